"""The MuJoCo plant: compensation modes, inverse dynamics, saturation, the closed elbow chain."""

import math

import numpy as np
import pytest
import torch

from pcmp_torch import robots
from pcmp_torch.sim import BatchedMujocoPlant, MujocoPlant

Q_TEST = torch.tensor([0.3, 0.5, 0.2, -1.2, 0.1, 1.0, 0.2])


@pytest.mark.parametrize("name", ["lwr4", "panda"])
def test_gravity_compensation_holds_still_and_none_falls(name):
    held = MujocoPlant(name, "gravity")
    q0, _ = held.reset(Q_TEST)
    free = MujocoPlant(name, "none")
    free.reset(Q_TEST)
    for _ in range(500):
        q_h, _ = held.step(torch.zeros(7))
        q_f, _ = free.step(torch.zeros(7))
    drift, fall = float((q_h - q0).abs().max()), float((q_f - q0).abs().max())
    print(f"{name}: drift with gravity compensation {drift:.2e} rad, without {fall:.3f} rad")
    assert drift < 1e-9
    assert fall > 0.05


def _trajectory(t):
    w = 2 * math.pi * 0.5
    q = Q_TEST + 0.3 * torch.sin(w * t + torch.arange(7.0))
    qd = 0.3 * w * torch.cos(w * t + torch.arange(7.0))
    qdd = -0.3 * w * w * torch.sin(w * t + torch.arange(7.0))
    return q, qd, qdd


@pytest.mark.parametrize("name", ["lwr4", "panda"])
def test_inverse_dynamics_torque_tracks_trajectory(name):
    """'none' + mj_inverse torque at the measured state tracks open loop (to the O(dt) drift of the
    semi-implicit Euler step against the analytic path, ~1.4 mrad over 1 s); 'full' compensation
    (M qdd_ref + c + g of the own model) plus the friction it lacks tracks with a compliant Kp = 50."""
    for mode in ("none", "full"):
        plant = MujocoPlant(name, mode)
        q, qd, _ = _trajectory(0.0)
        plant.reset(q, qd)
        worst = 0.0
        for k in range(1000):
            qr, qdr, qddr = _trajectory(k * plant.dt)
            if mode == "none":
                tau = plant.inverse_dynamics(plant.q, plant.qd, qddr)
                plant.step(tau)
            else:
                damping = torch.from_numpy(plant.model.dof_damping[plant.dof_adr].copy())
                plant.step(damping * plant.qd + 50.0 * (qr - plant.q) + 5.0 * (qdr - plant.qd), qdd_ref=qddr)
            qr1, _, _ = _trajectory((k + 1) * plant.dt)
            worst = max(worst, float((plant.q - qr1).abs().max()))
        print(f"{name} {mode}: max tracking error over 1 s {worst:.2e} rad")
        assert worst < (3e-3 if mode == "none" else 1e-3)


def test_inverse_dynamics_round_trip_and_batch_shapes():
    plant = MujocoPlant("lwr4")
    rng = torch.Generator().manual_seed(0)
    q = torch.rand(2, 3, 7, generator=rng)
    qd = torch.rand(2, 3, 7, generator=rng)
    qdd = torch.rand(2, 3, 7, generator=rng)
    tau = plant.inverse_dynamics(q, qd, qdd)
    assert tau.shape == (2, 3, 7)
    plant.reset(q[1, 2], qd[1, 2])
    plant.step(tau[1, 2])
    assert torch.allclose(plant.qdd, qdd[1, 2], atol=1e-9)
    single = plant.inverse_dynamics(q[0, 1], qd[0, 1], qdd[0, 1])
    assert torch.allclose(single, tau[0, 1], atol=1e-12)


