"""The oscillator's harmonic-lock detector (``subharmonic=True``): a deviation from eqs 2-7.

Eqs 2-3 can lock onto any component of ``q``: at ``Omega = 2 omega`` the series represents the input's
even harmonics, the coupling ``eps sin(phi)`` cannot see the odd ones (they average out against every
function of ``phi``), and that harmonic lock is as stable as the fundamental one. Where the second
harmonic dominates the fundamental (knee flexion in gait comes close) most starts end there. No
coupling that is a function of ``phi`` alone can remove that fixed point, so the oscillator watches its
residual at *half* its frequency: a half-rate phase ``psi`` (``psi_dot = phi_dot / 2``, wrapped) and
two cascaded first-order low-pass filters (time constant ``detect_time`` each, explicit Euler)::

    c_1_dot = (eps cos(psi) - c_1) / detect_time,   c_dot = (c_1 - c) / detect_time   (d: sin(psi))

and the residual's power ``p`` (``p_dot = (eps^2 - p) / detect_time``); ``eps`` is the residual of
eq 4. If ``|A_1| > detect_min`` (the oscillator has locked onto *something*), the half-rate amplitude
``r = 2 sqrt(c^2 + d^2)`` exceeds ``detect_ratio |A_1|`` and ``detect_min``, and its power ``r^2 / 2`` is
at least half of ``p`` (the residual *is* that component, not a mixture leaking through the filters),
the input has a steady component at ``Omega / 2``: the oscillator was locked onto its second harmonic,
and the state is replaced, in one step, by the one at ``Omega / 2`` that reproduces the same ``q_hat``
(eq 5) plus the detected component as its fundamental cosine (:func:`halve`). That lands on the P-AFO's
own lock (phase offset 0 to the fundamental cosine, ``A_1 > 0``), so the unique phase is kept; eqs 2-7
are unchanged between such events (the frequency-locked loop's filters, if on, restart). At the fundamental
lock the residual has no component at ``omega / 2`` (no input has one) and the detector stays silent.

The opposite mistake, a lock at ``Omega = omega / 2`` (the series' harmonics 2 and 4 represent the
input's 1st and 2nd, its odd ones vanish), is also a fixed point of eqs 2-7, and a weak coupling lets
some starts reach it. The detector therefore also *doubles*: where the odd harmonics' power
``sum_{i odd} (A_i^2 + B_i^2)`` is below ``detect_odd^2`` times the even ones' (``i >= 2``) minus
``(detect_odd detect_min)^2`` (so the even amplitude exceeds ``detect_min``), and the series explains
the input (``p < detect_ratio^2`` times the series' power ``sum_{i >= 1} (A_i^2 + B_i^2)``; without this
condition it would fire during acquisition, on coefficients still decaying from their random start),
the state is replaced by the one at ``2 Omega`` with the same ``q_hat`` (:func:`double`): old harmonic
``2 k`` becomes harmonic ``k``, and the new phase ``2 phi - atan2(B_2, A_2)`` puts the old second
harmonic on the fundamental cosine, again the P-AFO's own lock. At the fundamental lock of any input
with a fundamental ``a_1`` the odd power is at least ``a_1^2``, so the rule stays silent unless the
fundamental is below ``detect_odd`` times the even harmonics.

The detector's state is ``OscillatorState.sub = (psi, c_1, d_1, c, d, p)`` (:data:`SIZE` values). Its
settings (``detect_time``, ``detect_ratio``, ``detect_min``, ``detect_odd``) and the weight buffers of
:func:`buffers` live on the :class:`~pcmp_torch.AdaptiveOscillator`, which calls :func:`detect` at the
end of each step; the functions here read them from it (:class:`Host`). Measurements behind the rule
and its thresholds: docs/design.md, section 'Dominant second harmonic: the harmonic-lock detector'.
"""

from __future__ import annotations

import math
from typing import Protocol, TypeVar

import torch

from ._checks import is_traced
from .kernels import wrap_phase

SIZE = 6
"""Length of the detector's state ``(psi, c_1, d_1, c, d, p)`` (``OscillatorState.sub``)."""

State = TypeVar("State")
"""An ``OscillatorState`` (not imported: the oscillator imports this module); new states are made with ``_replace``."""


class Host(Protocol):
    """What the detector reads of its oscillator (the public attributes of
    :class:`~pcmp_torch.AdaptiveOscillator`; the tensors are the buffers of :func:`buffers` and
    ``cos_index = 0 .. m``)."""

    order: int
    sine_start: int
    detect_time: float
    detect_ratio: float
    detect_min: float
    detect_odd: float
    cos_index: torch.Tensor
    quarter_turn: torch.Tensor
    odd_weight: torch.Tensor
    power_weight: torch.Tensor


