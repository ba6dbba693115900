"""The demonstrated motion of a periodic task, looked up at a phase (the leader's, in the runner)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

import torch

if TYPE_CHECKING:
    from ..primitive import PCMP, PCMPState


class _PeriodicPath(Protocol):
    path: torch.Tensor

    def derivatives(self) -> tuple[torch.Tensor, torch.Tensor]: ...


class Demonstration:
    """Joint positions ``q(phi_k)`` of one period at ``K`` phases ``2 pi k / K`` with their phase
    derivatives; at frequency ``Omega`` the velocity is ``Omega dq/dphi``, the acceleration
    ``Omega^2 d2q/dphi2``. :meth:`at` takes the sample nearest to the phase (no interpolation).

    Parameters
    ----------
    path, d1, d2 : Tensor ``[K, n]``
        ``q``, ``dq/dphi`` and ``d2q/dphi2`` at the samples.
    """

    def __init__(self, path: torch.Tensor, d1: torch.Tensor, d2: torch.Tensor) -> None:
        if path.dim() != 2 or path.shape[0] < 1:
            raise ValueError(f"path: expected shape [K, n] with K >= 1, got {tuple(path.shape)}")
        for name, d in (("d1", d1), ("d2", d2)):
            if d.shape != path.shape:
                raise ValueError(f"{name}: expected shape {tuple(path.shape)} (path's), got {tuple(d.shape)}")
        self.path, self.d1, self.d2 = path, d1, d2

    @classmethod
    def from_task(cls, task: _PeriodicPath) -> Demonstration:
        """The motion of a :class:`~pcmp_torch.tasks.Task` (its path and spectral derivatives)."""
        return cls(task.path, *task.derivatives())

    def index(self, phase: float) -> int:
        """Index of the sample nearest to ``phase`` (rad, any value: wrapped)."""
        K = self.path.shape[0]
        return round(phase / (2 * math.pi) * K) % K

    def at(self, phase: float, omega: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(q, qd, qdd)`` ``[n]`` of the motion at ``phase`` executed at frequency ``omega`` (rad/s)."""
        i = self.index(phase)
        return self.path[i], omega * self.d1[i], omega**2 * self.d2[i]

    def start(self, skill: PCMP, phase: float, omega: float) -> tuple[PCMPState, torch.Tensor, torch.Tensor]:
        """A closed loop's fresh start on the motion at ``phase`` and frequency ``omega`` (rad/s): ``skill``'s
        state with the oscillator synchronised (phase ``phase``, ``Omega = omega``, ``A_1 = 1``, the other
        coefficients 0) and the P-DMP on the motion (``y = q(phase)``, ``z = dq/dphi``), and the robot's
        ``(q, qd)`` ``[n]`` on it (copies)."""
        i = self.index(phase)
        y0 = self.path[i].clone()
        state = skill.initial_state((), phase=phase, omega=omega, coef=0.0, y0=y0)
        a = state.osc.a.clone()
        a[1] = 1.0
        state = state._replace(osc=state.osc._replace(a=a), dmp=state.dmp._replace(z=self.d1[i].clone()))
        return state, y0, omega * self.d1[i]
