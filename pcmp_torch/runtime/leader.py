"""A leader driving the P-CMP in the robot loop, with an unsynchronised start and a sync gate.

In the paper's setting the oscillator's input is a *measured* periodic signal: a leader's joint (a
human knee, a leader robot). :class:`SourceLeader` gives the :class:`~pcmp_torch.runtime.Runner` such an
input from any :class:`~pcmp_torch.runtime.sources.LeaderSource` (a recording, a live read, the simulated
knee leader), starts the skill's oscillator unsynchronised and gates the robot's motion and learning on
a synchronisation criterion. :class:`MeasuredLeader` is the one with the simulated leader
(:func:`pcmp_torch.signals.leader_signal`: the knee-flexion profile with its harmonics, an amplitude and
mean offset not known in advance, ~0.5 deg RMS sensor noise, frequency steps and chirps).

What the task is when the leader is measured
--------------------------------------------
The P-CMP's phase ``phi`` (from the oscillator, eqs 2-7) drives the P-DMP and the P-TP (eq 1), so the
robot executes the task path at ``phi``; the tracking SSE is against the P-DMP output (the
:class:`~pcmp_torch.runtime.Runner`'s rule). The *demonstrated* motion, which global RLS anchors the P-DMP to
(eqs 12-15, the two-layer imitation system of Fig 6), is the task path at the phase of the leader's
fundamental cosine, ``theta - theta_1`` (``theta`` the leader's own phase, ``theta_1`` =
:func:`~pcmp_torch.signals.fundamental_phase` of its profile): that is where a P-AFO locks (it has no
``B_1`` term, so ``A_1 cos(phi)`` carries the fundamental). The oscillator's *phase offset* is
``phi - (theta - theta_1)`` (wrapped to ``[-pi, pi)``): a skill learned with one offset is reused
only where the oscillator has the same offset again, the P-AFO's point (measured in ``docs/leader.md``).

A leader without a known phase
------------------------------
Only a simulated leader knows ``theta`` (its source is a :class:`~pcmp_torch.runtime.sources.PhaseSource`).
A recorded or live signal does not, and then the oscillator's estimate stands in for it: :meth:`SourceLeader.phase`
is the oscillator's phase ``phi`` and :meth:`SourceLeader.freq_hz` its ``Omega / 2 pi`` (from the last gated
step, extrapolated at ``Omega`` to the time asked; before the first :meth:`~SourceLeader.start` the phase is
0 and the frequency the source's nominal one). For a P-AFO that is the estimate of ``theta - theta_1`` the
paragraph above asks for, up to its lock offset (0.01-0.03 rad on knee leaders, ``docs/leader.md``). So
the robot holds the task path at phase 0 (first start) until the gate opens, and RLS anchors the P-DMP to
the task path at the oscillator's own phase and frequency. What needs the true phase is absent:
:meth:`~SourceLeader.theta` and :meth:`~SourceLeader.offset_to` return ``None``.

Unsynchronised start and the sync gate
--------------------------------------
At a reset the oscillator starts from a random phase (uniform on ``[0, 2 pi)``), ``Omega(0)`` off the
source's frequency (the leader's own, or a recording's or live source's nominal one) by a uniform relative
error in ``[-omega_error, omega_error]`` (default 30 %) and zero Fourier coefficients, drawn from
``start_seed``. The robot starts at rest on the task path at the leader's demonstrated phase and *holds that
pose* under the compliant controller (``tau_f = 0``, no learning, no RLS) until the
:class:`~pcmp_torch.signals.SyncMonitor` (defaults: 5 s window, 1 % frequency deviation, reconstruction
error below 0.2 of the input's RMS variation) reports the oscillator synchronised for the first time. From
then on the motion is ramped in over ``ramp_seconds`` with the quintic ``r(s) = 10 s^3 - 15 s^4 + 6 s^5``,
``s = (t - t_sync) / ramp`` (continuous position, velocity and acceleration): the controller's reference is
``hold + r (p_d - hold)`` with the matching first and second derivatives, and ``tau_f`` is scaled by ``r``.
FEL and RLS run only when the ramp is complete and, for FEL, only while the monitor reports synchronised (it
drops out for a few seconds after a frequency step: learning pauses while the oscillator re-synchronises, so
the transient does not enter the P-TP).

Stop and go
-----------
When the leader stops (a patient pausing, a walker standing still), the robot disengages. The rule (on by
default, ``stop_ratio=None`` turns it off) compares two running variances of the input: a fast one, time
constant ``stop_periods`` (0.15) periods of the oscillator's ``Omega``, and a slow one, :data:`~.stop_hold.STOP_MEMORY`
(3) periods, frozen while stopped so that it remembers the moving leader's. The leader *stops* when the fast
RMS falls below ``stop_ratio`` (0.15) times the slow one, and moves again when it rises above it; both are in
periods, so the rule is the same at every frequency. On the 1 Hz knee leader of the test below it never
fired while the leader walked, and the ramp-out had begun within 0.5 s of the stop. On a stop the reference
ramps out over ``release_seconds`` (1 s) to a hold at the pose it has then (the same quintic,
``hold + r (p_d - p_d(t_stop))`` with ``r`` from its value at the stop to 0: position, velocity and
acceleration continuous), ``tau_f`` fades with it, and FEL and RLS pause. The robot then holds
that pose under the compliant controller (``tau_f = 0``), as at the start. When the leader moves again and
the monitor reports synchronised (the oscillator has re-locked), the motion ramps in from the hold as after
the first synchronisation. A loss of sync without a stop does not disengage (learning pauses, as above).
The oscillator is held through the stand-still (``hold_oscillator=True``, default; :mod:`.stop_hold` has the
rule and the hold): while stopped its input is its own estimate ``q_hat`` (:meth:`SourceLeader.input`), so that
``Omega`` and the series do not drift towards the still input, and when the leader moves again its phase and
``Omega`` are set to those of the stop (:attr:`SourceLeader.restart`, which the step controller writes into the
state: the same on every back end). Measured (docs/leader.md, "Stop and go"): ``tests/runtime/test_sources.py``,
``test_the_robot_disengages_when_the_leader_stops_and_reengages_when_it_goes_again``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from ..oscillator import AdaptiveOscillator, OscillatorState
from ..primitive import PCMPOutput
from ..signals import KNEE_FLEXION, SyncMonitor, SyncState, circular_mean
from .sources import LeaderSource, PhaseSource, SyntheticSource
from .stop_hold import StopHold


class SourceLeader:
    """The measured input of a :class:`~pcmp_torch.runtime.Runner` from any source, and its sync gate
    (module docstring). Pass :meth:`freq_hz` as :meth:`~pcmp_torch.runtime.Runner.execute`'s ``freq_hz``.

    Parameters
    ----------
    source : LeaderSource
        The signal (:mod:`~pcmp_torch.runtime.sources`: recorded, live or simulated).
    start_seed : int
        Draws the oscillator's unsynchronised start.
    omega_error : float
        Bound on the relative error of ``Omega(0)``, in ``[0, 1)``.
    monitor : SyncMonitor, optional
        The synchronisation criterion (default ``SyncMonitor()``).
    ramp_seconds : float
        Duration of the ramp-in after synchronisation, > 0.
    dt : float
        Sampling period of the measurement = the control period, seconds.
    stop_ratio : float or None
        The leader *stops* when the RMS of its input's fast variation (filtered over ``stop_periods``) falls
        below ``stop_ratio`` times that of its slow variation (over :data:`~.stop_hold.STOP_MEMORY` periods, frozen while
        stopped; module docstring, 'Stop and go'); ``None`` never disengages on a stop. In ``(0, 1)``.
    stop_periods : float
        Time constant of the fast variation, in periods of the oscillator's ``Omega``, > 0.
    release_seconds : float
        Duration of the ramp-out to a hold at the current pose after a stop, > 0.
    hold_oscillator : bool
        Hold the oscillator while the leader is stopped and set its phase and ``Omega`` at the restart (module
        docstring, 'Stop and go'; only with the stop rule).

    Attributes
    ----------
    source : LeaderSource
        The signal.
    sync_time : float or None
        When the criterion first passed since the last :meth:`start` (None: not yet).
    synced : bool
        Whether the criterion passed at the last gated step.
    stopped : bool
        Whether the stop rule held the leader stopped at the last gated step (module docstring, 'Stop and go').
    restart : tuple of float or None
        ``(phase, Omega)`` the oscillator takes now: set by the gated step at which the leader moved again (with
        ``hold_oscillator``), None otherwise; the step controller writes it into the oscillator's state.
    """

    def __init__(self, source: LeaderSource, *, start_seed: int = 0, omega_error: float = 0.3,
                 monitor: SyncMonitor | None = None, ramp_seconds: float = 2.0, dt: float = 1e-3,
                 stop_ratio: float | None = 0.15, stop_periods: float = 0.15, release_seconds: float = 1.0,
                 hold_oscillator: bool = True) -> None:
        if not isinstance(source, LeaderSource):
            raise TypeError(f"source: expected a LeaderSource (measure(t), freq_hz(t)), got {type(source).__name__}")
        if not 0.0 <= omega_error < 1.0:
            raise ValueError(f"omega_error: expected a relative error in [0, 1), got {omega_error}")
        if not ramp_seconds > 0 or not dt > 0:
            raise ValueError(f"ramp_seconds/dt: expected > 0, got {ramp_seconds}, {dt}")
        if stop_ratio is not None and not 0.0 < stop_ratio < 1.0:
            raise ValueError(f"stop_ratio: expected None or a ratio in (0, 1), got {stop_ratio}")
        if not stop_periods > 0 or not release_seconds > 0:
            raise ValueError(f"stop_periods/release_seconds: expected > 0, got {stop_periods}, {release_seconds}")
        self.source = source
        self._truth = source if isinstance(source, PhaseSource) else None
        self._estimate: tuple[float, float, float] | None = None  # the oscillator's (t, phi, Omega), phase unknown
        self.start_seed, self.omega_error = start_seed, omega_error
        self.monitor = monitor or SyncMonitor()
        self.ramp_seconds, self.dt = float(ramp_seconds), float(dt)
        self.stop_ratio = None if stop_ratio is None else float(stop_ratio)
        self.stop_periods, self.release_seconds = float(stop_periods), float(release_seconds)
        if not isinstance(hold_oscillator, bool):
            raise TypeError(f"hold_oscillator: expected a bool, got {type(hold_oscillator).__name__}")
        self.hold_oscillator = hold_oscillator
        self.hold: torch.Tensor | None = None
        self.sync_time: float | None = None
        self.synced = False
        self.stopped = False
        self._t = 0.0
        self._engage: float | None = None  # start of the latest ramp-in
        self._release: tuple[float, float] | None = None  # (start of the ramp-out, the weight then)
        self._anchor: torch.Tensor | None = None  # the P-DMP position the reference is ramped about
        self._rule: StopHold | None = None  # the stop rule (and the oscillator's hold), built at start
        self._raw: float | None = None  # the measurement behind the last input()
        self._q_hat: float | None = None  # the oscillator's estimate after the last gated step
        self.restart: tuple[float, float] | None = None

    # ------------------------------------------------------------------ the measured signal
    def measure(self, t: float) -> float:
        """The measured joint angle at time ``t`` (rad)."""
        return self.source.measure(t)

    def input(self, t: float) -> float:
        """The oscillator's input at ``t``: the measurement (:meth:`measure`, read once), or while the leader is
        stopped and the oscillator held, the oscillator's own estimate ``q_hat`` after the last gated step (module
        docstring, 'Stop and go'). The next :meth:`observe` judges the measurement, not the input."""
        self._raw = self.measure(t)
        if self.stopped and self.hold_oscillator and self._q_hat is not None:
            return self._q_hat
        return self._raw

    def theta(self, t: float) -> float | None:
        """The leader's own phase at ``t`` (known in simulation only; else None)."""
        return None if self._truth is None else self._truth.theta(t)

    def phase(self, t: float) -> float:
        """The demonstrated phase at ``t``, in ``[0, 2 pi)``: ``theta - theta_1``, or the oscillator's phase
        where the source has none (module docstring)."""
        if self._truth is not None:
            return self._truth.phase(t)
        if self._estimate is None:
            return 0.0
        t0, phi, omega = self._estimate
        return (phi + omega * (t - t0)) % (2 * math.pi)

    def freq_hz(self, t: float) -> float:
        """The leader's frequency at ``t``, Hz: the source's, or the oscillator's where the source has no phase
        (module docstring)."""
        if self._truth is not None or self._estimate is None:
            return self.source.freq_hz(t)
        return self._estimate[2] / (2 * math.pi)

    def offset_to(self, t: Sequence[float], phase: Sequence[float]) -> float | None:
        """Circular mean of the oscillator's phase offset ``phi - (theta - theta_1)`` over samples
        ``(t_k, phi_k)`` (e.g. a :class:`~pcmp_torch.runtime.Log`'s), rad in ``[-pi, pi)``; None where the
        source has no phase."""
        if len(t) != len(phase) or len(t) == 0:
            raise ValueError("t/phase: expected two non-empty sequences of equal length")
        if self._truth is None:
            return None
        d = torch.tensor(phase, dtype=torch.float64) - torch.tensor([self.phase(x) for x in t], dtype=torch.float64)
        return float(circular_mean(d))

    # ------------------------------------------------------------------ start and gate
    def start(self, oscillator: AdaptiveOscillator, t: float, hold: torch.Tensor) -> OscillatorState:
        """Reset the gate (hold ``hold``, the robot's start pose) and return the oscillator's random,
        unsynchronised start at time ``t`` (module docstring)."""
        g = torch.Generator().manual_seed(self.start_seed)
        u = torch.rand(2, generator=g, dtype=torch.float64).tolist()
        omega0 = 2 * math.pi * self.source.freq_hz(t) * (1.0 + self.omega_error * (2.0 * u[1] - 1.0))
        state = oscillator.initial_state((), phase=2 * math.pi * u[0], omega=omega0, coef=0.0)
        if self._truth is None:
            self._estimate = (t, float(state.phase), float(state.omega))
        self.hold = hold.clone()
        self.sync_time, self.synced, self._t = None, False, t
        u = self.measure(t)  # one sample (a live source is read once)
        self.stopped, self._engage, self._release, self._anchor = False, None, None, hold.clone()
        self._raw, self._q_hat, self.restart = None, None, None
        self._rule = self._make_rule(oscillator.omega_min or 0.1 * math.pi)
        if self._rule is not None:
            self._rule.reset([u])
        self._mon = self.monitor.initial_state(state.omega, torch.tensor(u, dtype=state.omega.dtype))
        return state

    def _make_rule(self, omega_low: float) -> StopHold | None:
        """The stop rule of this leader's options (None without one), its history for ``Omega`` down to ``omega_low``."""
        if self.stop_ratio is None:
            return None
        return StopHold(1, self.dt, stop_ratio=self.stop_ratio, stop_periods=self.stop_periods, hold=self.hold_oscillator,
                        omega_low=omega_low)

    @property
    def engaged(self) -> bool:
        """The ramp-in is complete: the robot executes the skill (and RLS may anchor its P-DMP)."""
        return self.sync_time is not None and self.weight(self._t) == 1.0

    def weight(self, t: float) -> float:
        """The ramp weight ``r`` at ``t`` (0 before synchronisation and after a ramp-out)."""
        return self._ramp(t)[0]

    def _ramp(self, t: float) -> tuple[float, float, float]:
        """``(r, dr/dt, d2r/dt2)``: the quintic ramp-in from the latest engagement, or the ramp-out after a stop."""
        if self._release is not None:
            t0, r0 = self._release
            r, rd, rdd = _quintic((t - t0) / self.release_seconds, self.release_seconds)
            return r0 * (1.0 - r), -r0 * rd, -r0 * rdd
        if self._engage is None:
            return 0.0, 0.0, 0.0
        return _quintic((t - self._engage) / self.ramp_seconds, self.ramp_seconds)

    # ------------------------------------------------------------------ checkpointing
    def _options(self) -> dict:
        return {"start_seed": self.start_seed, "omega_error": self.omega_error, "ramp_seconds": self.ramp_seconds,
                "dt": self.dt, "monitor": self.monitor.config(), "stop_ratio": self.stop_ratio,
                "stop_periods": self.stop_periods, "release_seconds": self.release_seconds,
                "hold_oscillator": self.hold_oscillator}

    def state_dict(self) -> dict:
        """The gate's state (plain values and tensors): the options it was built with, the oscillator's last
        estimate, the hold pose, the sync time and flag, the time of the last gated step and the criterion's
        state. The source itself is not kept: a recorded or simulated source is a function of time, a live
        one goes on from where it is."""
        mon = getattr(self, "_mon", None)
        return {"options": self._options(), "estimate": None if self._estimate is None else list(self._estimate),
                "hold": None if self.hold is None else self.hold.clone(), "sync_time": self.sync_time,
                "synced": self.synced, "t": self._t,
                "monitor": None if mon is None else {k: v.clone() for k, v in mon._asdict().items()},
                "stop": {"stopped": self.stopped, "engage": self._engage,
                         "release": None if self._release is None else list(self._release),
                         "anchor": None if self._anchor is None else self._anchor.clone(),
                         "rule": None if self._rule is None else self._rule.state_dict(), "q_hat": self._q_hat,
                         "restart": None if self.restart is None else list(self.restart)}}

    def load_state_dict(self, sd: dict) -> None:
        """Restore a :meth:`state_dict`; ``ValueError`` if it is not one or comes from a gate of other options
        (nothing changed then)."""
        keys = {"options", "estimate", "hold", "sync_time", "synced", "t", "monitor", "stop"}
        if not isinstance(sd, dict) or set(sd) != keys:
            raise ValueError(f"state_dict: not a SourceLeader state (expected the keys {sorted(keys)})")
        if sd["options"] != self._options():
            raise ValueError(f"state_dict: the gate's options {sd['options']} differ from this leader's {self._options()}")
        mon = sd["monitor"]
        if mon is not None and (not isinstance(mon, dict) or set(mon) != set(SyncState._fields)):
            raise ValueError(f"state_dict: the criterion's state must have the fields {SyncState._fields}")
        st, rule = sd["stop"], None
        if (st["rule"] is None) != (self.stop_ratio is None):
            raise ValueError("state_dict: the stop rule's state does not match this leader's stop_ratio")
        if st["rule"] is not None:  # loaded into a rule of this leader's options before anything is set
            options = st["rule"].get("options") if isinstance(st["rule"], dict) else None
            if not isinstance(options, dict) or "omega_low" not in options:
                raise ValueError("state_dict: the stop rule's state is not a StopHold state")
            rule = self._make_rule(options["omega_low"])
            rule.load_state_dict(st["rule"])
        self._estimate = None if sd["estimate"] is None else tuple(float(v) for v in sd["estimate"])
        self.hold = None if sd["hold"] is None else sd["hold"].clone()
        self.sync_time = None if sd["sync_time"] is None else float(sd["sync_time"])
        self.synced, self._t = bool(sd["synced"]), float(sd["t"])
        if mon is not None:
            self._mon = SyncState(**{k: v.clone() for k, v in mon.items()})
        self.stopped, self._engage = bool(st["stopped"]), None if st["engage"] is None else float(st["engage"])
        self._release = None if st["release"] is None else (float(st["release"][0]), float(st["release"][1]))
        self._anchor = None if st["anchor"] is None else st["anchor"].clone()
        self._rule = rule
        self._q_hat = None if st["q_hat"] is None else float(st["q_hat"])
        self.restart = None if st["restart"] is None else (float(st["restart"][0]), float(st["restart"][1]))

    @property
    def anchor(self) -> torch.Tensor | None:
        """The P-DMP position the reference is ramped about (:meth:`ramp`): the hold at an engagement, the P-DMP's
        position at a stop."""
        return self._anchor

    def ramp(self, t: float, learning: bool) -> tuple[tuple[float, float, float], bool]:
        """Before the control step at ``t``: the ramp weight and its time derivatives ``(r, r', r'')`` from the
        decisions up to the last observed step (:meth:`observe`), and whether the P-TP may learn at ``t`` (``learning``,
        synchronised and fully engaged). The step's P-CMP output is then ``h.ramped(hold, anchor, r, r', r'')``
        (:meth:`~pcmp_torch.PCMPOutput.ramped`, :attr:`hold` and :attr:`anchor` as they are now)."""
        r = self._ramp(t)
        return r, learning and self.synced and r[0] == 1.0

    def observe(self, t: float, phase: float, omega: float, q_hat: torch.Tensor, p: torch.Tensor,
                u: float) -> tuple[float, float] | None:
        """After the control step at ``t``: update the criterion with the input ``u``, the oscillator's estimate
        ``q_hat`` and ``Omega`` (and its ``phase``, the estimate of a source without one), the stop rule, and the
        engagement: a stop while engaged starts the ramp-out about the P-DMP position ``p`` (the step's, before any
        ramp), a synchronisation while not stopped the ramp-in from the hold. The next step's :meth:`ramp` reads
        the result: the gate acts one control period after what it observes, the same on every back end. The
        measurement judged is that of the last :meth:`input` (``u`` where there was none); returns :attr:`restart`,
        the oscillator's ``(phase, Omega)`` to write into its state now, or None."""
        self._t = t
        u = u if self._raw is None else self._raw
        self._raw, self._q_hat = None, float(q_hat)
        if self._truth is None:
            self._estimate = (t, phase, omega)
        self._mon, ok = self.monitor.step(self._mon, torch.tensor(u, dtype=q_hat.dtype), q_hat,
                                          torch.tensor(omega, dtype=q_hat.dtype), self.dt)
        self.synced = bool(ok)
        self.restart = None
        if self._rule is not None:
            went = self._rule.update([u], [phase], [omega])
            self.stopped = bool(self._rule.stopped[0])
            if went[0] and self.hold_oscillator:
                self.restart = tuple(float(v[0]) for v in self._rule.restart())
        if self.synced and self.sync_time is None:
            self.sync_time = t
        if self._release is None and self._engage is not None and self.stopped:  # ramp out about the pose now
            r_now = self._ramp(t)[0]
            self.hold = self.hold + r_now * (p - self._anchor)
            self._anchor, self._release = p.clone(), (t, r_now)
        elif self.synced and not self.stopped and (self._engage is None or self._ramp(t)[0] == 0.0):
            self._engage, self._release, self._anchor = t, None, self.hold.clone()  # ramp in from the hold
        return self.restart

    def gate(self, t: float, h: PCMPOutput, q_hat: torch.Tensor, u: float, learning: bool) -> tuple[PCMPOutput, bool]:
        """One control step of the gate on the reference path: :meth:`ramp` at ``t`` applied to the step's output
        ``h`` (held, ramped, or ``h`` itself), then :meth:`observe` of it; returns the output the controller
        should track and whether the P-TP may learn now (and :attr:`restart`, the oscillator's phase and ``Omega`` to
        set before the next step, or None)."""
        (r, rd, rdd), learn = self.ramp(t, learning)
        hold, anchor = self.hold, self._anchor
        self.observe(t, float(h.phase), float(h.omega), q_hat, h.p, u)
        return h.ramped(hold, anchor, *(torch.tensor(v, dtype=h.p.dtype) for v in (r, rd, rdd))), learn


