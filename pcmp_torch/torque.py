"""Periodic torque primitive, P-TP (eqs 16-18).

``tau_f(Omega, phi) = sum_ij v_ij psi_i(phi) Psi_j(Omega) / sum_ij psi_i(phi) Psi_j(Omega)`` per DOF,
with von Mises phase kernels (eq 17) and Gaussian frequency kernels (eq 18).

Frequency structure (``freq_basis``)
------------------------------------
``"gaussian"`` (eq 18, paper-faithful)
    K Gaussian kernels over Omega, normalised: a local interpolation between the trained frequencies.
    Learned one frequency at a time, it holds what it learned at frequencies far from the current one,
    but between and beyond trained frequencies it only blends them.
``"poly"`` (default; a deviation from eq 18)
    ``tau_f = sum_i psi_i(phi)/sum psi * (a_i + b_i x + c_i x^2)``, ``x = Omega / Omega_r``: the
    frequency factor is ``(1, x, x^2)`` (:func:`~pcmp_torch.kernels.poly_freq_features`, ``n_freq``
    terms). Reason: the rigid-body torque of a time-scaled periodic path is exactly of this form, so a
    few trained frequencies determine it at every frequency, including beyond the trained range
    (measured on the LWR-4: see docs and ``experiments.swing``). The support is global in Omega: a
    gradient rule (FEL) learning one frequency at a time drifts at the others; pair it with a learner
    that keeps information (:class:`~pcmp_torch.learn.MemoryFEL`). ``Omega_r`` (``freq_ref``) defaults to
    half the largest ``|Omega|`` of ``freq_range`` (the middle of ``[0, hi]``). Beyond twice the largest
    ``|Omega|`` of ``freq_range`` the frequency factor is held at its value there (finite at any input;
    the Gaussian kernels likewise tend to their edge).

Numerical choices the paper leaves open
---------------------------------------
See docs/design.md, sections 'P-TP widths' and 'Log-space bases'.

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
    phase_basis,
    phase_centres,
    phase_freq_factors,
    poly_freq_features,
    product_basis,
    validate_freq_range,
)

FREQ_BASES = ("poly", "gaussian")


class PTP(Configurable, nn.Module):
    """Phase- and frequency-dependent torque primitive (eqs 16-18).

    Parameters
    ----------
    n_dof : int
        Number of joints.
    n_phase : int
        M, phase kernels (eq 17).
    n_freq : int, optional
        K, frequency kernels (eq 18) or polynomial terms; default 6 (``"gaussian"``) or 3 (``"poly"``).
    freq_range : (float, float)
        Interval of the frequency centres c_j^Omega, rad/s, ``lo < hi`` (``"poly"``: sets the default
        ``freq_ref``, ``max(|lo|, |hi|) / 2``).
    phase_width, freq_width : float, optional
        h^phi and h^Omega; defaults in the module docstring (``freq_width``: ``"gaussian"`` only).
    freq_basis : {"poly", "gaussian"}
        Frequency structure, see the module docstring.
    freq_ref : float, optional
        Omega_r of the ``"poly"`` structure, rad/s, > 0.

    Attributes
    ----------
    weight : Parameter ``[n_dof, n_phase, n_freq]``
        v, one ``M x K`` matrix per joint.
    """

    def __init__(
        self,
        n_dof: int,
        n_phase: int = 25,
        n_freq: int | None = None,
        freq_range: tuple[float, float] = (0.0, 4 * math.pi),
        phase_width: float | None = None,
        freq_width: float | None = None,
        freq_basis: str = "poly",
        freq_ref: float | None = None,
    ) -> None:
        super().__init__()
        if freq_basis not in FREQ_BASES:
            raise ValueError(f"freq_basis: expected one of {FREQ_BASES}, got {freq_basis!r}")
        if n_freq is None:
            n_freq = 3 if freq_basis == "poly" else 6
        check_count("n_dof", n_dof)
        check_count("n_phase", n_phase)
        check_count("n_freq", n_freq)
        self.freq_range = validate_freq_range(freq_range)
        self.freq_basis = freq_basis
        self.n_dof, self.n_phase, self.n_freq = n_dof, n_phase, n_freq
        self.phase_width = check_width("phase_width", default_phase_width(n_phase) if phase_width is None else phase_width)
        self.weight = nn.Parameter(torch.zeros(n_dof, n_phase, n_freq))
        self.register_buffer("phase_centres", phase_centres(n_phase))
        if freq_basis == "gaussian":
            if freq_ref is not None:
                raise ValueError("freq_ref: only the 'poly' frequency structure has a reference frequency")
            self.freq_width = check_width(
                "freq_width", default_freq_width(self.freq_range, n_freq) if freq_width is None else freq_width
            )
            self.freq_ref = None
            self.register_buffer("freq_centres", freq_centres(self.freq_range, n_freq))
        else:
            if freq_width is not None:
                raise ValueError("freq_width: the 'poly' frequency structure has no kernel width")
            lo, hi = self.freq_range
            ref = 0.5 * max(abs(lo), abs(hi)) if freq_ref is None else freq_ref
            self.freq_ref = check_width("freq_ref", ref)
            self.freq_width = None
            self.freq_hold = 2.0 * max(abs(lo), abs(hi)) / self.freq_ref  # |x| held beyond twice the range

    def config(self) -> dict:
        """Constructor arguments (widths resolved); saved in the ``state_dict`` and checked on load."""
        return {"n_dof": self.n_dof, "n_phase": self.n_phase, "n_freq": self.n_freq, "freq_range": self.freq_range,
                "phase_width": self.phase_width, "freq_width": self.freq_width, "freq_basis": self.freq_basis,
                "freq_ref": self.freq_ref}

    def extra_repr(self) -> str:
        freq = (f"freq_width={self.freq_width:.4g}" if self.freq_basis == "gaussian" else f"freq_ref={self.freq_ref:.4g}")
        return (
            f"n_dof={self.n_dof}, n_phase={self.n_phase}, n_freq={self.n_freq}, freq_range={self.freq_range}, "
            f"freq_basis={self.freq_basis!r}, phase_width={self.phase_width:.4g}, {freq}"
        )

    def basis(self, phase: torch.Tensor | float, omega: torch.Tensor | float) -> torch.Tensor:
        """Activations ``[..., n_phase, n_freq]``: ``psi_i Psi_j / sum psi Psi`` (eq 16), or, with the
        ``"poly"`` structure, ``psi_i / sum psi * x^j``."""
        phase = as_tensor("phase", phase, self.weight)
        omega = as_tensor("omega", omega, self.weight)
        phase, omega = torch.broadcast_tensors(phase, omega)
        return self._basis(phase, omega)

    def _basis(self, phase: torch.Tensor, omega: torch.Tensor) -> torch.Tensor:
        return product_basis(*self._factors(phase, omega))

    def factors(self, phase: torch.Tensor | float, omega: torch.Tensor | float) -> tuple[torch.Tensor, torch.Tensor]:
        """The basis as its two factors ``([..., n_phase], [..., n_freq])`` (``basis`` is their outer product)."""
        phase = as_tensor("phase", phase, self.weight)
        omega = as_tensor("omega", omega, self.weight)
        phase, omega = torch.broadcast_tensors(phase, omega)
        return self._factors(phase, omega)

    def _factors(self, phase: torch.Tensor, omega: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.freq_basis == "poly":
            f = poly_freq_features(omega, self.freq_ref, self.n_freq, self.freq_hold)
            return phase_basis(phase, self.phase_centres, self.phase_width), f
        return phase_freq_factors(
            phase, omega, self.phase_centres, self.phase_width, self.freq_centres, self.freq_width
        )

    def forward(self, phase: torch.Tensor | float, omega: torch.Tensor | float) -> torch.Tensor:
        """Feed-forward torque ``tau_f [..., n_dof]`` for phase and frequency of shape ``[...]`` (eq 16)."""
        return self.evaluate_factors(*self.factors(phase, omega))

    def evaluate_factors(self, p: torch.Tensor, f: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
        """``tau_f`` from the basis factors of :meth:`factors`: ``sum_m p_m sum_k v_dmk f_k``, without
        forming the ``M x K`` basis: a ``[.., K] x [K, n_dof M]`` product on a view of the weights, then a sum
        over M weighted by ``p``."""
        v = self.weight if weight is None else weight
        n, m, k = v.shape
        if p.dim() == 1 and f.dim() == 1:  # one sample: two matrix-vector products
            return (v.reshape(n * m, k) @ f).reshape(n, m) @ p
        h = (f @ v.reshape(n * m, k).T).unflatten(-1, (n, m))
        return torch.linalg.vecdot(h, p.unsqueeze(-2))

    def evaluate(self, basis: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
        """``tau_f`` from a precomputed :meth:`basis` (lets a learner reuse the activations); ``weight``
        ``[n_dof, M, K]`` replaces ``self.weight`` (functional use, see :mod:`pcmp_torch.fused`)."""
        return torch.einsum("...mk,dmk->...d", basis, self.weight if weight is None else weight)
