"""Oscillator lock rates over input amplitudes and initial conditions (docs/design.md, section 'Input normalisation').

A run *locks* when, over the last ``window`` seconds, ``Omega`` stays within ``tolerance`` (relative) of
the input's fundamental ``omega`` (right frequency, right sign). The grid: input amplitudes (default
0.1 .. 10), three periodic inputs with fundamental ``omega`` (a cosine; a signal with weaker harmonics and
an offset; one whose second harmonic dominates), and ``n`` random initial conditions per amplitude and
input (phase uniform on ``[0, 2 pi)``, ``Omega(0)`` uniform on ``[omega/2, 3 omega/2]``, Fourier
coefficients uniform on ``[-0.5, 0.5]``, input switched on at a random time in ``[0, 2]`` s). All runs
are one batch of the oscillator (explicit Euler, ``dt``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch

from ..oscillator import AdaptiveOscillator

SIGNALS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "cosine": torch.cos,
    "harmonics": lambda x: 0.8 * torch.cos(x) + 0.3 * torch.sin(2 * x) + 0.2 * torch.cos(3 * x) - 0.1,
    "dominant_2nd": lambda x: 0.4 * torch.cos(x) + torch.cos(2 * x + 0.5),
}


@torch.no_grad()
def lock_rates(
    oscillator: AdaptiveOscillator,
    amplitudes: Sequence[float] = (0.1, 0.3, 1.0, 3.0, 10.0),
    signals: Sequence[str] = ("cosine", "harmonics", "dominant_2nd"),
    n: int = 40,
    seconds: float = 100.0,
    freq_hz: float = 1.0,
    dt: float = 1e-3,
    window: float = 10.0,
    tolerance: float = 0.02,
    seed: int = 0,
) -> dict:
    """Fraction of locked runs per ``(signal, amplitude)`` and per signal, for one oscillator configuration.

    Returns ``{"rates": {signal: {amplitude: rate}}, "by_signal": {signal: rate}, "runs": int, ...}``.
    """
    w = 2 * math.pi * freq_hz
    g = torch.Generator().manual_seed(seed)
    n_amp, n_sig = len(amplitudes), len(signals)
    shape = (n_sig, n_amp, n)
    like = oscillator.cos_index
    phase = torch.rand(shape, generator=g, dtype=like.dtype) * 2 * math.pi
    omega0 = w * (0.5 + torch.rand(shape, generator=g, dtype=like.dtype))
    a = torch.rand(*shape, oscillator.order + 1, generator=g, dtype=like.dtype) - 0.5
    b = torch.rand(*shape, oscillator.n_sine, generator=g, dtype=like.dtype) - 0.5
    t0 = 2.0 * torch.rand(shape, generator=g, dtype=like.dtype)
    amp = torch.tensor(amplitudes, dtype=like.dtype).view(1, n_amp, 1)
    state = oscillator.initial_state(shape, phase, omega0, a=a, b=b)
    steps = round(seconds / dt)
    tail = steps - round(window / dt)
    worst = torch.zeros(shape, dtype=like.dtype)
    for k in range(steps):
        t = k * dt
        x = torch.full((), w * t, dtype=like.dtype)
        q = torch.stack([SIGNALS[s](x) for s in signals]).view(n_sig, 1, 1) * amp * (t >= t0)
        state = oscillator.step(state, q, dt)
        if k >= tail:
            worst = torch.maximum(worst, (state.omega - w).abs() / w)
    locked = worst < tolerance
    rates = {s: {float(A): float(locked[i, j].double().mean()) for j, A in enumerate(amplitudes)} for i, s in enumerate(signals)}
    return {
        "rates": rates,
        "by_signal": {s: float(locked[i].double().mean()) for i, s in enumerate(signals)},
        "runs": locked.numel(),
        "seconds": seconds,
        "dt": dt,
        "window": window,
        "tolerance": tolerance,
        "final_omega_hz": {s: [float(v) for v in state.omega[i].median(-1).values / (2 * math.pi)] for i, s in enumerate(signals)},
    }