def _quintic(s: float, T: float) -> tuple[float, float, float]:
    """``(r, dr/dt, d2r/dt2)`` of ``r(s) = 10 s^3 - 15 s^4 + 6 s^5`` at ``s = (t - t0) / T``, clamped to [0, 1]."""
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    return s**3 * (10 - 15 * s + 6 * s * s), 30 * s * s * (1 - s) ** 2 / T, 60 * s * (1 - s) * (1 - 2 * s) / (T * T)


class MeasuredLeader(SourceLeader):
    """A :class:`SourceLeader` following the simulated knee leader (a :class:`~pcmp_torch.runtime.sources.SyntheticSource`).

    Parameters
    ----------
    knots, freqs_hz, seed, noise_deg, gain, offset, theta0, shape
        The simulated leader: as :class:`~pcmp_torch.runtime.sources.SyntheticSource` (its frequency
        profile, draws, sensor noise and Fourier profile).
    start_seed, omega_error, monitor, ramp_seconds, dt, stop_ratio, stop_periods, release_seconds, hold_oscillator
        The oscillator's unsynchronised start, the sync criterion, the ramp-in, the sampling period and the
        stop rule: as :class:`SourceLeader`.

    Attributes
    ----------
    gain, offset, theta0, theta_1 : float
        The source's amplitude factor, mean offset, start phase and fundamental phase
        (:class:`~pcmp_torch.runtime.sources.SyntheticSource`).
    """

    def __init__(self, knots: Sequence[float] = (0.0,), freqs_hz: Sequence[float] = (1.0,), *, seed: int = 0,
                 noise_deg: float = 0.5, gain: float | None = None, offset: float | None = None,
                 theta0: float | None = None, shape: dict = KNEE_FLEXION, start_seed: int = 0,
                 omega_error: float = 0.3, monitor: SyncMonitor | None = None, ramp_seconds: float = 2.0,
                 dt: float = 1e-3, stop_ratio: float | None = 0.15, stop_periods: float = 0.15,
                 release_seconds: float = 1.0, hold_oscillator: bool = True) -> None:
        source = SyntheticSource(knots, freqs_hz, seed=seed, noise_deg=noise_deg, gain=gain, offset=offset,
                                 theta0=theta0, shape=shape, dt=dt)
        super().__init__(source, start_seed=start_seed, omega_error=omega_error, monitor=monitor,
                         ramp_seconds=ramp_seconds, dt=dt, stop_ratio=stop_ratio, stop_periods=stop_periods,
                         release_seconds=release_seconds, hold_oscillator=hold_oscillator)
        self.gain, self.offset, self.theta0, self.theta_1 = source.gain, source.offset, source.theta0, source.theta_1
