"""What the runners need of a plant: the :class:`Plant` protocol (one robot) and :class:`BatchedPlant` (``B``
robots stepped together), their optional extras, and the loop's NumPy views of them (:class:`PlantPort`,
:class:`BatchPort`).

The protocol is written in torch tensors and says nothing of the device or of NumPy, so that a plant
on a GPU (e.g. MuJoCo Warp) can sit behind it. :class:`~pcmp_torch.sim.MujocoPlant` satisfies it.

Extras a plant may have:

* :class:`OwnModel`: the robot's own-model joint-space inertia ``M(q)``, needed by the runner's
  ``signal="deficit"``.
* :class:`ArrayPlant`: a check-free NumPy step of a CPU plant; the runner uses it when present (on the
  MuJoCo LWR-4 it saves the tensor conversions and input checks of :meth:`Plant.step`).
* :class:`ArrayBatch`: the same for a batched plant, which may also step only some of its robots
  (:class:`~pcmp_torch.sim.BatchedMujocoPlant` has it).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import torch


@runtime_checkable
class Plant(Protocol):
    """A robot driven by joint torques, one control period per :meth:`step`.

    Shapes are those of one robot with ``n`` actuated joints; tensors may live on any device, in any
    floating dtype (the runner sends float64 CPU tensors and brings the results to the CPU as float64).
    """

    @property
    def n(self) -> int:
        """Number of actuated joints (the length of ``q``, ``qd`` and ``tau``)."""
        ...

    @property
    def dt(self) -> float:
        """Seconds advanced by one :meth:`step` (the control period)."""
        ...

    @property
    def saturated(self) -> torch.Tensor:
        """``bool [n]``: the joints whose torque the last :meth:`step` clipped at its limits (the
        runner's anti-windup: such a joint does not learn from the next step)."""
        ...

    @property
    def saturations(self) -> torch.Tensor:
        """``int64 [n]``: clipped steps per joint since the last :meth:`reset`."""
        ...

    def reset(self, q: torch.Tensor | None = None, qd: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Put the robot at joint positions ``q [n]`` and velocities ``qd [n]`` (each optional: the
        plant's default), clear the saturation record; return the state ``(q, qd)``."""
        ...

    def step(self, tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Apply the commanded joint torque ``tau [n]`` for one period; return the new ``(q, qd)``."""
        ...

    def state(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The current ``(q [n], qd [n])``."""
        ...

    def state_dict(self) -> dict:
        """Everything needed to continue exactly from here (a checkpoint's part)."""
        ...

    def load_state_dict(self, sd: dict) -> None:
        """Restore a :meth:`state_dict`; ``ValueError`` if it does not fit this plant (nothing changed then)."""
        ...


@runtime_checkable
class OwnModel(Protocol):
    """A plant that reports its robot's own-model inertia, as a vendor's controller does."""

    def own_mass_matrix(self, q: torch.Tensor) -> torch.Tensor:
        """Joint-space inertia ``M(q) [n, n]`` at joint positions ``q [n]``."""
        ...


@runtime_checkable
class ArrayPlant(Protocol):
    """The optional NumPy fast path of a CPU plant (what :class:`PlantPort` uses when a plant has it)."""

    last_saturated: np.ndarray
    """``bool [n]``, as :attr:`Plant.saturated`."""

    def step_array(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`Plant.step` on float64 arrays ``[n]``, without input checks; returns new arrays."""
        ...


def check_plant(plant: object, n: int, dt: float) -> None:
    """Raise ``TypeError`` unless ``plant`` is a :class:`Plant`, ``ValueError`` unless it has ``n`` joints
    and the control period ``dt``."""
    if not isinstance(plant, Plant):
        missing = [m for m in ("n", "dt", "saturated", "saturations", "reset", "step", "state", "state_dict",
                               "load_state_dict") if not hasattr(plant, m)]
        raise TypeError(f"plant: expected a runtime.Plant, got {type(plant).__name__} (missing {missing})")
    if plant.n != n:
        raise ValueError(f"plant: has {plant.n} joints, the task {n}")
    if not np.isclose(plant.dt, dt, rtol=1e-12, atol=0.0):
        raise ValueError(f"plant: steps {plant.dt} s, the runner's dt is {dt} s")


def _array(t: torch.Tensor) -> np.ndarray:
    """A float64 CPU copy of ``t`` as an array (the plant may reuse its tensors)."""
    return t.detach().to("cpu", torch.float64).numpy().copy()


class PlantPort:
    """A :class:`Plant` as the runner's loop sees it: float64 NumPy arrays on the CPU.

    The runner keeps its per-step data in arrays (in place into the fused step's buffers); this is the
    one place where they cross to the plant. A plant with the :class:`ArrayPlant` extra is stepped
    through ``step_array``, any other through :meth:`Plant.step` with tensors (copied both ways, so the
    plant may keep or reuse what it gets and returns).
    """

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        self.fast = isinstance(plant, ArrayPlant)

    def reset(self, q: torch.Tensor, qd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`Plant.reset`; the state as float64 CPU tensors."""
        q, qd = self.plant.reset(q, qd)
        return torch.from_numpy(_array(q)), torch.from_numpy(_array(qd))

    def step(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`Plant.step` with ``tau [n]``; the new ``(q, qd)`` as new arrays."""
        if self.fast:
            return self.plant.step_array(tau)
        q, qd = self.plant.step(torch.from_numpy(tau.copy()))
        return _array(q), _array(qd)

    def saturated(self) -> np.ndarray:
        """:attr:`Plant.saturated` as a bool array."""
        return self.plant.last_saturated if self.fast else self.plant.saturated.detach().cpu().numpy()

    def saturations(self) -> int:
        """Clipped joint-steps since the last reset, all joints."""
        return int(self.plant.saturations.sum())

    def own_mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """:meth:`OwnModel.own_mass_matrix` at ``q`` as an array (for a plant that is an :class:`OwnModel`)."""
        return _array(self.plant.own_mass_matrix(torch.from_numpy(q)))


@runtime_checkable
class BatchedPlant(Protocol):
    """``B`` robots driven by joint torques, stepped together (:class:`~pcmp_torch.runtime.batched.BatchedRunner`):
    :class:`Plant`'s members with a leading batch dimension (``q, qd, tau [B, n]``, ``saturated`` and
    ``saturations [B, n]``). :class:`~pcmp_torch.sim.BatchedMujocoPlant` satisfies it."""

    @property
    def n(self) -> int:
        """Actuated joints of each robot."""
        ...

    @property
    def batch(self) -> int:
        """Number of robots ``B``."""
        ...

    @property
    def dt(self) -> float:
        """Seconds advanced by one :meth:`step`."""
        ...

    @property
    def saturated(self) -> torch.Tensor:
        """``bool [B, n]``: the joints whose torque the last :meth:`step` clipped."""
        ...

    @property
    def saturations(self) -> torch.Tensor:
        """``int64 [B, n]``: clipped steps per joint since the last :meth:`reset`."""
        ...

    def reset(self, q: torch.Tensor | None = None, qd: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Put the robots at ``q, qd [B, n]``, clear the saturation record; return the state."""
        ...

    def step(self, tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Apply ``tau [B, n]`` for one period; return the new ``(q, qd) [B, n]``."""
        ...


@runtime_checkable
class ArrayBatch(Protocol):
    """The optional NumPy fast path of a batched CPU plant (what :class:`BatchPort` uses when a plant has it)."""

    last_saturated: np.ndarray
    """``bool [B, n]``, as :attr:`BatchedPlant.saturated`."""
    saturation_count: np.ndarray
    """``int64 [B, n]``, as :attr:`BatchedPlant.saturations`."""

    def step_array(self, tau: np.ndarray, ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`BatchedPlant.step` on float64 arrays ``[B, n]``; only the robots ``ids`` (all when None) step,
        the others keep their state."""
        ...


def check_batched_plant(plant: object, batch: int, n: int, dt: float) -> None:
    """Raise ``TypeError`` unless ``plant`` is a :class:`BatchedPlant`, ``ValueError`` unless it has ``batch``
    robots of ``n`` joints and the control period ``dt``."""
    if not isinstance(plant, BatchedPlant):
        missing = [m for m in ("n", "batch", "dt", "saturated", "saturations", "reset", "step") if not hasattr(plant, m)]
        raise TypeError(f"plant: expected a runtime.BatchedPlant, got {type(plant).__name__} (missing {missing})")
    if plant.batch != batch or plant.n != n:
        raise ValueError(f"plant: has {plant.batch} robots of {plant.n} joints, the runs need {batch} of {n}")
    if not np.isclose(plant.dt, dt, rtol=1e-12, atol=0.0):
        raise ValueError(f"plant: steps {plant.dt} s, the runner's dt is {dt} s")


class BatchPort:
    """A :class:`BatchedPlant` as the loop sees it (:class:`~pcmp_torch.runtime.loop.LoopPlant`): float64 arrays
    ``[B, n]`` on the CPU. A plant with :class:`ArrayBatch` is stepped through ``step_array`` (finished runs no
    longer stepped); any other through :meth:`BatchedPlant.step` with tensors, every robot every step (a
    finished run's robot goes on under the torque its control step computes, or the last one it had)."""

    def __init__(self, plant: BatchedPlant) -> None:
        self.plant = plant
        self.fast = isinstance(plant, ArrayBatch)

    def reset(self, q: torch.Tensor, qd: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`BatchedPlant.reset`; the state as float64 arrays."""
        q, qd = self.plant.reset(q, qd)
        return _array(q), _array(qd)

    def step(self, tau: np.ndarray, ids: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        if self.fast:
            return self.plant.step_array(tau, ids=ids)
        q, qd = self.plant.step(torch.from_numpy(tau.copy()))
        return _array(q), _array(qd)

    def saturated(self) -> np.ndarray:
        return self.plant.last_saturated if self.fast else self.plant.saturated.detach().cpu().numpy()

    def saturations(self) -> np.ndarray:
        counts = self.plant.saturation_count if self.fast else self.plant.saturations.detach().cpu().numpy()
        return counts.sum(1)
