"""Model files vs published parameters and pytorch-kinematics vs MuJoCo."""

import math

import mujoco
import numpy as np
import pytest
import torch

from pcmp_torch import robots

# Standard DH of the LWR-4 (docs/robots.md, KUKA LWR-4, 'Kinematics'): (a, alpha, d) per joint, theta = q
LWR_DH = [(0, math.pi / 2, 0.3105), (0, -math.pi / 2, 0), (0, -math.pi / 2, 0.40), (0, math.pi / 2, 0),
          (0, math.pi / 2, 0.39), (0, -math.pi / 2, 0), (0, 0, 0.078)]
# Craig modified DH of the Panda (docs/robots.md, Franka Emika Panda, 'Kinematics'): (a_{i-1}, d_i, alpha_{i-1}); flange d = 0.107
PANDA_MDH = [(0, 0.333, 0), (0, 0, -math.pi / 2), (0, 0.316, math.pi / 2), (0.0825, 0, math.pi / 2),
             (-0.0825, 0.384, -math.pi / 2), (0, 0, math.pi / 2), (0.088, 0, math.pi / 2), (0, 0.107, 0)]
GAZ = {  # Gaz et al. 2019 p-hat: mass, COM (c1z from franka_ros)
    1: (4.970684, (3.875e-3, 2.081e-3, -0.04762)), 2: (0.646926, (-3.141e-3, -2.872e-2, 3.495e-3)),
    3: (3.228604, (2.7518e-2, 3.9252e-2, -6.6502e-2)), 4: (3.587895, (-5.317e-2, 1.04419e-1, 2.7454e-2)),
    5: (1.225946, (-1.1953e-2, 4.1065e-2, -3.8437e-2)), 6: (1.666555, (6.0149e-2, -1.4117e-2, -1.0517e-2)),
    7: (0.735522, (1.0517e-2, -4.252e-3, 6.1597e-2)),
}
LIMITS = {
    "lwr4": ([2.9671, 2.0944, 2.9671, 2.0944, 2.9671, 2.0944, 2.9671], [176, 176, 100, 100, 100, 38, 38]),
    "panda": ([(-2.8973, 2.8973), (-1.7628, 1.7628), (-2.8973, 2.8973), (-3.0718, -0.0698), (-2.8973, 2.8973),
               (-0.0175, 3.7525), (-2.8973, 2.8973)], [87, 87, 87, 87, 12, 12, 12]),
}


def _rz(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _rx(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _tr(x, y, z):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _dh_lwr(q):
    T = np.eye(4)
    for (a, al, d), qi in zip(LWR_DH, q, strict=True):
        T = T @ _rz(qi) @ _tr(0, 0, d) @ _tr(a, 0, 0) @ _rx(al)
    return T


def _mdh_panda(q):
    T = np.eye(4)
    for (a, d, al), qi in zip(PANDA_MDH, [*q, 0.0], strict=True):
        T = T @ _rx(al) @ _tr(a, 0, 0) @ _rz(qi) @ _tr(0, 0, d)
    return T


def _random_q(model, n, rng):
    lo, hi = model.jnt_range[:7, 0], model.jnt_range[:7, 1]
    return lo + (hi - lo) * rng.random((n, 7))


@pytest.mark.parametrize("name, dh", [("lwr4", _dh_lwr), ("panda", _mdh_panda), ("panda_elbow", _mdh_panda)])
def test_flange_fk_matches_dh(name, dh):
    m = robots.load_model(name)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    worst = 0.0
    for q in _random_q(m, 200, rng):
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        worst = max(worst, float(np.abs(d.site("flange").xpos - dh(q)[:3, 3]).max()))
    print(f"{name}: max |FK_mujoco - FK_DH| = {worst:.2e} m")
    assert worst < 1e-6


def test_lwr_flange_height_at_zero():
    m = robots.load_model("lwr4")
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    assert np.allclose(d.site("flange").xpos, [0, 0, 1.1785], atol=1e-12)


@pytest.mark.parametrize("name", ["lwr4", "panda", "panda_elbow"])
def test_pytorch_kinematics_matches_mujoco(name):
    m = robots.load_model(name)
    d = mujoco.MjData(m)
    chain = robots.kinematic_chain(name)
    rng = np.random.default_rng(1)
    qs = _random_q(m, 50, rng)
    fk = chain.forward_kinematics(torch.from_numpy(qs)).get_matrix()
    J = chain.jacobian(torch.from_numpy(qs))
    sid = m.site("flange").id
    worst_p = worst_j = 0.0
    for i, q in enumerate(qs):
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, sid)
        worst_p = max(worst_p, float(np.abs(fk[i, :3, 3].numpy() - d.site_xpos[sid]).max()))
        worst_p = max(worst_p, float(np.abs(fk[i, :3, :3].numpy() - d.site_xmat[sid].reshape(3, 3)).max()))
        worst_j = max(worst_j, float(np.abs(J[i].numpy() - np.vstack([jp, jr])[:, :7]).max()))
    print(f"{name}: FK {worst_p:.2e}, Jacobian {worst_j:.2e}")
    assert worst_p < 1e-6 and worst_j < 1e-6


@pytest.mark.parametrize("name", ["lwr4", "panda"])
def test_gravity_from_jacobians_matches_mj_inverse(name):
    """sum_k J_com,k^T m_k g from pytorch-kinematics frames vs MuJoCo inverse dynamics at rest."""
    m = robots.load_model(name)
    d = mujoco.MjData(m)
    chain = robots.kinematic_chain(name)
    rng = np.random.default_rng(2)
    g = np.array(m.opt.gravity)
    worst = 0.0
    for q in _random_q(m, 20, rng):
        d.qpos[:7], d.qvel[:], d.qacc[:] = q, 0, 0
        mujoco.mj_inverse(m, d)
        tau_mj = d.qfrc_inverse[:7].copy()
        frames = chain.forward_kinematics(torch.from_numpy(q), end_only=False)
        tau = np.zeros(7)
        for b in range(1, m.nbody):
            name_b = m.body(b).name
            if name_b not in frames or m.body_mass[b] == 0:
                continue
            T = frames[name_b].get_matrix()[0].numpy()
            com = T[:3, :3] @ m.body_ipos[b] + T[:3, 3]
            Jc = chain.jacobian(torch.from_numpy(q), locations=torch.from_numpy(
                np.linalg.inv(_chain_end_T(chain, q)) @ np.append(com, 1))[:3][None])[0, :3].numpy()
            # only joints that move body b contribute (the Jacobian is of the flange's link)
            Jc[:, _downstream(m, b):] = 0.0
            tau -= Jc.T @ (m.body_mass[b] * g)
        worst = max(worst, float(np.abs(tau - tau_mj).max() / max(np.abs(tau_mj).max(), 1e-9)))
    print(f"{name}: gravity relative error {worst:.2e}")
    assert worst < 1e-6


def _chain_end_T(chain, q):
    return chain.forward_kinematics(torch.from_numpy(q)).get_matrix()[0].numpy()


def _downstream(m, b):
    """Number of robot joints on the path from the base to body ``b``."""
    count, body = 0, b
    while body > 0:
        count += m.body_jntnum[body]
        body = m.body_parentid[body]
    return count


def test_panda_inertials_equal_gaz_2019():
    m = robots.load_model("panda")
    for i, (mass, com) in GAZ.items():
        b = m.body(f"link{i}")
        assert math.isclose(float(b.mass[0]), mass, rel_tol=1e-12)
        assert np.allclose(b.ipos, com, atol=1e-12)
    # link 1 full tensor (about the COM, link frame) equals Gaz's entries
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    b = m.body("link1")
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, b.iquat)
    R = R.reshape(3, 3)
    inertia = R @ np.diag(b.inertia) @ R.T
    gaz = np.array([[0.70337, -0.000139, 0.006772], [-0.000139, 0.70661, 0.019169], [0.006772, 0.019169, 0.009117]])
    assert np.allclose(inertia, gaz, atol=1e-9)


