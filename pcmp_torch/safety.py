"""Safety of the real-time control path: measurement validation and torque / torque-rate limits.

A real robot's 1 kHz loop must never raise and never send a non-finite or unbounded torque. This module
holds the pieces, written once and used by the fused step (:mod:`pcmp_torch.fused`, ``limits=...``) and
by the C++ loop (which runs the exported fused step):

* :class:`Limits`: per-joint bounds on the measurement (``q`` in ``[q_min, q_max]``, ``|qd| <= qd_max``),
  on the oscillator input or commanded frequency ``u`` (``[u_min, u_max]``), and on the commanded torque
  ``tau_u`` of eq 19 (``[tau_min, tau_max]`` and ``|d tau_u / dt| <= rate_max``).
  :func:`robot_limits` takes them from a robot model: torque limits from the actuators' ``ctrlrange``
  (the published joint torque limits), position bounds from the joint ranges widened by a margin, and
  the torque-rate limit 1000 Nm/s (Franka's published limit on the commanded joint-torque rate) for the
  Panda and 5000 Nm/s for the LWR-4, whose FRI publishes none (:data:`ROBOT_RATE_LIMITS`).
* :func:`measurement_ok`: a sample is *valid* when ``u``, ``q`` and ``qd`` are finite and in range.
* :func:`limit_torque`: the rate limit ``|tau - tau_prev| <= rate_max dt``, then the torque limit; since
  ``tau_prev`` is itself within the torque limits, the result satisfies both.
* :func:`hold_torque`: the safe torque of an invalid step (below).
* :func:`input_guard`: the limits of a step built for no known robot: every sample must be finite and
  plausible (``|q|, |qd|, |u| <= 1e3``) and ``|tau_u| <= 1e4`` Nm (above any manipulator joint's torque:
  the LWR-4's largest is 176 Nm, the Panda's 87 Nm); no rate limit in effect (``1e7`` Nm/s).
* :func:`resolve`: the one rule every fast path follows (below).

Robot-interface conventions
---------------------------
* *Start from zero torque* (libfranka's rule): after a reset the last applied torque is zero (unless
  ``tau0`` is given), so the rate limit ramps ``tau_u`` in at most ``rate_max dt`` per step (1 Nm per 1 ms
  step at 1000 Nm/s).
* *A missing or late measurement* is given to the step as NaN (``q``, ``qd`` or ``u``): it is then an
  invalid sample, held as above and counted in ``invalid``. (libfranka itself drops a late packet,
  reuses the last torque and stops after 20 consecutive drops; the hold torque decays instead, so a
  lasting outage fades to the robot's own compensation.)
* *A stuck sensor* (:func:`stuck_update`): a joint whose reading repeats bit for bit while its desired
  position ``p_d`` moves is *frozen*; once it has been frozen over ``stuck_time`` seconds of commanded
  motion (default :data:`STUCK_TIME`, 0.1 s; "commanded motion": a step in which ``p_d`` moves by more
  than ``stuck_speed dt``, default :data:`STUCK_SPEED` 0.01 rad/s), every sample is invalid (held,
  counted in ``invalid`` and in ``stuck``) until the reading changes. A real encoder's reading of a joint
  that is commanded to move changes within milliseconds (20 bits: a level of 6e-6 rad, crossed at 0.01
  rad/s in 0.6 ms; a turning point dwells ~2 ms within one level); the rule assumes levels finer than
  ``stuck_speed stuck_time`` (1e-3 rad: 13 bits or more per turn). ``stuck_time=math.inf`` turns it off.
  Before that, a joint frozen for a tenth of ``stuck_time`` (10 ms by default; :func:`suspect`) stops
  learning: its ``tau_b`` is the error to a reading that may be stale, and learning from it winds the
  feed-forward up (measured on the LWR-4 under the stuck faults of :func:`pcmp_torch.faults.schedule`:
  with MemoryFEL learning through each 0.1 s before the hold, the arm left its plausible range within 5 s
  and stayed held there; with the pause it tracks again between faults). The step itself goes on.

Safe by default
---------------
Every control path of this library runs the safe step unless told otherwise: a step built for a known
robot (a :class:`~pcmp_torch.tasks.Task` on one of ``models/``) gets :func:`robot_limits`, any other the
:func:`input_guard`. Turning the guard off is the explicit ``unsafe=True`` of :class:`~pcmp_torch.fused.FusedStep`,
:class:`~pcmp_torch.runtime.StepController`, :class:`~pcmp_torch.runtime.Runner` and
:class:`~pcmp_torch.runtime.BatchedRunner`, and it warns (:class:`UnsafeWarning`) each time.

Behaviour on an invalid step (the choice this library makes; the paper has no such case)
----------------------------------------------------------------------------------------
The step outputs the *last applied torque decayed*, ``tau_safe = exp(-dt / hold_time) tau_prev``
(default ``hold_time`` 0.05 s), rate- and torque-limited like every command: it needs no measurement
(the measurement is what is broken), it is continuous (no torque step into the robot), and over a
lasting fault it fades to zero, leaving the robot under its own controller's gravity / model
compensation. The P-CMP state, the P-TP weights and the FEL counters are left as they were (no learning,
no state update from a bad sample), and the event is counted. A stuck sensor with plausible values
is caught by the rule above after ``stuck_time``; until then the limits bound what reaches the robot.

The guard's own state
---------------------
The safe step carries, beside the P-CMP state, the guard's state ``[tau_prev, q_last, frozen, p_last]``
(``4 n``: :func:`guard_state`): the last applied torque (the rate limit's start and the hold torque's), the
last valid position reading, each joint's count of frozen commanded-motion steps, and the last commanded
desired position ``p_d`` (NaN before the first step: the first step commands no motion for the stuck rule).
Being the step's state, it is checkpointed with it and a resume is bit for bit.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import NamedTuple

import torch

from ._checks import as_tensor, check_positive

RATE_LIMIT = 1000.0
"""Default torque-rate limit, Nm/s (Franka FCI's published limit on the commanded torque derivative)."""

ROBOT_RATE_LIMITS = {"panda": RATE_LIMIT, "panda_elbow": RATE_LIMIT, "lwr4": 5000.0}
"""Torque-rate limit of :func:`robot_limits` per model, Nm/s. The Panda's is Franka's published 1000 Nm/s.
KUKA's FRI publishes none for the LWR-4; its learned swing torque asks for up to ~3000 Nm/s on the shoulder
joint (1 Hz, after ~45 s of learning), and at 1000 Nm/s the limit shaped the learned motion (30 s run of
``experiments.long_run``: last-window SSE 11.5 against 5.5, 216 saturated joint-steps against 0), so the
LWR-4 gets 5000 Nm/s: 5 Nm per 1 ms step, a bound on faults, not on the task."""

GUARD_TORQUE = 1e4
"""Torque bound of :func:`input_guard`, Nm: no manipulator joint commands this; a larger value is a fault."""

STUCK_TIME = 0.1
"""Default time (s) of commanded motion with a bit-identical reading after which a sensor is stuck."""

STUCK_SPEED = 0.01
"""Default desired speed (rad/s) above which a step counts as commanded motion for :func:`stuck_update`."""

GUARD_MEASUREMENT = 1e3
"""Bound of :func:`input_guard` on ``|q|`` (rad), ``|qd|`` (rad/s) and ``|u|``: a larger value is a fault."""


class UnsafeWarning(UserWarning):
    """Emitted whenever a control step is built with ``unsafe=True`` (no input guard, no limits)."""


class Limits(NamedTuple):
    """Bounds of the safe control path; every field is a tensor (``[n_dof]`` or a scalar)."""

    tau_min: torch.Tensor
    tau_max: torch.Tensor
    rate_max: torch.Tensor
    q_min: torch.Tensor
    q_max: torch.Tensor
    qd_max: torch.Tensor
    u_min: torch.Tensor
    u_max: torch.Tensor
    hold_time: float
    stuck_time: float = STUCK_TIME
    stuck_speed: float = STUCK_SPEED

    def to(self, like: torch.Tensor) -> Limits:
        """The same limits as tensors of ``like``'s dtype and device."""
        return Limits(*(t.to(like) for t in self[:8]), *self[8:])

    def stuck_steps(self, dt: float) -> float:
        """Frozen commanded-motion steps after which a sensor is stuck: ``ceil(stuck_time / dt)`` (inf: never)."""
        return math.ceil(self.stuck_time / dt - 1e-9) if math.isfinite(self.stuck_time) else math.inf

    def check(self, u: torch.Tensor, q: torch.Tensor, qd: torch.Tensor) -> None:
        """The validated form of :func:`measurement_ok`: ``ValueError`` naming the first argument that is
        non-finite or out of range."""
        for name, value, lo, hi in (("u", u, self.u_min, self.u_max), ("q", q, self.q_min, self.q_max),
                                    ("qd", qd, -self.qd_max, self.qd_max)):
            t = as_tensor(name, value, self.tau_max)
            bad = (t < lo) | (t > hi)
            if bool(bad.any()):
                raise ValueError(f"{name}: outside [{lo.tolist()}, {hi.tolist()}] at indices {bad.nonzero().tolist()}")


def _vector(name: str, value: float | Sequence[float] | torch.Tensor, n: int) -> torch.Tensor:
    t = as_tensor(name, value).to(torch.float64)
    if t.dim() > 1 or (t.dim() == 1 and t.shape[0] != n):
        raise ValueError(f"{name}: expected a scalar or a [{n}] vector, got shape {tuple(t.shape)}")
    return t.expand(n).clone()


def limits(
    tau_min: float | Sequence[float] | torch.Tensor,
    tau_max: float | Sequence[float] | torch.Tensor,
    q_min: float | Sequence[float] | torch.Tensor,
    q_max: float | Sequence[float] | torch.Tensor,
    *,
    n_dof: int,
    rate_max: float | Sequence[float] | torch.Tensor = RATE_LIMIT,
    qd_max: float | Sequence[float] | torch.Tensor = 10.0,
    u_range: tuple[float, float] = (-1e3, 1e3),
    hold_time: float = 0.05,
    stuck_time: float = STUCK_TIME,
    stuck_speed: float = STUCK_SPEED,
) -> Limits:
    """Build and check :class:`Limits` (float64; :meth:`Limits.to` converts).

    Parameters
    ----------
    tau_min, tau_max : float or ``[n_dof]``
        Torque limits on ``tau_u`` (Nm), ``tau_min <= 0 <= tau_max`` (zero torque must be admissible).
    q_min, q_max : float or ``[n_dof]``
        Plausible measured positions (rad), ``q_min < q_max``.
    n_dof : int
        Number of joints.
    rate_max : float or ``[n_dof]``
        Torque-rate limit (Nm/s), > 0.
    qd_max : float or ``[n_dof]``
        Plausible measured speed (rad/s), > 0 (default 10 rad/s, several times the LWR-4's and the
        Panda's published joint speed limits of 1.7-2.6 rad/s).
    u_range : (float, float)
        Plausible oscillator input (or commanded frequency in rad/s), ``lo < hi``.
    hold_time : float
        Decay time constant (s) of the safe torque of an invalid step (module docstring), > 0.
    stuck_time : float
        Commanded motion (s) with a bit-identical reading after which a joint's sensor is stuck
        (:func:`stuck_update`), > 0; ``math.inf``: no stuck-sensor detection.
    stuck_speed : float
        Desired speed (rad/s) above which a step is commanded motion for the stuck-sensor rule, >= 0.
    """
    lo, hi = _vector("tau_min", tau_min, n_dof), _vector("tau_max", tau_max, n_dof)
    if bool((lo > 0).any()) or bool((hi < 0).any()):
        raise ValueError(f"tau_min/tau_max: need tau_min <= 0 <= tau_max, got {lo.tolist()} / {hi.tolist()}")
    qlo, qhi = _vector("q_min", q_min, n_dof), _vector("q_max", q_max, n_dof)
    if bool((qlo >= qhi).any()):
        raise ValueError(f"q_min/q_max: need q_min < q_max, got {qlo.tolist()} / {qhi.tolist()}")
    rate, qd = _vector("rate_max", rate_max, n_dof), _vector("qd_max", qd_max, n_dof)
    check_positive("rate_max", rate)
    check_positive("qd_max", qd)
    ulo, uhi = (float(v) for v in u_range)
    if not (math.isfinite(ulo) and math.isfinite(uhi)) or ulo >= uhi:
        raise ValueError(f"u_range: expected finite lo < hi, got {u_range!r}")
    check_positive("hold_time", hold_time)
    if isinstance(stuck_time, bool) or not isinstance(stuck_time, (int, float)) or not stuck_time > 0:
        raise ValueError(f"stuck_time: expected a number > 0 (math.inf: off), got {stuck_time!r}")
    check_positive("stuck_speed", stuck_speed, allow_zero=True)
    f64 = torch.float64
    return Limits(lo, hi, rate, qlo, qhi, qd, torch.tensor(ulo, dtype=f64), torch.tensor(uhi, dtype=f64), float(hold_time),
                  float(stuck_time), float(stuck_speed))


def robot_limits(name: str, *, q_margin: float = 0.1, **kwargs) -> Limits:
    """:func:`limits` of a model in ``models/`` ("lwr4", "panda", "panda_elbow"): torque limits from the
    actuators' ``ctrlrange``, position bounds from the actuated joints' ranges widened by ``q_margin`` rad;
    ``kwargs`` as :func:`limits` (``rate_max`` default :data:`ROBOT_RATE_LIMITS` of the model)."""
    kwargs.setdefault("rate_max", ROBOT_RATE_LIMITS.get(name, RATE_LIMIT))
    from .robots import load_model

    m = load_model(name)
    joints = m.actuator_trnid[:, 0]
    rng = torch.from_numpy(m.jnt_range[joints].copy())
    limited = torch.from_numpy(m.jnt_limited[joints].astype(bool))
    inf = torch.full((m.nu,), 4 * math.pi, dtype=torch.float64)  # unlimited joints: any plausible angle
    q_lo = torch.where(limited, rng[:, 0] - q_margin, -inf)
    q_hi = torch.where(limited, rng[:, 1] + q_margin, inf)
    ctrl = torch.from_numpy(m.actuator_ctrlrange.copy())
    return limits(ctrl[:, 0], ctrl[:, 1], q_lo, q_hi, n_dof=m.nu, **kwargs)


def input_guard(n_dof: int) -> Limits:
    """The :class:`Limits` of a step built for no known robot (module docstring): finite, plausible samples
    (``|q|, |qd|, |u| <=`` :data:`GUARD_MEASUREMENT`) and ``|tau_u| <=`` :data:`GUARD_TORQUE`, no rate limit
    in effect. Bad samples then give the hold torque and change nothing, as with a robot's limits."""
    big = GUARD_MEASUREMENT
    return limits(-GUARD_TORQUE, GUARD_TORQUE, -big, big, n_dof=n_dof, rate_max=1e3 * GUARD_TORQUE, qd_max=big,
                  u_range=(-big, big))


def resolve(limits: Limits | None, unsafe: bool, n_dof: int, owner: str, robot: str | None = None) -> Limits | None:
    """The limits a control step of ``owner`` runs with (module docstring, "Safe by default"): ``limits``
    when given, else :func:`robot_limits` of ``robot`` when it names a model in ``models/`` of ``n_dof``
    joints, else
    :func:`input_guard`; ``None`` (the plain step) only with ``unsafe=True``, which warns
    (:class:`UnsafeWarning`) and refuses ``limits`` beside it."""
    from .robots import ROBOTS

    if not isinstance(unsafe, bool):
        raise TypeError(f"unsafe: expected a bool, got {type(unsafe).__name__}")
    if limits is not None and not isinstance(limits, Limits):
        raise TypeError(f"limits: expected pcmp_torch.safety.Limits or None, got {type(limits).__name__}")
    if unsafe:
        if limits is not None:
            raise ValueError("limits: unsafe=True runs the plain step, without limits; give one or the other")
        warnings.warn(f"{owner}(unsafe=True): no input guard and no torque limits; a NaN or absurd measurement or "
                      "weight reaches the torque", UnsafeWarning, stacklevel=3)
        return None
    if limits is not None:
        return limits
    return robot_limits(robot) if robot in ROBOTS and len(ROBOTS[robot].joints) == n_dof else input_guard(n_dof)


def measurement_ok(u: torch.Tensor, q: torch.Tensor, qd: torch.Tensor, lim: Limits) -> torch.Tensor:
    """``True`` per sample (batch shape ``[...]``) where ``u [...]``, ``q, qd [..., n]`` are finite and in
    range (NaN compares false, so it fails every bound; no Python branching: compiles and exports)."""
    u_ok = (u >= lim.u_min) & (u <= lim.u_max)
    q_ok = ((q >= lim.q_min) & (q <= lim.q_max)).all(-1)
    qd_ok = (qd.abs() <= lim.qd_max).all(-1)
    return u_ok & q_ok & qd_ok


def guard_state(tau0: torch.Tensor) -> torch.Tensor:
    """The guard's state at a start (module docstring, "The guard's own state"): ``[tau0, NaN, 0, NaN]`` per
    joint, ``[..., 4 n]`` for ``tau0 [..., n]`` (the torque applied before the first step, usually zero)."""
    nan = torch.full_like(tau0, math.nan)
    return torch.cat([tau0, nan, torch.zeros_like(tau0), nan], -1)


def guard_parts(g: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Views ``(tau_prev, q_last, frozen, p_last)``, each ``[..., n]``, of a guard state ``g [..., 4 n]``
    (:func:`guard_state`; writing into a view writes into ``g``)."""
    return g.unflatten(-1, (4, -1)).unbind(-2)


def stuck_update(
    q: torch.Tensor, q_last: torch.Tensor, frozen: torch.Tensor, y_old: torch.Tensor, y_new: torch.Tensor,
    ok: torch.Tensor, lim: Limits, dt: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The stuck-sensor rule (module docstring) for one step: ``(stuck [...], q_last, frozen [..., n])``.

    ``q [..., n]``: the reading; ``q_last``, ``frozen``: the guard's state; ``y_old``, ``y_new``: the
    commanded desired position ``p_d`` of the last step (the guard's ``p_last``) and of this one (a leader's
    sync gate that holds ``p_d`` commands no motion); ``ok [...]``: the sample is otherwise valid (an invalid
    sample leaves ``q_last`` and ``frozen`` as they were). A joint's ``frozen`` count grows by one at each
    step of commanded motion (``|y_new - y_old| > stuck_speed dt``) whose reading equals ``q_last`` bit for
    bit, is reset to 0 by any other reading, and is capped at :meth:`Limits.stuck_steps`; an otherwise
    valid sample is stuck while some joint's count is at the cap. Every selection is a ``torch.where`` (it compiles and
    exports)."""
    cap = lim.stuck_steps(dt)
    moving = ((y_new - y_old).abs() > lim.stuck_speed * dt).to(frozen.dtype)
    counted = torch.where(q == q_last, torch.clamp(frozen + moving, max=cap), torch.zeros_like(frozen))
    okc = ok[..., None]
    frozen = torch.where(okc, counted, frozen)
    return ok & (frozen >= cap).any(-1), torch.where(okc, q, q_last), frozen


def suspect(frozen: torch.Tensor, lim: Limits, dt: float) -> torch.Tensor:
    """``bool [..., n]``: the joints whose reading may be stuck (module docstring, "A stuck sensor"): frozen
    (:func:`stuck_update`'s count) for at least a tenth of :meth:`Limits.stuck_steps`, at least one step. They
    do not learn from the sample; never with ``stuck_time=math.inf``."""
    cap = lim.stuck_steps(dt)
    return frozen >= (max(1, math.ceil(cap / 10)) if math.isfinite(cap) else math.inf)


def hold_torque(tau_prev: torch.Tensor, lim: Limits, dt: float) -> torch.Tensor:
    """The safe torque of an invalid step: ``exp(-dt / hold_time) tau_prev`` (module docstring)."""
    return math.exp(-dt / lim.hold_time) * tau_prev


def limit_torque(
    tau: torch.Tensor, tau_prev: torch.Tensor, lim: Limits, dt: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Rate limit then torque limit of ``tau [..., n]`` after ``tau_prev`` (itself within the limits).

    Returns ``(tau_limited, rate_limited [..., n], torque_limited [..., n])``, the flags ``True`` per
    joint that was limited. Clamping into ``[tau_min, tau_max]`` moves a value towards ``tau_prev``'s interval,
    so the rate bound still holds afterwards.
    """
    step = lim.rate_max * dt
    r = torch.minimum(torch.maximum(tau, tau_prev - step), tau_prev + step)
    out = torch.minimum(torch.maximum(r, lim.tau_min), lim.tau_max)
    return out, r != tau, out != r
