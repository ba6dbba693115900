"""MuJoCo plant for learning loops: torque in, joint state out, as torch float64 tensors.

``compensation`` adds the robot's *own* model to the commanded torque, as the robot controllers of the
paper do: the KUKA joint-impedance law adds its dynamic model, the Franka FCI adds gravity. The own
model is the robot's MJCF (``panda`` for ``panda_elbow``: the Franka knows nothing of the human arm)
with joint damping removed, since a vendor's rigid-body model does not contain the friction; what the
compensation misses (friction, the human arm, inertial torques unless a reference acceleration is
given) is what a P-TP has to learn.

* ``"none"``: no compensation.
* ``"gravity"``: ``g(q)`` of the own model (``mj_inverse`` at zero velocity and acceleration).
* ``"full"``: ``c(q, qd) + g(q)``, plus ``M(q) qdd_ref`` when :meth:`MujocoPlant.step` is given a
  reference acceleration (the KUKA ``f_dynamics(q, qd, qdd)``).

The total torque is clipped to the actuators' ``ctrlrange`` (the published torque limits); every
clipping is recorded in ``saturation_count`` / ``last_saturated`` and optionally warned about.

``inverse_dynamics`` uses ``mj_inverse`` with ``mjENBL_INVDISCRETE``, so the torque it returns produces
the requested acceleration in the *discrete* step (MuJoCo's Euler treats joint damping implicitly).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import mujoco
import numpy as np
import torch

from .._checks import as_tensor, check_last_dim, check_positive
from ..robots import ROBOTS, load_model

COMPENSATIONS = ("none", "gravity", "full")
_F64 = torch.zeros((), dtype=torch.float64)  # dtype/device template for input conversion
_OWN_MODEL = {"lwr4": "lwr4", "panda": "panda", "panda_elbow": "panda"}


def own_model(name: str) -> str:
    """The model whose rigid-body dynamics the robot's own controller compensates for ``name``."""
    return _OWN_MODEL[name]


def _index(adr: np.ndarray) -> slice | np.ndarray:
    """``adr`` as a slice when it is a contiguous increasing range, else unchanged."""
    if len(adr) and np.array_equal(adr, np.arange(adr[0], adr[0] + len(adr))):
        return slice(int(adr[0]), int(adr[0]) + len(adr))
    return adr


class SaturationRecord:
    """The plant protocols' saturation members (:class:`~pcmp_torch.runtime.Plant`,
    :class:`~pcmp_torch.runtime.BatchedPlant`) as tensors, from a plant's arrays ``last_saturated`` and
    ``saturation_count`` (``[n]``, or ``[B, n]`` for a batch)."""

    last_saturated: np.ndarray
    saturation_count: np.ndarray

    @property
    def saturated(self) -> torch.Tensor:
        """``last_saturated`` as a bool tensor: the joints whose torque the last step clipped."""
        return torch.from_numpy(self.last_saturated.copy())

    @property
    def saturations(self) -> torch.Tensor:
        """``saturation_count`` as an int64 tensor: clipped steps per joint since the last reset."""
        return torch.from_numpy(self.saturation_count.copy())


