"""The runner over the Plant protocol, driven on a torch-only plant (no MuJoCo): the same closed loop as
one written out by hand, learning of the plant's inverse dynamics, saturation counts, checkpoint resume,
the fused step, timings and the errors for bad arguments."""

import copy
import math

import pytest
import torch

from pcmp_torch import CompliantController
from pcmp_torch.presets import make_skill
from pcmp_torch.runtime import Runner, Timings

from .torch_plant import point_task, torch_plant

F = 2.0  # Hz: 500 control steps per period
OMEGA = 2 * math.pi * F


@pytest.fixture(scope="module")
def task():
    return point_task()


def test_runner_is_the_closed_loop_written_out(task):
    """Learning off, the runner's trajectory and SSE are those of the loop of Fig. 1 written out here with
    the modules and the plant: leader ``cos(Omega t)`` -> P-CMP -> ``tau_b + tau_f`` -> plant."""
    skill = make_skill(task, OMEGA)
    runner = Runner(task, skill, plant=torch_plant())
    recs = runner.execute(F, periods=1, learn=False, log_every=1)

    d1 = task.derivatives()[0]
    ctrl = CompliantController(task.kp, task.kd()).double()
    state = skill.initial_state((), phase=0.0, omega=OMEGA, coef=0.0, y0=task.path[0])
    a = state.osc.a.clone()
    a[1] = 1.0
    state = state._replace(osc=state.osc._replace(a=a), dmp=state.dmp._replace(z=d1[0].clone()))
    plant = torch_plant()
    q, qd = plant.reset(task.path[0], OMEGA * d1[0])
    leader, sse, qs = 0.0, 0.0, []
    with torch.no_grad():
        for _ in range(500):
            leader = (leader + OMEGA * 1e-3) % (2 * math.pi)
            state, h = skill.step(state, torch.tensor(math.cos(leader)), 1e-3)
            q, qd = plant.step(ctrl(h.p, h.pd, h.pdd, q, qd) + h.tau_f)
            sse += float(((h.p - q) ** 2).sum())
            qs.append(q)
    torch.testing.assert_close(torch.stack(runner.log.q), torch.stack(qs), rtol=0, atol=1e-12)
    assert recs[0]["sse"] == pytest.approx(sse, rel=1e-12)
    assert runner.t == pytest.approx(0.5) and recs[0]["freq_hz"] == F


def test_memory_fel_learns_the_plants_inverse_dynamics(task):
    """MemoryFEL on the deficit signal (the plant's own_mass_matrix) removes > 99% of the tracking SSE and its
    P-TP approaches the torque the plant needs on the motion, ``m qdd + b qd + g``."""
    skill = make_skill(task, OMEGA, freq_basis="poly")
    plant = torch_plant()
    runner = Runner(task, skill, learner="memory", signal="deficit", plant=plant)
    recs = runner.execute(F, periods=6, baseline_periods=1)
    assert [r["learning"] for r in recs] == [False] + [True] * 5
    assert recs[-1]["sse"] < 0.01 * recs[0]["sse"]
    phase = task.phase_samples()
    d1, d2 = task.derivatives()
    with torch.no_grad():
        tau_f = skill.ptp(phase, torch.full_like(phase, OMEGA))
    need = plant.torque(OMEGA * d1, OMEGA**2 * d2)
    assert float((tau_f - need).norm() / need.norm()) < 0.1


def test_saturations_are_the_plants(task):
    """A torque limit the motion exceeds: every clipped joint-step is in the records, and only on that joint."""
    plant = torch_plant(tau_max=(200.0, 4.0))
    recs = Runner(task, make_skill(task, OMEGA), plant=plant).execute(F, periods=2)
    assert sum(r["saturations"] for r in recs) == int(plant.saturations.sum()) > 0
    assert int(plant.saturations[0]) == 0