@pytest.mark.parametrize("name", ["lwr4", "panda", "panda_elbow"])
def test_inertias_physically_valid(name):
    m = robots.load_model(name)
    for b in range(1, m.nbody):
        ev = m.body_inertia[b]
        if m.body_mass[b] == 0:
            continue
        assert (ev > 0).all(), m.body(b).name
        a, bb, c = ev
        assert a + bb >= c and a + c >= bb and bb + c >= a, m.body(b).name


@pytest.mark.parametrize("name", ["lwr4", "panda"])
def test_joint_and_torque_limits(name):
    m = robots.load_model(name)
    pos, tau = LIMITS[name]
    for j in range(7):
        lo, hi = (-pos[j], pos[j]) if name == "lwr4" else pos[j]
        assert np.allclose(m.jnt_range[j], [lo, hi], atol=1e-4)
        assert np.allclose(m.actuator_ctrlrange[j], [-tau[j], tau[j]])


def test_unknown_model_name():
    with pytest.raises(ValueError, match="name"):
        robots.model_path("ur5")
    with pytest.raises(TypeError, match="name"):
        robots.model_path(3)


def test_kinematic_chain_accepts_model_paths(tmp_path):
    """A model path (installed file, or a copy elsewhere whose joints come from its actuators) gives the
    same chain as the name, as MujocoPlant accepts both."""
    import shutil

    from pcmp_torch.sim import MujocoPlant

    copy_lwr4 = tmp_path / "my_lwr4.xml"
    shutil.copy(robots.model_path("lwr4"), copy_lwr4)
    copy_panda = tmp_path / "panda"
    shutil.copytree(robots.model_path("panda").parent, copy_panda)
    q = torch.from_numpy(_random_q(robots.load_model("lwr4"), 20, np.random.default_rng(3)))
    for name, paths in (("lwr4", [robots.model_path("lwr4"), str(copy_lwr4)]), ("panda", [copy_panda / "panda.xml"])):
        ref = robots.kinematic_chain(name)
        for path in paths:
            chain = robots.kinematic_chain(path)
            assert tuple(chain.get_joint_parameter_names()) == robots.robot_spec(name).joints
            assert torch.allclose(chain.forward_kinematics(q).get_matrix(), ref.forward_kinematics(q).get_matrix(),
                                  atol=1e-14)
            assert MujocoPlant(path).n == len(chain.get_joint_parameter_names())
    with pytest.raises(ValueError, match="end"):
        robots.kinematic_chain(copy_lwr4, end="no_such_site")
    with pytest.raises(ValueError, match="name_or_path"):
        robots.kinematic_chain(tmp_path / "missing.xml")
    with pytest.raises(TypeError, match="name_or_path"):
        robots.kinematic_chain(3)
