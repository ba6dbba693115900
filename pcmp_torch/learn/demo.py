"""A P-DMP from a recorded demonstration in one call: frequency, phase, derivatives and the fit (eq 12).

:meth:`PDMP.fit <pcmp_torch.PDMP.fit>` needs the phase, the frequency and the velocity and acceleration of
every sample. A demonstration gives time-stamped, noisy joint positions instead. :func:`fit_demonstration`
estimates the rest from them:

1. **Spectral peak**: for frequencies ``f`` on a grid of step ``1 / (8 D)`` from one period over the
   recording (``D`` its duration) to ``max_freq``, the power
   ``P_j(f) = |sum_k w_k (q_jk - mean q_j) exp(-2 pi i f t_k)|^2`` with trapezoid weights ``w_k`` (the
   continuous-time Fourier transform of non-uniform samples), normalised per DOF by its variance and
   summed over the DOFs; its highest peak ``f_p``.
2. **Refined frequency**: the motion is modelled as a Fourier series of ``H = n_harmonics`` harmonics of
   ``omega``, ``q(t) = c + sum_h a_h cos(h omega t) + b_h sin(h omega t)``, fitted to all DOFs by linear
   least squares at fixed ``omega``; ``omega`` minimises the residual near ``f_p`` (a scan over
   ``+- 1 / (2 D)``, then a golden-section search). This uses the samples as they are: no resampling,
   any spacing. The peak may be a harmonic (a second harmonic larger than the fundamental): while the
   series at ``f / d`` (``d`` = 2, 3) holds at least :data:`SUBHARMONIC_POWER` of its power in harmonics
   that are not multiples of ``d``, ``f / d`` (refined) is taken instead. Measured on 3-DOF 2-harmonic
   motions with 1% and 5% noise: frequency error <= 6e-4 (1.3 periods), 1e-3 (2.5), 4e-4 (6); with
   exactly one period the search sits at its lower bound and the error reaches ~2%.
3. **Phase**: ``phi(t) = omega t - theta`` wrapped to ``[0, 2 pi)``, where ``theta`` puts ``phi = 0`` at
   the maximum of the *fundamental cosine* of the reference DOF (``a_1 cos + b_1 sin = R cos(phi)``).
   That is the phase a P-AFO locks to when this DOF is its input (eqs 2-7, no ``B_1`` term), so the
   fitted primitive can be driven by a P-AFO synchronised to the same signal.
4. **Derivatives** (the smoothing): velocity and acceleration are the analytic derivatives of the fitted
   Fourier series. Truncating at ``H`` harmonics is the smoothing: it keeps the periodic part of the
   motion up to ``H omega`` and averages the noise of all periods; the derivatives are periodic by
   construction.
5. **Fit**: :meth:`PDMP.fit` (eq 12) on ``samples`` phases ``2 pi k / samples`` of one period of the
   series, at the estimated ``omega``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from .._checks import as_tensor, check_count, check_positive
from ..dmp import PDMP
from ..kernels import wrap_phase

SUBHARMONIC_POWER = 0.02
"""Share of the power of the series at ``f / d`` outside the multiples of ``d`` above which ``f / d`` is
taken as the fundamental (a fundamental of about 0.14 times the amplitude of the peak's harmonic). Measured
share when ``f`` is the fundamental, 3-DOF 2-harmonic motion over 6 periods: 1e-5 (1% noise) to 2e-3
(10% noise), so noise alone stays 10x below it."""

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


class DemoEstimate(NamedTuple):
    """What :func:`fit_demonstration` estimated from a demonstration.

    Attributes
    ----------
    omega : float
        Frequency Omega, rad/s.
    phase : Tensor ``[T]``
        Phase phi of each sample, wrapped to ``[0, 2 pi)`` (phase 0: maximum of the reference DOF's
        fundamental cosine).
    y, yd, ydd : Tensor ``[T, n_dof]``
        The fitted Fourier series and its time derivatives at the samples (smoothed positions,
        velocities, accelerations).
    residual_rms : Tensor ``[n_dof]``
        RMS of ``q - y`` per DOF (noise plus whatever the ``H`` harmonics do not hold).
    reference : int
        The DOF that defines phase 0.
    """

    omega: float
    phase: torch.Tensor
    y: torch.Tensor
    yd: torch.Tensor
    ydd: torch.Tensor
    residual_rms: torch.Tensor
    reference: int

    @property
    def freq_hz(self) -> float:
        """Frequency in Hz."""
        return self.omega / (2 * math.pi)


def _design(t: torch.Tensor, omega: float, n_harmonics: int, order: int = 0) -> torch.Tensor:
    """``[T, 2H + 1]`` columns ``1, cos(h omega t), sin(h omega t)`` (``order``-th time derivative)."""
    h = torch.arange(1, n_harmonics + 1, dtype=t.dtype, device=t.device)
    x = omega * t[:, None] * h
    cos, sin = torch.cos(x), torch.sin(x)
    if order == 0:
        return torch.cat([torch.ones_like(t)[:, None], cos, sin], 1)
    hw = omega * h
    if order == 1:
        return torch.cat([torch.zeros_like(t)[:, None], -hw * sin, hw * cos], 1)
    return torch.cat([torch.zeros_like(t)[:, None], -(hw**2) * cos, -(hw**2) * sin], 1)


def _series_fit(t: torch.Tensor, q: torch.Tensor, omega: float, n_harmonics: int) -> tuple[torch.Tensor, float]:
    """Least-squares Fourier coefficients ``[2H + 1, n_dof]`` at ``omega`` and the residual sum of squares."""
    X = _design(t, omega, n_harmonics)
    coef = torch.linalg.lstsq(X, q).solution
    return coef, float((X @ coef - q).pow(2).sum())


def _min_freq(t: torch.Tensor) -> float:
    """Lowest frequency searched, Hz: one period over the recording, ``1 / (D + 2 mean dt)`` (the samples of
    exactly one period span one period less a sample)."""
    duration = float(t[-1] - t[0])
    return 1.0 / (duration * (1.0 + 2.0 / (t.shape[0] - 1)))


def _spectral_peak(t: torch.Tensor, q: torch.Tensor, max_freq: float) -> float:
    """Highest peak (Hz) of the least-squares spectrum summed over the DOFs (module docstring, step 1)."""
    duration = float(t[-1] - t[0])
    step = 1.0 / (8.0 * duration)
    freqs = torch.arange(_min_freq(t), max_freq + step, step, dtype=t.dtype)
    dts = t.diff()
    w = torch.cat([dts[:1], dts[1:] + dts[:-1], dts[-1:]]) / 2
    x = q - q.mean(0)
    x = x / x.pow(2).mean(0).sqrt().clamp_min(torch.finfo(t.dtype).tiny)
    power = torch.zeros_like(freqs)
    for chunk in torch.split(torch.arange(len(freqs)), max(1, 2_000_000 // len(t))):
        arg = 2 * math.pi * freqs[chunk, None] * t[None, :]
        re, im = (torch.cos(arg) * w) @ x, (torch.sin(arg) * w) @ x
        power[chunk] = (re**2 + im**2).sum(1)
    return float(freqs[power.argmax()])


def _refine(t: torch.Tensor, q: torch.Tensor, f0: float, n_harmonics: int) -> float:
    """Frequency (Hz) minimising the series' residual near ``f0`` (step 2): a scan of 9 points over
    ``f0 +- 1 / (2 D)`` (not below one period over the recording, where the series of a longer period
    would fit anything), then a golden-section search between the best point's neighbours."""
    duration, f_min = float(t[-1] - t[0]), _min_freq(t)

    def rss(f: float) -> float:
        return _series_fit(t, q, 2 * math.pi * f, n_harmonics)[1]

    grid = [f for f in (f0 + (k - 4) / (8 * duration) for k in range(9)) if f >= f_min] or [f_min]
    best = min(range(len(grid)), key=lambda k: rss(grid[k]))
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
    x1, x2 = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
    r1, r2 = rss(x1), rss(x2)
    while hi - lo > 1e-10 * f0:
        if r1 < r2:
            hi, x2, r2 = x2, x1, r1
            x1 = hi - _GOLDEN * (hi - lo)
            r1 = rss(x1)
        else:
            lo, x1, r1 = x1, x2, r2
            x2 = lo + _GOLDEN * (hi - lo)
            r2 = rss(x2)
    return (lo + hi) / 2


def _subharmonic_share(t: torch.Tensor, q: torch.Tensor, f: float, d: int, n_harmonics: int) -> float:
    """Share of the power of the series at ``f / d`` (``d H`` harmonics) in the harmonics that are not
    multiples of ``d``: about 0 when ``f`` is the fundamental."""
    H = d * n_harmonics
    coef, _ = _series_fit(t, q, 2 * math.pi * f / d, H)
    power = coef[1 : H + 1].pow(2).sum(1) + coef[H + 1 :].pow(2).sum(1)
    multiple = torch.arange(1, H + 1) % d == 0
    return float(power[~multiple].sum() / power.sum().clamp_min(torch.finfo(t.dtype).tiny))


def _frequency(t: torch.Tensor, q: torch.Tensor, max_freq: float, n_harmonics: int) -> float:
    """Fundamental frequency in Hz (steps 1-2): the refined spectral peak, replaced by its refined
    ``f / d`` (``d`` = 2, 3, repeatedly) while the series at ``f / d`` holds at least
    :data:`SUBHARMONIC_POWER` of its power outside the multiples of ``d``."""
    f_min = _min_freq(t)
    f = _refine(t, q, _spectral_peak(t, q, max_freq), n_harmonics)
    lowered = True
    while lowered:
        lowered = False
        for d in (2, 3):
            if f / d >= f_min and t.shape[0] > 2 * d * n_harmonics + 1 and (
                _subharmonic_share(t, q, f, d, n_harmonics) >= SUBHARMONIC_POWER
            ):
                f = _refine(t, q, f / d, n_harmonics)
                lowered = True
                break
    return f


def fit_demonstration(
    t: torch.Tensor,
    q: torch.Tensor,
    n_kernels: int = 25,
    n_harmonics: int = 6,
    reference: int | None = None,
    samples: int = 200,
    max_freq: float = 5.0,
    dmp: PDMP | None = None,
) -> tuple[PDMP, DemoEstimate]:
    """Fit a P-DMP to time-stamped, noisy joint positions of one or more periods, in one call.

    Estimates the frequency and the phase of every sample, computes smoothed periodic velocities and
    accelerations and fits the P-DMP by batch regression (eq 12); the module docstring gives each step.

    Parameters
    ----------
    t : Tensor ``[T]``
        Sample times, seconds, strictly increasing (any spacing). The samples must cover at least one
        period.
    q : Tensor ``[T, n_dof]``
        Joint positions.
    n_kernels : int
        N, the P-DMP's phase kernels (eq 11), when a new P-DMP is built.
    n_harmonics : int
        H, harmonics of the Fourier series that models (and smooths) the motion.
    reference : int, optional
        The DOF whose fundamental cosine defines phase 0 (the signal a P-AFO will synchronise to).
        Default: the DOF with the largest fundamental amplitude.
    samples : int
        Phases per period at which the P-DMP is fitted.
    max_freq : float
        Highest frequency searched, Hz (default 5 Hz; the lowest is one period over the recording).
    dmp : PDMP, optional
        Fitted in place instead of a new ``PDMP(n_dof, n_kernels)``.

    Returns
    -------
    dmp : PDMP
        Fitted weights ``w`` and goal ``g`` (the series' mean).
    estimate : DemoEstimate
        Frequency, phase per sample, the smoothed motion and its derivatives, residual RMS.

    Examples
    --------
    >>> dmp, est = fit_demonstration(t, q)                                # doctest: +SKIP
    >>> y = dmp.rollout(phase, est.omega, dt, dmp.initial_state(est.y[0], est.yd[0] / est.omega)).y  # doctest: +SKIP
    """
    t = as_tensor("t", t)
    if t.dim() != 1:
        raise ValueError(f"t: expected shape [T], got {tuple(t.shape)}")
    q = as_tensor("q", q, t)
    if q.dim() != 2 or q.shape[0] != t.shape[0]:
        raise ValueError(f"q: expected shape [{t.shape[0]}, n_dof], got {tuple(q.shape)}")
    check_count("n_harmonics", n_harmonics)
    check_count("samples", samples, minimum=2 * n_harmonics + 1)
    check_positive("max_freq", max_freq)
    n_dof = q.shape[1]
    if t.shape[0] < 2 * n_harmonics + 2:
        raise ValueError(f"t: need at least 2 * n_harmonics + 2 = {2 * n_harmonics + 2} samples, got {t.shape[0]}")
    if not bool((t.diff() > 0).all()):
        raise ValueError("t: must be strictly increasing")
    if reference is not None and not (isinstance(reference, int) and 0 <= reference < n_dof):
        raise ValueError(f"reference: expected a DOF index in [0, {n_dof}), got {reference!r}")
    if dmp is not None and dmp.n_dof != n_dof:
        raise ValueError(f"dmp: has {dmp.n_dof} DOF, q has {n_dof}")
    if max_freq <= _min_freq(t):
        raise ValueError(f"max_freq: {max_freq} Hz is below one period over the recording ({float(t[-1] - t[0]):.3g} s)")
    tau = t - t[0]
    omega = 2 * math.pi * _frequency(tau, q, max_freq, n_harmonics)
    coef, _ = _series_fit(tau, q, omega, n_harmonics)

    # phase 0 at the maximum of the reference DOF's fundamental cosine (step 3)
    a1, b1 = coef[1], coef[1 + n_harmonics]
    ref = int((a1**2 + b1**2).argmax()) if reference is None else reference
    theta = math.atan2(float(b1[ref]), float(a1[ref]))
    phase = wrap_phase(omega * tau - theta)
    y, yd, ydd = (_design(tau, omega, n_harmonics, order) @ coef for order in (0, 1, 2))

    # P-DMP regression on one period of the series (step 5)
    grid = torch.arange(samples, dtype=t.dtype) * (2 * math.pi / samples)
    tg = (grid + theta) / omega
    yg, ydg, yddg = (_design(tg, omega, n_harmonics, order) @ coef for order in (0, 1, 2))
    dmp = dmp if dmp is not None else PDMP(n_dof, n_kernels=n_kernels).to(t.dtype)
    dmp.fit(grid, omega, yg, ydg, yddg)
    residual = (q - y).pow(2).mean(0).sqrt()
    return dmp, DemoEstimate(omega, phase, y, yd, ydd, residual, ref)
