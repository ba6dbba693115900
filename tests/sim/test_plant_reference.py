"""The plant against references: compensation torques against ``mj_inverse`` of a freshly loaded own
model at moving states, saturation at both limits over many steps with exact per-step masks and
counts (and the FEL anti-windup mask they drive), and every row of a batched plant."""

import math

import mujoco
import numpy as np
import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.robots import model_path
from pcmp_torch.sim import BatchedMujocoPlant, MujocoPlant

OWN = {"lwr4": "lwr4", "panda": "panda", "panda_elbow": "panda"}


def _own_inverse(name: str, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """mj_inverse of the robot's own MJCF without joint damping and friction loss (the vendor model)."""
    m = mujoco.MjModel.from_xml_path(str(model_path(OWN[name])))
    m.dof_damping[:] = 0.0
    m.dof_frictionloss[:] = 0.0
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.qacc[:] = q, qd, qdd
    mujoco.mj_inverse(m, d)
    return d.qfrc_inverse.copy()


@pytest.mark.parametrize("name", ["lwr4", "panda", "panda_elbow"])
@pytest.mark.parametrize("mode", ["gravity", "full"])
def test_compensation_equals_mj_inverse_at_moving_states(name, mode):
    """30 steps from a moving start with a reference acceleration given on every step: the applied
    torque is clip(tau + comp) with comp = g(q) ("gravity", velocity and qdd_ref ignored) or
    c(q, qd) + g(q) + M(q) qdd_ref ("full"), the own model's mj_inverse at the state before the step."""
    g = torch.Generator().manual_seed(1)
    plant = MujocoPlant(name, mode)
    home = torch.tensor(pc.robots.robot_spec(name).home)
    plant.reset(home + 0.2 * torch.randn(7, generator=g), 1.5 * torch.randn(7, generator=g))
    zeros = np.zeros(7)
    spread = 0.0
    for _ in range(30):
        q, qd = plant.q.numpy(), plant.qd.numpy()
        tau = 2.0 * torch.randn(7, generator=g)
        qdd_ref = 3.0 * torch.randn(7, generator=g)
        grav = _own_inverse(name, q, zeros, zeros)
        full = _own_inverse(name, q, qd, qdd_ref.numpy())
        comp = grav if mode == "gravity" else full
        spread = max(spread, float(np.abs(full - grav).max()))
        np.testing.assert_allclose(plant.compensation_torque(q, qd, qdd_ref.numpy()), comp, rtol=0, atol=1e-10)
        plant.step(tau, qdd_ref=qdd_ref)
        expected = np.clip(tau.numpy() + comp, plant.tau_min, plant.tau_max)
        np.testing.assert_allclose(plant.applied_torque.numpy(), expected, rtol=0, atol=1e-10)
    print(f"{name} {mode}: largest full - gravity difference {spread:.2f} Nm")
    assert spread > 8.0  # measured 17-22 Nm: the states really move, velocity and acceleration terms matter


def test_no_compensation_applies_the_command():
    plant = MujocoPlant("lwr4", "none")
    plant.reset(qd=torch.ones(7))
    tau = torch.linspace(-5.0, 5.0, 7)
    for _ in range(5):
        plant.step(tau, qdd_ref=torch.ones(7))
        assert torch.equal(plant.applied_torque, tau)


# per-step command as a fraction of the limit: above the upper limit, exactly at it, inside, exactly at
# the lower limit, below it (a torque at a limit is not clipped, so it does not count)
FRACTIONS = (1.5, 1.0, 0.5, -0.5, -1.0, -1.5)


@pytest.mark.parametrize("name", ["lwr4", "panda"])
def test_saturation_at_both_limits_counted_exactly(name):
    """60 steps of commands cycling through both limits (joint 0 beyond a limit on every step): the
    applied torque, the per-step mask and the per-joint counts equal the reference exactly, and the
    FEL anti-windup mask ``active = ~last_saturated`` keeps a saturated joint's weights unchanged."""
    plant = MujocoPlant(name, "none")
    plant.reset()
    ptp = pc.PTP(7, 8, 3)
    fel = pc.learn.FEL(ptp, rate=10.0, normalise=False)  # eq 21 as printed: the update expected below
    lo, hi = plant.tau_min, plant.tau_max
    count = np.zeros(7, dtype=int)
    expected_w = np.zeros((7, 8, 3))
    for k in range(60):
        frac = np.array([(1.5 if k % 2 == 0 else -1.5)] + [FRACTIONS[(k + 2 * j) % 6] for j in range(1, 7)])
        tau = np.where(frac > 0, frac * hi, -frac * lo)
        plant.step(torch.from_numpy(tau))
        sat = np.abs(frac) > 1.0
        assert plant.last_saturated.tolist() == sat.tolist()
        assert np.array_equal(plant.applied_torque.numpy(), np.clip(tau, lo, hi))
        count += sat
        # one FEL update with the feedback torque of this step and the mask the plant reports
        phase, om, tau_b = 0.1 * k, 4.0, torch.from_numpy(0.01 * tau)
        fel.step(phase, om, tau_b, 1e-3, active=torch.from_numpy(~plant.last_saturated))
        expected_w += 1e-2 * (0.01 * tau * ~sat)[:, None, None] * ptp.basis(phase, om).numpy()
    assert plant.saturation_count.tolist() == count.tolist()
    assert count.tolist() == [60] + [20] * 6
    assert plant.steps == 60
    w = ptp.weight.detach().numpy()
    assert not w[0].any()  # saturated on every step: never learned
    np.testing.assert_allclose(w, expected_w, rtol=1e-12, atol=1e-15)


def test_saturation_of_the_compensated_total():
    """Gravity compensation counts into the limit: a command of limit - g(q) + margin saturates, one of
    limit - g(q) - margin does not (margin 0.5 Nm), at both limits."""
    plant = MujocoPlant("lwr4", "gravity")
    plant.reset()
    for k in range(20):
        grav = _own_inverse("lwr4", plant.q.numpy(), np.zeros(7), np.zeros(7))
        upper = k % 2 == 0
        margin = np.where(np.arange(7) % 2 == k % 2, 0.5, -0.5)  # alternate joints over / under
        limit = plant.tau_max if upper else plant.tau_min
        tau = limit - grav + (margin if upper else -margin)
        plant.step(torch.from_numpy(tau))
        assert plant.last_saturated.tolist() == (margin > 0).tolist()
    assert plant.saturation_count.tolist() == [10] * 7


def test_batched_plant_equals_single_on_every_row():
    """Three rows with different starts, torques (one row saturating) and reference accelerations,
    "full" compensation: every row equals a single plant bit for bit, saturation record included."""
    g = torch.Generator().manual_seed(4)
    home = torch.tensor(pc.robots.robot_spec("lwr4").home)
    q0 = home + 0.2 * torch.randn(3, 7, generator=g)
    qd0 = torch.randn(3, 7, generator=g)
    batch = BatchedMujocoPlant("lwr4", 3, compensation="full")
    batch.reset(q0, qd0)
    singles = [MujocoPlant("lwr4", "full") for _ in range(3)]
    for i, s in enumerate(singles):
        s.reset(q0[i], qd0[i])
    for _ in range(25):
        tau = 5.0 * torch.randn(3, 7, generator=g)
        tau[1] *= 60.0  # this row saturates
        qdd = torch.randn(3, 7, generator=g)
        qb, qdb = batch.step(tau, qdd_ref=qdd)
        for i, s in enumerate(singles):
            qs, qds = s.step(tau[i], qdd_ref=qdd[i])
            assert torch.equal(qb[i], qs) and torch.equal(qdb[i], qds)
    for i, s in enumerate(singles):
        assert np.array_equal(batch.saturation_count[i], s.saturation_count)
    assert batch.saturation_count[1].sum() > 25 and batch.saturation_count[0].sum() == 0
    assert math.isfinite(float(batch.q.abs().max()))


def test_model_given_as_a_path_string():
    """An MJCF file path (as a str) is its own model: same dynamics as the named robot, no name."""
    by_path = MujocoPlant(str(model_path("lwr4")), "gravity")
    named = MujocoPlant("lwr4", "gravity")
    assert by_path.name is None and named.name == "lwr4"
    q0 = torch.tensor(pc.robots.robot_spec("lwr4").home)
    for p in (by_path, named):
        p.reset(q0, torch.ones(7))
    for _ in range(10):
        qa, _ = by_path.step(torch.ones(7))
        qb, _ = named.step(torch.ones(7))
    torch.testing.assert_close(qa, qb, rtol=0, atol=1e-12)


def test_plant_state_dict_refusals():
    """Each field check_state_dict compares, changed on its own, is refused."""
    plant = MujocoPlant("lwr4")
    plant.reset()
    plant.step(torch.ones(7))
    good = plant.state_dict()
    plant.check_state_dict(good)
    for key, value in (("model", "panda"), ("nq", good["nq"] + 1), ("mj_state", good["mj_state"][:-1])):
        with pytest.raises(ValueError, match="does not fit"):
            plant.check_state_dict({**good, key: value})
    with pytest.raises(ValueError, match="lacks"):
        plant.check_state_dict({k: v for k, v in good.items() if k != "steps"})
    other = MujocoPlant("lwr4")
    other.load_state_dict(good)
    assert torch.equal(other.q, plant.q) and torch.equal(other.qd, plant.qd) and other.steps == 1
    assert torch.equal(other.qdd, plant.qdd) and bool(plant.qdd.abs().max() > 0)  # the measured acceleration too
    fresh = MujocoPlant("lwr4").state_dict()  # before any step: no previous velocity
    assert fresh["qd_old"] is None and fresh["steps"] == 0


def test_batch_of_one():
    batch = BatchedMujocoPlant("panda", 1, compensation="gravity")
    assert batch.n == 7
    q, _ = batch.reset()
    q1, _ = batch.step(torch.zeros(1, 7))
    assert q.shape == q1.shape == (1, 7)


def test_closed_chain_reset_solves_the_passive_joint():
    """panda_elbow: reset puts the passive elbow where the cuff residual r = p2 - p1 is least (normal
    equations J_p^T r = 0; the home pose leaves r = 2.4e-5 m, one hinge cannot close three equations)
    and gives it the least-squares velocity of J_p qd_p = -J_r qd_r; a model without constraints
    reports no violation."""
    plant = MujocoPlant("panda_elbow", "gravity")
    q0 = torch.tensor(pc.robots.robot_spec("panda_elbow").home)
    plant.reset(q0, 0.3 * torch.ones(7))
    m, d = plant.model, plant.data
    s1, s2 = int(m.eq_obj1id[0]), int(m.eq_obj2id[0])
    j1, j2 = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, j1, None, s1)
    mujoco.mj_jacSite(m, d, j2, None, s2)
    J, r = j2 - j1, d.site_xpos[s2] - d.site_xpos[s1]
    jp, jr = J[:, plant.passive_dofs], J[:, plant.dof_adr]
    assert float(np.abs(r).max()) < 1e-4 and plant.constraint_violation() == pytest.approx(float(np.abs(r).max()))
    np.testing.assert_allclose(jp.T @ r, 0.0, atol=1e-12)
    qd_p = np.linalg.lstsq(jp, -jr @ d.qvel[plant.dof_adr], rcond=None)[0]
    np.testing.assert_allclose(d.qvel[plant.passive_dofs], qd_p, rtol=1e-10, atol=1e-12)
    assert abs(float(qd_p[0])) > 0.1  # measured 0.36 rad/s: the elbow moves with the robot
    free = MujocoPlant("lwr4")
    assert free.constraint_violation() == 0.0 and free.steps == 0


