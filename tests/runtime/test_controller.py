"""The step-wise controller: a user's own loop over a plant, every back end equal to the reference, the
safe step on every back end, and the back-end registry's one argument check."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from pcmp_torch import CompliantController
from pcmp_torch.presets import make_skill
from pcmp_torch.runtime import BACKENDS, StepController, check_backend
from pcmp_torch.safety import UnsafeWarning, input_guard, limits
from pcmp_torch.sim import MujocoPlant
from pcmp_torch.tasks import swing_task

from .torch_plant import point_task, torch_plant


def _user_loop(ctl: StepController, plant, task, steps: int, freq_hz: float = 1.0, learn: bool = True,
               corrupt: dict | None = None):
    """What a robot's torque callback does, written by hand: the leader's cosine in, one ``step``, the torque
    out. ``corrupt``: ``{step index: (q, qd)}`` measurements replaced at those steps. Returns per-step
    ``tau_u`` and the tracking error ``p_d - q`` after the step."""
    omega = 2 * math.pi * freq_hz
    ctl.reset(ctl.skill.initial_state(phase=0.0, omega=omega, coef=0.0, y0=task.path[0])
              ._replace(osc=ctl.skill.oscillator.initial_state((), 0.0, omega, 0.0)))
    q, qd = (x.numpy().copy() for x in plant.reset(task.path[0], torch.zeros(task.n, dtype=torch.float64)))
    taus, errors = [], []
    for k in range(steps):
        q_meas, qd_meas = (corrupt or {}).get(k, (q, qd))
        tau = ctl.step(math.cos(omega * k * ctl.dt), q_meas, qd_meas, learn)
        taus.append(tau.copy())
        p_d = ctl.p_d.copy()
        q, qd = (x.numpy().copy() for x in plant.step(torch.from_numpy(tau.copy())))
        errors.append(p_d - q)
    return np.array(taus), np.array(errors)


def _system(task, freq_basis=None):
    skill = make_skill(task, 2 * math.pi, freq_basis=freq_basis)
    return skill, CompliantController(task.kp, task.kd()).double()


def test_a_user_loop_on_a_torch_plant_learns():
    """A hand-written loop around ``StepController.step`` on a plant without MuJoCo: FEL (eq 21) takes the
    tracking error down (measured: last-second SSE 0.094x the first second's, 4.46 / 47.5 rad^2)."""
    task = point_task()
    skill, ctrl = _system(task, "gaussian")
    _, err = _user_loop(StepController(skill, ctrl, 1e-3, learner="fel", rate=20.0), torch_plant(), task, 6000)
    first, last = (float((e**2).sum()) for e in (err[:1000], err[-1000:]))
    assert last < 0.2 * first, (first, last)


@pytest.mark.parametrize("backend", [b for b, entry in BACKENDS.items() if entry.fused and b != "compile"])
def test_every_fused_backend_equals_the_reference_in_a_user_loop(backend):
    """Torques and learned weights of the fused step equal the reference modules' over 400 steps of the LWR-4
    (MuJoCo), learning on."""
    task = swing_task()
    runs = {}
    for name in ("reference", backend):
        skill, ctrl = _system(task)
        ctl = StepController(skill, ctrl, 1e-3, backend=name)
        taus, _ = _user_loop(ctl, MujocoPlant("lwr4", compensation="full"), task, 400)
        runs[name] = taus, skill.ptp.weight.detach().clone(), int(ctl.learner.updates)
    (t_ref, w_ref, n_ref), (t_f, w_f, n_f) = runs["reference"], runs[backend]
    np.testing.assert_allclose(t_f, t_ref, rtol=0, atol=1e-9)
    torch.testing.assert_close(w_f, w_ref, rtol=0, atol=1e-10)
    assert n_ref == n_f == 400


def test_the_safe_step_is_the_same_on_the_reference_and_the_fused_path():
    """With limits, a NaN and an out-of-range measurement give the hold torque and change nothing, and the
    rate limit bites (start from rest): the reference path's safe step equals the fused guard's, event counts
    included, and no torque is ever non-finite (measured: 2 invalid, 91 rate-limited samples)."""
    task = point_task()
    lim = limits(-200.0, 200.0, -3.0, 3.0, n_dof=task.n, rate_max=200.0)
    nan = np.full(task.n, np.nan)
    corrupt = {50: (nan, np.zeros(task.n)), 51: (np.full(task.n, 5.0), np.zeros(task.n))}
    runs = {}
    for name in ("reference", "eager"):
        skill, ctrl = _system(task)
        ctl = StepController(skill, ctrl, 1e-3, backend=name, limits=lim)
        taus, _ = _user_loop(ctl, torch_plant(), task, 300, corrupt=corrupt)
        runs[name] = taus, skill.ptp.weight.detach().clone(), ctl.events
    (t_ref, w_ref, e_ref), (t_f, w_f, e_f) = runs["reference"], runs["eager"]
    assert np.isfinite(t_ref).all() and bool(torch.isfinite(w_ref).all())
    np.testing.assert_allclose(t_ref, t_f, rtol=0, atol=1e-9)
    torch.testing.assert_close(w_ref, w_f, rtol=0, atol=1e-10)
    assert e_ref == e_f and e_ref["invalid"] == 2 and e_ref["rate_limited"] >= 30, (e_ref, e_f)
    hold = math.exp(-1e-3 / lim.hold_time)
    np.testing.assert_allclose(t_ref[50], hold * t_ref[49], rtol=0, atol=1e-12)  # decayed last torque


def test_by_default_a_bad_measurement_gives_the_hold_torque_and_unsafe_is_loud():
    """Safe by default: with no limits given the input guard holds a NaN sample (every back end); the
    explicit ``unsafe=True`` warns, and the reference API then refuses the NaN with its ValueError."""
    task = point_task()
    skill, ctrl = _system(task)
    ctl = StepController(skill, ctrl, 1e-3)
    ctl.reset(skill.initial_state(y0=task.path[0]))
    tau = ctl.step(1.0, np.full(task.n, np.nan), np.zeros(task.n))
    assert np.all(tau == 0.0) and ctl.events["invalid"] == 1  # the hold torque of tau_prev = 0
    with pytest.warns(UnsafeWarning, match="unsafe=True"):
        ctl = StepController(skill, ctrl, 1e-3, unsafe=True)
    ctl.reset(skill.initial_state(y0=task.path[0]))
    with pytest.raises(ValueError, match="^p: contains NaN"):  # eq 20's name of the measured position
        ctl.step(1.0, np.full(task.n, np.nan), np.zeros(task.n))
    assert ctl.events == {}
    with pytest.raises(ValueError, match="^limits: unsafe=True"):
        StepController(skill, ctrl, 1e-3, unsafe=True, limits=input_guard(task.n))


def test_an_unsafe_fused_controller_warns_once():
    """``unsafe=True`` warns once per controller, also when a fused step is built under it at reset."""
    import warnings

    task = point_task()
    skill, ctrl = _system(task)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ctl = StepController(skill, ctrl, 1e-3, backend="eager", unsafe=True)
        ctl.reset(skill.initial_state(y0=task.path[0]))
    assert [w.category for w in caught] == [UnsafeWarning] and ctl.events == {} and ctl.guard is None


def test_the_controller_checks_its_arguments():
    task = point_task()
    skill, ctrl = _system(task)
    with pytest.raises(ValueError, match="^mass_matrix"):
        StepController(skill, ctrl, signal="deficit")
    with pytest.raises(ValueError, match="^backend: 'eager' does not support signal='deficit'"):
        StepController(skill, ctrl, backend="eager", signal="deficit", mass_matrix=lambda q: np.eye(task.n))
    with pytest.raises(TypeError, match="^limits"):
        StepController(skill, ctrl, limits=(1.0, 2.0))
    with pytest.raises(RuntimeError, match="reset"):
        StepController(skill, ctrl).step(1.0, np.zeros(task.n), np.zeros(task.n))
    ctl = StepController(skill, ctrl)
    other = copy.deepcopy(skill)
    with pytest.raises(ValueError, match="^learner"):
        ctl.learner = StepController(other, ctrl).learner


def test_the_registry_names_what_each_backend_supports():
    assert set(BACKENDS) == {"reference", "eager", "compile", "aoti"}
    assert BACKENDS["reference"].leader and not BACKENDS["reference"].batched
    assert all(BACKENDS[b].batched and BACKENDS[b].learners == ("fel", "memory") for b in ("eager", "compile", "aoti"))
    assert check_backend("reference", learner="memory", signal="deficit", leader=True) is BACKENDS["reference"]
    refused = r"^backend: 'aoti' does not support signal='deficit'; back ends that do: \('reference',\)"
    with pytest.raises(ValueError, match=refused):
        check_backend("aoti", signal="deficit")
    with pytest.raises(ValueError, match="^backend: 'reference' does not support batched runs"):
        check_backend("reference", batched=True)
    with pytest.raises(ValueError, match="^backend: expected one of"):
        check_backend("fast")
    with pytest.raises(ValueError, match="^learner: expected one of"):
        check_backend("reference", learner="sgd")


def test_the_documented_user_loop_runs_as_written():
    """docs/runtime.md, "Your own loop": the block runs as printed there (5 s of the LWR-4 at 1 Hz, safe eager
    step of ``StepController.for_task``: the task's preset, MemoryFEL on the poly P-TP, learning from no
    feed-forward); no sample invalid or limited, and the last error is that of the learning run (measured: max
    |p_d - q| 0.0144 rad at the end; the paper's FEL on the Gaussian P-TP left 0.237 rad over the same 5 s)."""
    text = (Path(__file__).parents[2] / "docs" / "runtime.md").read_text()
    section = text[text.index("## Your own loop"):]
    block = section[section.index("```python") + len("```python"):section.index("```\n", section.index("```python") + 9)]
    scope: dict = {}
    exec(compile(block, "docs/runtime.md", "exec"), scope)
    from pcmp_torch.learn import MemoryFEL

    control, q = scope["control"], scope["q"]
    assert control.events == {"invalid": 0, "rate_limited": 0, "torque_limited": 0, "stuck": 0}
    assert isinstance(control.learner, MemoryFEL)
    assert 0.005 < float(np.abs(control.p_d - q).max()) < 0.04


def test_for_task_builds_the_step_of_a_preset():
    """``StepController.for_task``: the task's gains, the preset's learner and signal; equal to the controller
    built by hand (the user loop's torques, 300 steps), and a preset of another P-TP structure is refused."""
    from pcmp_torch.learn import FEL, MemoryFEL
    from pcmp_torch.presets import MODEL_BASED, PAPER, RECOMMENDED

    task = point_task()
    plant = torch_plant()
    paper = StepController.for_task(task, make_skill(task, 2 * math.pi, freq_basis="gaussian"), PAPER)
    assert isinstance(paper.learner, FEL) and paper.signal == "tau_b"
    skill, ctrl = _system(task, "gaussian")
    by_hand = StepController(skill, ctrl, 1e-3, learner="fel", rate=10.0)
    a, _ = _user_loop(paper, plant, task, 300)
    b, _ = _user_loop(by_hand, torch_plant(), task, 300)
    np.testing.assert_array_equal(a, b)
    model_based = StepController.for_task(task, make_skill(task, 2 * math.pi, freq_basis="poly"), MODEL_BASED,
                                          mass_matrix=lambda q: np.diag(plant.m.numpy()))
    assert isinstance(model_based.learner, MemoryFEL) and model_based.signal == "deficit"
    recommended = StepController.for_task(task, make_skill(task, 2 * math.pi, freq_basis="poly"), RECOMMENDED, "eager")
    assert isinstance(recommended.learner, MemoryFEL) and recommended.signal == "tau_b"  # on a fused back end
    with pytest.raises(ValueError, match="^preset: freq_basis 'poly'"):
        StepController.for_task(task, make_skill(task, 2 * math.pi, freq_basis="gaussian"), RECOMMENDED)
    with pytest.raises(ValueError, match="^preset: expected a name of"):
        StepController.for_task(task, skill, {"learner": "fel"})
    default = StepController.for_task(task, make_skill(task, 2 * math.pi))  # the task's preset: recommended
    assert isinstance(default.learner, MemoryFEL) and default.learner.gain == 2.0 and default.signal == "tau_b"


@pytest.mark.parametrize("backend", ["reference", "eager"])
def test_a_joint_whose_reading_may_be_stuck_stops_learning_before_the_hold(backend):
    """A sensor that repeats its reading while ``p_d`` moves: the step goes on (nothing invalid before the stuck
    rule's 0.1 s), but a joint frozen for 10 steps (:func:`~pcmp_torch.safety.suspect`: its stuck count at a
    tenth of the rule's 100) learns nothing from the sample, every other joint-step learns; once the reading
    moves again, learning goes on. The same on the reference and the fused path."""
    from pcmp_torch.safety import guard_parts

    task = point_task()
    skill, ctrl = _system(task)
    ctl = StepController(skill, ctrl, 1e-3, backend=backend)
    omega = 2 * math.pi
    ctl.reset(skill.initial_state(phase=0.0, omega=omega, coef=0.0, y0=task.path[0])
              ._replace(osc=skill.oscillator.initial_state((), 0.0, omega, 0.0)))
    plant = torch_plant()
    q, qd = (x.numpy().copy() for x in plant.reset(task.path[0], torch.zeros(task.n, dtype=torch.float64)))
    stuck_from, stuck_to, paused = 300, 360, 0
    for k in range(400):
        if k == stuck_from:
            frozen = q.copy(), qd.copy()
        q_meas, qd_meas = frozen if stuck_from <= k < stuck_to else (q, qd)
        before = skill.ptp.weight.detach().clone()
        tau = ctl.step(math.cos(omega * k * 1e-3), q_meas, qd_meas)
        moved = (skill.ptp.weight.detach() != before).flatten(1).any(1)  # per joint
        count = guard_parts(ctl.guard)[2]  # each joint's stuck count after the step
        assert torch.equal(moved, count < 10), (k, moved, count)
        paused += int((count >= 10).sum())
        q, qd = (x.numpy().copy() for x in plant.step(torch.from_numpy(tau.copy())))
    assert paused > 80  # joint-steps without learning: most of the 60 stuck steps of both joints (measured 99)
    assert ctl.events["invalid"] == 0 and ctl.events["stuck"] == 0
