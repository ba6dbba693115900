"""The safe control path (pcmp_torch.safety, FusedStep(limits=...)): limits, invalid samples, fault fuzzing."""

import math

import numpy as np
import pytest
import torch

import pcmp_torch as pc
from pcmp_torch import faults, presets, safety
from pcmp_torch.fast import FusedStep
from pcmp_torch.learn import FEL
from pcmp_torch.runtime import StepController
from pcmp_torch.sim import MujocoPlant
from pcmp_torch.tasks import swing_task

N = 7
DT = 1e-3


def _system(seed=0):
    torch.manual_seed(seed)
    skill = pc.PCMP(pc.PAFO(), pc.PDMP(N, 25), pc.PTP(N, 25, 6)).double()
    with torch.no_grad():
        skill.dmp.weight.normal_()
        skill.ptp.weight.normal_()
    ctrl = pc.CompliantController(torch.linspace(20.0, 60.0, N), torch.linspace(1.0, 4.0, N)).double()
    return skill, ctrl, FEL(skill.ptp, rate=10.0)


def test_robot_limits_from_the_model():
    lim = safety.robot_limits("lwr4")
    plant = MujocoPlant("lwr4")
    assert torch.equal(lim.tau_max, torch.from_numpy(plant.tau_max)) and torch.equal(lim.tau_min, torch.from_numpy(plant.tau_min))
    rng = torch.from_numpy(plant.model.jnt_range[plant.joint_ids])
    torch.testing.assert_close(lim.q_max, rng[:, 1] + 0.1, rtol=0, atol=1e-15)
    assert bool((lim.rate_max == safety.ROBOT_RATE_LIMITS["lwr4"]).all()) and safety.ROBOT_RATE_LIMITS["lwr4"] == 5000.0
    assert bool((safety.robot_limits("panda").rate_max == 1000.0).all())  # Franka's published limit


def test_limits_refuse_bad_arguments():
    with pytest.raises(ValueError, match="tau_min/tau_max"):
        safety.limits(1.0, 2.0, -1, 1, n_dof=2)
    with pytest.raises(ValueError, match="rate_max"):
        safety.limits(-1.0, 1.0, -1, 1, n_dof=2, rate_max=0.0)
    with pytest.raises(ValueError, match="q_max: expected a scalar or a \\[2\\]"):
        safety.limits(-1.0, 1.0, [0, 0], [1, 2, 3], n_dof=2)
    with pytest.raises(ValueError, match="q_min/q_max"):
        safety.limits(-1.0, 1.0, [0, 0], [1, 0], n_dof=2)
    with pytest.raises(ValueError, match="u_range"):
        safety.limits(-1.0, 1.0, -1, 1, n_dof=2, u_range=(1.0, float("nan")))


def test_check_names_the_argument():
    lim = safety.robot_limits("lwr4")
    lim.check(torch.tensor(0.5), torch.zeros(N), torch.zeros(N))
    with pytest.raises(ValueError, match="^q: outside"):
        lim.check(torch.tensor(0.5), torch.full((N,), 1e6), torch.zeros(N))
    with pytest.raises(ValueError, match="^qd: contains NaN"):
        lim.check(torch.tensor(0.5), torch.zeros(N), torch.full((N,), math.nan))
    with pytest.raises(ValueError, match="^u: outside"):
        lim.check(torch.tensor(2e3), torch.zeros(N), torch.zeros(N))


def test_validated_controller_refuses_non_finite_measurement():
    ctrl = pc.CompliantController(50.0, 2.0)
    z = torch.zeros(3)
    with pytest.raises(ValueError, match="^p: contains NaN"):
        ctrl(z, z, z, torch.tensor([0.0, math.nan, 0.0]), z)
    with pytest.raises(ValueError, match="^pd: contains NaN"):
        ctrl(z, z, z, z, torch.tensor([math.inf, 0.0, 0.0]))


