"""The fused control step as a pure function of packed tensors: P-CMP + compliant controller + FEL.

:func:`make_step` builds it from the modules' own step methods (``PCMP._step``,
``CompliantController.feedback``, ``FEL.admits`` / ``FEL.increment``, or ``MemoryFEL.increment`` with the
learner's covariance as part of the packed state), so there is one source of truth
for the math: the fused step is the reference modules minus input validation, autograd and Python
dispatch between them. Its output is ``tau_u = tau_b + tau_f`` (eq 19) with the feedback torque
``tau_b`` (eq 20), the feed-forward torque ``tau_f`` (eq 16) and ``p_d``; with a learner it applies
the FEL update of eq 21 to the P-TP weights. The positions in the packed tensors are those of
:class:`~pcmp_torch.fused.layout.Layout`.

:func:`guard` wraps a step into the safe one (``limits=``, :mod:`pcmp_torch.safety`) for a real robot:
an invalid measurement or input gives a defined hold torque and changes no state or weight, and
``tau_u`` is rate- and torque-limited. Every selection is a ``torch.where``: the step has no Python
branching on data, so it exports and compiles (:mod:`pcmp_torch.fused.stepper` runs it, docs/performance.md).

``Ki`` (acceleration-error gain) must be 0: the fused step takes no acceleration measurement.
Equality with the reference (``PCMP.step`` + ``CompliantController`` + ``FEL.step``): tests/test_fast.py
(every back end, float64, 1e-12).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch
from torch.nn.functional import pad

from .._checks import check_dt
from ..control import CompliantController
from ..learn.fel import FEL
from ..learn.memory_fel import MemoryFEL
from ..primitive import PCMP
from ..safety import Limits, guard_parts, hold_torque, limit_torque, measurement_ok, stuck_update, suspect
from .layout import COUNTERS, Layout, layout

DRIVES = ("input", "omega")
"""What drives the oscillator: its input signal (``"input"``) or a commanded frequency (``"omega"``)."""


class FusedOutput(NamedTuple):
    """Torques and desired position of one fused step, ``[..., n_dof]``."""

    tau_u: torch.Tensor
    tau_b: torch.Tensor
    tau_f: torch.Tensor
    p_d: torch.Tensor


def make_step(
    skill: PCMP,
    controller: CompliantController,
    dt: float,
    fel: FEL | MemoryFEL | None = None,
    drive: str = "input",
    limits: Limits | None = None,
    runs: bool = False,
    ramped: bool = False,
) -> Callable[..., tuple[torch.Tensor, ...]]:
    """The pure fused step on packed tensors (few inputs and outputs: each costs the compiled call
    about a microsecond).

    Signature (``L = layout(skill)``, ``n = n_dof``)::

        step(state [..., L.state], ptp_weight [n, M, K], counters int64 [2],
             dmp_weight [n, N], goal [n], meas [..., L.meas], flags bool [1 + n])
          -> (state [..., L.state], ptp_weight, counters, out [..., 4 n])

    ``meas = [u, q, qd]``: ``u`` is the oscillator's input signal (``drive="input"``) or the commanded
    frequency (``drive="omega"``), ``q, qd`` the measured joint state. ``flags = [learning, active_1 ..
    active_n]``: apply FEL this step, and the per-joint anti-windup mask of :meth:`FEL.step`.
    ``counters = [updates, gated]`` of the FEL (:data:`~pcmp_torch.fused.layout.COUNTERS` names the
    columns). ``out = [tau_u, tau_b, tau_f, p_d]``.

    With ``limits`` (:mod:`pcmp_torch.safety`) the step is the safe one of :func:`guard`: one more input
    and output ``guard [..., 4 n]`` (the guard's state: the last applied torque, the last reading, the
    stuck-sensor counts, the last commanded ``p_d``), ``counters`` of length
    :data:`~pcmp_torch.fused.layout.N_COUNTERS` and ``out [..., 4 n + 2]``.

    With ``runs=True`` the step is that of ``R`` independent runs (:func:`torch.func.vmap` of the one-run
    step over a leading run dimension of *every* argument): each run has its own P-TP and P-DMP
    weights, goal, FEL counters and learning rate iota, so its FEL update is its own sample's (not an
    average over the batch)::

        step(state [R, L.state], ptp_weight [R, n, M, K], counters [R, 2], dmp_weight [R, n, N],
             goal [R, n], meas [R, L.meas], flags [R, 1 + n], rate [R])
          -> (state, ptp_weight, counters, out [R, 4 n])

    With ``ramped`` the measurement goes on with a leader's ramp ``[r, r', r'', hold, anchor]``
    (:attr:`~pcmp_torch.fused.layout.Layout.ramp`): the P-CMP's output is ramped
    (:meth:`~pcmp_torch.PCMPOutput.ramped`) before the controller, as :class:`~pcmp_torch.runtime.StepController`
    does on the reference path (``r = 1``: the plain step's output exactly).

    Run ``r`` computes exactly what the one-run step computes on its slices (tests/test_fast.py). With
    ``limits`` too, each run is the safe one-run step (its own ``guard [R, 4 n]`` after ``out``, then
    ``rate``; counters ``[R, N_COUNTERS]``): a bad sample holds that run only.
    """
    check_dt(dt)
    if drive not in DRIVES:
        raise ValueError(f"drive: expected one of {DRIVES}, got {drive!r}")
    if bool((controller.ki != 0).any()):
        raise ValueError("controller: the fused step needs ki == 0 (it takes no acceleration measurement)")
    if fel is not None and not isinstance(fel, FEL | MemoryFEL):
        raise TypeError(f"fel: expected a FEL or a MemoryFEL, got {type(fel).__name__}")
    if fel is not None and fel.ptp is not skill.ptp:
        raise ValueError("fel: must train skill.ptp")
    memory = isinstance(fel, MemoryFEL)
    if memory and fel.leak:
        raise ValueError("fel: the fused step runs MemoryFEL with leak=0 only (the reference back end has the leak)")
    by_input = drive == "input"
    lay = layout(skill, fel, ramped)
    k = skill.ptp.n_freq

    def step(state, ptp_weight, counters, dmp_weight, goal, meas, flags, rate=None):
        u, q, qd = meas[..., lay.u], meas[..., lay.q], meas[..., lay.qd]
        new, h = skill._step(lay.unpack(state), u if by_input else None, None if by_input else u, dt, dmp_weight, goal,
                             ptp_weight)
        if ramped:
            r = meas[..., lay.ramp]
            h = h.ramped(meas[..., lay.hold], meas[..., lay.anchor], r[..., 0:1], r[..., 1:2], r[..., 2:3])
        tau_b = controller.feedback(h.p, h.pd, q, qd)
        cov = state[..., lay.learner].reshape(k, k) if memory else None
        if fel is not None:
            ok = fel.admits(tau_b)
            learning = flags[lay.learn]
            apply = learning & ok
            signal = tau_b * flags[lay.active].to(tau_b.dtype)
            if memory:  # one sample (checked by FusedStep.reset); C [K, K] is packed state
                inc, c_new = fel.increment(signal, h.factors, dt, cov, h.omega, rate)
                cov = torch.where(apply, c_new, cov)
            else:
                inc = fel.increment(signal, h.factors, dt, rate)
            ptp_weight = ptp_weight + torch.where(apply, inc, torch.zeros_like(inc))
            counters = counters + torch.stack([apply, learning & ~ok]).to(counters.dtype)  # [updates, gated]
        out = torch.stack([tau_b + h.tau_f, tau_b, h.tau_f, h.p], -2).flatten(-2)  # (not cat: see Layout.pack)
        return lay.pack(new, skill.oscillator.input_scale, cov), ptp_weight, counters, out

    if limits is not None:
        step = guard(step, lay, limits.to(skill.ptp.weight.detach()), dt)
    return torch.func.vmap(step) if runs else step


def guard(
    step: Callable[..., tuple[torch.Tensor, ...]], lay: Layout, lim: Limits, dt: float
) -> Callable[..., tuple[torch.Tensor, ...]]:
    """The safe form of a :func:`make_step` step (:mod:`pcmp_torch.safety`).

    Signature: ``step(state, ptp_weight, counters [N_COUNTERS], dmp_weight, goal, meas, flags, guard,
    rate=None) -> (state, ptp_weight, counters, out [..., 4 n + 2], guard)`` (``guard [..., 4 n]``: the
    guard's state ``[tau_prev, q_last, frozen, p_last]`` of :func:`~pcmp_torch.safety.guard_state`; ``rate``: the
    per-run step's iota, passed on to ``step``).

    A sample whose measurement is invalid (:func:`~pcmp_torch.safety.measurement_ok`), whose sensor is
    stuck (:func:`~pcmp_torch.safety.stuck_update`), or whose step
    would give a non-finite state or output, keeps its state and outputs the hold torque; the P-TP
    weights and FEL counters are updated only when every sample of the batch is valid (the update is
    one average over the batch). ``tau_u`` is then rate- and torque-limited
    (:func:`~pcmp_torch.safety.limit_torque`), and a joint whose torque was limited (in any sample)
    keeps its P-TP weights this step: anti-windup, as for actuator saturation in :meth:`FEL.step`
    (each joint's weights learn from that joint's ``tau_b`` only, so this is exactly "the joint did not
    learn from this sample"; without it FEL integrates the error the limit causes and winds up - seen on
    the LWR-4's shoulder joint, whose learned torque asks for up to 3000 Nm/s after ~45 s at 1 Hz). So does
    a joint whose reading may be stuck (:func:`~pcmp_torch.safety.suspect`): until the stuck rule holds the
    step, its ``tau_b`` is the error to a reading that may be stale, and learning from it winds ``tau_f`` up
    the same way.
    On an invalid sample ``tau_b = tau_f = 0`` and ``p_d`` is the held P-DMP position. ``out``'s last two
    columns are 1.0 where the sample was invalid and where ``tau_u`` was limited;
    ``counters[COUNTERS.events]`` add up the invalid (stuck ones included), rate-limited, torque-limited
    and stuck samples. Every selection is a ``torch.where`` (no Python branching: it exports and compiles).
    """
    n, y = lay.n_dof, lay.y
    learner = COUNTERS.learner

    def safe(state, ptp_weight, counters, dmp_weight, goal, meas, flags, g, rate=None):
        q = meas[..., lay.q]
        tau_prev, q_last, frozen, p_last = guard_parts(g)
        ok = measurement_ok(meas[..., lay.u], q, meas[..., lay.qd], lim)
        new, w, c, out = step(state, ptp_weight, counters[learner], dmp_weight, goal, meas, flags, rate)
        # a sum is finite only if every term is (an overflow to inf counts as non-finite: conservative), and one
        # reduction is cheaper than an isfinite per element and an all()
        ok = ok & torch.isfinite(new.sum(-1) + out.sum(-1))
        stuck, q_last, frozen = stuck_update(q, q_last, frozen, p_last, out[..., 3 * n :], ok, lim, dt)  # p_d commanded
        ok = ok & ~stuck
        every = ok.all() & torch.isfinite(w.sum())
        c = torch.where(every, c, counters[learner])
        okc = ok[..., None]
        new = torch.where(okc, new, state)
        tau = torch.where(okc, out[..., :n], hold_torque(tau_prev, lim, dt))
        tau, rate_hit, torque_hit = limit_torque(tau, tau_prev, lim, dt)
        hit = rate_hit | torque_hit
        # joints limited, or whose reading may be stuck, in some sample: [n, 1, 1]
        held = (hit | suspect(frozen, lim, dt)).reshape(-1, n).any(0)[:, None, None]
        w = torch.where(every & ~held, w, ptp_weight)
        rate_hit, torque_hit = rate_hit.any(-1), torque_hit.any(-1)
        parts = torch.where(okc, out[..., n : 3 * n], torch.zeros_like(out[..., n : 3 * n]))
        p_d = torch.where(okc, out[..., 3 * n :], new[..., y])
        # no torch.cat (under vmap it pins the number of runs of an exported per-run step): counters + increments
        # in COUNTERS' order, and out's flag columns padded in
        step_counts = (c - counters[learner]).unbind(-1)
        delta = torch.stack([*step_counts, (~ok).sum(), rate_hit.sum(), torque_hit.sum(), stuck.sum()]).to(counters.dtype)
        torques = torch.stack([tau, parts[..., :n], parts[..., n:], p_d], -2).flatten(-2)
        flags_out = torch.stack([~ok, hit.any(-1)], -1).to(out.dtype)
        guard_out = torch.stack([tau, q_last, frozen, p_d], -2).flatten(-2)
        return new, w, counters + delta, pad(torques, (0, 2)) + pad(flags_out, (4 * n, 0)), guard_out

    return safe