def test_resume_from_state_dict_is_bit_identical(task):
    def runner():
        return Runner(task, make_skill(task, OMEGA), plant=torch_plant(tau_max=(200.0, 6.0)))  # MemoryFEL, its C too

    straight = runner()
    straight.execute(F, periods=1)
    straight.execute(F, periods=2, reset=False)
    first = runner()
    first.execute(F, periods=1)
    resumed = runner()
    resumed.load_state_dict(copy.deepcopy(first.state_dict()))
    resumed.execute(F, periods=2, reset=False)
    assert resumed.log.periods == straight.log.periods and sum(r["saturations"] for r in straight.log.periods) > 0
    assert torch.equal(resumed.skill.ptp.weight, straight.skill.ptp.weight)
    assert torch.equal(resumed.q, straight.q) and resumed.t == straight.t


def test_fused_step_on_a_torch_plant_equals_reference(task):
    runs = []
    for backend in ("reference", "eager"):
        r = Runner(task, make_skill(task, OMEGA), backend=backend, plant=torch_plant(tau_max=(200.0, 6.0)))
        recs = r.execute(F, periods=2, baseline_periods=1, log_every=1)
        runs.append((recs, torch.stack(r.log.q), r.skill.ptp.weight.detach().clone()))
    (rec_a, q_a, w_a), (rec_b, q_b, w_b) = runs
    torch.testing.assert_close(q_b, q_a, rtol=0, atol=1e-10)
    torch.testing.assert_close(w_b, w_a, rtol=0, atol=1e-10)
    assert [r["saturations"] for r in rec_a] == [r["saturations"] for r in rec_b] and rec_a[1]["saturations"] > 0


def _memory_run(task, backend, periods, freq_hz, plant=None):
    """A fresh poly skill learned by MemoryFEL on ``tau_b`` for ``periods`` on ``backend``: (records, q log, P-TP
    weights, C)."""
    r = Runner(task, make_skill(task, 2 * math.pi * freq_hz, freq_basis="poly"), learner="memory", signal="tau_b",
               backend=backend, plant=plant)
    recs = r.execute(freq_hz, periods=periods, log_every=1)
    return recs, torch.stack(r.log.q), r.skill.ptp.weight.detach().clone(), r.fel.C.clone()


def test_memory_fel_on_the_fused_step_equals_reference(task):
    """The model-free MemoryFEL (signal ``tau_b``) on the fused step: 2500 steps of learning in the closed loop
    equal the reference API to 1e-9 (trajectory, weights, covariance)."""
    (ra, qa, wa, ca), (rb, qb, wb, cb) = (_memory_run(task, b, 5, F, torch_plant()) for b in ("reference", "eager"))
    torch.testing.assert_close(qb, qa, rtol=0, atol=1e-9)
    torch.testing.assert_close(wb, wa, rtol=0, atol=1e-9)
    torch.testing.assert_close(cb, ca, rtol=0, atol=1e-9)
    assert ra[-1]["sse"] < 0.2 * ra[0]["sse"] and [x["sse"] for x in rb] == pytest.approx([x["sse"] for x in ra], rel=1e-9)


@pytest.mark.slow
def test_memory_fel_on_aoti_equals_reference_on_the_lwr4():
    """The same on the LWR-4 swing (MuJoCo) through AOTInductor: 1e4 steps at 1 Hz, equal to 1e-9."""
    from pcmp_torch.tasks import swing_task

    lwr = swing_task()
    (ra, qa, wa, ca), (rb, qb, wb, cb) = (_memory_run(lwr, b, 10, 1.0) for b in ("reference", "aoti"))
    torch.testing.assert_close(qb, qa, rtol=0, atol=1e-9)
    torch.testing.assert_close(wb, wa, rtol=0, atol=1e-9)
    torch.testing.assert_close(cb, ca, rtol=0, atol=1e-9)
    assert ra[-1]["sse"] < 0.02 * ra[0]["sse"]


