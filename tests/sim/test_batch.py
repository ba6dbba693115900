"""BatchedMujocoPlant (mujoco.batch.Batch) against single MujocoPlants, row by row."""

import mujoco
import numpy as np
import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.sim import BatchedMujocoPlant, MujocoPlant


@pytest.mark.parametrize("robot,compensation", [("lwr4", "full"), ("panda_elbow", "gravity"), ("panda", "none")])
@pytest.mark.parametrize("nthread", [1, 2])
def test_batch_equals_single_plants_bit_for_bit(robot, compensation, nthread):
    """Different starts and torques per row (one row saturating): every row equals its own single plant
    exactly (q, qd and the saturation record), on one thread and on two."""
    g = torch.Generator().manual_seed(7)
    home = torch.tensor(pc.robots.robot_spec(robot).home)
    q0, qd0 = home + 0.1 * torch.randn(3, 7, generator=g), torch.randn(3, 7, generator=g)
    batch = BatchedMujocoPlant(robot, 3, compensation=compensation, nthread=nthread)
    q, qd = batch.reset(q0, qd0)
    singles = [MujocoPlant(robot, compensation) for _ in range(3)]
    for i, s in enumerate(singles):
        qs, qds = s.reset(q0[i], qd0[i])
        assert torch.equal(q[i], qs) and torch.equal(qd[i], qds)
    for _ in range(60):
        tau = 3.0 * torch.randn(3, 7, generator=g)
        tau[1] *= 60.0
        qb, qdb = batch.step(tau)
        for i, s in enumerate(singles):
            qs, qds = s.step(tau[i])
            assert torch.equal(qb[i], qs) and torch.equal(qdb[i], qds)
            assert np.array_equal(batch.last_saturated[i], s.last_saturated)
    for i, s in enumerate(singles):
        assert np.array_equal(batch.saturation_count[i], s.saturation_count)
    assert batch.saturation_count[1].sum() > 60 and batch.saturation_count[0].sum() < batch.saturation_count[1].sum()


def test_reference_acceleration_compensation_equals_single():
    """``compensation="full"`` with ``qdd_ref`` (M(q) qdd_ref + c + g of the own model) per row."""
    g = torch.Generator().manual_seed(3)
    batch = BatchedMujocoPlant("lwr4", 2, compensation="full")
    batch.reset()
    singles = [MujocoPlant("lwr4", "full") for _ in range(2)]
    for s in singles:
        s.reset()
    for _ in range(20):
        tau, qdd = torch.randn(2, 7, generator=g), torch.randn(2, 7, generator=g)
        qb, _ = batch.step(tau, qdd_ref=qdd)
        for i, s in enumerate(singles):
            assert torch.equal(qb[i], s.step(tau[i], qdd_ref=qdd[i])[0])


def test_per_simulation_patients_equal_single_plants_with_edited_models():
    """panda_elbow with the forearm's mass and inertia and the elbow's stiffness scaled per simulation
    equals single plants whose models are edited the same way (and mj_setConst run): exactly, passive
    elbow included; the patients really differ."""
    scale = np.array([0.7, 1.0, 1.3])
    batch = BatchedMujocoPlant("panda_elbow", 3, compensation="gravity")
    m = batch.model
    fid, jid = m.body("forearm").id, m.joint("elbow").id
    batch.set_body("forearm", mass=m.body_mass[fid] * scale, inertia=m.body_inertia[fid] * scale[:, None])
    batch.set_joint("elbow", stiffness=m.jnt_stiffness[jid] * scale[::-1])
    batch.reset()
    singles = []
    for i in range(3):
        s = MujocoPlant("panda_elbow", "gravity")
        s.model.body_mass[fid] *= scale[i]
        s.model.body_inertia[fid] *= scale[i]
        s.model.jnt_stiffness[jid] *= scale[::-1][i]
        mujoco.mj_setConst(s.model, s.data)
        s.reset()
        singles.append(s)
        assert batch.model_of(i).body_mass[fid] == pytest.approx(m.body_mass[fid] * scale[i])
    g = torch.Generator().manual_seed(5)
    for _ in range(100):
        tau = torch.randn(3, 7, generator=g)
        qb, qdb = batch.step(tau)
        for i, s in enumerate(singles):
            qs, qds = s.step(tau[i])
            assert torch.equal(qb[i], qs) and torch.equal(qdb[i], qds)
    assert float((qb[0] - qb[2]).abs().max()) > 1e-3  # different patients move differently


