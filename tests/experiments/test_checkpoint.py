"""Interrupted learning: stopping at a period boundary and resuming from a checkpoint gives exactly
the run that never stopped; bad checkpoints are refused; a failed save never replaces a good file."""

import math
import pickle

import pytest
import torch

from pcmp_torch import checkpoint
from pcmp_torch.presets import make_skill
from pcmp_torch.runtime import Runner
from pcmp_torch.tasks import swing_task


def _runner(task, rls=False):
    return Runner(task, make_skill(task, 2 * math.pi), rls=rls)


@pytest.mark.slow
@pytest.mark.parametrize("rls", [False, True])
def test_resume_is_bit_identical(tmp_path, rls):
    task = swing_task()
    straight = _runner(task, rls)
    straight.execute(1.0, periods=2, learn=False)
    straight.execute(1.0, periods=3, reset=False)

    first = _runner(task, rls)
    first.execute(1.0, periods=2, learn=False)
    first.execute(1.0, periods=1, reset=False)
    path = checkpoint.save(first.state_dict(), tmp_path / "run.ckpt")
    del first
    resumed = _runner(task, rls)
    resumed.load_state_dict(checkpoint.load(path))
    resumed.execute(1.0, periods=2, reset=False)

    assert [r["sse"] for r in resumed.log.periods] == [r["sse"] for r in straight.log.periods]
    assert torch.equal(resumed.skill.ptp.weight, straight.skill.ptp.weight)
    assert torch.equal(resumed.skill.dmp.weight, straight.skill.dmp.weight)
    assert torch.equal(resumed.q, straight.q) and torch.equal(resumed.qd, straight.qd)
    assert resumed.t == straight.t


def test_corrupted_and_mismatched_checkpoints_refused(tmp_path):
    task = swing_task()
    r = _runner(task)
    with pytest.raises(RuntimeError, match="before the first"):
        r.state_dict()  # nothing to checkpoint yet
    r.execute(1.0, periods=1, learn=False)
    path = checkpoint.save(r.state_dict(), tmp_path / "good.ckpt")
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="path"):
        checkpoint.load(bad)
    (tmp_path / "junk.ckpt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="path"):
        checkpoint.load(tmp_path / "junk.ckpt")
    sd = checkpoint.load(path)
    sd["robot"] = "panda_elbow"
    with pytest.raises(ValueError, match="state_dict"):
        _runner(task).load_state_dict(sd)
    with pytest.raises(ValueError, match="RLS"):
        _runner(task, rls=True).load_state_dict(checkpoint.load(path))
    old = checkpoint.load(path)
    del old["plant"]["qd_old"]  # a plant state from another version
    fresh = _runner(task)
    w0 = fresh.skill.ptp.weight.detach().clone()
    with pytest.raises(ValueError, match="qd_old"):
        fresh.load_state_dict(old)
    assert torch.equal(fresh.skill.ptp.weight, w0)  # refused before anything was loaded


def test_failed_save_keeps_previous_file(tmp_path):
    path = checkpoint.save({"x": torch.ones(3)}, tmp_path / "c.ckpt")
    with pytest.raises((AttributeError, TypeError, pickle.PicklingError)):
        checkpoint.save({"x": lambda: 0}, path)
    assert torch.equal(checkpoint.load(path)["x"], torch.ones(3))
    assert not (tmp_path / "c.ckpt.tmp").exists()


@pytest.mark.slow
def test_resume_with_memory_fel_and_deficit_signal_is_bit_identical(tmp_path):
    """The recommended configuration's learner state (MemoryFEL's covariance) and the deficit signal's
    acceleration estimate travel through a checkpoint file."""
    task = swing_task()

    def runner():
        return Runner(task, make_skill(task, 2 * math.pi, freq_basis="poly"), learner="memory", signal="deficit")

    straight = runner()
    straight.execute(1.0, periods=2)
    straight.execute(1.0, periods=1, reset=False)
    first = runner()
    first.execute(1.0, periods=2)
    resumed = runner()
    resumed.load_state_dict(checkpoint.load(checkpoint.save(first.state_dict(), tmp_path / "run.ckpt")))
    resumed.execute(1.0, periods=1, reset=False)
    assert torch.equal(straight.skill.ptp.weight, resumed.skill.ptp.weight)
    assert torch.equal(straight.q, resumed.q) and torch.equal(straight.fel.C, resumed.fel.C)