def test_a_float32_plant_gives_the_float64_loop_to_its_precision(task):
    q = []
    for dtype in (torch.float64, torch.float32):
        r = Runner(task, make_skill(task, OMEGA), plant=torch_plant(dtype=dtype))
        r.execute(F, periods=1, learn=False)
        assert r.q.dtype == torch.float64
        q.append(torch.stack(r.log.q))
    torch.testing.assert_close(q[1], q[0], rtol=0, atol=1e-4)


def test_timings_count_every_step(task):
    timings = Timings()
    Runner(task, make_skill(task, OMEGA), plant=torch_plant()).execute(F, periods=1, timings=timings)
    assert timings.calls == {"control": 500, "plant": 500}
    us = timings.per_call_us()
    assert us["control"] > 0 and us["plant"] > 0
    with pytest.raises(ValueError, match="part"):
        timings.timed("loop", print)


BAD_RUNNER = [
    ({"backend": "jit"}, ValueError, "backend"),
    ({"learner": "adam"}, ValueError, "learner"),
    ({"signal": "tau_u"}, ValueError, "signal"),
    ({"signal": "deficit", "backend": "eager"}, ValueError, "backend"),
    ({"dt": 0.0}, ValueError, "dt"),
    ({"accel_cutoff_hz": -1.0}, ValueError, "accel_cutoff_hz"),
    ({"plant": object()}, TypeError, "plant"),
    ({"plant": torch_plant(dt=2e-3)}, ValueError, "plant"),
]


@pytest.mark.parametrize(("kwargs", "exc", "name"), BAD_RUNNER)
def test_bad_runner_arguments_are_named(task, kwargs, exc, name):
    kwargs = {"plant": torch_plant(), **kwargs}
    with pytest.raises(exc, match=f"^{name}"):
        Runner(task, make_skill(task, OMEGA), **kwargs)


def test_deficit_signal_needs_an_own_model(task):
    class NoOwnModel:
        def __init__(self):
            self.inner = torch_plant()

        def __getattr__(self, name):
            if name == "own_mass_matrix":
                raise AttributeError(name)
            return getattr(self.inner, name)

    with pytest.raises(ValueError, match="^plant: signal='deficit'"):
        Runner(task, make_skill(task, OMEGA), signal="deficit", plant=NoOwnModel())


def test_skill_of_another_size_is_refused(task):
    other = point_task()
    other.path = torch.zeros(100, 3)
    with pytest.raises(ValueError, match="^skill"):
        Runner(task, make_skill(other, OMEGA), plant=torch_plant())


BAD_EXECUTE = [
    ({}, ValueError, "periods/seconds"),
    ({"periods": 1, "seconds": 1.0}, ValueError, "periods/seconds"),
    ({"periods": 0}, ValueError, "periods"),
    ({"periods": 1.5}, TypeError, "periods"),
    ({"seconds": -1.0}, ValueError, "seconds"),
    ({"seconds": 0.1, "window": 0.5}, ValueError, "seconds/window"),
    ({"periods": 1, "window": -0.5}, ValueError, "window"),
    ({"periods": 1, "freq_hz": -1.0}, ValueError, "freq_hz"),
    ({"periods": 1, "freq_hz": "fast"}, TypeError, "freq_hz"),
    ({"periods": 1, "freq_hz": lambda t: 0.0}, ValueError, "freq_hz"),
    ({"periods": 1, "log_every": 0}, ValueError, "log_every"),
    ({"periods": 1, "baseline_periods": -1}, ValueError, "baseline_periods"),
    ({"periods": 1, "noise_std": -0.1}, ValueError, "noise_std"),
    ({"periods": 1, "hook": 3}, TypeError, "hook"),
]


@pytest.mark.parametrize(("kwargs", "exc", "name"), BAD_EXECUTE)
def test_bad_execute_arguments_are_named_and_change_nothing(task, kwargs, exc, name):
    runner = Runner(task, make_skill(task, OMEGA), plant=torch_plant())
    kwargs = {"freq_hz": F, **kwargs}
    with pytest.raises(exc, match=f"^{name}"):
        runner.execute(**kwargs)
    assert runner.t == 0.0 and not runner.log.periods