def test_limit_torque_bounds_rate_and_magnitude():
    lim = safety.limits(-10.0, 10.0, -1, 1, n_dof=2, rate_max=1000.0)
    prev = torch.tensor([9.5, 0.0], dtype=torch.float64)
    out, rate_hit, torque_hit = safety.limit_torque(torch.tensor([10.3, -0.5], dtype=torch.float64), prev, lim, DT)
    assert out.tolist() == [10.0, -0.5] and torque_hit.tolist() == [True, False] and not bool(rate_hit.any())
    out, rate_hit, _ = safety.limit_torque(torch.tensor([-50.0, 3.0], dtype=torch.float64), prev, lim, DT)
    assert out.tolist() == [8.5, 1.0] and rate_hit.tolist() == [True, True]


def test_safe_step_equals_plain_step_on_valid_unlimited_input():
    """With limits that never bind, the safe step gives the plain step's torques, state and weights exactly."""
    plain, safe = _system(), _system()
    loose = safety.limits(-1e9, 1e9, -10.0, 10.0, n_dof=N, rate_max=1e12)
    fa = FusedStep(*plain[:2], DT, plain[2])
    fb = FusedStep(*safe[:2], DT, safe[2], limits=loose)
    fa.reset(plain[0].initial_state())
    fb.reset(safe[0].initial_state())
    g = torch.Generator().manual_seed(1)
    for k in range(100):
        q, qd = 0.3 * torch.randn(N, generator=g), torch.randn(N, generator=g)
        a, b = fa(math.cos(6 * k * DT), q, qd), fb(math.cos(6 * k * DT), q, qd)
        assert torch.equal(a.tau_u, b.tau_u) and torch.equal(a.p_d, b.p_d)
    assert torch.equal(fa.packed_state, fb.packed_state) and torch.equal(plain[0].ptp.weight, safe[0].ptp.weight)
    assert fb.events == {"invalid": 0, "rate_limited": 0, "torque_limited": 0, "stuck": 0}


@pytest.mark.parametrize("bad", ["u", "q", "qd"])
def test_invalid_sample_holds_state_and_weights(bad):
    skill, ctrl, fel = _system()
    fs = FusedStep(skill, ctrl, DT, fel, limits=safety.robot_limits("lwr4"))
    fs.reset(skill.initial_state())
    for _ in range(20):
        fs(0.5, torch.zeros(N), torch.zeros(N))
    state, w, updates, prev = fs.packed_state.clone(), skill.ptp.weight.detach().clone(), int(fel.updates), fs.tau_prev.clone()
    u, q, qd = 0.5, torch.zeros(N), torch.zeros(N)
    if bad == "u":
        u = math.nan
    elif bad == "q":
        q[2] = 1e6
    else:
        qd[4] = -math.inf
    fs(u, q, qd)
    assert torch.equal(fs.packed_state, state) and torch.equal(skill.ptp.weight, w) and int(fel.updates) == updates
    torch.testing.assert_close(fs.tau_prev, math.exp(-DT / 0.05) * prev, rtol=0, atol=1e-15)
    assert fs.out[-2].item() == 1.0 and fs.events["invalid"] == 1


def test_limited_joint_does_not_learn():
    """Anti-windup: the weights of a joint whose torque is limited stay; the other joints learn."""
    skill, ctrl, fel = _system()
    tight = torch.full((N,), 1e3, dtype=torch.float64)
    tight[0] = 1e-6
    fs = FusedStep(skill, ctrl, DT, fel, limits=safety.limits(-tight, tight, -10.0, 10.0, n_dof=N))
    fs.reset(skill.initial_state())
    w0 = skill.ptp.weight.detach().clone()
    for k in range(50):
        fs(math.cos(6 * k * DT), torch.full((N,), 0.2), torch.zeros(N))
    assert torch.equal(skill.ptp.weight[0], w0[0]) and bool((skill.ptp.weight[1:] != w0[1:]).any())
    assert fs.events["torque_limited"] == 50 and int(fel.updates) == 50