def buffers(order: int, sine_start: int, detect_odd: float, detect_ratio: float) -> dict[str, torch.Tensor]:
    """The constant tensors of the detector, in the default dtype, for the oscillator to register as
    (non-persistent) buffers: ``quarter_turn = (0, 1)`` (quarter turns, times ``pi / 2`` where used: exact in every
    dtype) and the weights of the squared coefficients
    ``(A_0..A_m, B_s..B_m)^2`` in the doubling test's two sums, ``odd_weight``: ``sum_odd c^2 - detect_odd^2
    sum_even c^2`` (harmonics >= 1), and ``power_weight``: ``detect_ratio^2`` times the series' power ``sum_{i >= 1}``."""
    odd = [(1.0 if i % 2 else -detect_odd**2) if i else 0.0 for i in range(order + 1)]
    power = [detect_ratio**2 if i else 0.0 for i in range(order + 1)]
    return {"quarter_turn": torch.tensor([0.0, 1.0]), "odd_weight": torch.tensor(odd + odd[sine_start:]),
            "power_weight": torch.tensor(power + power[sine_start:])}


def fresh(phase: torch.Tensor) -> torch.Tensor:
    """A detector at rest for an oscillator at ``phase``: ``psi = phi / 2``, filters 0, ``[..., SIZE]``."""
    zero = torch.zeros_like(phase)
    return torch.stack([0.5 * phase, zero, zero, zero, zero, zero], -1)


def detect(osc: Host, old: State, new: State, coef: torch.Tensor, e: torch.Tensor, dphase: torch.Tensor,
           own: torch.Tensor | float) -> State:
    """One step of the detector after the oscillator's step ``old -> new`` (the new coefficients as one vector
    ``coef = (A_0..A_m, B_s..B_m)``, the step's residual ``e = eps [..., 1]`` and phase increment ``dphase``):
    filter ``eps`` at the half-rate phase ``psi`` and, where its amplitude passes the thresholds, replace the
    state by :func:`halve`'s; where the odd harmonics vanish (and not halving), by :func:`double`'s."""
    sub = old.sub if old.sub is not None else fresh(old.phase)
    psi, z1, z, p = sub.split_with_sizes((1, 2, 2, 1), -1)  # [..., 1], (c_1, d_1), (c, d), [..., 1]
    w = own / osc.detect_time  # the filters' rate per step, in the oscillator's own time
    w = w.unsqueeze(-1) if isinstance(w, torch.Tensor) else w
    # (cos psi, sin psi) as cos(psi - (0, 1) pi / 2)
    z1 = torch.lerp(z1, e * torch.cos(torch.sub(psi, osc.quarter_turn, alpha=0.5 * math.pi)), w)  # (c_1, d_1)
    z = torch.lerp(z, z1, w)  # (c, d)
    p = torch.lerp(p, e * e, w)
    psi = wrap_phase(torch.add(psi, dphase.unsqueeze(-1), alpha=0.5))
    kept = new._replace(sub=torch.cat([psi, z1, z, p], -1))
    # halving needs the half-rate power amp2 = 4 (c^2 + d^2) above detect_min^2; doubling, odd harmonics below
    # detect_odd times the even ones (and the even amplitude above detect_min, implied by the margin)
    zz = torch.linalg.vecdot(z, z)
    sq = coef * coef
    odd = torch.linalg.vecdot(sq, osc.odd_weight)
    floor, odd_bound = osc.detect_min**2, -(osc.detect_odd * osc.detect_min) ** 2
    traced = is_traced(zz)
    if not traced and not _anywhere(zz, 0.25 * floor, odd, odd_bound):
        return kept  # eager fast path: neither rule's first condition (amp2 > detect_min^2, few odd) holds anywhere
    low_odd = odd < odd_bound
    amp2, a1_2, p = 4.0 * zz, sq[..., 1], p.squeeze(-1)
    # |A_1| > detect_min, amp2 above detect_ratio |A_1| and detect_min, and the power amp2 / 2 at least half of p
    bound = torch.maximum((osc.detect_ratio**2 * a1_2).clamp(min=floor), p)
    fire = (amp2 > bound) & (a1_2 > floor)
    # ... and the series explains the input (residual power p below detect_ratio^2 times the series' power)
    dbl = low_odd & (p < torch.linalg.vecdot(sq, osc.power_weight))
    if not traced and not bool((fire | dbl).any()):
        return kept
    psi = psi.squeeze(-1)
    moves = [(fire, halve(osc, new, psi, z[..., 0], z[..., 1], torch.sqrt(amp2)))]
    if osc.order >= 2:  # order 1 has no even harmonic to double from
        moves.append((dbl & ~fire, double(osc, new)))
    out = kept
    for sel, moved in moves:
        f = sel.unsqueeze(-1)
        out = out._replace(
            phase=torch.where(sel, moved.phase, out.phase), omega=torch.where(sel, moved.omega, out.omega),
            a=torch.where(f, moved.a, out.a), b=torch.where(f, moved.b, out.b), sub=torch.where(f, moved.sub, out.sub),
            fll=None if out.fll is None else torch.where(f, moved.fll, out.fll),
        )
    return out


