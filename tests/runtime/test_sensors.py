"""The sensor model: a SensedPlant is a Plant (and passes the own model through), transparent with every
option off, its noise of the asked std, positions on the encoder's grid within half a level, the differenced,
filtered and delayed measurements as defined, seeded, checkpointed bit for bit, and a learning run on the
LWR-4 through noisy, quantised, differenced sensors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from pcmp_torch import checkpoint
from pcmp_torch.presets import MODEL_BASED, RECOMMENDED, make_skill
from pcmp_torch.runtime import ArrayPlant, OwnModel, Runner, SensedPlant, check_plant
from pcmp_torch.runtime.sensors import MAX_BITS
from pcmp_torch.sim import MujocoPlant
from pcmp_torch.tasks import swing_task

from ..helpers import defaults
from .torch_plant import point_task, torch_plant

DT = 1e-3


class VelocityPlant:
    """Joints that move at the commanded velocity: ``qd = tau``, ``q += tau dt`` (the protocol's members only,
    no own model): a known position signal for the velocity estimates."""

    def __init__(self, n: int = 2) -> None:
        self.n, self.dt = n, DT
        self.saturated = torch.zeros(n, dtype=torch.bool)
        self.saturations = torch.zeros(n, dtype=torch.int64)
        self.reset()

    def reset(self, q=None, qd=None):
        self._q = torch.zeros(self.n, dtype=torch.float64) if q is None else q.clone()
        self._qd = torch.zeros(self.n, dtype=torch.float64) if qd is None else qd.clone()
        return self.state()

    def step(self, tau):
        self._qd = tau.to(torch.float64).clone()
        self._q = self._q + self.dt * self._qd
        return self.state()

    def state(self):
        return self._q.clone(), self._qd.clone()

    def state_dict(self):
        return {"q": self._q.clone(), "qd": self._qd.clone()}

    def load_state_dict(self, sd):
        self._q, self._qd = sd["q"].clone(), sd["qd"].clone()


def _lwr4() -> MujocoPlant:
    return MujocoPlant("lwr4", compensation="full")


def _drive(plant, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Reset ``plant`` (a SensedPlant) and drive it with a torque of 3 Nm at 0.5-1.1 Hz per joint; returns the
    measured and the true ``q, qd`` ``[steps + 1, n]`` (row 0: the reset)."""
    q, qd = plant.reset()
    meas, true = [(q.numpy(), qd.numpy())], [tuple(x.numpy() for x in plant.true_state())]
    freqs = 0.5 + 0.1 * np.arange(plant.n)
    for k in range(steps):
        meas.append(plant.step_array(3.0 * np.sin(2 * math.pi * freqs * k * DT)))
        true.append(tuple(x.numpy() for x in plant.true_state()))
    return (*(np.array(x) for x in zip(*meas, strict=True)), *(np.array(x) for x in zip(*true, strict=True)))


def test_a_sensed_plant_is_a_plant_and_passes_the_own_model_through():
    sensed = SensedPlant(_lwr4(), noise_std=1e-3, bits=20, velocity="differenced")
    check_plant(sensed, 7, DT)
    assert isinstance(sensed, ArrayPlant) and isinstance(sensed, OwnModel)
    q = torch.linspace(-0.5, 0.5, 7, dtype=torch.float64)
    torch.testing.assert_close(sensed.own_mass_matrix(q), sensed.plant.own_mass_matrix(q), rtol=0, atol=0)
    plain = SensedPlant(VelocityPlant())
    check_plant(plain, 2, DT)
    assert not isinstance(plain, OwnModel)
    with pytest.raises(ValueError, match="^plant: signal='deficit'"):
        Runner(point_task(), make_skill(point_task(), 2 * math.pi), signal="deficit", plant=plain)


def test_with_every_option_off_a_run_is_the_plants_bit_for_bit():
    """Torch plant (the tensor path) and MuJoCo LWR-4 (the array path), learning on: records, trajectory and
    weights equal."""
    for task, make, freq in ((point_task(), torch_plant, 2.0), (swing_task(), _lwr4, 1.0)):
        runs = []
        for plant in (make(), SensedPlant(make())):
            r = Runner(task, make_skill(task, 2 * math.pi * freq), plant=plant)
            runs.append((r.execute(freq, periods=1, log_every=1), r))
        (recs, a), (recs_s, b) = runs
        assert recs == recs_s
        assert torch.equal(torch.stack(a.log.q), torch.stack(b.log.q))
        assert torch.equal(a.skill.ptp.weight, b.skill.ptp.weight) and torch.equal(a.q, b.q) and torch.equal(a.qd, b.qd)


