"""Phase and frequency kernels shared by the P-DMP (eqs 10-11) and the P-TP (eqs 16-18).

One implementation serves both primitives:

* von Mises phase kernels ``psi_i(phi) = exp(h (cos(phi - c_i) - 1))`` (eqs 11 and 17), centres
  ``c_i`` equally spaced on ``[0, 2*pi)``;
* Gaussian frequency kernels ``Psi_j(Omega) = exp(-h^Omega (Omega - c_j)^2)`` (eq 18), centres
  equally spaced on a closed interval ``freq_range``;
* normalised bases ``psi_i / sum(psi)`` (eq 10) and ``psi_i Psi_j / sum(psi Psi)`` (eq 16).

Normalised bases never underflow to ``0/0``: with frequency centres on ``[0, pi]`` every ``Psi_j`` at
``Omega = 2 pi`` is below ``1e-30`` and the naive ratio is NaN above about 13.4 rad/s (docs/design.md, section
'Log-space bases'). Both normalised bases are therefore a softmax of log-activations (maximum subtracted);
for the phase basis that is ``softmax(h cos(phi - c_i))`` (the constant ``-h`` of ``log psi_i`` cancels), one exponential per kernel
and finite for every width. Far outside the covered range a frequency basis tends to the nearest edge
kernel, the natural extrapolation of a normalised RBF model.
"""

from __future__ import annotations

import math

import torch

from ._checks import check_count, check_positive, is_traced

TWO_PI = 2.0 * math.pi


def default_phase_width(n_kernels: int) -> float:
    """Default phase-kernel width ``h = 2.5 N`` (eqs 11, 17; the paper gives none: docs/design.md,
    section 'P-DMP kernel widths')."""
    return 2.5 * n_kernels


def default_freq_width(freq_range: tuple[float, float], n_kernels: int) -> float:
    """Width ``h^Omega`` at which neighbouring frequency kernels cross at 0.5 (eq 18; docs/design.md, section 'P-TP widths').

    With spacing ``d``, ``exp(-h (d/2)^2) = 0.5`` gives ``h = 4 ln 2 / d^2``. A single kernel
    (``K = 1``) makes the frequency dependence constant; its width is then set from the range.
    """
    lo, hi = freq_range
    d = (hi - lo) / (n_kernels - 1) if n_kernels > 1 else max(hi - lo, 1.0)
    return 4.0 * math.log(2.0) / d**2


def phase_centres(n_kernels: int, dtype: torch.dtype | None = None) -> torch.Tensor:
    """Centres ``c_i = 2 pi i / N``, ``i = 0..N-1``, equally spaced on ``[0, 2 pi)``."""
    check_count("n_kernels", n_kernels)
    return torch.arange(n_kernels, dtype=dtype or torch.get_default_dtype()) * (TWO_PI / n_kernels)


def freq_centres(freq_range: tuple[float, float], n_kernels: int, dtype: torch.dtype | None = None) -> torch.Tensor:
    """Centres ``c_j`` equally spaced on the closed interval ``freq_range`` (both ends included)."""
    check_count("n_freq", n_kernels)
    lo, hi = validate_freq_range(freq_range)
    if n_kernels == 1:
        return torch.tensor([0.5 * (lo + hi)], dtype=dtype or torch.get_default_dtype())
    return torch.linspace(lo, hi, n_kernels, dtype=dtype or torch.get_default_dtype())


def validate_freq_range(freq_range: tuple[float, float]) -> tuple[float, float]:
    """Check ``freq_range = (lo, hi)`` is a finite increasing pair."""
    try:
        lo, hi = (float(v) for v in freq_range)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"freq_range: expected a pair (lo, hi) of numbers, got {freq_range!r}") from exc
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        raise ValueError(f"freq_range: expected finite lo < hi, got {freq_range!r}")
    return lo, hi


def log_phase_kernels(phase: torch.Tensor, centres: torch.Tensor, width: float | torch.Tensor) -> torch.Tensor:
    """``log psi_i(phi) = h (cos(phi - c_i) - 1)``, shape ``[..., N]`` (eqs 11, 17)."""
    return width * (torch.cos(phase.unsqueeze(-1) - centres) - 1.0)


def log_freq_kernels(omega: torch.Tensor, centres: torch.Tensor, width: float | torch.Tensor) -> torch.Tensor:
    """``log Psi_j(Omega) = -h^Omega (Omega - c_j)^2``, shape ``[..., K]`` (eq 18)."""
    return -width * (omega.unsqueeze(-1) - centres) ** 2


def phase_kernels(phase: torch.Tensor, centres: torch.Tensor, width: float | torch.Tensor) -> torch.Tensor:
    """Raw activations ``psi_i(phi)`` in ``(0, 1]``, shape ``[..., N]`` (eq 11)."""
    return torch.exp(log_phase_kernels(phase, centres, width))


