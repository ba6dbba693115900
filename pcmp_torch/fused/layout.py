"""Where each quantity sits in the packed tensors of the fused step (:mod:`pcmp_torch.fused.step`).

The fused step takes and returns a few packed tensors instead of the modules' named tuples: each
argument costs the compiled call about a microsecond (docs/performance.md). :class:`Layout` names the
positions in them (state, measurement, flags, output), packs a :class:`~pcmp_torch.PCMPState` into one
state tensor and unpacks it into views; :class:`Counters` names the columns of the counter tensor
(the FEL's ``updates`` and ``gated`` of eq 21's gate, and the safe step's event counts).
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from .. import frequency_loop, harmonic_lock
from ..dmp import DMPState
from ..kernels import join_last
from ..learn.fel import FeedbackLearner
from ..learn.memory_fel import MemoryFEL
from ..oscillator import OscillatorState, rest_level
from ..primitive import PCMP, PCMPState


class Counters(NamedTuple):
    """Column indices of the step's int64 counters: the FEL's ``[updates, gated]`` (the plain and per-run
    step have these two), then the safe step's ``[invalid, rate_limited, torque_limited, stuck]`` events
    (``invalid`` counts every held sample, the stuck ones too; ``stuck`` those held for a stuck sensor)."""

    updates: int = 0
    gated: int = 1
    invalid: int = 2
    rate_limited: int = 3
    torque_limited: int = 4
    stuck: int = 5

    @property
    def learner(self) -> slice:
        """The FEL's counters ``[updates, gated]``."""
        return slice(self.updates, self.gated + 1)

    @property
    def events(self) -> slice:
        """The safe step's event counters ``[invalid, rate_limited, torque_limited, stuck]`` (the rest)."""
        return slice(self.invalid, None)


COUNTERS = Counters()
"""The counter columns by name: ``counters[..., COUNTERS.gated]``, ``counters[..., COUNTERS.events]``."""

N_LEARNER_COUNTERS = COUNTERS.gated + 1
"""Counters of the plain and the per-run step: ``[updates, gated]``."""

N_COUNTERS = len(COUNTERS)
"""Counters of the safe step: ``[updates, gated, invalid, rate_limited, torque_limited, stuck]``."""

EVENTS = Counters._fields[COUNTERS.events]
"""Names of the safe step's event counters, in column order (:attr:`FusedStep.events`)."""


