"""The safe control path (pcmp_torch.safety, FusedStep(limits=...)): limits, invalid samples, fault fuzzing."""

import math

import numpy as np
import pytest
import torch

import pcmp_torch as pc
from pcmp_torch import presets, safety
from pcmp_torch.fast import FusedStep
from pcmp_torch.learn import FEL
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
    assert fb.events == {"invalid": 0, "rate_limited": 0, "torque_limited": 0}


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


def _faulty(steps, seed):
    """A fault schedule: per step a code (0 none, 1 NaN, 2 inf, 3 1e6 spike, 4 stuck sensor, 5 dropped
    input) and, for codes 1-3, the corrupted entry of ``[u, q, qd]``."""
    rng = np.random.default_rng(seed)
    code = np.zeros(steps, dtype=int)
    k = 50
    while k < steps:
        kind = int(rng.integers(1, 6))
        length = 1 if kind < 4 else int(rng.integers(10, 100))
        code[k : k + length] = kind
        k += length + int(rng.geometric(1 / 100))
    return code, rng.integers(0, 1 + 2 * N, steps)


def fuzz(steps: int, backend: str = "eager", seed: int = 0, package_path=None) -> dict:
    """The LWR-4 swinging task at 1 Hz with FEL through the safe fused step, measurements corrupted by
    :func:`_faulty`; returns the figures the tests assert."""
    task = swing_task()
    skill = presets.make_skill(task, 2 * math.pi)
    ctrl = pc.CompliantController(task.kp, task.kd()).double()
    fel = FEL(skill.ptp, rate=10.0)
    lim = safety.robot_limits("lwr4", rate_max=safety.RATE_LIMIT)  # the stricter (Franka's) rate limit: it binds here
    fs = FusedStep(skill, ctrl, DT, fel, backend=backend, limits=lim, package_path=package_path)
    plant = MujocoPlant("lwr4", compensation="full")
    q, qd = (t.numpy() for t in plant.reset(task.path[0], 2 * math.pi * task.derivatives()[0][0]))
    state = skill.initial_state((), omega=2 * math.pi, y0=task.path[0])
    fs.reset(state._replace(osc=state.osc._replace(a=torch.tensor([0.0, 1.0, 0, 0, 0], dtype=torch.float64))))
    code, where = _faulty(steps, seed)
    meas, out = fs.meas.numpy(), fs.out.numpy()
    taus = np.empty((steps, N))
    bad_state = bad_w = injected = true_invalid = expected = 0
    first_true_invalid = None
    lo = np.concatenate([[lim.u_min.item()], lim.q_min.numpy()])
    hi = np.concatenate([[lim.u_max.item()], lim.q_max.numpy()])
    qd_max = lim.qd_max.numpy()
    stuck = None
    for k in range(steps):
        u = math.cos(2 * math.pi * k * DT)
        m = np.concatenate([[u], q, qd])
        c = int(code[k])
        true_invalid += not bool(safety.measurement_ok(torch.tensor(u), torch.from_numpy(q), torch.from_numpy(qd), lim))
        if true_invalid and first_true_invalid is None:
            first_true_invalid = k
        if c in (1, 2, 3):
            m[where[k]] = (math.nan, math.inf, 1e6)[c - 1]
            injected += 1
        elif c == 4:
            stuck = m[1:].copy() if stuck is None else stuck  # the sensor repeats its last reading
            m[1:] = stuck
        elif c == 5:
            m[0] = math.nan  # the leader's input did not arrive
            injected += 1
        if c != 4:
            stuck = None
        # what the step must call invalid, by the documented rule written out here in NumPy
        with np.errstate(invalid="ignore"):
            expected += not (np.isfinite(m).all() and (m[: 1 + N] >= lo).all() and (m[: 1 + N] <= hi).all()
                             and (np.abs(m[1 + N :]) <= qd_max).all())
        meas[:] = m
        fs.run()
        taus[k] = out[:N]
        if k % 97 == 0 or k == steps - 1:
            bad_state += not bool(torch.isfinite(fs.packed_state).all())
            bad_w += not bool(torch.isfinite(skill.ptp.weight).all())
        q, qd = plant.step_array(taus[k].copy())
    rate = np.abs(np.diff(np.vstack([np.zeros(N), taus]), axis=0)) / DT
    return {
        "steps": steps, "injected_invalid": injected, "true_invalid": true_invalid, "expected_invalid": expected,
        "events": fs.events, "non_finite_torques": int((~np.isfinite(taus)).sum()),
        "non_finite_state_checks": bad_state, "non_finite_weight_checks": bad_w,
        "max_tau_over_limit": float(np.max(np.abs(taus) / lim.tau_max.numpy())),
        "max_rate_nm_s": float(rate.max()), "updates": int(fel.updates),
        "stuck_steps": int((code == 4).sum()), "first_true_invalid": first_true_invalid,
        "q_final_finite": bool(np.isfinite(q).all()),
    }


def _assert_fuzz(r):
    assert r["non_finite_torques"] == 0 and r["non_finite_state_checks"] == 0 and r["non_finite_weight_checks"] == 0
    assert r["max_tau_over_limit"] <= 1.0
    assert r["max_rate_nm_s"] <= 1000.0 * (1 + 1e-9)  # (rounding of the difference of two torques)
    # every corrupted sample caught, and the true measurement when it leaves the plausible range; no false alarm
    assert r["events"]["invalid"] == r["expected_invalid"] >= r["injected_invalid"] > 0
    assert r["stuck_steps"] > 0 and r["updates"] > 0.5 * r["steps"] and r["q_final_finite"]


def test_fuzz_short():
    """3000 steps (3 s) of the safe fused step in closed loop with injected faults."""
    _assert_fuzz(fuzz(3000))


@pytest.mark.slow
def test_fuzz_1e5_steps_aoti(tmp_path):
    """The full 1e5-step fuzz run through the AOTInductor-compiled safe step (~1 min)."""
    _assert_fuzz(fuzz(100_000, backend="aoti", package_path=tmp_path / "safe.pt2"))
