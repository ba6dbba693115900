"""Faults during execution on the MuJoCo LWR-4: a push, sensor noise, a sudden frequency change, torque
saturation. The robot recovers, the learning gate keeps the push out of the P-TP, torques never exceed
the limits and every saturation is counted. The push and noise tests run the paper's configuration (FEL's gate
on ``|tau_b|``, the values measured with it); the frequency step is measured with both."""

import math

import numpy as np
import pytest
import torch

from pcmp_torch.experiments.learning import frozen_sse, without_feedforward
from pcmp_torch.presets import PAPER, make_skill
from pcmp_torch.runtime import Runner
from pcmp_torch.tasks import swing_task

pytestmark = pytest.mark.slow  # long tests (pytest --durations=0): not in the inner loop

F = 0.5  # Hz


def _paper(task, freq_hz):
    """A runner of the paper's configuration (Gaussian P-TP, FEL at iota 10)."""
    skill = make_skill(task, 2 * math.pi * freq_hz, freq_basis=PAPER["freq_basis"])
    return Runner(task, skill, PAPER["rate"], learner=PAPER["learner"])


def _learned_state():
    task = swing_task()
    r = _paper(task, F)
    r.execute(F, periods=8)  # 16 s of learning
    return task, r.state_dict()


def _resume(task, state, gate):
    r = _paper(task, F)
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
    r = _paper(task, 1.0)
    r.execute(1.0, periods=3)
    noisy = r.execute(1.0, periods=3, reset=False, noise_std=1e-3)
    assert all(np.isfinite(x["sse"]) for x in noisy)
    assert noisy[-1]["sse"] < 0.85 * noisy[0]["sse"]  # learning goes on under noise: measured 90.7 -> 61.7
    # a sudden change from 1 Hz to 0.75 Hz: the P-AFO follows and tracking stays bounded
    recs = r.execute(lambda t: 0.75, periods=4, reset=False)
    omega = torch.tensor(r.log.omega[-100:])
    assert float((omega - 2 * math.pi * 0.75).abs().max()) < 0.15  # measured 0.065 rad/s
    assert recs[-1]["sse"] < 0.5 * noisy[-1]["sse"]  # measured 14.2 vs 61.7


def test_the_default_stays_bounded_through_a_step_of_the_leaders_frequency():
    """The task's preset (MemoryFEL on the poly P-TP) learned at 1 Hz, then the leader steps to 0.75 Hz with
    learning on while the P-AFO adapts (benchmarks/frequency_step.py): the error rises above no feed-forward in the
    transition (measured max 1.62x no-FF, 138 saturated joint-steps: MemoryFEL at resolution 0 on a drifting
    Omega, docs "A step of the leader's frequency") and is back to 5.8% of no-FF 8 periods after the step."""
    task = swing_task()
    r = Runner(task, make_skill(task, 2 * math.pi))
    r.execute(1.0, periods=6)
    after = r.execute(lambda t: 0.75, periods=8, reset=False)
    no_ff = frozen_sse(task, without_feedforward(r.skill), 0.75)["sse"]
    assert all(np.isfinite(x["sse"]) for x in after)
    assert max(x["sse"] for x in after) < 3.0 * no_ff
    assert after[-1]["sse"] < 0.15 * no_ff and after[-1]["saturations"] == 0


def test_saturation_never_exceeded_and_counted():
    """A 400 N shove for 0.3 s: on every step the applied torque is the command plus compensation
    clipped to the limits, each clipped joint is counted, and FEL's anti-windup mask (the plant's
    last_saturated) leaves the weights of a joint saturated on the previous step unchanged."""
    task = swing_task()
    r = Runner(task, make_skill(task, 2 * math.pi))
    plant = r.plant
    step_array = plant.step_array
    seen = {"steps": 0, "clipped": np.zeros(plant.n, dtype=int), "frozen": 0, "learned": 0}
    prev_w = [None]

    def checked_step(tau, qdd_ref=None):
        total = tau + plant.compensation_torque(qdd_ref=qdd_ref)
        out = step_array(tau, qdd_ref)
        applied = plant.applied_torque.numpy()
        assert np.array_equal(applied, np.clip(total, plant.tau_min, plant.tau_max))
        assert np.array_equal(plant.last_saturated, applied != total)
        seen["steps"] += 1
        seen["clipped"] += plant.last_saturated
        return out

    def shove(runner):
        runner.plant.set_external_wrench("link7", (0.0, 0.0, -400.0 if 1.0 <= runner.t < 1.3 else 0.0))
        # called after the control step (FEL already applied with active = ~last_saturated)
        w = runner.skill.ptp.weight.detach()
        if prev_w[0] is not None and runner.plant.last_saturated.any():
            frozen = torch.from_numpy(runner.plant.last_saturated)
            assert torch.equal(w[frozen], prev_w[0][frozen])
            seen["frozen"] += 1
            seen["learned"] += not torch.equal(w[~frozen], prev_w[0][~frozen])  # the others learn meanwhile
        prev_w[0] = w.clone()

    plant.step_array = checked_step
    recs = r.execute(1.0, periods=2, hook=shove)
    assert seen["steps"] == 2000
    assert sum(x["saturations"] for x in recs) == int(seen["clipped"].sum()) == int(plant.saturation_count.sum())
    print(f"saturated joint-steps {seen['clipped'].tolist()}, learning steps with a frozen joint {seen['frozen']}")
    # measured (the default safe step: the LWR-4's torque and rate limits): [0, 135, 0, 35, 0, 0, 0] saturated
    # joint-steps, 162 learning steps with a frozen joint, in 60 of which the other joints learned (in the others
    # the safe step's limits held them too: a rate- or torque-limited joint does not learn)
    assert 100 <= seen["clipped"].sum() <= 250 and seen["clipped"][[0, 2, 4, 5, 6]].sum() == 0
    print(f"learning steps with a frozen joint in which the others learned: {seen['learned']}")
    assert 100 <= seen["frozen"] <= 250 and 0.25 * seen["frozen"] <= seen["learned"] <= seen["frozen"]
