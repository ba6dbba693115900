"""Recursive least squares for P-DMP weights (eqs 12-15).

Two variants, selected by ``mode``:

``"local"`` (paper-faithful, default)
    The per-kernel rule of eqs 13-15 (Gams et al. 2009): every ``w_i`` tracks ``f_d`` near its centre
    with its own scalar ``P_i``::

        P_i <- (P_i - P_i^2 / (lambda / psi_i + P_i)) / lambda  ==  P_i / (lambda + psi_i P_i)
        w_i <- w_i + psi_i P_i e_r,   e_r = f_d - w_i

    The right-hand form is algebraically identical and never divides by ``psi_i`` (which underflows
    far from the centre). The printed start ``P_i = 0`` never moves the weights (P stays 0), so the
    start is ``p0 = 1`` (Gams et al. 2009; docs/design.md, section 'RLS initial covariance').
``"global"``
    Ordinary full-covariance RLS over the normalised basis (shared by all DOFs, since they share the
    phase); converges to the global least-squares fit of eq 10 and is far more accurate for wide
    kernels.

Forgetting factor: applied per sample, so the memory time constant is ``dt / (1 - lambda)``
(``lambda = 0.995`` at 1 kHz forgets within ~0.2 s; docs/design.md, section 'RLS forgetting'). :func:`forgetting_from_time_constant`
converts. Wind-up guard: with ``lambda < 1`` an unexcited direction grows ``P`` by ``1/lambda`` every
step; ``max_covariance`` caps ``P_i`` (local) or the mean diagonal of ``P`` (global, by scaling).
"""

from __future__ import annotations

import math
from typing import Any

import torch

from .._checks import as_tensor, check_last_dim, check_positive
from ..dmp import PDMP
from ..kernels import phase_kernels
from ._base import OnlineLearner


def forgetting_from_time_constant(time_constant: float, dt: float) -> float:
    """``lambda = exp(-dt / time_constant)``: the forgetting factor with the given memory in seconds."""
    check_positive("time_constant", time_constant)
    check_positive("dt", dt)
    return math.exp(-dt / time_constant)


class RLS(OnlineLearner):
    """On-line RLS learner of a :class:`~pcmp_torch.PDMP`'s weights (eqs 12-15).

    Parameters
    ----------
    dmp : PDMP
        The primitive whose ``weight`` is learned in place (``goal`` is used, not learned).
    forgetting : float
        lambda in ``(0, 1]``.
    mode : {"local", "global"}
        Per-kernel paper rule or full-covariance RLS (see module docstring).
    p0 : float
        Initial ``P`` (``P_i = p0`` local, ``P = p0 I`` global), > 0.
    max_covariance : float
        Wind-up guard (see module docstring), >= ``p0``.
    """

    _state_names = ("P",)

    def __init__(
        self,
        dmp: PDMP,
        forgetting: float = 0.995,
        mode: str = "local",
        p0: float = 1.0,
        max_covariance: float = 1e4,
    ) -> None:
        if not isinstance(dmp, PDMP):
            raise TypeError(f"dmp: expected a PDMP, got {type(dmp).__name__}")
        if not (0.0 < forgetting <= 1.0):
            raise ValueError(f"forgetting: must be in (0, 1], got {forgetting}")
        if mode not in ("local", "global"):
            raise ValueError(f"mode: expected 'local' or 'global', got {mode!r}")
        check_positive("p0", p0)
        if not (max_covariance >= p0):
            raise ValueError(f"max_covariance: must be >= p0 = {p0}, got {max_covariance}")
        self.dmp = dmp
        self.forgetting = float(forgetting)
        self.mode = mode
        self.p0 = float(p0)
        self.max_covariance = float(max_covariance)
        w = dmp.weight.detach()
        if mode == "local":
            self.P = torch.full_like(w, self.p0)
        else:
            self.P = self.p0 * torch.eye(dmp.n_kernels, dtype=w.dtype, device=w.device)

    def _config(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "forgetting": self.forgetting,
            "p0": self.p0,
            "max_covariance": self.max_covariance,
            "n_dof": self.dmp.n_dof,
            "n_kernels": self.dmp.n_kernels,
        }

    @torch.no_grad()
    def step(
        self,
        phase: torch.Tensor | float,
        omega: torch.Tensor | float,
        y_d: torch.Tensor,
        yd_d: torch.Tensor,
        ydd_d: torch.Tensor,
    ) -> torch.Tensor:
        """Update ``dmp.weight`` with one sample (or ``[B]`` samples, processed in order).

        Parameters
        ----------
        phase, omega : Tensor ``[]`` or ``[B]``
        y_d, yd_d, ydd_d : Tensor ``[n_dof]`` or ``[B, n_dof]``
            The demonstrated position, velocity and acceleration (eq 12).

        Returns
        -------
        Tensor ``[n_dof]`` (or ``[B, n_dof]``)
            The a-priori error ``f_d - f(phi)`` of each sample.
        """
        like = self.dmp.weight
        phase = as_tensor("phase", phase, like)
        omega = as_tensor("omega", omega, like)
        if phase.dim() > 1:
            raise ValueError(f"phase: expected shape [] or [B], got {tuple(phase.shape)}")
        omega = omega.expand_as(phase)
        if bool((omega == 0).any()):
            raise ValueError("omega: must be non-zero (eq 12 divides by Omega)")
        vals = []
        for name, v in (("y_d", y_d), ("yd_d", yd_d), ("ydd_d", ydd_d)):
            t = as_tensor(name, v, like)
            check_last_dim(name, t, self.dmp.n_dof)
            if t.shape[:-1] != phase.shape:
                raise ValueError(f"{name}: expected shape {(*phase.shape, self.dmp.n_dof)}, got {tuple(t.shape)}")
            vals.append(t)
        fd = self.dmp.forcing_target(omega, *vals)
        if phase.dim() == 0:
            return self._update(phase, fd)
        return torch.stack([self._update(ph, f) for ph, f in zip(phase, fd, strict=True)])

    def _update(self, phase: torch.Tensor, fd: torch.Tensor) -> torch.Tensor:
        w = self.dmp.weight
        lam = self.forgetting
        x = self.dmp.basis(phase)
        err = fd - w @ x
        if self.mode == "local":
            psi = phase_kernels(phase, self.dmp.centres, self.dmp.width)
            P = (self.P / (lam + psi * self.P)).clamp(max=self.max_covariance)
            w.add_(psi * P * (fd.unsqueeze(-1) - w))
            self.P = P
        else:
            Px = self.P @ x
            k = Px / (lam + x @ Px)
            w.add_(err.unsqueeze(-1) * k)
            P = (self.P - torch.outer(k, Px)) / lam
            P = 0.5 * (P + P.T)
            mean_diag = P.diagonal().mean()
            if mean_diag > self.max_covariance:
                P = P * (self.max_covariance / mean_diag)
            self.P = P
        return err