def phase_basis(phase: torch.Tensor, centres: torch.Tensor, width: float | torch.Tensor) -> torch.Tensor:
    """Normalised basis ``psi_i / sum_k psi_k``, shape ``[..., N]``, rows sum to 1 (eq 10), as
    ``softmax(h cos(phi - c_i))`` (module docstring)."""
    return torch.softmax(width * torch.cos(phase.unsqueeze(-1) - centres), dim=-1)


def phase_freq_basis(
    phase: torch.Tensor,
    omega: torch.Tensor,
    phase_c: torch.Tensor,
    phase_w: float | torch.Tensor,
    freq_c: torch.Tensor,
    freq_w: float | torch.Tensor,
) -> torch.Tensor:
    """Normalised product basis ``psi_i Psi_j / sum psi Psi``, shape ``[..., M, K]`` (eq 16): the outer
    product of :func:`phase_freq_factors`."""
    return product_basis(*phase_freq_factors(phase, omega, phase_c, phase_w, freq_c, freq_w))


def product_basis(p: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    """The ``[..., M, K]`` basis of eq 16 from its factors ``p [..., M]`` and ``f [..., K]`` (outer product)."""
    return p.unsqueeze(-1) * f.unsqueeze(-2)


def phase_freq_factors(
    phase: torch.Tensor,
    omega: torch.Tensor,
    phase_c: torch.Tensor,
    phase_w: float | torch.Tensor,
    freq_c: torch.Tensor,
    freq_w: float | torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The two factors ``(psi / sum psi [..., M], Psi / sum Psi [..., K])`` of the product basis of eq 16.

    The denominator factorises, ``sum_ij psi_i Psi_j = (sum_i psi_i)(sum_j Psi_j)``, so the normalised
    basis is their outer product (``M + K`` exponentials instead of ``M K``), finite for every finite
    ``(phase, omega)``.
    """
    f = torch.softmax(log_freq_kernels(omega, freq_c, freq_w), dim=-1)
    return phase_basis(phase, phase_c, phase_w), f


def poly_freq_features(omega: torch.Tensor, ref: float, n: int, x_max: float) -> torch.Tensor:
    """Polynomial frequency features ``x^j``, ``x = Omega / Omega_r`` held within ``[-x_max, x_max]``,
    ``j = 0..n-1``, shape ``[..., n]``.

    The frequency factor of the P-TP's ``"poly"`` structure (an alternative to eq 18): the rigid-body
    torque along a time-scaled periodic path ``q(t) = p(phi(t))``, ``phi_dot = Omega``, is exactly
    ``a(phi) + Omega b(phi) + Omega^2 c(phi)`` (gravity and Coulomb friction in ``a``, viscous damping
    in ``b``, inertial and Coriolis terms in ``c``), so ``n = 3`` represents it at every frequency.
    ``ref`` scales ``Omega`` for conditioning; holding ``|x| <= x_max`` keeps the features finite (and a
    primitive's extrapolation bounded) at any input frequency, as the Gaussian kernels tend to their edge.
    """
    x = (omega / ref).clamp(-x_max, x_max)
    feats = [torch.ones_like(x)]
    for _ in range(n - 1):
        feats.append(feats[-1] * x)  # repeated products: finite gradients at Omega = 0, unlike x**j
    return torch.stack(feats, dim=-1)


def check_width(name: str, width: float) -> float:
    """Kernel widths must be finite and positive."""
    check_positive(name, width)
    return float(width)


_BELOW_TWO_PI = {d: float(torch.nextafter(torch.tensor(TWO_PI, dtype=d), torch.tensor(0.0, dtype=d)))
                 for d in (torch.float64, torch.float32, torch.float16, torch.bfloat16)}
"""Per floating dtype, the largest value below that dtype's ``2 pi`` (the bound of :func:`wrap_phase`)."""


def wrap_phase(phase: torch.Tensor) -> torch.Tensor:
    """Wrap to ``[0, 2 pi)`` (docs/design.md, section 'Wrapped phases').

    ``remainder`` of a tiny negative number rounds to exactly ``2 pi``; that value is clamped to the largest
    value of the dtype below ``2 pi`` (the same angle to within one rounding, as 0 would be; one operation fewer
    than a mask and a fill, on the path every step takes).
    """
    return torch.remainder(phase, TWO_PI).clamp(max=_BELOW_TWO_PI[phase.dtype])


def join_last(parts: list[torch.Tensor]) -> torch.Tensor:
    """``torch.cat(parts, -1)`` for parts of one leading shape; while traced (compiled, exported or under
    ``torch.func``), written block by block into one new tensor instead: under ``vmap`` the rule of ``cat`` reads
    the concrete batch size, which would pin an exported per-run step to one number of runs."""
    if not is_traced(parts[0]):
        return torch.cat(parts, -1)
    x = parts[0].new_empty(*parts[0].shape[:-1], sum(p.shape[-1] for p in parts))
    i = 0
    for part in parts:
        x[..., i : i + part.shape[-1]] = part
        i += part.shape[-1]
    return x
