"""Measured-like leader signals for the oscillator, and a criterion for when its phase can be trusted.

A *leader* is the periodic joint trajectory (a human joint, a leader robot) that the P-AFO (eqs 2-7)
synchronises to. :func:`leader_signal` generates one as a measurement would look: a multi-harmonic
profile of its own phase ``theta``, an amplitude and mean offset not known in advance, sensor noise,
and a frequency that may step or sweep; it also returns ``theta`` itself, so that the oscillator's
phase offset to the signal can be measured.

Knee flexion profile (:data:`KNEE_FLEXION`)
-------------------------------------------
The default shape is the knee flexion angle of level walking over one stride, ``theta = 0`` at
initial contact. It is a 6-harmonic Fourier series fitted (least squares on a periodic cubic spline)
through the key values of the normal knee flexion curve as the gait literature describes it (Perry &
Burnfield, *Gait Analysis: Normal and Pathological Function*, 2nd ed. 2010, knee chapter; Winter,
*Biomechanics and Motor Control of Human Movement*, 4th ed. 2009, normal-cadence knee angle), read as
approximate values, not a data set: about 5 deg at initial contact, a loading-response flexion peak
of about 18 deg at 15 % of the stride, near extension (5 deg) at 40 %, about 35 deg at toe-off (60 %),
the swing peak of 60 deg at 72 %, and extension again before the next contact. Its harmonic
amplitudes are 20.1, 15.9, 3.4, 1.3, 0.2, 0.2 deg: the second harmonic is 0.79 of the fundamental.

Frequency changes
-----------------
The stride frequency ``f(t)`` (Hz) is piecewise linear in time between ``knots``; a step is two knots
at the same time. The phase is its exact integral ``theta(t) = theta_0 + 2 pi int_0^t f``, so a chirp
has no phase error.

Synchronisation criterion (:class:`SyncMonitor`)
------------------------------------------------
The oscillator's phase is trusted (``synced``) when, with exponential running averages of time
constant ``window``: the frequency estimate ``Omega`` stays within ``freq_tol`` (relative, mean
absolute deviation from its running mean) and the reconstruction error ``q - q_hat`` has an RMS below
``error_tol`` times the RMS of the input's variation, and at least ``window`` seconds have passed.
Defaults (5 s, 1 %, 0.2), measured in ``tests/test_signals.py``: the default P-AFO on knee leaders
at 0.8-1.25 Hz (0.5 deg noise, random gain, offset and start, Omega(0) off by up to 30 %, zero
coefficients) meets them after 26-32 s, and from then on its phase offset to the leader stays within
0.1 rad of the offset at 60 s.

In periods
~~~~~~~~~~
A window in seconds is a different criterion at every frequency: 5 s are five periods of a 1 Hz leader and
half a period of a 0.1 Hz one (the input's running variance then follows the signal within a period).
``SyncMonitor(per_period=True)`` counts ``window`` (and the time before trusting) in periods of the
oscillator's ``Omega``: its rate per step is ``dt |Omega| / (2 pi window)`` (at most 1). With the per-period
oscillator (:data:`~pcmp_torch.oscillator.PER_PERIOD_OSCILLATOR`) the pair is invariant to the time scale: an
input ``s`` times slower, sampled ``s`` times slower, passes the criterion at the same sample
(``tests/test_signals.py``, ``test_a_per_period_monitor_is_invariant_to_the_time_scale``). Not the default: the
leader experiments and their stored figures use the 5 s window.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import torch

from ._checks import as_tensor, check_positive
from .kernels import wrap_phase

KNEE_FLEXION = {
    "mean": 22.21,
    "cos": (-1.47, -14.36, -0.11, -1.27, -0.02, -0.08),
    "sin": (-20.03, 6.84, 3.42, 0.15, 0.19, 0.21),
}
"""Fourier series of the knee flexion angle over one stride, degrees (module docstring):
``q(theta) = mean + sum_k cos[k-1] cos(k theta) + sin[k-1] sin(k theta)``, ``theta = 0`` at initial contact."""

ELBOW_FLEXION = {"mean": 60.0, "cos": (-25.0, 3.0, 0.5), "sin": (5.0, -1.5, 0.3)}
"""A synthetic elbow-flexion profile over one repetition of a flexion-extension exercise, degrees (the form of
:data:`KNEE_FLEXION`): about 35-85 deg of flexion, the 2nd harmonic 0.13 of the fundamental (flexion and extension
at slightly different speeds). Not a measured curve: a smooth leader for the elbow's rehabilitation range."""


class LeaderSignal(NamedTuple):
    """A sampled leader, time-first ``[T]`` tensors (radians, rad/s).

    Attributes
    ----------
    q : measured joint angle (profile x gain + offset + noise), rad.
    theta : the signal's own phase, wrapped to ``[0, 2 pi)``.
    omega : its angular frequency ``2 pi f(t)``, rad/s.
    clean : ``q`` without the noise.
    gain, offset : the amplitude factor and mean offset used (not known to the oscillator).
    """

    q: torch.Tensor
    theta: torch.Tensor
    omega: torch.Tensor
    clean: torch.Tensor
    gain: float
    offset: float