def test_position_and_velocity_noise_have_the_asked_std():
    """``N = 7 x 3000`` samples: the sample std is within 5 of its standard errors (``std / sqrt(2 N)``) of
    the asked one, the mean within 5 of ``std / sqrt(N)`` of 0."""
    std, vstd, steps = 1e-3, 2e-2, 3000
    q, qd, q_true, qd_true = _drive(SensedPlant(_lwr4(), noise_std=std, velocity_noise_std=vstd), steps)
    for err, s in ((q - q_true, std), (qd - qd_true, vstd)):
        n_samples = err.size
        assert abs(err.std() / s - 1) < 5 / math.sqrt(2 * n_samples), err.std()
        assert abs(err.mean()) < 5 * s / math.sqrt(n_samples), err.mean()
    assert np.isfinite(qd).all() and np.abs(q_true).max() > 0.05  # the robot moved


@pytest.mark.parametrize("bits", [12, 20])
def test_positions_lie_on_the_encoder_grid_within_half_a_level(bits):
    level = 2 * math.pi / 2**bits
    q, _, q_true, _ = _drive(SensedPlant(_lwr4(), bits=bits), 2000)
    err = np.abs(q - q_true)
    assert err.max() <= 0.5 * level * (1 + 1e-9)
    assert err.max() > 0.4 * level  # rounded to the nearest level, and the motion crossed many
    np.testing.assert_array_equal(np.round(q / level) * level, q)


@pytest.mark.parametrize("velocity", ["differenced", "filtered"])
def test_differenced_velocity_is_the_backward_difference_of_the_measured_positions(velocity):
    """From the first step after reset on (difference to the reset's measured position); the filter is the
    first-order recursion on that difference, started at the reset velocity."""
    sensed = SensedPlant(_lwr4(), noise_std=1e-4, bits=20, velocity=velocity, cutoff_hz=30.0)
    q, qd, _, qd_true = _drive(sensed, 500)
    diff = (q[1:] - q[:-1]) / DT
    if velocity == "differenced":
        np.testing.assert_array_equal(qd[1:], diff)
    else:
        a = -math.expm1(-2 * math.pi * 30.0 * DT)
        v, expected = qd_true[0], []
        for d in diff:
            v = v + a * (d - v)
            expected.append(v)
        np.testing.assert_array_equal(qd[1:], np.array(expected))
    np.testing.assert_array_equal(qd[0], qd_true[0])  # the reset returns the velocity it set


@pytest.mark.parametrize("cutoff_hz", [5.0, 40.0])
def test_the_filters_step_response_is_the_first_order_filters(cutoff_hz):
    """A velocity step of 1 rad/s at rest: ``1 - exp(-2 pi cutoff_hz t)`` at every sample (the filter is
    discretised to match it there), ``1 - 1/e`` after one time constant."""
    sensed = SensedPlant(VelocityPlant(), velocity="filtered", cutoff_hz=cutoff_hz)
    sensed.reset()
    steps = round(5 / (2 * math.pi * cutoff_hz * DT))
    out = np.array([sensed.step(torch.ones(2, dtype=torch.float64))[1].numpy() for _ in range(steps)])
    t = DT * np.arange(1, steps + 1)
    np.testing.assert_allclose(out, np.tile(-np.expm1(-2 * math.pi * cutoff_hz * t)[:, None], (1, 2)), rtol=0, atol=1e-9)
    tau_steps = round(1 / (2 * math.pi * cutoff_hz * DT))
    assert out[tau_steps - 1, 0] == pytest.approx(1 - math.exp(-1), abs=2 * 2 * math.pi * cutoff_hz * DT)


