"""Faults during execution on the MuJoCo LWR-4: a push, sensor noise, a sudden frequency change, torque
saturation. The robot recovers, the learning gate keeps the push out of the P-TP, torques never exceed
the limits and every saturation is counted."""

import math

import numpy as np
import pytest
import torch

from pcmp_torch.experiments.learning import Runner, make_skill
from pcmp_torch.experiments.tasks import swing_task

pytestmark = pytest.mark.slow  # long tests (pytest --durations=0): not in the inner loop

F = 0.5  # Hz


def _learned_state():
    task = swing_task()
    r = Runner(task, make_skill(task, 2 * math.pi * F))
    r.execute(F, periods=8)  # 16 s of learning
    return task, r.state_dict()


def _resume(task, state, gate):
    r = Runner(task, make_skill(task, 2 * math.pi * F))
    r.load_state_dict(state)
    r.fel.gate = gate
    return r


def test_push_recovers_and_gate_keeps_it_out_of_the_primitive():
    task, state = _learned_state()
    t0 = state["t"]
    push = (t0 + 2.8, t0 + 3.0)  # 0.2 s, in the middle of the second period

    def hook(runner):
        runner.plant.set_external_wrench("link4", (0.0, 60.0 if push[0] <= runner.t < push[1] else 0.0, 0.0))

    results = {}
    for gate in (None, 6.0):
        clean = _resume(task, state, gate)
        clean.execute(F, periods=4, reset=False)
        pushed = _resume(task, state, gate)
        recs = pushed.execute(F, periods=4, reset=False, hook=hook)
        change = (pushed.skill.ptp.weight - clean.skill.ptp.weight).detach().norm()
        results[gate] = float(change / clean.skill.ptp.weight.detach().norm())
        before, during, _, after = (r["sse"] for r in recs)
        print(f"gate {gate}: SSE per period {[round(r['sse'], 3) for r in recs]}")
        assert during > 2 * before  # the push is felt
        assert after < 1.5 * before  # and two periods later the robot is back on its learned level
        if gate is not None:
            assert recs[1]["gated"] > 0 and recs[0]["gated"] == 0
    print(f"relative P-TP change caused by the push: no gate {results[None]:.4f}, gate {results[6.0]:.4f}")
    assert results[6.0] < 0.75 * results[None]  # measured: the gate removes ~45% of the imprint


def test_sensor_noise_and_frequency_change():
    task = swing_task()
    r = Runner(task, make_skill(task, 2 * math.pi))
    r.execute(1.0, periods=3)
    noisy = r.execute(1.0, periods=3, reset=False, noise_std=1e-3)
    assert all(np.isfinite(x["sse"]) for x in noisy)
    # a sudden change from 1 Hz to 0.75 Hz: the P-AFO follows and tracking stays bounded
    recs = r.execute(lambda t: 0.75, periods=4, reset=False)
    omega = torch.tensor(r.log.omega[-100:])
    assert float((omega - 2 * math.pi * 0.75).abs().max()) < 0.05 * 2 * math.pi
    assert recs[-1]["sse"] < 2 * noisy[-1]["sse"] + 50


def test_saturation_never_exceeded_and_counted():
    task = swing_task()
    r = Runner(task, make_skill(task, 2 * math.pi))

    def shove(runner):
        runner.plant.set_external_wrench("link7", (0.0, 0.0, -400.0 if 1.0 <= runner.t < 1.3 else 0.0))

    recs = r.execute(1.0, periods=2, hook=shove)
    assert sum(x["saturations"] for x in recs) > 0
    applied = r.plant.applied_torque.numpy()
    assert np.all(applied <= r.plant.tau_max + 1e-12) and np.all(applied >= r.plant.tau_min - 1e-12)
