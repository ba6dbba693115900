"""Periodic torque primitive, P-TP (eqs 16-18).

``tau_f(Omega, phi) = sum_ij v_ij psi_i(phi) Psi_j(Omega) / sum_ij psi_i(phi) Psi_j(Omega)`` per DOF,
with von Mises phase kernels (eq 17) and Gaussian frequency kernels (eq 18).

Numerical choices the paper leaves open (DESIGN 3.3)
----------------------------------------------------
* Phase width ``h^phi = 2.5 M``; frequency width such that neighbouring kernels cross at 0.5,
  ``h^Omega = 4 ln 2 / d^2`` with ``d`` the centre spacing.
* Frequency centres equally spaced on ``freq_range`` including both ends (paper: ``[0, 4 pi]``,
  ``[0, pi]`` in the Panda experiment).
* The normalised basis is a softmax of log-activations, finite for every finite input frequency
  (outside the range it tends to the nearest edge kernel).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ._checks import as_tensor, check_count
from ._config import Configurable
from .kernels import (
    check_width,
    default_freq_width,
    default_phase_width,
    freq_centres,
    phase_centres,
    phase_freq_basis,
    phase_freq_factors,
    validate_freq_range,
)


class PTP(Configurable, nn.Module):
    """Phase- and frequency-dependent torque primitive (eqs 16-18).

    Parameters
    ----------
    n_dof : int
        Number of joints.
    n_phase : int
        M, phase kernels (eq 17).
    n_freq : int
        K, frequency kernels (eq 18).
    freq_range : (float, float)
        Interval of the frequency centres c_j^Omega, rad/s, ``lo < hi``.
    phase_width, freq_width : float, optional
        h^phi and h^Omega; defaults in the module docstring.

    Attributes
    ----------
    weight : Parameter ``[n_dof, n_phase, n_freq]``
        v, one ``M x K`` matrix per joint.
    """

    def __init__(
        self,
        n_dof: int,
        n_phase: int = 25,
        n_freq: int = 6,
        freq_range: tuple[float, float] = (0.0, 4 * math.pi),
        phase_width: float | None = None,
        freq_width: float | None = None,
    ) -> None:
        super().__init__()
        check_count("n_dof", n_dof)
        check_count("n_phase", n_phase)
        check_count("n_freq", n_freq)
        self.freq_range = validate_freq_range(freq_range)
        self.n_dof, self.n_phase, self.n_freq = n_dof, n_phase, n_freq
        self.phase_width = check_width("phase_width", default_phase_width(n_phase) if phase_width is None else phase_width)
        self.freq_width = check_width(
            "freq_width", default_freq_width(self.freq_range, n_freq) if freq_width is None else freq_width
        )
        self.weight = nn.Parameter(torch.zeros(n_dof, n_phase, n_freq))
        self.register_buffer("phase_centres", phase_centres(n_phase))
        self.register_buffer("freq_centres", freq_centres(self.freq_range, n_freq))

    def config(self) -> dict:
        """Constructor arguments (widths resolved); saved in the ``state_dict`` and checked on load."""
        return {"n_dof": self.n_dof, "n_phase": self.n_phase, "n_freq": self.n_freq, "freq_range": self.freq_range,
                "phase_width": self.phase_width, "freq_width": self.freq_width}

    def extra_repr(self) -> str:
        return (
            f"n_dof={self.n_dof}, n_phase={self.n_phase}, n_freq={self.n_freq}, freq_range={self.freq_range}, "
            f"phase_width={self.phase_width:.4g}, freq_width={self.freq_width:.4g}"
        )

    def basis(self, phase: torch.Tensor | float, omega: torch.Tensor | float) -> torch.Tensor:
        """Normalised activations ``psi_i Psi_j / sum psi Psi``, ``[..., n_phase, n_freq]`` (eq 16)."""
        phase = as_tensor("phase", phase, self.weight)
        omega = as_tensor("omega", omega, self.weight)
        phase, omega = torch.broadcast_tensors(phase, omega)
        return self._basis(phase, omega)

    def _basis(self, phase: torch.Tensor, omega: torch.Tensor) -> torch.Tensor:
        return phase_freq_basis(
            phase, omega, self.phase_centres, self.phase_width, self.freq_centres, self.freq_width
        )

    def factors(self, phase: torch.Tensor | float, omega: torch.Tensor | float) -> tuple[torch.Tensor, torch.Tensor]:
        """The basis as its two factors ``([..., n_phase], [..., n_freq])`` (``basis`` is their outer product)."""
        phase = as_tensor("phase", phase, self.weight)
        omega = as_tensor("omega", omega, self.weight)
        phase, omega = torch.broadcast_tensors(phase, omega)
        return self._factors(phase, omega)

    def _factors(self, phase: torch.Tensor, omega: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return phase_freq_factors(
            phase, omega, self.phase_centres, self.phase_width, self.freq_centres, self.freq_width
        )

    def forward(self, phase: torch.Tensor | float, omega: torch.Tensor | float) -> torch.Tensor:
        """Feed-forward torque ``tau_f [..., n_dof]`` for phase and frequency of shape ``[...]`` (eq 16)."""
        return self.evaluate_factors(*self.factors(phase, omega))

    def evaluate_factors(self, p: torch.Tensor, f: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
        """``tau_f`` from the basis factors of :meth:`factors`: ``sum_k f_k sum_m p_m v_dmk``, without
        forming the ``M x K`` basis (a ``[.., M] x [M, n_dof K]`` product, then a weighted sum over K)."""
        v = self.weight if weight is None else weight
        n, m, k = v.shape
        h = (p.reshape(-1, m) @ v.permute(1, 0, 2).reshape(m, n * k)).reshape(*p.shape[:-1], n, k)
        return (h * f.unsqueeze(-2)).sum(-1)

    def evaluate(self, basis: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
        """``tau_f`` from a precomputed :meth:`basis` (lets a learner reuse the activations); ``weight``
        ``[n_dof, M, K]`` replaces ``self.weight`` (functional use, see :mod:`pcmp_torch.fast`)."""
        return torch.einsum("...mk,dmk->...d", basis, self.weight if weight is None else weight)