@pytest.mark.parametrize("velocity", ["differenced", "filtered", "true"])
def test_the_delay_returns_the_measurement_of_delay_steps_before(velocity):
    delay, opts = 3, {"noise_std": 1e-3, "bits": 16, "velocity": velocity, "seed": 5}
    q, qd, *_ = _drive(SensedPlant(_lwr4(), **opts), 200)
    sensed = SensedPlant(_lwr4(), delay=delay, **opts)
    q_d, qd_d, q_true, _ = _drive(sensed, 200)
    np.testing.assert_array_equal(q_d[delay:], q[:-delay])
    np.testing.assert_array_equal(qd_d[delay:], qd[:-delay])
    np.testing.assert_array_equal(q_d[:delay + 1], np.tile(q[0], (delay + 1, 1)))  # the reset's, then
    np.testing.assert_array_equal(sensed.state()[0].numpy(), q_d[-1])
    np.testing.assert_array_equal(sensed.true_q.numpy(), q_true[-1])  # the true state is not delayed


def test_the_same_seed_gives_the_same_measurements_another_seed_others():
    opts = {"noise_std": 1e-3, "bits": 20, "velocity": "filtered"}
    a, b, c = (_drive(SensedPlant(_lwr4(), seed=s, **opts), 100)[:2] for s in (1, 1, 2))
    for x, y, z in zip(a, b, c, strict=True):
        np.testing.assert_array_equal(x, y)
        assert not np.array_equal(x, z)


BAD = [
    ({"noise_std": -1e-3}, ValueError, "noise_std"),
    ({"noise_std": math.nan}, ValueError, "noise_std"),
    ({"noise_std": "0.1"}, TypeError, "noise_std"),
    ({"bits": 0}, ValueError, "bits"),
    ({"bits": -3}, ValueError, "bits"),
    ({"bits": MAX_BITS + 1}, ValueError, "bits"),
    ({"bits": 20.0}, TypeError, "bits"),
    ({"velocity": "measured"}, ValueError, "velocity"),
    ({"cutoff_hz": 0.0}, ValueError, "cutoff_hz"),
    ({"cutoff_hz": math.inf}, ValueError, "cutoff_hz"),
    ({"velocity_noise_std": -1.0}, ValueError, "velocity_noise_std"),
    ({"velocity_noise_std": 0.1, "velocity": "differenced"}, ValueError, "velocity_noise_std"),
    ({"delay": -1}, ValueError, "delay"),
    ({"delay": 1.0}, TypeError, "delay"),
    ({"seed": -1}, ValueError, "seed"),
    ({"seed": True}, TypeError, "seed"),
]


@pytest.mark.parametrize(("kwargs", "exc", "name"), BAD)
def test_bad_arguments_are_named(kwargs, exc, name):
    with pytest.raises(exc, match=f"^{name}: "):
        SensedPlant(VelocityPlant(), **kwargs)


def test_a_plant_that_is_not_one_is_refused():
    with pytest.raises(TypeError, match="^plant: expected a runtime.Plant"):
        SensedPlant(object())


@pytest.mark.parametrize("preset", [RECOMMENDED, MODEL_BASED], ids=["recommended", "model-based"])
def test_the_memory_learners_run_through_noisy_quantised_differenced_sensors(preset):
    """The LWR-4 at 1 Hz, 1e-3 rad noise, 20 bits, differenced velocity, MemoryFEL on ``tau_b`` and on the deficit
    signal (through the wrapper's own model): every record and weight finite. (Whether it learns well there is a
    measurement, not a property: docs/runtime.md, "Sensors".)"""
    task = swing_task()
    skill = make_skill(task, 2 * math.pi, freq_basis=preset["freq_basis"])
    plant = SensedPlant(_lwr4(), noise_std=1e-3, bits=20, velocity="differenced")
    runner = Runner(task, skill, learner=preset["learner"], signal=preset["signal"], plant=plant)
    recs = runner.execute(1.0, periods=2, baseline_periods=1)
    assert [r["learning"] for r in recs] == [False, True] and all(math.isfinite(r["sse"]) for r in recs)
    weight = skill.ptp.weight.detach()
    assert bool(torch.isfinite(weight).all()) and float(weight.norm()) > 0