STUCK = round(safety.STUCK_TIME / DT)


def _fused_default(task, skill, ctrl, backend, package_path):
    """The safe fused step as a user builds it, with no limits given (the input guard)."""
    fel = FEL(skill.ptp, rate=10.0)
    fs = FusedStep(skill, ctrl, DT, fel, backend=backend, package_path=package_path)
    return fs, fs.limits, fel


def _fused_robot(task, skill, ctrl, backend, package_path):
    """The safe fused step with the robot's limits and Franka's stricter rate limit (it binds here)."""
    fel = FEL(skill.ptp, rate=10.0)
    lim = safety.robot_limits("lwr4", rate_max=safety.RATE_LIMIT)
    return FusedStep(skill, ctrl, DT, fel, backend=backend, limits=lim, package_path=package_path), lim, fel


def fuzz(steps: int, backend: str = "eager", seed: int = 0, package_path=None, path: str = "fused-robot") -> dict:
    """The LWR-4 swinging task at 1 Hz with FEL through a default safe path, measurements corrupted by
    :func:`pcmp_torch.faults.schedule`; returns the figures the tests assert. ``path``: ``"fused-robot"`` (FusedStep, the
    robot's limits), ``"fused-default"`` (FusedStep, no limits given) or ``"controller"`` (the runners' step,
    ``StepController.for_task`` with every default, on ``backend``)."""
    task = swing_task()
    skill = presets.make_skill(task, 2 * math.pi)
    ctrl = pc.CompliantController(task.kp, task.kd()).double()
    state = skill.initial_state((), omega=2 * math.pi, y0=task.path[0])
    state = state._replace(osc=state.osc._replace(a=torch.tensor([0.0, 1.0, 0, 0, 0], dtype=torch.float64)))
    if path == "controller":
        ctl = StepController.for_task(task, skill, backend=backend)
        lim, fel = ctl.limits, ctl.learner
        ctl.reset(state)

        def step(m):
            return ctl.step(m[0], m[1 : 1 + N], m[1 + N :]), ctl.p_d

        events, packed = (lambda: ctl.events), (lambda: torch.cat([t.reshape(-1) for t in ctl.state.osc if t is not None]
                                                                    + list(ctl.state.dmp)))
    else:
        make = {"fused-robot": _fused_robot, "fused-default": _fused_default}[path]
        fs, lim, fel = make(task, skill, ctrl, backend, package_path)
        fs.reset(state)
        meas, out = fs.meas.numpy(), fs.out.numpy()

        def step(m):
            meas[:] = m
            fs.run()
            return out[:N], out[3 * N : 4 * N]

        events, packed = (lambda: fs.events), (lambda: fs.packed_state)
    plant = MujocoPlant("lwr4", compensation="full")
    q, qd = (t.numpy() for t in plant.reset(task.path[0], 2 * math.pi * task.derivatives()[0][0]))
    schedule = faults.schedule(steps, N, seed)
    code, inject = schedule[:, 0], faults.Injector(schedule)
    taus = np.empty((steps, N))
    held = np.zeros(steps, dtype=bool)
    bad_state = bad_w = injected = true_invalid = expected = 0
    first_true_invalid = None
    lo = np.concatenate([[lim.u_min.item()], lim.q_min.numpy()])
    hi = np.concatenate([[lim.u_max.item()], lim.q_max.numpy()])
    qd_max = lim.qd_max.numpy()
    for k in range(steps):
        u = math.cos(2 * math.pi * k * DT)
        m = np.concatenate([[u], q, qd])
        true_invalid += not bool(safety.measurement_ok(torch.tensor(u), torch.from_numpy(q), torch.from_numpy(qd), lim))
        if true_invalid and first_true_invalid is None:
            first_true_invalid = k
        injected += inject(k, m) not in (0, 4)
        # what the step must call invalid, by the documented rule written out here in NumPy
        with np.errstate(invalid="ignore"):
            expected += not (np.isfinite(m).all() and (m[: 1 + N] >= lo).all() and (m[: 1 + N] <= hi).all()
                             and (np.abs(m[1 + N :]) <= qd_max).all())
        before = events()["invalid"]
        tau, _ = step(m)
        taus[k] = tau
        held[k] = events()["invalid"] > before
        if k % 97 == 0 or k == steps - 1:
            bad_state += not bool(torch.isfinite(packed()).all())
            bad_w += not bool(torch.isfinite(skill.ptp.weight).all())
        q, qd = plant.step_array(taus[k].copy())
    rate = np.abs(np.diff(np.vstack([np.zeros(N), taus]), axis=0)) / DT
    # the stuck rule: held samples inside a stuck segment, from the segment's STUCK-th repeated reading on
    seg_pos = np.zeros(steps, dtype=int)  # position in the stuck segment (0: the first, fresh reading)
    for k in range(1, steps):
        seg_pos[k] = seg_pos[k - 1] + 1 if code[k] == 4 and code[k - 1] == 4 else 0
    in_stuck = code == 4
    return {
        "steps": steps, "injected_invalid": injected, "true_invalid": true_invalid, "expected_invalid": expected,
        "events": events(), "non_finite_torques": int((~np.isfinite(taus)).sum()),
        "non_finite_state_checks": bad_state, "non_finite_weight_checks": bad_w,
        "max_tau_over_limit": float(np.max(np.abs(taus) / lim.tau_max.numpy())),
        "max_rate_nm_s": float(rate.max()), "rate_max": float(lim.rate_max.max()), "updates": int(fel.updates),
        "stuck_steps": int(in_stuck.sum()), "first_true_invalid": first_true_invalid,
        "stuck_held_early": int((held & in_stuck & (seg_pos < STUCK)).sum()),
        "stuck_expected": int(np.maximum(seg_pos[in_stuck] - STUCK + 1, 0).astype(bool).sum()),
        "q_final_finite": bool(np.isfinite(q).all()),
    }