def fourier_profile(theta: torch.Tensor, shape: dict = KNEE_FLEXION) -> torch.Tensor:
    """Evaluate a Fourier-series profile ``{"mean", "cos", "sin"}`` (as :data:`KNEE_FLEXION`) at ``theta``."""
    cos_c = torch.as_tensor(shape["cos"], dtype=theta.dtype, device=theta.device)
    sin_c = torch.as_tensor(shape["sin"], dtype=theta.dtype, device=theta.device)
    if cos_c.shape != sin_c.shape or cos_c.dim() != 1:
        raise ValueError("shape: 'cos' and 'sin' must be equal-length sequences of harmonic coefficients")
    k = torch.arange(1, cos_c.numel() + 1, dtype=theta.dtype, device=theta.device)
    x = theta.unsqueeze(-1) * k
    return shape["mean"] + (cos_c * torch.cos(x) + sin_c * torch.sin(x)).sum(-1)


def circular_mean(x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Circular mean of angles ``x`` (rad) along ``dim``: ``atan2(mean sin x, mean cos x)``, in ``(-pi, pi]``."""
    return torch.atan2(torch.sin(x).mean(dim), torch.cos(x).mean(dim))


def circular_deviation(x: torch.Tensor) -> torch.Tensor:
    """Angles ``x`` (rad, any shape) relative to the circular mean of all of them, wrapped to ``[-pi, pi)``
    (a phase offset's scatter: its spread is ``max - min``)."""
    return wrap_phase(x - circular_mean(x.flatten()) + math.pi) - math.pi


def fundamental_phase(shape: dict = KNEE_FLEXION) -> float:
    """``theta_1`` with ``cos[0] cos(theta) + sin[0] sin(theta) = r_1 cos(theta - theta_1)``: a P-AFO locked
    to the profile has phase ``theta - theta_1`` (eqs 2-7 lock onto the fundamental *cosine*)."""
    return math.atan2(shape["sin"][0], shape["cos"][0])


def frequency_phase(t: torch.Tensor, knots: Sequence[float], freqs_hz: Sequence[float]) -> tuple[torch.Tensor, torch.Tensor]:
    """Piecewise-linear frequency ``f(t)`` through ``(knots, freqs_hz)`` (constant outside) and its exact
    integral ``2 pi int_0^t f`` (unwrapped), both ``[T]``. Equal consecutive knots make a step; a frequency of 0
    is a leader standing still (stop and go: ``knots=(t1, t1, t2, t2), freqs_hz=(f, 0, 0, f')``)."""
    if len(knots) != len(freqs_hz) or len(knots) == 0:
        raise ValueError("knots/freqs_hz: expected two non-empty sequences of equal length")
    if any(k1 < k0 for k0, k1 in zip(knots, knots[1:], strict=False)) or min(knots) < 0:
        raise ValueError(f"knots: must be non-negative and non-decreasing, got {list(knots)}")
    if min(freqs_hz) < 0 or freqs_hz[0] <= 0:
        raise ValueError(f"freqs_hz: must be >= 0 (0: standing still), the first > 0, got {list(freqs_hz)}")
    # segments: [0, k0] at f0, then linear between knots, then constant at the last value
    ts = [0.0, *map(float, knots)]
    fs = [float(freqs_hz[0]), *map(float, freqs_hz)]
    f = torch.full_like(t, fs[-1])
    cycles = torch.zeros_like(t)
    acc = 0.0  # cycles up to the start of the current segment
    for i in range(len(ts) - 1):
        t0, t1, f0, f1 = ts[i], ts[i + 1], fs[i], fs[i + 1]
        inside = (t >= t0) & (t < t1)
        if t1 > t0:
            tau = (t - t0).clamp(0.0, t1 - t0)
            slope = (f1 - f0) / (t1 - t0)
            f = torch.where(inside, f0 + slope * tau, f)
            cycles = torch.where(inside, acc + f0 * tau + 0.5 * slope * tau * tau, cycles)
            acc += 0.5 * (f0 + f1) * (t1 - t0)
    after = t >= ts[-1]
    cycles = torch.where(after, acc + fs[-1] * (t - ts[-1]), cycles)
    return f, 2 * math.pi * cycles


def leader_signal(
    t: torch.Tensor,
    *,
    knots: Sequence[float] = (0.0,),
    freqs_hz: Sequence[float] = (1.0,),
    shape: dict = KNEE_FLEXION,
    gain: float | None = None,
    offset: float | None = None,
    noise_deg: float = 0.5,
    theta0: float | None = None,
    seed: int = 0,
) -> LeaderSignal:
    """A measured-like leader joint signal on the time grid ``t [T]`` (seconds).

    ``q = gain * profile(theta) [deg -> rad] + offset + noise``; ``theta`` integrates the
    piecewise-linear frequency of :func:`frequency_phase` from ``theta0``. ``gain`` (default: uniform
    on ``[0.5, 1.5]``), ``offset`` (rad, default uniform on ``[-0.3, 0.3]``) and ``theta0`` (default
    uniform on ``[0, 2 pi)``) are drawn from ``seed`` when not given; the noise is white Gaussian with
    RMS ``noise_deg`` degrees. Deterministic for a given ``seed``.
    """
    t = as_tensor("t", t)
    if t.dim() != 1:
        raise ValueError(f"t: expected a 1-D time grid [T], got shape {tuple(t.shape)}")
    check_positive("noise_deg", noise_deg, allow_zero=True)
    g = torch.Generator().manual_seed(seed)
    draws = torch.rand(3, generator=g, dtype=torch.float64).tolist()
    gain = 0.5 + draws[0] if gain is None else float(gain)
    offset = 0.6 * draws[1] - 0.3 if offset is None else float(offset)
    theta0 = 2 * math.pi * draws[2] if theta0 is None else float(theta0)
    f, cycles = frequency_phase(t, knots, freqs_hz)
    theta = cycles + theta0
    clean = gain * torch.deg2rad(fourier_profile(theta, shape)) + offset
    noise = torch.randn(t.shape, generator=g, dtype=torch.float64).to(t) * math.radians(noise_deg)
    return LeaderSignal(clean + noise, torch.remainder(theta, 2 * math.pi), 2 * math.pi * f, clean, gain, offset)


class SyncState(NamedTuple):
    """Running averages of :class:`SyncMonitor`, batch shape ``[...]``."""

    omega_mean: torch.Tensor
    omega_dev: torch.Tensor
    q_mean: torch.Tensor
    q_var: torch.Tensor
    err_pow: torch.Tensor
    time: torch.Tensor  # seconds, or periods of Omega with SyncMonitor(per_period=True)


class SyncMonitor:
    """The synchronisation criterion of the module docstring: when the oscillator's phase can be trusted.

    Parameters
    ----------
    window : float
        Time constant of the running averages and the minimum time before trusting, > 0: seconds, or periods
        of the oscillator's ``Omega`` with ``per_period``.
    freq_tol : float
        Bound on the mean relative deviation of ``Omega`` from its running mean, > 0.
    error_tol : float
        Bound on RMS(q - q_hat) / RMS(q - mean q), > 0.
    per_period : bool
        Count ``window`` in periods (module docstring, 'In periods'): each step's rate is
        ``dt |Omega| / (2 pi window)`` and :attr:`SyncState.time` counts periods, so the criterion means the same
        at every frequency. Default False (seconds).
    """

    def __init__(self, window: float = 5.0, freq_tol: float = 0.01, error_tol: float = 0.2,
                 per_period: bool = False) -> None:
        check_positive("window", window)
        check_positive("freq_tol", freq_tol)
        check_positive("error_tol", error_tol)
        self.window, self.freq_tol, self.error_tol = float(window), float(freq_tol), float(error_tol)
        self.per_period = bool(per_period)

    def config(self) -> list:
        """``[window, freq_tol, error_tol, per_period]``: what a checkpoint compares."""
        return [self.window, self.freq_tol, self.error_tol, self.per_period]

    def initial_state(self, omega: torch.Tensor, q: torch.Tensor) -> SyncState:
        """Start from the first frequency estimate and input sample (any equal batch shape)."""
        zero = torch.zeros_like(omega)
        return SyncState(omega.clone(), zero + 1.0, q.clone(), zero, zero + 1.0, zero)

    def step(self, state: SyncState, q: torch.Tensor, q_hat: torch.Tensor, omega: torch.Tensor,
             dt: float) -> tuple[SyncState, torch.Tensor]:
        """Update with the input ``q``, the oscillator's ``q_hat`` and ``Omega``; return the new state
        and ``synced`` (bool tensor)."""
        if self.per_period:
            elapsed = omega.abs() * (dt / (2 * math.pi))
            w = (elapsed / self.window).clamp(max=1.0)
        else:
            elapsed, w = dt, dt / self.window
        om = state.omega_mean + w * (omega - state.omega_mean)
        dev = state.omega_dev + w * ((omega - om).abs() / om.abs().clamp(min=1e-9) - state.omega_dev)
        qm = state.q_mean + w * (q - state.q_mean)
        var = state.q_var + w * ((q - qm) ** 2 - state.q_var)
        err = state.err_pow + w * ((q - q_hat) ** 2 - state.err_pow)
        new = SyncState(om, dev, qm, var, err, state.time + elapsed)
        synced = (new.time >= self.window) & (dev < self.freq_tol) & (err < self.error_tol**2 * var)
        return new, synced
