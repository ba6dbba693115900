"""Runner back ends: the fused control step (eager, AOTInductor) reproduces the reference loop on the
MuJoCo LWR-4, with learning, RLS, the commanded-frequency drive and checkpoint resume; the runtime's
runner, re-exported here, on its default plant."""

import math

import pytest
import torch

from pcmp_torch.presets import make_skill
from pcmp_torch.runtime import Runner
from pcmp_torch.tasks import swing_task

pytestmark = pytest.mark.slow  # long tests (pytest --durations=0): not in the inner loop


@pytest.fixture(scope="module")
def task():
    return swing_task()


def _run(task, backend, rls=False, commanded=False, periods=2):
    r = Runner(task, make_skill(task, 2 * math.pi), rls=rls, commanded=commanded, backend=backend, gate=8.0)
    recs = r.execute(1.0, periods=periods, baseline_periods=1, log_every=1)
    return r, recs


@pytest.mark.parametrize(("backend", "rls", "commanded"), [("eager", False, True), ("eager", True, False), ("aoti", False, False)])
def test_fused_runner_matches_reference(task, backend, rls, commanded):
    ref, rec_ref = _run(task, "reference", rls, commanded)
    fast, rec_fast = _run(task, backend, rls, commanded)
    q_ref, q_fast = torch.stack(ref.log.q), torch.stack(fast.log.q)
    assert q_ref.shape == q_fast.shape == (2000, 7)
    assert float((q_ref - q_fast).abs().max()) < 1e-10
    torch.testing.assert_close(fast.skill.ptp.weight, ref.skill.ptp.weight, rtol=0, atol=1e-10)
    torch.testing.assert_close(fast.skill.dmp.weight, ref.skill.dmp.weight, rtol=0, atol=1e-10)
    for a, b in zip(rec_ref, rec_fast, strict=True):
        assert a["sse"] == pytest.approx(b["sse"], rel=1e-9)
        assert (a["gated"], a["saturations"]) == (b["gated"], b["saturations"])
    assert rec_ref[1]["gated"] > 0  # the gate was exercised
    assert int(fast.fel.updates) == int(ref.fel.updates) > 0
    for a, b in zip(list(ref.state.osc) + list(ref.state.dmp), list(fast.state.osc) + list(fast.state.dmp), strict=True):
        torch.testing.assert_close(b, a, rtol=0, atol=1e-10)


def test_fused_runner_resumes_from_checkpoint(task):
    """Stopping after one period and resuming in a new eager-backend runner gives the uninterrupted run."""
    whole, _ = _run(task, "eager")
    first = Runner(task, make_skill(task, 2 * math.pi), backend="eager", gate=8.0)
    first.execute(1.0, periods=1, baseline_periods=1, log_every=1)
    second = Runner(task, make_skill(task, 2 * math.pi), backend="eager", gate=8.0)
    second.load_state_dict(first.state_dict())
    second.execute(1.0, periods=1, reset=False, log_every=1)
    assert torch.equal(second.skill.ptp.weight, whole.skill.ptp.weight)
    assert torch.equal(second.q, whole.q)


def test_experiments_learning_re_exports_the_runtime_runner(task):
    """``experiments.learning.Runner`` is the runtime's; its default plant is the task's MujocoPlant, and
    an explicit one gives the same run bit for bit."""
    from pcmp_torch import runtime
    from pcmp_torch.experiments import learning
    from pcmp_torch.sim import MujocoPlant

    assert learning.Runner is runtime.Runner and learning.Log is runtime.Log
    default = Runner(task, make_skill(task, 4 * math.pi))
    assert isinstance(default.plant, MujocoPlant) and default.plant.compensation == task.compensation
    explicit = Runner(task, make_skill(task, 4 * math.pi), plant=MujocoPlant(task.robot, compensation=task.compensation))
    assert default.execute(2.0, periods=2) == explicit.execute(2.0, periods=2)
    assert torch.equal(default.q, explicit.q)


@pytest.mark.parametrize("freq_basis", ["poly", "gaussian"])
def test_make_skill_is_float64_whatever_the_default_dtype(task, freq_basis):
    """The skill of a float32-default process (the ``learn`` command, a Ray worker) equals the one of a
    float64-default process bit for bit: constants and the P-DMP fit are computed in float64."""
    ref = make_skill(task, 2 * math.pi, freq_basis=freq_basis).state_dict()
    torch.set_default_dtype(torch.float32)
    try:
        other = make_skill(task, 2 * math.pi, freq_basis=freq_basis).state_dict()
        assert torch.get_default_dtype() == torch.float32  # restored
    finally:
        torch.set_default_dtype(torch.float64)
    assert ref.keys() == other.keys()
    for k, v in ref.items():
        if isinstance(v, torch.Tensor):
            assert v.dtype == other[k].dtype and torch.equal(v, other[k]), k
        else:
            assert v == other[k], k
