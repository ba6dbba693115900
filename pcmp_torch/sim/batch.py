"""Many simulations of one robot stepped together on MuJoCo's thread pool (``mujoco.batch.Batch``).

:class:`BatchedMujocoPlant` is ``B`` :class:`~pcmp_torch.sim.MujocoPlant` s in one object: the same
own-model compensation, the same torque clipping at ``ctrlrange`` and the same saturation records, per
simulation. MuJoCo's batch keeps each simulation as its ``mjSTATE_INTEGRATION`` row and steps the rows
on ``nthread`` threads with the GIL released; its results are bit-identical to a loop over one
``MjData`` per simulation (tests/sim/test_batch.py checks every row against a single plant).

Own-model compensation without a reference acceleration is ``qfrc_bias`` of the own model (``c(q, qd) +
g(q)``, or ``g(q)`` at zero velocity for ``"gravity"``): the same recursive Newton-Euler that ``mj_inverse``
runs at zero acceleration in :meth:`MujocoPlant.compensation_torque`. Where the own model is the plant's
model but for joint damping and friction (``lwr4``, ``panda``, an MJCF file), which ``qfrc_bias`` does not
contain, and no model field is per simulation, ``"full"`` compensation reads the plant's own
``qfrc_bias``, which the batch computes at the new state with each step (``stage=mjSTAGE_VEL``, free in a
persistent batch); otherwise a second batch on the own model computes it (``mj_forward`` to the
velocity stage). With a reference acceleration (``qdd_ref``,
``"full"`` only) the compensation is ``mj_inverse`` per simulation through the single plant's own code.

Per-simulation model parameters (:meth:`BatchedMujocoPlant.set_model_field`): any expandable ``MjModel``
field of the *plant* model (the robot's own model, which the compensation uses, stays nominal: the
vendor's controller does not know the patient), e.g. the forearm's ``body_mass`` / ``body_inertia`` and
the elbow's ``jnt_stiffness`` of ``panda_elbow`` (:meth:`BatchedMujocoPlant.set_body` /
:meth:`BatchedMujocoPlant.set_joint`); constants derived from them follow (``mj_setConst``).
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Sequence
from pathlib import Path

import mujoco
import mujoco.batch
import numpy as np
import torch

from .._checks import as_tensor
from .plant import MujocoPlant, SaturationRecord, own_model

_F64 = torch.zeros((), dtype=torch.float64)
_VEL = mujoco.mjtStage.mjSTAGE_VEL.value
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


class BatchedMujocoPlant(SaturationRecord):
    """``batch`` independent simulations of one robot, stepped on MuJoCo's thread pool.

    Parameters
    ----------
    name_or_path, compensation, timestep, warn_saturation
        As :class:`~pcmp_torch.sim.MujocoPlant` (every simulation has them).
    batch : int
        Number of simulations ``B`` (>= 1).
    nthread : int
        Threads of the batch (``mujoco.batch.Batch``; 0: all CPUs, 1: the caller's only).

    Notes
    -----
    ``step(tau [B, n])`` returns ``(q, qd)`` ``[B, n]``; :meth:`step_array` is the unchecked NumPy fast
    path. ``saturation_count [B, n]`` and ``last_saturated [B, n]`` record the clipping per simulation.
    """

    def __init__(
        self,
        name_or_path: str | Path,
        batch: int,
        compensation: str = "none",
        timestep: float = 1e-3,
        warn_saturation: bool = False,
        nthread: int = 1,
    ) -> None:
        if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
            raise ValueError(f"batch: expected an int >= 1, got {batch!r}")
        if isinstance(nthread, bool) or not isinstance(nthread, int) or nthread < 0:
            raise ValueError(f"nthread: expected an int >= 0, got {nthread!r}")
        # a single plant holds the indices and the own model, and resets each simulation (its model is
        # overwritten with that simulation's fields); the batch runs on a copy of the nominal model
        self._one = MujocoPlant(name_or_path, compensation, timestep, warn_saturation)
        one = self._one
        self.name, self.n, self.compensation, self.batch = one.name, one.n, compensation, batch
        self.tau_min, self.tau_max = one.tau_min, one.tau_max
        self._sim = mujoco.batch.Batch(copy.copy(one.model), batch, nthread, persistent=True)
        self.model = self._sim.model
        self._qpos, self._qvel, self._ctrl = (self._sim.bind(f) for f in ("qpos", "qvel", "ctrl"))
        self._qpos_ix, self._dof_ix = one.qpos_adr, one.dof_adr
        self._nthread = nthread
        self._own: mujoco.batch.Batch | None = None
        own_is_plant = self.name is None or own_model(self.name) == self.name
        self._bias = self._sim.bind("qfrc_bias") if compensation == "full" and own_is_plant else None
        if compensation != "none" and self._bias is None:
            self._own_batch()
        self.saturation_count = np.zeros((batch, self.n), dtype=np.int64)
        self.last_saturated = np.zeros((batch, self.n), dtype=bool)
        self.steps = 0
        self._state = np.empty(mujoco.mj_stateSize(one.model, _STATE))
        self._fields: list[str] = []  # the model fields given per-simulation values

    def _own_batch(self) -> None:
        """The batch on the robot's own model that computes the compensation."""
        one = self._one
        self._own = mujoco.batch.Batch(one.own_model, self.batch, self._nthread)
        self._own_qpos, self._own_qvel = self._own.bind("qpos"), self._own.bind("qvel")
        self._own_bias = self._own.bind("qfrc_bias")
        self._own_q_ix, self._own_dof_ix = one.own_qpos_adr, one.own_dof_adr

    # ------------------------------------------------------------------ model parameters
    def set_model_field(self, field: str, index: int | Sequence[int] | slice, values) -> None:
        """Give the plant model's ``field[index]`` a value per simulation: ``values`` ``[B, ...]`` (or
        broadcastable to it), then recompute the derived constants (``mj_setConst``). Call before
        :meth:`reset` (which settles passive joints with each simulation's model)."""
        try:
            rows = self._sim.expand(field)
        except ValueError as exc:
            raise ValueError(f"field: {exc}") from exc
        target = rows[:, index]
        v = np.asarray(values, dtype=target.dtype)
        try:
            v = np.broadcast_to(v, target.shape)
        except ValueError as exc:
            raise ValueError(f"values: expected shape {tuple(target.shape)} (or broadcastable), got {v.shape}") from exc
        if not np.isfinite(v).all():
            raise ValueError(f"values: {field} must be finite")
        rows[:, index] = v
        if field not in self._fields:
            self._fields.append(field)
        self._sim.set_const()
        if self._bias is not None:  # the plant's model is no longer the own model: compensate with the own batch
            self._bias = None
            self._own_batch()

    def set_body(self, body: str, mass=None, inertia=None) -> None:
        """Per-simulation ``mass [B]`` (kg) and principal ``inertia [B, 3]`` (kg m^2) of ``body``."""
        bid = self._id(mujoco.mjtObj.mjOBJ_BODY, "body", body)
        if mass is not None:
            self.set_model_field("body_mass", bid, self._positive("mass", mass, (self.batch,)))
        if inertia is not None:
            self.set_model_field("body_inertia", bid, self._positive("inertia", inertia, (self.batch, 3)))

    def set_joint(self, joint: str, stiffness=None, damping=None) -> None:
        """Per-simulation passive ``stiffness [B]`` (Nm/rad) and ``damping [B]`` (Nms/rad) of ``joint``."""
        jid = self._id(mujoco.mjtObj.mjOBJ_JOINT, "joint", joint)
        if stiffness is not None:
            self.set_model_field("jnt_stiffness", jid, self._positive("stiffness", stiffness, (self.batch,), strict=False))
        if damping is not None:
            dof = int(self.model.jnt_dofadr[jid])
            self.set_model_field("dof_damping", dof, self._positive("damping", damping, (self.batch,), strict=False))

    def model_of(self, sim: int) -> mujoco.MjModel:
        """Simulation ``sim``'s model (a copy, with its per-simulation fields)."""
        return self._sim.get_model(int(sim))

    def _id(self, kind, what: str, name: str) -> int:
        i = mujoco.mj_name2id(self.model, kind, name)
        if i < 0:
            raise ValueError(f"{what}: unknown {what} {name!r}")
        return i

    def _positive(self, name: str, v, shape: tuple[int, ...], strict: bool = True) -> np.ndarray:
        a = np.broadcast_to(as_tensor(name, v, _F64).numpy(), shape) if np.ndim(v) <= len(shape) else None
        if a is None or not np.isfinite(a).all() or (a <= 0 if strict else a < 0).any():
            raise ValueError(f"{name}: expected finite {'positive' if strict else 'non-negative'} values of shape {shape}")
        return a

    # ------------------------------------------------------------------ state
    @property
    def q(self) -> torch.Tensor:
        """Joint positions ``[B, n]``."""
        return torch.from_numpy(self._qpos[:, self._qpos_ix])

    @property
    def qd(self) -> torch.Tensor:
        """Joint velocities ``[B, n]``."""
        return torch.from_numpy(self._qvel[:, self._dof_ix])

    @property
    def dt(self) -> float:
        """Seconds advanced by one step (every simulation's timestep)."""
        return self._one.dt


    @property
    def time(self) -> np.ndarray:
        """Simulation times ``[B]`` (s)."""
        return self._sim.bind("time").copy()

    def reset(self, q=None, qd=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Reset every simulation as :meth:`MujocoPlant.reset` (``q``/``qd``: ``[B, n]``, ``[n]`` shared or
        None for the home pose and zero velocity), passive joints settled with each simulation's model."""
        qs, qds = (None if v is None else self._rows(name, v) for name, v in (("q", q), ("qd", qd)))
        one = self._one
        for i in range(self.batch):
            self._sim.get_model(i, one.model)  # simulation i's fields into the single plant's model
            one.reset(None if qs is None else qs[i], None if qds is None else qds[i])
            mujoco.mj_getState(one.model, one.data, self._state, _STATE)
            self._sim.state[i] = self._state
        self._sim.forward(stage=_VEL)  # qfrc_bias at the start
        self.saturation_count[:] = 0
        self.last_saturated[:] = False
        self.steps = 0
        return self.q, self.qd

    def _rows(self, name: str, v) -> np.ndarray:
        t = as_tensor(name, v, _F64)
        if t.shape not in ((self.n,), (self.batch, self.n)):
            raise ValueError(f"{name}: expected shape [{self.batch}, {self.n}] or [{self.n}], got {tuple(t.shape)}")
        return np.array(np.broadcast_to(t.detach().cpu().numpy(), (self.batch, self.n)))

    # ------------------------------------------------------------------ dynamics
    def compensation_torque(self, qdd_ref: np.ndarray | None = None) -> np.ndarray:
        """The own-model torque ``[B, n]`` that ``compensation`` adds at the current state."""
        if self.compensation == "none":
            return np.zeros((self.batch, self.n))
        if qdd_ref is None and self._bias is not None:
            return self._bias[:, self._dof_ix]
        if qdd_ref is not None and self.compensation == "full":
            one = self._one
            q, qd = self._qpos[:, self._qpos_ix], self._qvel[:, self._dof_ix]
            return np.stack([one.compensation_torque(q[i], qd[i], qdd_ref[i]) for i in range(self.batch)])
        self._own_qpos[:, self._own_q_ix] = self._qpos[:, self._qpos_ix]
        self._own_qvel[:, self._own_dof_ix] = self._qvel[:, self._dof_ix] if self.compensation == "full" else 0.0
        self._own.forward(stage=_VEL)
        return self._own_bias[:, self._own_dof_ix]

    def step(self, tau, qdd_ref=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Apply joint torques ``tau [B, n]`` (plus compensation) for one step; ``qdd_ref [B, n]``: reference
        acceleration of ``compensation="full"``. Returns ``(q, qd)`` ``[B, n]``."""
        t = as_tensor("tau", tau, _F64)
        if t.shape != (self.batch, self.n):
            raise ValueError(f"tau: expected shape [{self.batch}, {self.n}]")
        tau_np = np.array(t.detach().cpu().numpy())
        ref = None if qdd_ref is None else self._rows("qdd_ref", qdd_ref)
        q, qd = self.step_array(tau_np, ref)
        return torch.from_numpy(q), torch.from_numpy(qd)

    def step_array(self, tau: np.ndarray, qdd_ref: np.ndarray | None = None,
                   ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` on float64 arrays ``[B, n]`` without input checks; returns copies of ``(q, qd)``.
        ``ids``: sorted indices (or a boolean mask) of the simulations to step; the others keep their state
        and saturation record (their rows of ``tau`` are not used). Default: all."""
        total = np.add(tau, self.compensation_torque(qdd_ref))
        if ids is None:  # all simulations: clip straight into the controls
            clipped = np.clip(total, self.tau_min, self.tau_max, out=self._ctrl)
            sat = self.last_saturated = clipped != total
        else:
            stepped = np.zeros(self.batch, dtype=bool)
            stepped[ids] = True
            clipped = np.clip(total, self.tau_min, self.tau_max)
            self._ctrl[stepped] = clipped[stepped]
            sat = (clipped != total) & stepped[:, None]
            self.last_saturated = np.where(stepped[:, None], sat, self.last_saturated)  # the others keep their record
        if sat.any():
            self.saturation_count += sat
            if self._one.warn_saturation:
                rows = np.flatnonzero(sat.any(1)).tolist()
                warnings.warn(f"torque saturated in simulations {rows} at step {self.steps}", RuntimeWarning, stacklevel=2)
        self._sim.step(ids, stage=_VEL)  # position and velocity stages at the new state (qfrc_bias), reused by the next step
        self.steps += 1
        return self._qpos[:, self._qpos_ix], self._qvel[:, self._dof_ix]

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict:
        """Every simulation's integration state ``[B, nstate]``, the saturation records and the
        per-simulation model fields (:meth:`set_model_field`; the dynamics the state belongs to)."""
        return {"model": self.name or "", "batch": self.batch, "mj_state": torch.from_numpy(self._sim.state.copy()),
                "saturation_count": torch.from_numpy(self.saturation_count.copy()),
                "last_saturated": torch.from_numpy(self.last_saturated.copy()), "steps": self.steps,
                "model_fields": self._model_fields()}

    def _model_fields(self) -> dict[str, torch.Tensor]:
        return {f: torch.from_numpy(np.array(self._sim.expand(f))) for f in sorted(self._fields)}

    def load_state_dict(self, sd: dict) -> None:
        """Restore a :meth:`state_dict`; ``ValueError`` if it is of another model or batch size, or of
        other per-simulation model fields (a state of other dynamics)."""
        if sd.get("model") != (self.name or "") or sd.get("batch") != self.batch or \
                tuple(sd["mj_state"].shape) != self._sim.state.shape:
            raise ValueError(f"state_dict: plant state of model {sd.get('model')!r} x {sd.get('batch')} does not fit "
                             f"{self.name!r} x {self.batch}")
        theirs, mine = sd.get("model_fields", {}), self._model_fields()
        if theirs.keys() != mine.keys() or any(not torch.equal(theirs[f], mine[f]) for f in mine):
            raise ValueError(f"state_dict: per-simulation model fields {sorted(theirs)} differ from this plant's "
                             f"{sorted(mine)} (set_model_field before loading)")
        self._sim.state[:] = sd["mj_state"].numpy()
        self._sim.forward(stage=_VEL)
        self.saturation_count = sd["saturation_count"].numpy().copy()
        self.last_saturated = sd["last_saturated"].numpy().copy()
        self.steps = int(sd["steps"])