def test_a_checkpointed_run_resumes_bit_for_bit(tmp_path):
    """Through a checkpoint file (``torch.load(weights_only=True)``), with every part of the sensors' state in
    use (noise, grid, filter, delay line); the resumed wrapper is built with another seed (the generator's
    state comes from the checkpoint)."""
    task, freq = point_task(), 2.0
    opts = {"noise_std": 1e-3, "bits": 16, "velocity": "filtered", "cutoff_hz": 50.0, "delay": 2}

    def runner(seed: int) -> Runner:
        plant = SensedPlant(torch_plant(tau_max=(200.0, 6.0)), seed=seed, **opts)
        return Runner(task, make_skill(task, 2 * math.pi * freq), plant=plant)  # the task's preset: MemoryFEL

    straight = runner(3)
    straight.execute(freq, periods=1)
    straight.execute(freq, periods=1, reset=False)
    first = runner(3)
    first.execute(freq, periods=1)
    resumed = runner(4)
    resumed.load_state_dict(checkpoint.load(checkpoint.save(first.state_dict(), tmp_path / "run.ckpt")))
    resumed.execute(freq, periods=1, reset=False)
    assert resumed.log.periods == straight.log.periods
    assert torch.equal(resumed.skill.ptp.weight, straight.skill.ptp.weight)
    assert torch.equal(resumed.q, straight.q) and torch.equal(resumed.qd, straight.qd)
    for x, y in zip(resumed.plant.state(), straight.plant.state(), strict=True):
        assert torch.equal(x, y)


@pytest.mark.parametrize("change", [{"delay": 3}, {"bits": 12}, {"velocity": "differenced"}])
def test_a_state_of_other_sensors_is_refused_and_changes_nothing(change):
    opts = {"noise_std": 1e-3, "bits": 16, "velocity": "filtered", "delay": 2}
    source = SensedPlant(VelocityPlant(), **opts)
    source.reset(torch.ones(2, dtype=torch.float64))
    target = SensedPlant(VelocityPlant(), **{**opts, **change})
    before = target.state_dict()
    with pytest.raises(ValueError, match="^state_dict: "):
        target.load_state_dict(source.state_dict())
    after = target.state_dict()
    assert torch.equal(after["plant"]["q"], before["plant"]["q"])
    assert all(torch.equal(a, b) for a, b in zip(after["sensors"]["generators"], before["sensors"]["generators"],
                                                 strict=True))
    with pytest.raises(ValueError, match="^state_dict: not a SensedPlant state"):
        target.load_state_dict(before["plant"])


def test_measurements_stay_finite_on_a_coarse_noisy_grid():
    """1 bit (two levels per turn), 0.1 rad noise, the filtered difference: finite from finite states."""
    q, qd, *_ = _drive(SensedPlant(_lwr4(), noise_std=0.1, bits=1, velocity="filtered", cutoff_hz=1e4), 300)
    assert np.isfinite(q).all() and np.isfinite(qd).all()
    assert set(np.unique(np.round(q / math.pi))) <= {-1.0, 0.0, 1.0}


def test_the_documented_example_runs_as_written():
    """docs/runtime.md, "Sensors": the block runs as printed there; the records are finite and the measurement
    is not the true state."""
    text = (Path(__file__).parents[2] / "docs" / "runtime.md").read_text()
    section = text[text.index("## Sensors: what a robot measures"):]
    start = section.index("```python") + len("```python")
    scope: dict = {}
    exec(compile(section[start:section.index("```\n", start)], "docs/runtime.md", "exec"), scope)
    assert [r["learning"] for r in scope["records"]] == [False, True, True]
    assert all(math.isfinite(r["sse"]) for r in scope["records"])
    measured, true = scope["robot"].state()[0], scope["q_true"]
    assert 0 < float((measured - true).abs().max()) < 0.01