def _assert_fuzz(r):
    assert r["non_finite_torques"] == 0 and r["non_finite_state_checks"] == 0 and r["non_finite_weight_checks"] == 0
    assert r["max_tau_over_limit"] <= 1.0
    assert r["max_rate_nm_s"] <= r["rate_max"] * (1 + 1e-9)  # (rounding of the difference of two torques)
    # every corrupted sample caught, and the true measurement when it leaves the plausible range; a stuck sensor
    # from its STUCK-th repeated reading on (a joint whose p_d moves faster than 0.01 rad/s; here some always
    # does), and no other sample: no false alarm
    e = r["events"]
    assert e["invalid"] - e["stuck"] == r["expected_invalid"] >= r["injected_invalid"] > 0
    assert e["stuck"] == r["stuck_expected"] > 0 and r["stuck_held_early"] == 0
    assert r["updates"] > 0.5 * r["steps"] and r["q_final_finite"]


@pytest.mark.parametrize(("path", "backend"), [("fused-robot", "eager"), ("fused-default", "eager"),
                                             ("controller", "reference"), ("controller", "eager")])
def test_fuzz_short(path, backend):
    """5000 steps (5 s) of each default safe path in closed loop with injected faults."""
    _assert_fuzz(fuzz(5000, backend=backend, path=path))


@pytest.mark.slow
@pytest.mark.parametrize("path", ["fused-robot", "fused-default"])
def test_fuzz_1e5_steps_aoti(tmp_path, path):
    """The full 1e5-step fuzz run through the AOTInductor-compiled safe step (~1 min each)."""
    _assert_fuzz(fuzz(100_000, backend="aoti", package_path=tmp_path / "safe.pt2", path=path))
