"""The runner's ``"deficit"`` learning signal ``tau_b + M(q) (pdd_d - qdd)`` (beyond the paper).

Under the compliant loop ``M e_dd + Kd e_d + Kp e = torque deficit``, so this is the deficit itself,
where ``tau_b`` (eq 21's signal) lags it and shrinks near and above the loop's bandwidth. ``M`` is the
robot's own-model inertia (:class:`~pcmp_torch.runtime.OwnModel`), ``qdd`` the measured acceleration:
the backward difference of the velocity, low-passed by a first-order filter (:class:`AccelerationFilter`).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .._checks import check_positive


class AccelerationFilter:
    """Acceleration estimate from the measured velocity, updated once per control step.

    ``raw_k = (qd_k - qd_{k-1}) / dt`` (0 at the first step), ``qdd_k = qdd_{k-1} + alpha (raw_k -
    qdd_{k-1})`` (``qdd_0 = raw_0``), with ``alpha = w / (1 + w)``, ``w = 2 pi cutoff_hz dt``: the
    backward-Euler discretisation of a first-order low-pass at ``cutoff_hz``.
    """

    def __init__(self, cutoff_hz: float, dt: float) -> None:
        check_positive("accel_cutoff_hz", cutoff_hz)
        check_positive("dt", dt)
        w = 2 * math.pi * cutoff_hz * dt
        self.alpha, self.dt = w / (1 + w), dt
        self.qd_prev: np.ndarray | None = None
        self.qdd: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the velocity history (a new start)."""
        self.qd_prev = self.qdd = None

    def update(self, qd: np.ndarray) -> np.ndarray:
        """Take the step's measured velocity ``qd [n]``; return the new estimate ``qdd [n]``."""
        raw = np.zeros_like(qd) if self.qd_prev is None else (qd - self.qd_prev) / self.dt
        self.qd_prev = qd.copy()
        self.qdd = raw if self.qdd is None else self.qdd + self.alpha * (raw - self.qdd)
        return self.qdd

    def state(self) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """``(qd_prev, qdd)`` as tensors (None before the first update), for a checkpoint."""
        return tuple(None if v is None else torch.from_numpy(v.copy()) for v in (self.qd_prev, self.qdd))

    def load_state(self, state: tuple[torch.Tensor | None, torch.Tensor | None]) -> None:
        """Restore a :meth:`state`."""
        self.qd_prev, self.qdd = (None if v is None else v.numpy().copy() for v in state)


def inertial_deficit(mass_matrix: np.ndarray, pdd: np.ndarray, qdd: np.ndarray) -> torch.Tensor:
    """``M (pdd_d - qdd)`` ``[n]``: what ``signal="deficit"`` adds to ``tau_b``."""
    return torch.from_numpy(mass_matrix @ (pdd - qdd))