def test_saturation_is_reported():
    plant = MujocoPlant("panda", "none")
    plant.reset()
    plant.step(torch.tensor([200.0, 0, 0, 0, 50.0, 0, 0]))
    assert plant.last_saturated.tolist() == [True, False, False, False, True, False, False]
    assert torch.allclose(plant.applied_torque, torch.tensor([87.0, 0, 0, 0, 12.0, 0, 0]))
    assert plant.saturation_count.sum() == 2
    warn = MujocoPlant("panda", "none", warn_saturation=True)
    warn.reset()
    with pytest.warns(RuntimeWarning, match="saturated"):
        warn.step(torch.full((7,), 100.0))


def test_bad_input():
    with pytest.raises(ValueError, match="name_or_path"):
        MujocoPlant("ur5")
    with pytest.raises(ValueError, match="compensation"):
        MujocoPlant("lwr4", "partial")
    plant = MujocoPlant("lwr4")
    plant.reset()
    with pytest.raises(ValueError, match="tau"):
        plant.step(torch.zeros(6))
    with pytest.raises(ValueError, match="tau"):
        plant.step(torch.tensor([0, 0, float("nan"), 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="q"):
        plant.reset(torch.zeros(3))


def test_batched_plant_equals_single():
    batch = BatchedMujocoPlant("lwr4", 3, compensation="gravity")
    q0 = Q_TEST.expand(3, 7) + 0.1 * torch.arange(3.0)[:, None]
    batch.reset(q0)
    single = MujocoPlant("lwr4", "gravity")
    single.reset(q0[2])
    tau = torch.ones(3, 7)
    for _ in range(20):
        qb, _ = batch.step(tau)
        qs, _ = single.step(tau[2])
    assert qb.shape == (3, 7)
    assert torch.equal(qb[2], qs)


@pytest.mark.slow
def test_elbow_follows_robot_along_arc():
    """Moving the robot along the elbow arc (IK with pytorch-kinematics) flexes the elbow through the
    stretching range, with the cuff constraint held to < 1 mm."""
    plant = MujocoPlant("panda_elbow", "gravity")
    elbow, radius = robots.elbow_geometry(plant.model)
    chain = robots.kinematic_chain("panda_elbow")
    angles = torch.linspace(0.5, 1.6, 60)
    q0 = torch.tensor(robots.robot_spec("panda_elbow").home)
    path = robots.elbow_arc_ik(chain, elbow, radius, angles, q0)
    plant.reset(path[0])
    assert abs(float(plant.passive_state()[0]) - 0.5) < 1e-3
    kp, kd = 400.0, 40.0
    seen, worst = [], 0.0
    steps_per_point = 100
    for i in range(1, len(path)):
        for _ in range(steps_per_point):
            q, qd = plant.q, plant.qd
            plant.step(kp * (path[i] - q) - kd * qd)
            worst = max(worst, plant.constraint_violation())
        seen.append(float(plant.passive_state()[0]))
    print(f"elbow flexion {min(seen):.3f} .. {max(seen):.3f} rad, max cuff violation {worst * 1e3:.3f} mm")
    assert min(seen) < 0.55 and max(seen) > 1.55
    assert worst < 1e-3


def test_elbow_passive_torque_shows_in_robot_torques():
    """Holding the same pose costs different robot torques with the forearm attached (its weight and
    passive elbow spring) than the Panda alone."""
    with_arm = MujocoPlant("panda_elbow", "gravity")
    alone = MujocoPlant("panda", "gravity")
    q0 = torch.tensor(robots.robot_spec("panda_elbow").home)
    for p in (with_arm, alone):
        p.reset(q0)
    kp, kd = 300.0, 30.0
    for _ in range(2000):
        ta = kp * (q0 - with_arm.q) - kd * with_arm.qd
        tb = kp * (q0 - alone.q) - kd * alone.qd
        with_arm.step(ta)
        alone.step(tb)
    diff = float((ta - tb).abs().max())
    print(f"steady holding torque difference due to the forearm: {diff:.2f} Nm")
    assert diff > 0.5
    assert float((alone.q - q0).abs().max()) < 1e-6
    assert np.isfinite(with_arm.passive_state()[0].numpy()).all()