class Layout(NamedTuple):
    """Sizes of the packed tensors of :func:`make_step` (last dimension)."""

    n_dof: int
    n_cos: int
    n_sin: int
    n_sub: int = 0
    n_learn: int = 0
    ramped: bool = False
    n_fll: int = 0

    @property
    def state(self) -> int:
        """``[phase, omega, A_0..A_m, B_s..B_m, scale, level, y (n_dof), z (n_dof), sub (n_sub), fll (n_fll),
        learner (n_learn)]``; ``n_sub`` is 6 (:data:`pcmp_torch.harmonic_lock.SIZE`) with the oscillator's harmonic-lock
        detector on, else 0; ``n_fll`` is 4 (:data:`pcmp_torch.frequency_loop.SIZE`) with its frequency-locked loop on,
        else 0; ``level`` is the first stage of its input-scale filter; ``learner`` is the
        learner's own state (:class:`~pcmp_torch.learn.MemoryFEL`'s covariance ``C [K, K]``, row-major: ``n_learn =
        K^2``; 0 for FEL, which has none)."""
        return 4 + self.n_cos + self.n_sin + 2 * self.n_dof + self.n_sub + self.n_fll + self.n_learn

    @property
    def meas(self) -> int:
        """``[u, q (n_dof), qd (n_dof)]``, then, for a step that takes a leader's ramp (``ramped``), ``[r, r', r'',
        hold (n_dof), anchor (n_dof)]`` (:meth:`~pcmp_torch.PCMPOutput.ramped`)."""
        return 1 + 2 * self.n_dof + (3 + 2 * self.n_dof if self.ramped else 0)

    # named positions in the packed tensors (index the last dimension: ``meas[..., lay.q]``)
    @property
    def phase(self) -> int:
        """Index of the phase phi in the state."""
        return 0

    @property
    def omega(self) -> int:
        """Index of the frequency Omega in the state."""
        return 1

    @property
    def y(self) -> slice:
        """The P-DMP position ``y`` (the desired ``p_d``) in the state."""
        start = 4 + self.n_cos + self.n_sin
        return slice(start, start + self.n_dof)

    @property
    def learner(self) -> slice:
        """The learner's state in the state (:attr:`state`; empty for FEL)."""
        return slice(self.state - self.n_learn, self.state)

    @property
    def u(self) -> int:
        """Index of the oscillator input (or commanded frequency) in the measurement."""
        return 0

    @property
    def q(self) -> slice:
        """The measured joint positions in the measurement."""
        return slice(1, 1 + self.n_dof)

    @property
    def qd(self) -> slice:
        """The measured joint velocities in the measurement."""
        return slice(1 + self.n_dof, 1 + 2 * self.n_dof)

    @property
    def ramp(self) -> slice:
        """The ramp weight and its derivatives ``(r, r', r'')`` in the measurement of a ``ramped`` step."""
        return slice(1 + 2 * self.n_dof, 4 + 2 * self.n_dof)

    @property
    def hold(self) -> slice:
        """The hold pose in the measurement of a ``ramped`` step."""
        return slice(4 + 2 * self.n_dof, 4 + 3 * self.n_dof)

    @property
    def anchor(self) -> slice:
        """The ramp's anchor (the P-DMP position it is taken about) in the measurement of a ``ramped`` step."""
        return slice(4 + 3 * self.n_dof, 4 + 4 * self.n_dof)

    @property
    def learn(self) -> int:
        """Index of the learning flag (apply FEL this step) in the flags."""
        return 0

    @property
    def active(self) -> slice:
        """The per-joint anti-windup mask in the flags (a joint learns from this step)."""
        return slice(1, 1 + self.n_dof)

    @property
    def flags(self) -> int:
        """Length of the flags, ``[learning, active (n_dof)]``."""
        return 1 + self.n_dof

    @property
    def tau_u(self) -> slice:
        """``tau_u = tau_b + tau_f`` (eq 19) in the output."""
        return slice(0, self.n_dof)

    @property
    def tau_b(self) -> slice:
        """The feedback torque ``tau_b`` (eq 20) in the output."""
        return slice(self.n_dof, 2 * self.n_dof)

    @property
    def tau_f(self) -> slice:
        """The feed-forward torque ``tau_f`` (eq 16) in the output."""
        return slice(2 * self.n_dof, 3 * self.n_dof)

    @property
    def p_d(self) -> slice:
        """The desired position ``p_d`` in the output."""
        return slice(3 * self.n_dof, 4 * self.n_dof)

    @property
    def out(self) -> int:
        """Length of the plain step's output ``[tau_u, tau_b, tau_f, p_d]`` (the safe step adds the
        columns :attr:`invalid` and :attr:`limited`)."""
        return 4 * self.n_dof

    @property
    def invalid(self) -> int:
        """Index of the safe step's "sample invalid" column in the output."""
        return 4 * self.n_dof

    @property
    def limited(self) -> int:
        """Index of the safe step's "``tau_u`` limited" column in the output."""
        return 4 * self.n_dof + 1

    def pack(self, state: PCMPState, input_scale: float, learner: torch.Tensor | None = None) -> torch.Tensor:
        """A :class:`~pcmp_torch.PCMPState` (and the learner's state ``learner``, ``n_learn`` values in any
        shape, the same for every sample; required when ``n_learn > 0``) as one ``[..., state]`` tensor."""
        o = state.osc
        scale = o.scale if o.scale is not None else torch.full_like(o.phase, input_scale)
        level = o.level if o.level is not None else rest_level(scale)
        parts = [o.phase[..., None], o.omega[..., None], o.a, o.b, scale[..., None], level[..., None], state.dmp.y,
                 state.dmp.z]
        if self.n_sub:
            parts.append(o.sub if o.sub is not None else harmonic_lock.fresh(o.phase))
        if self.n_fll:
            parts.append(o.fll if o.fll is not None else frequency_loop.fresh(o.phase))
        if self.n_learn:
            if learner is None or learner.numel() != self.n_learn:
                raise ValueError(f"learner: the layout holds {self.n_learn} values of learner state, got "
                                 f"{None if learner is None else learner.numel()}")
            parts.append(learner.reshape(self.n_learn).expand(*o.phase.shape, self.n_learn))
        return join_last(parts)  # (not torch.cat while traced: it would pin the per-run step's number of runs)

    def unpack(self, x: torch.Tensor) -> PCMPState:
        """Inverse of :meth:`pack` (views into ``x``)."""
        n, c, s = self.n_dof, self.n_cos, self.n_sin
        i = 2 + c + s
        j = i + 2 + 2 * n
        sub = x[..., j : j + self.n_sub] if self.n_sub else None
        k = j + self.n_sub
        fll = x[..., k : k + self.n_fll] if self.n_fll else None
        osc = OscillatorState(x[..., 0], x[..., 1], x[..., 2 : 2 + c], x[..., 2 + c : i], x[..., i], sub, x[..., i + 1], fll)
        return PCMPState(osc, DMPState(x[..., i + 2 : i + 2 + n], x[..., i + 2 + n : j]))


def layout(skill: PCMP, learner: FeedbackLearner | None = None, ramped: bool = False) -> Layout:
    """The packed layout of ``skill``'s fused step with ``learner`` (its state, if it has one, is packed); ``ramped``:
    the step takes a leader's ramp in its measurement."""
    osc = skill.oscillator
    n_learn = skill.ptp.n_freq ** 2 if isinstance(learner, MemoryFEL) else 0
    return Layout(skill.n_dof, osc.order + 1, osc.n_sine, harmonic_lock.SIZE if osc.subharmonic else 0, n_learn, ramped,
                  frequency_loop.SIZE if osc.fll_gain else 0)
