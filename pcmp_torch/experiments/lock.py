"""Oscillator lock rates over input amplitudes and initial conditions (docs/design.md, section 'Input normalisation').

A run *locks* when, over the last ``window`` seconds, ``Omega`` stays within ``tolerance`` (relative) of
the input's fundamental ``omega`` (right frequency, right sign). The grid: input amplitudes (default
0.1 .. 10), periodic inputs with fundamental ``omega`` (:data:`SIGNALS`: a cosine; a signal with weaker
harmonics and an offset; one whose second harmonic is 2.5 times its fundamental, at a relative phase drawn
per run; the knee flexion profile of :mod:`pcmp_torch.signals`), white noise of RMS ``noise`` times the
amplitude, and ``n`` random initial conditions per amplitude and input (phase uniform on ``[0, 2 pi)``,
``Omega(0)`` uniform on ``[omega/2, 3 omega/2]``, Fourier coefficients uniform on ``[-0.5, 0.5]``, input
switched on at a random time in ``[0, 2]`` s). All runs are one batch of the oscillator (explicit Euler,
``dt``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch

from ..oscillator import AdaptiveOscillator
from ..runtime.stop_hold import StopHold
from ..signals import ELBOW_FLEXION, KNEE_FLEXION, circular_deviation, circular_mean, fourier_profile, leader_signal

SIGNALS: dict[str, Callable[[torch.Tensor, torch.Tensor], torch.Tensor]] = {
    "cosine": lambda x, u: torch.cos(x).expand_as(u),
    "harmonics": lambda x, u: (0.8 * torch.cos(x) + 0.3 * torch.sin(2 * x) + 0.2 * torch.cos(3 * x) - 0.1).expand_as(u),
    "dominant_2nd": lambda x, u: 0.4 * torch.cos(x) + torch.cos(2 * x + 2 * math.pi * u),
    "knee": lambda x, u: (fourier_profile(x, KNEE_FLEXION) / 20.0).expand_as(u),
}
"""Inputs of :func:`lock_rates` as functions of the fundamental's phase ``x`` and a per-run uniform draw ``u``
(the relative phase of ``dominant_2nd``'s harmonic). ``knee``: the knee flexion profile in units of 20 deg
(fundamental 1.0, second harmonic 0.79, mean 1.1)."""


def _random_start(oscillator: AdaptiveOscillator, shape: tuple[int, ...],
                  g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random starts, drawn in this order: phase uniform on ``[0, 2 pi)``, a uniform draw for ``Omega(0)``,
    the Fourier coefficients uniform on ``[-0.5, 0.5]`` (cosine, then sine)."""
    d = oscillator.cos_index.dtype
    phase = torch.rand(shape, generator=g, dtype=d) * 2 * math.pi
    u = torch.rand(shape, generator=g, dtype=d)
    a = torch.rand(*shape, oscillator.order + 1, generator=g, dtype=d) - 0.5
    b = torch.rand(*shape, oscillator.n_sine, generator=g, dtype=d) - 0.5
    return phase, u, a, b


@torch.no_grad()
def lock_rates(
    oscillator: AdaptiveOscillator,
    amplitudes: Sequence[float] = (0.1, 0.3, 1.0, 3.0, 10.0),
    signals: Sequence[str] = ("cosine", "harmonics", "dominant_2nd", "knee"),
    n: int = 40,
    seconds: float = 100.0,
    freq_hz: float = 1.0,
    dt: float = 1e-3,
    window: float = 10.0,
    tolerance: float = 0.02,
    noise: float = 0.01,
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
    phase, u_omega, a, b = _random_start(oscillator, shape, g)
    omega0 = w * (0.5 + u_omega)
    t0 = 2.0 * torch.rand(shape, generator=g, dtype=like.dtype)
    u = torch.rand(shape, generator=g, dtype=like.dtype)
    amp = torch.tensor(amplitudes, dtype=like.dtype).view(1, n_amp, 1)
    state = oscillator.initial_state(shape, phase, omega0, a=a, b=b)
    steps = round(seconds / dt)
    tail = steps - round(window / dt)
    worst = torch.zeros(shape, dtype=like.dtype)
    for k in range(steps):
        t = k * dt
        x = torch.full((), w * t, dtype=like.dtype)
        clean = torch.stack([SIGNALS[s](x, u[i]) for i, s in enumerate(signals)])
        q = (clean + noise * torch.randn(shape, generator=g, dtype=like.dtype)) * amp * (t >= t0)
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
        "noise": noise,
        "final_omega_hz": {s: [float(v) for v in state.omega[i].median(-1).values / (2 * math.pi)] for i, s in enumerate(signals)},
        "unlocked_final_hz": {s: [round(float(v), 4) for v in state.omega[i][~locked[i]] / (2 * math.pi)]
                              for i, s in enumerate(signals)},
    }


@torch.no_grad()
def offset_spread(
    oscillator: AdaptiveOscillator,
    freqs_hz: Sequence[float] = (0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3),
    n: int = 8,
    seconds: float = 60.0,
    average_periods: int = 10,
    dt: float = 1e-3,
    omega_error: float = 0.3,
    noise_deg: float = 0.5,
    seed: int = 0,
) -> dict:
    """Converged phase offset of ``oscillator`` to a knee-flexion leader's own phase, over stride
    frequencies and initial conditions.

    Each of ``len(freqs_hz) x n`` runs gets its own leader (:func:`pcmp_torch.signals.leader_signal`:
    knee profile, random gain, offset and start phase, ``noise_deg`` sensor noise) and a random
    oscillator start (phase uniform, ``Omega(0)`` off by up to ``omega_error`` relative, zero
    coefficients). The offset ``phi(t_k) - theta(t_k)`` is circular-averaged over the last
    ``average_periods`` whole periods of each run; ``phi(t_k)`` is the phase before the sample of ``t_k``
    (the explicit-Euler step that takes that sample moves the phase to its estimate for ``t_k + dt``:
    comparing that with ``theta(t_k)`` would add ``Omega dt`` to the offset, a spread of 0.004 rad over
    0.7-1.3 Hz at 1 ms). Returns the offsets (``[len(freqs_hz), n]``, rad, relative to their
    circular mean), ``spread`` (max - min), the final frequencies and the lock fraction (2 %).
    """
    like = oscillator.cos_index
    g = torch.Generator().manual_seed(seed)
    n_f = len(freqs_hz)
    shape = (n_f, n)
    steps = round(seconds / dt)
    t = torch.arange(steps, dtype=like.dtype) * dt
    q = torch.empty(steps, *shape, dtype=like.dtype)
    theta = torch.empty_like(q)
    for i, f in enumerate(freqs_hz):
        for j in range(n):
            sig = leader_signal(t, freqs_hz=(f,), noise_deg=noise_deg, seed=seed * 100_003 + i * n + j)
            q[:, i, j], theta[:, i, j] = sig.q, sig.theta
    w = 2 * math.pi * torch.tensor(freqs_hz, dtype=like.dtype).view(n_f, 1)
    omega0 = w * (1.0 + omega_error * (2.0 * torch.rand(shape, generator=g, dtype=like.dtype) - 1.0))
    phase0 = 2 * math.pi * torch.rand(shape, generator=g, dtype=like.dtype)
    state = oscillator.initial_state(shape, phase0, omega0)
    # each run averages over its own last whole periods
    first = steps - torch.round(average_periods / (w / (2 * math.pi)) / dt).long().expand(shape)
    first_min = int(first.min())
    sin_sum = torch.zeros(shape, dtype=like.dtype)
    cos_sum = torch.zeros(shape, dtype=like.dtype)
    for k in range(steps):
        if k >= first_min:  # the phase at t_k (before the sample of t_k: after it, the estimate is for t_k+1)
            d, on = state.phase - theta[k], (k >= first).to(like.dtype)
            sin_sum = sin_sum + torch.sin(d) * on
            cos_sum = cos_sum + torch.cos(d) * on
        state = oscillator.step(state, q[k], dt)
    offset = torch.atan2(sin_sum, cos_sum)
    centred = circular_deviation(offset)
    locked = (state.omega - w).abs() / w < 0.02
    return {
        "offset_mean": float(circular_mean(offset.flatten())),
        "offsets": centred.tolist(),
        "spread": float(centred.max() - centred.min()),
        "spread_per_freq": [float(r.max() - r.min()) for r in centred],
        "mean_per_freq": [float(circular_mean(r)) for r in centred],
        "locked": float(locked.double().mean()),
        "final_omega_hz": (state.omega / (2 * math.pi)).tolist(),
        "freqs_hz": list(freqs_hz),
        "runs": n_f * n,
        "seconds": seconds,
        "dt": dt,
    }


@torch.no_grad()
def frequency_lock(
    oscillator: AdaptiveOscillator,
    freqs_hz: Sequence[float] = (0.1, 0.2, 0.5, 1.0, 2.0),
    n: int = 40,
    ratio: tuple[float, float] = (1.2, 2.5),
    periods: float = 60.0,
    lock_periods: float = 30.0,
    dt: float = 1e-3,
    tolerance: float = 0.02,
    noise: float = 0.01,
    omega_error: float = 0.3,
    seed: int = 0,
) -> dict:
    """Lock onto the fundamental of inputs whose second harmonic dominates, at fundamentals from ``freqs_hz``.

    Each of ``len(freqs_hz) x n`` runs gets ``q = a (cos x + r cos(2 x + u)) + o + noise`` (``x = 2 pi f t``;
    ratio ``r`` uniform on ``ratio``, ``u`` uniform on ``[0, 2 pi)``, amplitude ``a`` log-uniform on
    ``[0.1, 10]``, offset ``o`` uniform on ``[-a, a]``, white noise of RMS ``noise a``), switched on at a
    random time in the first 2 periods, and a random start (phase uniform, ``Omega(0)`` off by a uniform
    relative error in ``[-omega_error, omega_error]``, as :class:`~pcmp_torch.runtime.MeasuredLeader` starts,
    coefficients uniform on ``[-0.5, 0.5]``). A run's *lock time* is the last moment within its first
    ``periods`` periods at which ``Omega`` was ``tolerance`` (relative) or more off ``2 pi f``, in periods
    after the input appeared; it *locked* when that is at most ``lock_periods``. All runs are one batch
    (explicit Euler, ``dt``); each is judged over its own ``periods``.

    Returns ``{"by_freq": {f: {"locked", "median_periods", "max_periods", "final_ratio_unlocked"}}, "locked",
    "runs", ...}`` (``final_ratio_unlocked``: ``Omega / (2 pi f)`` at the end of each run that did not lock).
    """
    like = oscillator.cos_index
    d = like.dtype
    g = torch.Generator().manual_seed(seed)
    n_f = len(freqs_hz)
    shape = (n_f, n)
    f = torch.tensor(freqs_hz, dtype=d).view(n_f, 1).expand(shape)
    w = 2 * math.pi * f
    phase0, u_omega, a0, b0 = _random_start(oscillator, shape, g)
    omega0 = w * (1.0 + omega_error * (2.0 * u_omega - 1.0))
    r = ratio[0] + (ratio[1] - ratio[0]) * torch.rand(shape, generator=g, dtype=d)
    u = 2 * math.pi * torch.rand(shape, generator=g, dtype=d)
    amp = 10.0 ** (2.0 * torch.rand(shape, generator=g, dtype=d) - 1.0)
    offset = amp * (2.0 * torch.rand(shape, generator=g, dtype=d) - 1.0)
    t0 = 2.0 / f * torch.rand(shape, generator=g, dtype=d)
    end = t0 + periods / f
    state = oscillator.initial_state(shape, phase0, omega0, a=a0, b=b0)
    last_out = t0.clone()
    for k in range(round(float(end.max()) / dt)):
        t = k * dt
        x = w * t
        wave = torch.cos(x) + r * torch.cos(2.0 * x + u) + noise * torch.randn(shape, generator=g, dtype=d)
        q = (amp * wave + offset) * (t >= t0)
        state = oscillator.step(state, q, dt)
        out = ((state.omega - w).abs() >= tolerance * w) & (t < end)
        last_out = torch.where(out, torch.full_like(last_out, t + dt), last_out)
    lock = (last_out - t0) * f  # periods after the input appeared
    locked = lock <= lock_periods
    final = state.omega / w
    return {
        "by_freq": {float(fr): {"locked": float(locked[i].double().mean()), "median_periods": float(lock[i].median()),
                                "max_periods": float(lock[i].max()),
                                "final_ratio_unlocked": [round(float(v), 4) for v in final[i][~locked[i]]]}
                    for i, fr in enumerate(freqs_hz)},
        "locked": float(locked.double().mean()),
        "runs": locked.numel(),
        "median_periods": float(lock.median()),
        "max_periods": float(lock.max()),
        "periods": periods, "lock_periods": lock_periods, "ratio": list(ratio), "dt": dt, "tolerance": tolerance,
        "noise": noise, "omega_error": omega_error, "seed": seed,
    }


@torch.no_grad()
def stop_go(
    oscillator: AdaptiveOscillator,
    n: int = 48,
    freq_range: tuple[float, float] = (0.7, 1.3),
    walk_seconds: float = 30.0,
    stand_range: tuple[float, float] = (3.0, 8.0),
    after_periods: float = 40.0,
    average_periods: int = 5,
    dt: float = 1e-3,
    tolerance: float = 0.02,
    omega_error: float = 0.3,
    noise_deg: float = 0.5,
    seed: int = 0,
    hold: bool = False,
) -> dict:
    """Re-lock after a stop and go: a knee leader walks, stands still, and walks on at another stride frequency.

    Each of ``n`` runs gets its own knee-flexion leader (:func:`pcmp_torch.signals.leader_signal`: random gain,
    offset and start phase, ``noise_deg`` sensor noise) that walks at ``f_1`` for ``walk_seconds``, stands still
    for a time uniform on ``stand_range`` (its knee held at the angle it reached: the phase stops, the frequency
    drops to 0 within 1 ms), then walks at ``f_2`` for ``after_periods`` periods (``f_1``, ``f_2`` uniform on
    ``freq_range``), and a random oscillator start (phase uniform, ``Omega(0)`` within ``omega_error`` of ``f_1``,
    zero coefficients). A run's *re-lock time* is the last moment after the restart at which ``Omega`` was
    ``tolerance`` (relative) or more off ``2 pi f_2``, in periods of ``f_2`` after the restart (0: it never left);
    the *phase offset* ``phi(t_k) - theta(t_k)`` (the phase before the step of ``t_k``, as in
    :func:`offset_spread`) is circular-averaged over the last ``average_periods`` periods before the stop and
    before the end. Runs not locked before the stop (2 %) are reported and left out of the re-lock figures.
    Returns the re-lock times, their median and maximum, the fractions within 5 and 8 periods, the offsets'
    spread before the stop and at the end (relative to their circular means, over the runs locked at both) and
    the change of each run's offset across the stop. With ``hold`` the leaders' stop rule holds the oscillator
    through the stand-still as a :class:`~pcmp_torch.runtime.SourceLeader` does (:mod:`pcmp_torch.runtime.stop_hold`:
    its own estimate as the input while stopped, phase and ``Omega`` set at the restart).
    """
    like = oscillator.cos_index
    d = like.dtype
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(4, n, generator=g, dtype=d)
    f1 = freq_range[0] + (freq_range[1] - freq_range[0]) * u[0]
    f2 = freq_range[0] + (freq_range[1] - freq_range[0]) * u[1]
    stand = stand_range[0] + (stand_range[1] - stand_range[0]) * u[2]
    t_stop, t_go = torch.full_like(f1, walk_seconds), walk_seconds + stand
    end = t_go + after_periods / f2
    steps = round(float(end.max()) / dt)
    t = torch.arange(steps, dtype=d) * dt
    q, theta = torch.empty(steps, n, dtype=d), torch.empty(steps, n, dtype=d)
    for j in range(n):
        ts, tg = float(t_stop[j]), float(t_go[j])
        sig = leader_signal(t, knots=(ts, ts, tg, tg), freqs_hz=(float(f1[j]), 0.0, 0.0, float(f2[j])),
                            noise_deg=noise_deg, seed=seed * 100_003 + j)
        q[:, j], theta[:, j] = sig.q, sig.theta
    w1, w2 = 2 * math.pi * f1, 2 * math.pi * f2
    state = oscillator.initial_state((n,), 2 * math.pi * u[3], w1 * (1.0 + omega_error * (2.0 * torch.rand(n, generator=g,
                                     dtype=d) - 1.0)))
    before = (t_stop - average_periods / f1, t_stop)
    after = (end - average_periods / f2, end)
    sums = torch.zeros(2, 2, n, dtype=d)  # (before, after) x (sin, cos)
    last_out = t_go.clone()
    locked_before = torch.zeros(n, dtype=torch.bool)
    rule = StopHold(n, dt, omega_low=oscillator.omega_min or 0.1 * math.pi) if hold else None
    rule_u = q.numpy()
    for k in range(steps):
        tk = k * dt
        dphi = state.phase - theta[k]
        for i, (lo, hi) in enumerate((before, after)):
            on = ((tk >= lo) & (tk < hi)).to(d)
            sums[i, 0] += torch.sin(dphi) * on
            sums[i, 1] += torch.cos(dphi) * on
        if rule is None:
            state = oscillator.step(state, q[k], dt)
        else:  # while stopped the input is the oscillator's own estimate; at a restart, phase and Omega are set
            held = torch.from_numpy(rule.stopped)
            state = oscillator.step(state, torch.where(held, oscillator.estimate(state), q[k]), dt)
            went = rule.update(rule_u[k], state.phase.numpy(), state.omega.numpy())
            if went.any():
                phase, omega = (torch.from_numpy(v).to(d) for v in rule.restart())
                go = torch.from_numpy(went)
                state = state._replace(phase=torch.where(go, phase, state.phase), omega=torch.where(go, omega, state.omega))
        if abs(tk + dt - walk_seconds) < 0.5 * dt:
            locked_before = (state.omega - w1).abs() < tolerance * w1
        out = ((state.omega - w2).abs() >= tolerance * w2) & (tk >= t_go) & (tk < end)
        last_out = torch.where(out, torch.full_like(last_out, tk + dt), last_out)
    relock = ((last_out - t_go) * f2)[locked_before]
    offsets = torch.atan2(sums[:, 0], sums[:, 1])  # [2, n]
    final_locked = (state.omega - w2).abs() < tolerance * w2
    both = locked_before & final_locked
    centred = [circular_deviation(o[both]) for o in offsets]
    change = torch.remainder(offsets[1] - offsets[0] + math.pi, 2 * math.pi) - math.pi
    return {
        "relock_periods": [round(float(v), 3) for v in relock],
        "median_periods": float(relock.median()),
        "max_periods": float(relock.max()),
        "within_5": float((relock <= 5.0).double().mean()),
        "within_8": float((relock <= 8.0).double().mean()),
        "locked_before_stop": int(locked_before.sum()),
        "locked_at_end": int(final_locked.sum()),
        "offset_spread_before": float(centred[0].max() - centred[0].min()),
        "offset_spread_after": float(centred[1].max() - centred[1].min()),
        "offset_change_max": float(change[both].abs().max()),
        "runs": n, "freq_range": list(freq_range), "walk_seconds": walk_seconds, "stand_range": list(stand_range),
        "after_periods": after_periods, "tolerance": tolerance, "omega_error": omega_error, "noise_deg": noise_deg,
        "dt": dt, "seed": seed, "hold": hold,
    }


PACE_SHAPES = {"knee": KNEE_FLEXION, "elbow": ELBOW_FLEXION, "dominant_2nd": {"mean": 0.0, "cos": (8.0, 20.0), "sin": (0.0, 0.0)}}
"""Leaders of :func:`pace_step` (degrees, :func:`pcmp_torch.signals.fourier_profile` form): the knee and elbow
flexion profiles of :mod:`pcmp_torch.signals` and one whose 2nd harmonic is 2.5 times its fundamental."""


def pace_step(
    oscillator: AdaptiveOscillator,
    ratios: Sequence[float] = (0.5, 0.67, 0.8, 1.25, 1.5, 2.0),
    shapes: dict[str, dict] | None = None,
    n: int = 4,
    freq_hz: float = 0.3,
    before_periods: float = 20.0,
    after_periods: float = 30.0,
    dt: float = 1e-3,
    tolerance: float = 0.02,
    noise_deg: float = 0.5,
    seed: int = 0,
) -> dict:
    """Re-lock after a step of the leader's pace: ``freq_hz`` for ``before_periods``, then ``ratio * freq_hz``.

    Per shape of ``shapes`` (default :data:`PACE_SHAPES`), ratio and seed ``0 .. n - 1`` one leader
    (:func:`pcmp_torch.signals.leader_signal`: random gain, offset and start phase, ``noise_deg`` sensor noise) whose
    pace steps at once (a person who changes pace), and an oscillator started at ``freq_hz`` with phase 1 and zero
    coefficients. A run's *re-lock time* is the last moment after the step at which ``Omega`` was ``tolerance``
    (relative) or more off the new frequency, in periods of the new frequency (0: it never left; ``after_periods``:
    not re-locked). Returns, per shape and ratio, the re-lock times and their median and maximum, the overall median
    and maximum, how many runs were locked (within ``tolerance``) at the step, and the settings. One batch, explicit
    Euler at ``dt``.
    """
    shapes = PACE_SHAPES if shapes is None else shapes
    d = oscillator.cos_index.dtype
    runs = [(name, r, j) for name in shapes for r in ratios for j in range(n)]
    t_step = before_periods / freq_hz
    steps = round((t_step + after_periods / (freq_hz * min(ratios))) / dt)
    t = torch.arange(steps, dtype=d) * dt
    q = torch.stack([leader_signal(t, knots=(t_step, t_step), freqs_hz=(freq_hz, freq_hz * r), shape=shapes[name],
                                   noise_deg=noise_deg, seed=seed * 100_003 + j).q for name, r, j in runs], -1)
    w2 = torch.tensor([2 * math.pi * freq_hz * r for _, r, _ in runs], dtype=d)
    end = t_step + after_periods / (w2 / (2 * math.pi))
    state = oscillator.initial_state((len(runs),), 1.0, 2 * math.pi * freq_hz)
    last_out = torch.full_like(w2, t_step)
    k_step = round(t_step / dt)
    for k in range(steps):
        state = oscillator.step(state, q[k], dt)
        if k + 1 == k_step:
            locked = ((state.omega - 2 * math.pi * freq_hz).abs() < tolerance * 2 * math.pi * freq_hz).tolist()
        out = ((state.omega - w2).abs() >= tolerance * w2) & (k >= k_step) & (k * dt < end)
        last_out = torch.where(out, torch.full_like(last_out, (k + 1) * dt), last_out)
    relock = ((last_out - t_step) * w2 / (2 * math.pi)).tolist()
    table: dict = {}
    for (name, r, _), v in zip(runs, relock, strict=True):
        table.setdefault(name, {}).setdefault(str(r), []).append(round(v, 2))
    summary = {name: {r: {"periods": v, "median": float(torch.tensor(v).median()), "max": max(v)} for r, v in by.items()}
               for name, by in table.items()}
    every = torch.tensor(relock)
    return {"by_shape": summary, "median_periods": float(every.median()), "max_periods": float(every.max()),
            "locked_at_step": sum(locked), "runs": len(runs), "ratios": list(ratios), "freq_hz": freq_hz,
            "before_periods": before_periods, "after_periods": after_periods, "tolerance": tolerance,
            "noise_deg": noise_deg, "dt": dt, "seed": seed}