PENDULUM = """<mujoco><worldbody><body><joint name="a" type="hinge" axis="0 1 0"/><geom size="0.1" mass="1"/>
{second}</body></worldbody><actuator>{motor}</actuator></mujoco>"""


def test_model_files_with_one_and_no_actuators(tmp_path):
    one = tmp_path / "one.xml"
    one.write_text(PENDULUM.format(second="", motor='<motor joint="a" ctrlrange="-2 2" ctrllimited="true"/>'))
    plant = MujocoPlant(one)
    assert plant.n == 1 and plant.name is None
    plant.reset()
    plant.step(torch.tensor([5.0]))
    assert plant.last_saturated.tolist() == [True] and float(plant.applied_torque[0]) == 2.0
    none = tmp_path / "none.xml"
    none.write_text(PENDULUM.format(second="", motor=""))
    with pytest.raises(ValueError, match="no actuators"):
        MujocoPlant(none)
    passive = tmp_path / "passive.xml"
    passive.write_text(PENDULUM.format(second='<body pos="0 0 -0.3"><joint name="b" type="hinge" axis="0 1 0"/>'
                                              '<geom size="0.1" mass="1"/></body>',
                                       motor='<motor joint="a" ctrlrange="-2 2" ctrllimited="true"/>'))
    with pytest.raises(ValueError, match="own model"):
        MujocoPlant(passive)


def test_external_wrench():
    plant = MujocoPlant("lwr4")
    plant.reset()
    plant.set_external_wrench("link4", (1.0, 2.0, 3.0), (0.0, 0.0, 0.5))
    bid = plant.model.body("link4").id
    assert plant.data.xfrc_applied[bid].tolist() == [1.0, 2.0, 3.0, 0.0, 0.0, 0.5]
    plant.set_external_wrench("link4")
    assert not plant.data.xfrc_applied.any()
    for force, torque in (((1.0, 2.0), (0.0, 0.0, 0.0)), ((1.0, 2.0, 3.0), (0.0, 0.0))):
        with pytest.raises(ValueError, match="3-vectors"):
            plant.set_external_wrench("link4", force, torque)
    with pytest.raises(ValueError, match="body"):
        plant.set_external_wrench("link99")
