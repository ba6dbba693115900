"""One control period at a time: the step a robot's own loop calls (a libfranka torque callback, a
ros2_control ``update()``), on any back end.

Per call of :meth:`StepController.step` (Fig. 1, section 3.3): the oscillator takes the input ``u`` (or the
phase integrates a commanded frequency), the P-CMP gives ``p_d, pd_d, pdd_d`` and ``tau_f`` (eq 1), the
compliant controller ``tau_b`` (eq 20), the command is ``tau_u = tau_b + tau_f`` (eq 19) and the P-TP's
learner takes one step (FEL, eq 21, or :class:`~pcmp_torch.learn.MemoryFEL`) from the learning signal.
:class:`~pcmp_torch.runtime.Runner`'s loop is built on it.

Back ends (:mod:`.backends`): ``"reference"`` runs the modules' public API; the fused back ends run
:class:`~pcmp_torch.fused.FusedStep` (the same math, measured equal). Every back end is the safe step
(:mod:`pcmp_torch.safety`; ``unsafe=True`` is the explicit exception, and it warns): an invalid measurement (non-finite or out of
range), or a step whose result is not finite, outputs the hold torque and changes no state and no weight;
``tau_u`` is rate- and torque-limited, and a limited joint does not learn from that step.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np
import torch

from ..control import CompliantController
from ..fused import FusedStep
from ..fused.layout import EVENTS
from ..learn import FEL, MemoryFEL
from ..presets import RATES, RECOMMENDED, for_task
from ..presets import preset as resolve_preset
from ..primitive import PCMP, PCMPState
from ..safety import (
    Limits,
    UnsafeWarning,
    guard_parts,
    guard_state,
    hold_torque,
    limit_torque,
    measurement_ok,
    resolve,
    stuck_update,
    suspect,
)
from .backends import LEARNERS, check_backend
from .deficit import AccelerationFilter, inertial_deficit

if TYPE_CHECKING:
    from ..tasks import Task

class SyncGate(Protocol):
    """A measured leader's engagement gate as the step controller calls it (:class:`~pcmp_torch.runtime.SourceLeader`
    behind the :class:`~pcmp_torch.runtime.Runner`): before each step, the ramp that shapes the P-CMP's output
    (:meth:`~pcmp_torch.PCMPOutput.ramped`) and whether the learner may learn; after a valid step, what it did."""

    def ramp(self, learning: bool) -> tuple[torch.Tensor, torch.Tensor, tuple[float, float, float], bool]:
        """``(hold, anchor, (r, r', r''), learning)`` for the coming step."""
        ...

    def observe(self, phase: float, omega: float, q_hat: torch.Tensor, p: torch.Tensor, u: float) -> tuple[float, float] | None:
        """The step's oscillator phase, ``Omega``, estimate ``q_hat``, P-DMP position ``p`` (before the ramp) and input;
        returns the oscillator's ``(phase, Omega)`` to set before the next step (a leader that moves again after a
        stop, :class:`~pcmp_torch.runtime.SourceLeader`), or None."""
        ...


def make_learner(ptp, learner: str, rate: float | None = None, gate: float | None = None,
                 **options) -> FEL | MemoryFEL:
    """The P-TP's on-line learner: ``"fel"`` (eq 21 at the rate iota = ``rate``, 1/s) or ``"memory"``
    (:class:`MemoryFEL` at the gain per period ``rate``); ``rate=None``: the learner's own default (FEL's
    iota 10, MemoryFEL's gain 2); ``options`` are further keyword arguments of the learner's constructor (the
    rate itself only as ``rate``)."""
    if learner == "memory" and "gain" in options:  # FEL's is the rate parameter itself
        raise ValueError("learner_options: the learner's rate is the rate argument, not learner_options['gain']")
    if learner == "fel":
        return FEL(ptp, gate=gate, **options) if rate is None else FEL(ptp, rate=rate, gate=gate, **options)
    if learner == "memory":
        return MemoryFEL(ptp, gate=gate, **options) if rate is None else MemoryFEL(ptp, gain=rate, gate=gate, **options)
    raise ValueError(f"learner: expected one of {LEARNERS}, got {learner!r}")


def fill_config(task: Task, learner: str | None, signal: str | None,
                rate: float | None) -> tuple[str, str, float]:
    """``(learner, signal, rate)`` with each part not given taken from ``task``'s preset
    (:func:`~pcmp_torch.presets.for_task`); a learner given without a rate runs at its own default rate
    (:data:`~pcmp_torch.presets.RATES`), since a preset's rate is its learner's."""
    preset = for_task(task)
    learner = learner or preset["learner"]
    if learner not in RATES:  # check_backend's message, before a rate is looked up for it
        raise ValueError(f"learner: expected one of {LEARNERS}, got {learner!r}")
    if rate is None:
        rate = preset["rate"] if learner == preset["learner"] else RATES[learner]
    return learner, signal or preset["signal"], rate


class StepController:
    """A skill's control step for a user's own loop (module docstring).

    Parameters
    ----------
    skill : PCMP
        Its P-TP is learned in place.
    controller : CompliantController
        The feedback law of eq 20 (gains Kp, Kd; ``Ki`` 0 on the fused back ends).
    dt : float
        Control period, s.
    backend : {"reference", "eager", "compile", "aoti"}
        :data:`~pcmp_torch.runtime.backends.REGISTRY` says what each supports.
    learner : {"memory", "fel"}
        The P-TP's learner (:func:`make_learner`; :attr:`learner`); default :data:`~pcmp_torch.presets.RECOMMENDED`'s.
    signal : {"tau_b", "deficit"}
        What the learner learns from: the feedback torque (eq 21; default) or ``tau_b + M(q) (pdd_d - qdd)``
        (:mod:`.deficit`; needs ``mass_matrix``).
    rate, gate, learner_options
        The learner's rate (FEL's iota in 1/s, MemoryFEL's gain per period; ``None``: the learner's default),
        gate on ``|tau_b|`` (Nm) and further options.
    commanded : bool
        ``u`` is a commanded frequency (rad/s) instead of the oscillator's input.
    limits : Limits, optional
        The safe step's bounds (module docstring); :attr:`events` counts what it did. Default (``None``):
        :func:`~pcmp_torch.safety.input_guard`, or the limits of ``robot``.
    robot : str, optional
        The robot the step is built for: with ``limits=None``, a model of ``models/`` with ``n_dof`` joints
        gets its :func:`~pcmp_torch.safety.robot_limits` (:func:`~pcmp_torch.safety.resolve`; :meth:`for_task`
        passes the task's robot).
    unsafe : bool
        The plain step, no guard and no limits: the explicit choice, which warns
        (:class:`~pcmp_torch.safety.UnsafeWarning`). Default False.
    mass_matrix : callable, optional
        ``q [n] -> M(q) [n, n]`` (float64 arrays), the robot's own-model inertia, for ``signal="deficit"``.
    accel_cutoff_hz : float
        Cut-off of the acceleration estimate's low-pass (``signal="deficit"``).
    sync_gate : SyncGate, optional
        A measured leader's gate: its ramp shapes each step's P-CMP output and learning flag, and it observes every
        valid step (on every back end: the fused step then takes the ramp as part of its measurement).
    inductor_configs : dict, optional
        Inductor options of the ``"aoti"`` build.

    Notes
    -----
    Use :meth:`reset` with a :class:`~pcmp_torch.PCMPState`, then :meth:`step` once per control period.
    Measurements and outputs are float64 NumPy arrays ``[n]``; the outputs of a step (:attr:`p_d`,
    :attr:`tau_b`, :attr:`tau_f`, and the returned ``tau_u``) are valid until the next step.
    """

    def __init__(self, skill: PCMP, controller: CompliantController, dt: float = 1e-3, *, backend: str = "reference",
                 learner: str = RECOMMENDED["learner"], signal: str = RECOMMENDED["signal"], rate: float | None = None,
                 gate: float | None = None, learner_options: dict | None = None, commanded: bool = False,
                 limits: Limits | None = None,
                 robot: str | None = None, unsafe: bool = False,
                 mass_matrix: Callable[[np.ndarray], np.ndarray] | None = None, accel_cutoff_hz: float = 50.0,
                 sync_gate: SyncGate | None = None, inductor_configs: dict | None = None) -> None:
        self.entry = check_backend(backend, learner=learner, signal=signal, leader=sync_gate is not None)
        if signal == "deficit" and mass_matrix is None:
            raise ValueError("mass_matrix: signal='deficit' needs the robot's own-model inertia M(q)")
        self.skill, self.controller, self.dt, self.backend = skill, controller, dt, backend
        self.signal, self.commanded, self.sync_gate = signal, commanded, sync_gate
        limits = resolve(limits, unsafe, skill.n_dof, "StepController", robot)
        self.limits = None if limits is None else limits.to(skill.ptp.weight.detach())
        self.mass_matrix = mass_matrix
        self.accel = AccelerationFilter(accel_cutoff_hz, dt)
        self._learner = make_learner(skill.ptp, learner, rate, gate, **(learner_options or {}))
        self._inductor_configs = inductor_configs
        self._fused: FusedStep | None = None
        self._state: PCMPState | None = None
        self._events = dict.fromkeys(EVENTS, 0)
        self._guard: torch.Tensor | None = None  # the reference path's guard state (safety.guard_state)

    @classmethod
    def for_task(cls, task: Task, skill: PCMP, preset: str | dict | None = None, backend: str = "reference", *,
                 limits: Limits | None = None, dt: float = 1e-3,
                 mass_matrix: Callable[[np.ndarray], np.ndarray] | None = None, **options) -> StepController:
        """The step controller of ``skill`` on ``task``'s robot: the compliant controller of the task's gains
        (Kp, Kd; eq 20), the learner, signal and rate of ``preset`` (a name or a dict of
        :data:`~pcmp_torch.presets.PRESETS`; default the task's, :func:`~pcmp_torch.presets.for_task`; its
        ``freq_basis`` must be the skill's), the back end and the robot's ``limits`` (default:
        :func:`~pcmp_torch.safety.robot_limits` of ``task.robot`` when it is one of ``models/``, else the input
        guard). ``options``: further constructor arguments (``gate``, ``commanded``, ``unsafe``, ...)."""
        preset = for_task(task) if preset is None else resolve_preset(preset)
        if preset["freq_basis"] != skill.ptp.freq_basis:
            raise ValueError(f"preset: freq_basis {preset['freq_basis']!r}, the skill's P-TP has {skill.ptp.freq_basis!r}")
        controller = CompliantController(task.kp, task.kd()).to(skill.ptp.weight.dtype)
        return cls(skill, controller, dt, backend=backend, learner=preset["learner"], signal=preset["signal"],
                   rate=preset["rate"], limits=limits, robot=task.robot, mass_matrix=mass_matrix, **options)

    @property
    def learner(self) -> FEL | MemoryFEL:
        """The P-TP's on-line learner (replaceable, e.g. one learner shared by several controllers)."""
        return self._learner

    @learner.setter
    def learner(self, value: FEL | MemoryFEL) -> None:
        if value.ptp is not self.skill.ptp:
            raise ValueError("learner: must learn this controller's skill.ptp")
        self._learner, self._fused = value, None  # a fused step is built around its learner: rebuilt at reset

    @property
    def events(self) -> dict[str, int]:
        """Safe-step counts since construction: ``invalid`` samples, ``rate_limited`` and ``torque_limited``
        samples, ``stuck`` ones (invalid for a stuck sensor, among ``invalid``; empty with ``unsafe=True``)."""
        if self.limits is None:
            return {}
        return self._fused.events if self.entry.fused and self._fused is not None else dict(self._events)

    @property
    def guard(self) -> torch.Tensor | None:
        """The safe step's guard state ``[4 n]`` (a copy: :func:`~pcmp_torch.safety.guard_state`'s ``[tau_prev,
        q_last, frozen, p_last]``, what :meth:`reset`'s ``guard`` restores); ``None`` with ``unsafe=True``."""
        if self.limits is None:
            return None
        if self._state is None and self._fused is None:
            raise RuntimeError("StepController: call reset(state) first")
        return (self._fused.guard if self.entry.fused else self._guard).clone()

    @property
    def tau_prev(self) -> torch.Tensor | None:
        """The last applied torque ``[n]`` (a copy; the safe step's rate-limit start); ``None`` with ``unsafe=True``."""
        g = self.guard
        return None if g is None else guard_parts(g)[0]

    @property
    def state(self) -> PCMPState:
        """The current :class:`~pcmp_torch.PCMPState`."""
        if self._state is None and self._fused is None:
            raise RuntimeError("StepController: call reset(state) first")
        return self._fused.state if self.entry.fused else self._state

    def reset(self, state: PCMPState, tau0: torch.Tensor | None = None, guard: torch.Tensor | None = None) -> None:
        """Start (or go on) from ``state``; ``tau0``: the torque applied before the first step (the rate
        limit's start, default 0; with limits only), or ``guard``: a whole guard state ``[4 n]`` to go on
        from (:attr:`guard`, e.g. a checkpoint's). The learner and the acceleration estimate are kept."""
        if tau0 is not None and guard is not None:
            raise ValueError("tau0/guard: give one or the other (guard holds tau_prev)")
        if self.entry.fused:
            if self._fused is None:
                with warnings.catch_warnings():  # (an unsafe controller warned when it was built)
                    warnings.simplefilter("ignore", UnsafeWarning)
                    self._fused = FusedStep(self.skill, self.controller, self.dt, self._learner,
                                            drive="omega" if self.commanded else "input", backend=self.backend,
                                            limits=self.limits, unsafe=self.limits is None,
                                            inductor_configs=self._inductor_configs, ramped=self.sync_gate is not None)
            self._fused.reset(state, tau0)
            if guard is not None and self.limits is not None:
                self._fused.guard.copy_(guard)
            f = self._fused  # views of the step's in-place buffers
            self._meas, self._flags, self._out = f.meas.numpy(), f.flags.numpy(), f.out.numpy()
            self._packed = f.packed_state.numpy()
        else:
            self._state = state
            if self.limits is not None:
                zero = torch.zeros(self.skill.n_dof, dtype=torch.float64)
                self._guard = guard_state(zero if tau0 is None else zero + torch.as_tensor(tau0, dtype=torch.float64))
                if guard is not None:
                    self._guard.copy_(guard)

    @torch.no_grad()
    def step(self, u: float, q: np.ndarray, qd: np.ndarray, learn: bool = True,
             active: np.ndarray | None = None) -> np.ndarray:
        """One control period from the input ``u`` (or commanded frequency, rad/s) and the measured joint
        state ``q, qd [n]``; returns ``tau_u [n]`` (eq 19). ``learn``: the learner takes its step; ``active``
        ``bool [n]``: the joints that may learn (anti-windup; default all). Sets :attr:`p_d`, :attr:`tau_b`,
        :attr:`tau_f`, :attr:`phase`, :attr:`omega`. Runs without autograd (the learner updates the P-TP's
        weights in place)."""
        if self.entry.fused:
            return self._step_fused(u, q, qd, learn, active)
        if self._state is None:
            raise RuntimeError("StepController: call reset(state) first")
        return self._step_reference(u, q, qd, learn, active)

    def _step_fused(self, u, q, qd, learn, active) -> np.ndarray:
        lay, m, fl, gate = self._fused.layout, self._meas, self._flags, self.sync_gate
        m[lay.u] = u
        m[lay.q] = q
        m[lay.qd] = qd
        if gate is not None:
            hold, anchor, ramp, learn = gate.ramp(learn)
            m[lay.ramp], m[lay.hold], m[lay.anchor] = ramp, hold.numpy(), anchor.numpy()
        fl[lay.learn] = learn
        fl[lay.active] = True if active is None else active
        self._fused.run()
        out, state = self._out, self._packed  # views of the step's in-place buffers
        restart = None
        if gate is not None and (self.limits is None or out[lay.invalid] == 0.0):
            new = lay.unpack(self._fused.packed_state)
            restart = gate.observe(float(state[lay.phase]), float(state[lay.omega]), self.skill.oscillator.estimate(new.osc),
                                   new.dmp.y.clone(), float(u))
        self.p_d, self.tau_b, self.tau_f = out[lay.p_d], out[lay.tau_b], out[lay.tau_f]
        self.phase, self.omega = state[lay.phase], state[lay.omega]  # the step's, as the reference path reports
        if restart is not None:  # into the packed state the next step reads
            state[lay.phase], state[lay.omega] = restart
        return out[lay.tau_u]

    def _step_reference(self, u, q, qd, learn, active) -> np.ndarray:
        skill, dt, lim = self.skill, self.dt, self.limits
        q_t, qd_t = torch.from_numpy(q), torch.from_numpy(qd)
        u_t = torch.tensor(float(u), dtype=torch.float64)
        valid = lim is None or bool(measurement_ok(u_t, q_t, qd_t, lim))
        gate = self.sync_gate
        if valid:
            if self.commanded:
                state, h = skill.step(self._state, None, dt, omega=u_t)
            else:
                state, h = skill.step(self._state, u_t, dt)
            raw = h
            if gate is not None:
                hold, anchor, ramp, learn = gate.ramp(learn)
                h = h.ramped(hold, anchor, *(torch.tensor(v, dtype=h.p.dtype) for v in ramp))
            tau_b = self.controller(h.p, h.pd, h.pdd, q_t, qd_t)
            tau_u = tau_b + h.tau_f
            finite = (tau_u, *state.dmp, state.osc.phase, state.osc.omega)
            valid = lim is None or all(bool(torch.isfinite(t).all()) for t in finite)
        if lim is not None:
            tau_prev, q_last, frozen, p_last = guard_parts(self._guard)  # views: written in place below
            if valid:  # the commanded p_d's motion (a sync gate's held p_d commands none)
                stuck, q_new, frozen_new = stuck_update(q_t, q_last, frozen, p_last, h.p, torch.tensor(True), lim, dt)
                q_last.copy_(q_new)
                frozen.copy_(frozen_new)
                valid = not bool(stuck)
                self._events["stuck"] += int(stuck)
            if not valid:  # the hold torque; no state change, nothing learned
                self._events["invalid"] += 1
                tau_u = hold_torque(tau_prev, lim, dt)
            tau_u, rate_hit, torque_hit = limit_torque(tau_u, tau_prev, lim, dt)
            self._events["rate_limited"] += int(rate_hit.any())
            self._events["torque_limited"] += int(torque_hit.any())
            tau_prev.copy_(tau_u)
            p_last.copy_(h.p if valid else self._state.dmp.y)  # the p_d commanded (held on an invalid step)
            hit = (rate_hit | torque_hit | suspect(frozen, lim, dt)).numpy()  # limited, or its reading may be stuck
            active = ~hit if active is None else active & ~hit
            if not valid:
                zero = np.zeros(skill.n_dof)
                self.p_d, self.tau_b, self.tau_f = self._state.dmp.y.numpy(), zero, zero.copy()
                self.phase, self.omega = self._state.osc.phase, self._state.osc.omega
                return tau_u.numpy()
        self._state = state
        if gate is not None:
            restart = gate.observe(float(raw.phase), float(raw.omega), skill.oscillator.estimate(state.osc), raw.p, float(u))
            if restart is not None:
                osc = state.osc
                self._state = state._replace(osc=osc._replace(phase=torch.full_like(osc.phase, restart[0]),
                                                              omega=torch.full_like(osc.omega, restart[1])))
        signal = tau_b
        if self.signal == "deficit":
            signal = tau_b + inertial_deficit(self.mass_matrix(q), h.pdd.numpy(), self.accel.update(qd))
        if learn:
            mask = None if active is None else torch.from_numpy(np.asarray(active, dtype=bool))
            self._learner.step(h.phase, h.omega, signal, dt, basis=h.factors, active=mask)
        self.p_d, self.tau_b, self.tau_f = h.p.numpy(), tau_b.numpy(), h.tau_f.numpy()
        self.phase, self.omega = h.phase, h.omega
        return tau_u.numpy()