def test_a_sensed_batch_measures_each_robot_as_a_sensed_plant_with_its_seed():
    """Robot ``i`` of a :class:`SensedBatchedPlant` (noise, grid, filter and delay in use) is measured bit for bit
    as the same robot alone through a :class:`SensedPlant` seeded ``seed + i``, under the same torques."""
    from pcmp_torch.runtime import SensedBatchedPlant

    from .torch_plant import FRICTION, LOAD, BatchedTorchPlant, TorchPlant

    opts = {"noise_std": 1e-3, "bits": 16, "velocity": "filtered", "cutoff_hz": 50.0, "delay": 2, "seed": 5}
    masses = [(0.8, 0.5), (1.2, 0.7), (1.0, 1.0)]
    batch = SensedBatchedPlant(BatchedTorchPlant(masses, FRICTION, LOAD, 200.0), **opts)
    alone = [SensedPlant(TorchPlant(m, FRICTION, LOAD, (200.0, 200.0)), **{**opts, "seed": 5 + i})
             for i, m in enumerate(masses)]
    q0 = torch.tensor([[0.1, -0.2]] * 3, dtype=torch.float64)
    got = [batch.reset(q0, torch.zeros_like(q0))]
    want = [[s.reset(q0[i], torch.zeros(2, dtype=torch.float64)) for i, s in enumerate(alone)]]
    gen = torch.Generator().manual_seed(0)
    for _ in range(50):
        tau = torch.randn(3, 2, generator=gen, dtype=torch.float64)
        got.append(batch.step(tau))
        want.append([s.step(tau[i]) for i, s in enumerate(alone)])
    for (q, qd), rows in zip(got, want, strict=True):
        assert torch.equal(q, torch.stack([r[0] for r in rows])) and torch.equal(qd, torch.stack([r[1] for r in rows]))
    assert not torch.equal(got[-1][0][0], got[-1][0][1])  # other robots, other noise
    with pytest.raises(TypeError, match="^plant: expected a runtime.BatchedPlant"):
        SensedBatchedPlant(torch_plant())
    with pytest.raises(RuntimeError, match="reset"):
        SensedBatchedPlant(BatchedTorchPlant(masses, FRICTION, LOAD, 200.0)).step(torch.zeros(3, 2))


def test_a_batched_run_through_sensors_equals_single_runs_through_theirs():
    """BatchedRunner on a SensedBatchedPlant (noisy, quantised, differenced) learns what each run learns alone on
    a SensedPlant with its seed (the recommended MemoryFEL, eager): records and weights to 1e-9."""
    from pcmp_torch.runtime import SensedBatchedPlant
    from pcmp_torch.runtime.batched import BatchedRunner

    from .torch_plant import FRICTION, LOAD, BatchedTorchPlant, TorchPlant

    task = point_task()
    opts = {"noise_std": 1e-3, "bits": 20, "velocity": "differenced"}
    masses, freqs = [(0.8, 0.5), (1.2, 0.7)], [1.0, 1.25]
    skills = [make_skill(task, 2 * math.pi * f) for f in freqs]
    plant = SensedBatchedPlant(BatchedTorchPlant(masses, FRICTION, LOAD, 200.0), **opts)
    recs = BatchedRunner(task, skills, plant=plant).execute(freqs, periods=3, baseline_periods=1)
    for i, (m, f) in enumerate(zip(masses, freqs, strict=True)):
        skill = make_skill(task, 2 * math.pi * f)
        single = Runner(task, skill, backend="eager",
                        plant=SensedPlant(TorchPlant(m, FRICTION, LOAD, (200.0, 200.0)), **opts, seed=i))
        ref = single.execute(f, periods=3, baseline_periods=1)
        assert [r["sse"] for r in recs[i]] == pytest.approx([r["sse"] for r in ref], rel=1e-9)
        torch.testing.assert_close(skills[i].ptp.weight.detach(), skill.ptp.weight.detach(), rtol=0, atol=1e-9)
    assert recs[0][-1]["sse"] < recs[0][0]["sse"]  # it learned through the sensors


def test_sensed_plants_take_the_sensor_models_defaults():
    """SensedPlant and SensedBatchedPlant repeat Sensors' measurement options: the same defaults (the class
    docstring's: exact positions, the true velocity, a 100 Hz velocity filter when differenced, no delay)."""
    from pcmp_torch.runtime.sensors import SensedBatchedPlant, Sensors

    base = defaults(Sensors)
    for cls in (SensedPlant, SensedBatchedPlant):
        assert defaults(cls, list(base)) == base, cls.__name__
    assert base == {"noise_std": 0.0, "bits": None, "velocity": "true", "cutoff_hz": 100.0, "velocity_noise_std": 0.0,
                    "delay": 0, "seed": 0}