def _anywhere(zz: torch.Tensor, zz_bound: float, odd: torch.Tensor, odd_bound: float) -> bool:
    """Whether ``zz > zz_bound`` or ``odd < odd_bound`` for any oscillator of the batch (eager only): for one
    oscillator as two Python comparisons, for a batch as one reduction."""
    if zz.dim() == 0:
        return float(zz) > zz_bound or float(odd) < odd_bound
    return bool(((zz > zz_bound) | (odd < odd_bound)).any())


def full_b(osc: Host, b: torch.Tensor) -> torch.Tensor:
    """``B_0 .. B_m`` (zeros below ``sine_start``)."""
    return torch.nn.functional.pad(b, (osc.sine_start, 0))


def rotate(a: torch.Tensor, b: torch.Tensor, angle: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(A', B')`` with ``A cos(x + angle) + B sin(x + angle) = A' cos(x) + B' sin(x)``."""
    ca, sa = torch.cos(angle), torch.sin(angle)
    return a * ca + b * sa, b * ca - a * sa


def double(osc: Host, state: State) -> State:
    """The state at twice the frequency with the same ``q_hat``, for an oscillator locked at half the
    input's frequency (its odd harmonics vanish): old harmonic ``2 k`` becomes harmonic ``k`` and the
    new phase ``2 phi - beta``, ``beta = atan2(B_2, A_2)``, puts the old second harmonic on the
    fundamental *cosine* (the P-AFO's own lock); harmonics above ``m / 2`` start at 0."""
    m, n_half = osc.order, osc.order // 2
    b_full = full_b(osc, state.b)
    beta = torch.atan2(b_full[..., 2], state.a[..., 2])
    phase = wrap_phase(2.0 * state.phase - beta)
    k = osc.cos_index[1 : n_half + 1]
    a_k, b_k = rotate(state.a[..., 2 : 2 * n_half + 1 : 2], b_full[..., 2 : 2 * n_half + 1 : 2], k * beta.unsqueeze(-1))
    pad = (0, m - n_half)
    a_new = torch.cat([state.a[..., :1], torch.nn.functional.pad(a_k, pad)], -1)
    b_new = torch.cat([torch.zeros_like(state.a[..., :1]), torch.nn.functional.pad(b_k, pad)], -1)[..., osc.sine_start :]
    return state._replace(phase=phase, omega=2.0 * state.omega, a=a_new, b=b_new, sub=fresh(phase), fll=_rest(state.fll))


def halve(osc: Host, state: State, psi: torch.Tensor, c: torch.Tensor, d: torch.Tensor,
          amp: torch.Tensor) -> State:
    """The state at half the frequency that reproduces the same ``q_hat`` plus the detected half-rate
    component ``amp cos(psi - alpha)``, ``alpha = atan2(d, c)``, as its fundamental *cosine*: new phase
    ``psi - alpha``, ``Omega / 2``, ``A_1 = amp``; old harmonic ``i`` becomes harmonic ``2 i``
    (rotated by ``2 i alpha``); harmonics above ``m`` are dropped, the other odd ones start at 0."""
    alpha = torch.atan2(d, c)
    phase = wrap_phase(psi - alpha)
    m, s = osc.order, osc.sine_start
    n_even = m // 2
    zeros = torch.zeros_like(state.a[..., :1])
    b_full = full_b(osc, state.b)
    i = osc.cos_index[1 : n_even + 1]
    a_even, b_even = rotate(state.a[..., 1 : n_even + 1], b_full[..., 1 : n_even + 1], 2.0 * i * alpha.unsqueeze(-1))
    z = zeros.expand_as(a_even)
    tail = m - 1  # harmonics 2 .. m, as (even, odd) pairs
    a_new = torch.cat([state.a[..., :1], amp.unsqueeze(-1), torch.stack([a_even, z], -1).flatten(-2)[..., :tail]], -1)
    b_new = torch.cat([zeros, zeros, torch.stack([b_even, z], -1).flatten(-2)[..., :tail]], -1)[..., s:]
    return state._replace(phase=phase, omega=0.5 * state.omega, a=a_new, b=b_new, sub=fresh(phase), fll=_rest(state.fll))


def _rest(fll: torch.Tensor | None) -> torch.Tensor | None:
    """The frequency-locked loop's state (:mod:`pcmp_torch.frequency_loop`) restarted: the phase has jumped."""
    return None if fll is None else torch.zeros_like(fll)