class MujocoPlant(SaturationRecord):
    """A MuJoCo simulation of one robot, stepped with joint torques.

    Parameters
    ----------
    name_or_path : str or Path
        "lwr4", "panda", "panda_elbow" or an MJCF file (whose actuated joints are the robot).
    compensation : {"none", "gravity", "full"}
        The robot's own-model compensation added to every command (module docstring).
    timestep : float
        Simulation step in seconds (default 1 ms, the 1 kHz of FRI and FCI).
    warn_saturation : bool
        Also emit a ``RuntimeWarning`` whenever the torque is clipped.
    """

    def __init__(
        self,
        name_or_path: str | Path,
        compensation: str = "none",
        timestep: float = 1e-3,
        warn_saturation: bool = False,
    ) -> None:
        if compensation not in COMPENSATIONS:
            raise ValueError(f"compensation: expected one of {COMPENSATIONS}, got {compensation!r}")
        check_positive("timestep", timestep)
        self.name = name_or_path if isinstance(name_or_path, str) and name_or_path in ROBOTS else None
        self.model = load_model(name_or_path)
        self.model.opt.timestep = float(timestep)
        # mj_inverse consistent with the discrete-time (implicit-damping Euler) step
        self.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_INVDISCRETE
        self.data = mujoco.MjData(self.model)
        self.compensation = compensation
        self.warn_saturation = warn_saturation
        m = self.model
        if m.nu == 0:
            raise ValueError("name_or_path: the model has no actuators")
        self.joint_ids = np.array([m.actuator_trnid[i, 0] for i in range(m.nu)])
        self.qpos_adr = m.jnt_qposadr[self.joint_ids]
        self.dof_adr = m.jnt_dofadr[self.joint_ids]
        self.n = m.nu
        self.tau_min, self.tau_max = m.actuator_ctrlrange[:, 0].copy(), m.actuator_ctrlrange[:, 1].copy()
        self.passive_dofs = np.setdiff1d(np.arange(m.nv), self.dof_adr)
        self.passive_qpos = np.array([m.jnt_qposadr[m.dof_jntid[i]] for i in self.passive_dofs], dtype=int)
        own = load_model(_OWN_MODEL[self.name]) if self.name is not None else load_model(name_or_path)
        own.dof_damping[:] = 0.0
        own.dof_frictionloss[:] = 0.0
        own.opt.timestep = float(timestep)
        self._own = own
        self._own_data = mujoco.MjData(own)
        own_dofs = own.jnt_dofadr[[own.actuator_trnid[i, 0] for i in range(own.nu)]]
        if own.nu != self.n or own.nv != self.n:
            raise ValueError("name_or_path: the robot's own model must have one actuated hinge per DOF")
        self._own_qpos = own.jnt_qposadr[[own.actuator_trnid[i, 0] for i in range(own.nu)]]
        self._own_dofs = own_dofs
        # hot-path indices: slices where the addresses are contiguous (views instead of gathers)
        self._qpos_ix, self._dof_ix = _index(self.qpos_adr), _index(self.dof_adr)
        self._own_qpos_ix, self._own_dof_ix = _index(self._own_qpos), _index(own_dofs)
        self.saturation_count = np.zeros(self.n, dtype=np.int64)
        self.last_saturated = np.zeros(self.n, dtype=bool)
        self.steps = 0
        self._qd_old: np.ndarray | None = None

    # ------------------------------------------------------------------ state
    @property
    def dt(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def q(self) -> torch.Tensor:
        """Robot joint positions ``[n]``."""
        return torch.from_numpy(self.data.qpos[self.qpos_adr].copy())

    @property
    def qd(self) -> torch.Tensor:
        """Robot joint velocities ``[n]``."""
        return torch.from_numpy(self.data.qvel[self.dof_adr].copy())

    @property
    def qdd(self) -> torch.Tensor:
        """Measured joint accelerations ``[n]`` of the last step: ``(qd_new - qd_old) / dt`` (the
        acceleration the discrete step realised, implicit damping included)."""
        if self._qd_old is None:
            return torch.zeros(self.n, dtype=torch.float64)
        return torch.from_numpy((self.data.qvel[self._dof_ix] - self._qd_old) / self.model.opt.timestep)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def state(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(q, qd)`` ``[n]`` (the :class:`~pcmp_torch.runtime.Plant` protocol)."""
        return self.q, self.qd


    @property
    def own_model(self) -> mujoco.MjModel:
        """The robot's own model that ``compensation`` uses (joint damping and friction removed)."""
        return self._own

    @property
    def own_qpos_adr(self) -> np.ndarray:
        """``qpos`` addresses of the robot's joints in :attr:`own_model` (in actuator order)."""
        return self._own_qpos

    @property
    def own_dof_adr(self) -> np.ndarray:
        """DOF addresses of the robot's joints in :attr:`own_model` (in actuator order)."""
        return self._own_dofs

    def passive_state(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Positions and velocities of the unactuated joints (e.g. the human elbow), ``[n_passive]``."""
        return (
            torch.from_numpy(self.data.qpos[self.passive_qpos].copy()),
            torch.from_numpy(self.data.qvel[self.passive_dofs].copy()),
        )

    def _vec(self, name: str, value, default: np.ndarray | None = None) -> np.ndarray:
        if value is None:
            if default is None:
                raise ValueError(f"{name}: required")
            return default
        t = self._batch(name, value)
        if t.ndim != 1:
            raise ValueError(f"{name}: expected shape [{self.n}], got {tuple(t.shape)}")
        return t

    def reset(self, q=None, qd=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Set the robot state (default: home pose of a named robot, else zeros; zero velocity).

        Passive joints closed by an equality constraint (``panda_elbow``) are solved for so that the
        constraint holds (Gauss-Newton on the constraint residual), with matching velocities.
        """
        mujoco.mj_resetData(self.model, self.data)
        home = np.array(ROBOTS[self.name].home) if self.name else np.zeros(self.n)
        self.data.qpos[self.qpos_adr] = self._vec("q", q, home)
        self.data.qvel[self.dof_adr] = self._vec("qd", qd, np.zeros(self.n))
        if len(self.passive_dofs) and self.model.neq:
            self._settle_passive()
        mujoco.mj_forward(self.model, self.data)
        self.saturation_count[:] = 0
        self.last_saturated[:] = False
        self.steps = 0
        self._qd_old: np.ndarray | None = None
        return self.q, self.qd

    def _connect_sites(self) -> list[tuple[int, int]]:
        m = self.model
        pairs = []
        for i in range(m.neq):
            if m.eq_type[i] != mujoco.mjtEq.mjEQ_CONNECT or m.eq_objtype[i] != mujoco.mjtObj.mjOBJ_SITE:
                raise ValueError("name_or_path: only site-to-site connect constraints can be settled on reset")
            pairs.append((int(m.eq_obj1id[i]), int(m.eq_obj2id[i])))
        return pairs

    def _constraint_residual(self) -> tuple[np.ndarray, np.ndarray]:
        """Stacked site-position residuals ``p2 - p1`` and their Jacobians ``[3k, nv]``."""
        m, d = self.model, self.data
        res, jac = [], []
        for s1, s2 in self._connect_sites():
            j1, j2 = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, j1, None, s1)
            mujoco.mj_jacSite(m, d, j2, None, s2)
            res.append(d.site_xpos[s2] - d.site_xpos[s1])
            jac.append(j2 - j1)
        return np.concatenate(res), np.concatenate(jac)

    def _settle_passive(self) -> None:
        m, d = self.model, self.data
        for _ in range(50):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            r, J = self._constraint_residual()
            if np.abs(r).max() < 1e-12:
                break
            d.qpos[self.passive_qpos] -= np.linalg.lstsq(J[:, self.passive_dofs], r, rcond=None)[0]
        rhs = -J[:, self.dof_adr] @ d.qvel[self.dof_adr]
        d.qvel[self.passive_dofs] = np.linalg.lstsq(J[:, self.passive_dofs], rhs, rcond=None)[0]

    def constraint_violation(self) -> float:
        """Largest distance (m) between the sites of a connect constraint (0 without constraints)."""
        if not self.model.neq:
            return 0.0
        return float(np.abs(self._constraint_residual()[0]).max())

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict:
        """Full integration state (``mj_getState(mjSTATE_INTEGRATION)``) and the saturation record."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return {
            "model": self.name or "",
            "nq": int(self.model.nq),
            "mj_state": torch.from_numpy(state),
            "saturation_count": torch.from_numpy(self.saturation_count.copy()),
            "last_saturated": torch.from_numpy(self.last_saturated.copy()),
            "qd_old": None if self._qd_old is None else torch.from_numpy(self._qd_old.copy()),
            "steps": self.steps,
        }

    def check_state_dict(self, sd: dict) -> None:
        """Raise ``ValueError`` unless ``sd`` is a :meth:`state_dict` of this model (nothing is changed)."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        size = mujoco.mj_stateSize(self.model, spec)
        missing = {"model", "nq", "mj_state", "saturation_count", "last_saturated", "qd_old", "steps"} - set(sd)
        if missing:
            raise ValueError(f"state_dict: plant state lacks {sorted(missing)} (written by another version?)")
        if sd.get("model") != (self.name or "") or sd.get("nq") != self.model.nq or sd["mj_state"].numel() != size:
            raise ValueError(f"state_dict: plant state of model {sd.get('model')!r} does not fit {self.name!r}")

    def load_state_dict(self, sd: dict) -> None:
        """Restore a :meth:`state_dict`; ``ValueError`` if it belongs to another model."""
        self.check_state_dict(sd)
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        mujoco.mj_setState(self.model, self.data, sd["mj_state"].numpy().astype(np.float64), spec)
        mujoco.mj_forward(self.model, self.data)
        self.saturation_count = sd["saturation_count"].numpy().copy()
        self.last_saturated = sd["last_saturated"].numpy().copy()
        self._qd_old = None if sd["qd_old"] is None else sd["qd_old"].numpy().copy()
        self.steps = int(sd["steps"])

    # ------------------------------------------------------------------ dynamics
    def compensation_torque(self, q=None, qd=None, qdd_ref=None) -> np.ndarray:
        """The own-model torque that ``compensation`` adds at ``(q, qd)`` (default: current state)."""
        if self.compensation == "none":
            return np.zeros(self.n)
        m, d = self._own, self._own_data
        d.qpos[self._own_qpos_ix] = self.data.qpos[self._qpos_ix] if q is None else q
        full = self.compensation == "full"
        d.qvel[self._own_dof_ix] = (self.data.qvel[self._dof_ix] if qd is None else qd) if full else 0.0
        d.qacc[self._own_dof_ix] = qdd_ref if (full and qdd_ref is not None) else 0.0
        mujoco.mj_inverse(m, d)
        return d.qfrc_inverse[self._own_dof_ix].copy()

    def own_mass_matrix(self, q=None) -> torch.Tensor:
        """Joint-space inertia ``M(q) [n, n]`` of the robot's *own* model (the one ``compensation`` uses; what
        a vendor's controller reports), at ``q [n]`` (default: the current positions)."""
        m, d = self._own, self._own_data
        d.qpos[self._own_qpos_ix] = self.data.qpos[self._qpos_ix] if q is None else self._vec("q", q)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        return torch.from_numpy(M[np.ix_(self._own_dofs, self._own_dofs)])

    def step(self, tau, qdd_ref=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Apply joint torque ``tau [n]`` (plus compensation) for one time step; return ``(q, qd)``.

        ``qdd_ref`` ``[n]``: reference acceleration for ``compensation="full"``.
        """
        tau_np = self._vec("tau", tau)
        ref = None if qdd_ref is None else self._vec("qdd_ref", qdd_ref)
        self.step_array(tau_np, ref)
        return self.q, self.qd

    def step_array(self, tau: np.ndarray, qdd_ref: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` without input checks on float64 NumPy arrays ``[n]`` (the fast path of a
        control loop); returns copies of ``(q, qd)`` as arrays."""
        total = tau + self.compensation_torque(qdd_ref=qdd_ref)
        clipped = np.minimum(np.maximum(total, self.tau_min), self.tau_max)
        sat = clipped != total
        self.last_saturated = sat
        if sat.any():
            self.saturation_count += sat
            if self.warn_saturation:
                warnings.warn(f"torque saturated on joints {np.flatnonzero(sat).tolist()} at t={self.time:.3f}s",
                              RuntimeWarning, stacklevel=2)
        d = self.data
        d.ctrl[:] = clipped
        self._qd_old = d.qvel[self._dof_ix].copy()
        mujoco.mj_step(self.model, d)
        self.steps += 1
        return d.qpos[self._qpos_ix].copy(), d.qvel[self._dof_ix].copy()

    def set_external_wrench(self, body: str, force=(0.0, 0.0, 0.0), torque=(0.0, 0.0, 0.0)) -> None:
        """Apply a world-frame force (N) and torque (Nm) at ``body``'s centre of mass until changed
        (``mjData.xfrc_applied``): a push. ``set_external_wrench(body)`` removes it."""
        try:
            bid = self.model.body(body).id
        except KeyError as exc:
            raise ValueError(f"body: unknown body {body!r}") from exc
        f = as_tensor("force", force, _F64)
        t = as_tensor("torque", torque, _F64)
        if f.shape != (3,) or t.shape != (3,):
            raise ValueError("force/torque: expected 3-vectors")
        self.data.xfrc_applied[bid, :3] = f.numpy()
        self.data.xfrc_applied[bid, 3:] = t.numpy()

    @property
    def applied_torque(self) -> torch.Tensor:
        """The (clipped) actuator torque of the last step ``[n]``."""
        return torch.from_numpy(self.data.ctrl.copy())

    def inverse_dynamics(self, q, qd, qdd) -> torch.Tensor:
        """Joint torques that produce ``qdd`` at ``(q, qd)`` in the *plant* model (``mj_inverse``).

        Inputs ``[..., n]`` (any batch shape); passive joints are held at their current state.
        Returns ``[..., n]`` float64.
        """
        arrs = [self._batch(nm, v) for nm, v in (("q", q), ("qd", qd), ("qdd", qdd))]
        shape = np.broadcast_shapes(*(a.shape for a in arrs))
        arrs = [np.broadcast_to(a, shape).reshape(-1, self.n) for a in arrs]
        d = mujoco.MjData(self.model)
        d.qpos[:], d.qvel[:] = self.data.qpos, self.data.qvel
        out = np.empty_like(arrs[0])
        for i, (qi, qdi, qddi) in enumerate(zip(*arrs, strict=True)):
            d.qpos[self.qpos_adr], d.qvel[self.dof_adr] = qi, qdi
            d.qacc[:] = 0.0
            d.qacc[self.dof_adr] = qddi
            mujoco.mj_inverse(self.model, d)
            out[i] = d.qfrc_inverse[self.dof_adr]
        return torch.from_numpy(out.reshape(shape))

    def _batch(self, name: str, value) -> np.ndarray:
        t = as_tensor(name, value, _F64)
        check_last_dim(name, t, self.n)
        return t.detach().cpu().numpy()
