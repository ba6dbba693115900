"""The safe control path (pcmp_torch.safety, FusedStep(limits=...)): limits, invalid samples, fault fuzzing."""

import math

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch import safety
from pcmp_torch.fast import FusedStep
from pcmp_torch.learn import FEL
from pcmp_torch.sim import MujocoPlant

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