def test_state_dict_round_trip_continues_exactly():
    batch = BatchedMujocoPlant("lwr4", 2, compensation="gravity")
    batch.reset()
    tau = torch.ones(2, 7)
    batch.step(tau)
    sd = batch.state_dict()
    a = batch.step(tau)[0].clone()
    other = BatchedMujocoPlant("lwr4", 2, compensation="gravity")
    other.load_state_dict(sd)
    assert torch.equal(other.step(tau)[0], a) and other.steps == 2
    with pytest.raises(ValueError, match="does not fit"):
        BatchedMujocoPlant("lwr4", 3).load_state_dict(sd)


def test_state_dict_carries_the_per_simulation_fields():
    """A state of other patients (other per-simulation masses) is refused; the same patients load."""
    def patients(scale):
        p = BatchedMujocoPlant("panda_elbow", 2, compensation="full")
        m = p.model
        p.set_body("forearm", mass=m.body_mass[m.body("forearm").id] * np.asarray(scale))
        p.reset()
        return p

    sd = patients([0.8, 1.2]).state_dict()
    assert set(sd["model_fields"]) == {"body_mass"}
    patients([0.8, 1.2]).load_state_dict(sd)
    with pytest.raises(ValueError, match="model fields"):
        patients([0.8, 1.3]).load_state_dict(sd)
    nominal = BatchedMujocoPlant("panda_elbow", 2, compensation="full")
    with pytest.raises(ValueError, match="model fields"):
        nominal.load_state_dict(sd)


def test_bad_arguments():
    with pytest.raises(ValueError, match="batch"):
        BatchedMujocoPlant("lwr4", 0)
    with pytest.raises(ValueError, match="nthread"):
        BatchedMujocoPlant("lwr4", 1, nthread=-1)
    batch = BatchedMujocoPlant("panda_elbow", 2)
    batch.reset()
    with pytest.raises(ValueError, match="tau"):
        batch.step(torch.zeros(7))
    with pytest.raises(ValueError, match="tau"):
        batch.step(torch.zeros(3, 7))
    with pytest.raises(ValueError, match="body"):
        batch.set_body("nose", mass=[1.0, 1.0])
    with pytest.raises(ValueError, match="mass"):
        batch.set_body("forearm", mass=[1.0, -1.0])
    with pytest.raises(ValueError, match="stiffness"):
        batch.set_joint("elbow", stiffness=[1.0, float("nan")])
    with pytest.raises(ValueError, match="field"):
        batch.set_model_field("no_such_field", 0, 1.0)


def test_stepping_a_subset_leaves_the_others_unchanged():
    """``step_array(ids=...)``: the simulations stepped equal single plants, the others keep state and record."""
    batch = BatchedMujocoPlant("lwr4", 3, compensation="full")
    batch.reset()
    singles = [MujocoPlant("lwr4", "full") for _ in range(3)]
    for s in singles:
        s.reset()
    tau = 200.0 * np.ones((3, 7))  # saturates
    for k in range(10):
        ids = np.array([0, 2]) if k >= 4 else None
        q, _ = batch.step_array(tau, ids=ids)
        for i, s in enumerate(singles):
            if ids is None or i in ids:
                assert np.array_equal(q[i], s.step_array(tau[i])[0])
            else:
                assert np.array_equal(q[i], s.q.numpy()) and np.array_equal(batch.last_saturated[i], s.last_saturated)
    for i, s in enumerate(singles):
        assert np.array_equal(batch.saturation_count[i], s.saturation_count)
    assert batch.saturation_count[1].sum() < batch.saturation_count[0].sum()
