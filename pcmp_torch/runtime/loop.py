"""The closed loop (Fig. 1): ``B`` runs stepped together, one control period per step; a single run is a
batch of one. :class:`~pcmp_torch.runtime.Runner` and :class:`~pcmp_torch.runtime.batched.BatchedRunner`
(and so the sweeps) are this loop with their own control step and plant.

Per step: each run's frequency schedule gives ``Omega`` (Hz -> rad/s), the leader advances (:class:`Leaders`:
its phase by ``Omega dt``, the input ``cos`` of it or the commanded ``Omega``), the control step maps the
measured ``q, qd`` to ``tau_u`` (eq 19), the plant steps, and the tracking error ``p_ref - q`` after the step
adds to the run's SSE. Each run's records are windows of ``n_win`` steps (:class:`Clocks`); the first
``base`` windows do not learn. A run that has finished keeps its plant state (the plant no longer steps it)
and, where the control step can (``shrink``), leaves the control step's rows.

The pieces a loop is made of are small protocols in arrays (float64 NumPy, rows = runs):
:class:`LoopControl` (the control step of the runs) and :class:`LoopPlant` (the plant of the runs);
:class:`StepHooks` holds what one caller adds per step (measurement noise, the tracked reference, a hook
before the plant step, a step log), each ``None`` when unused.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from .records import PeriodRecord

Schedule = Callable[[float], float]
"""A run's frequency (Hz) as a function of time (s)."""


class LoopControl(Protocol):
    """The control step of the runs still in its rows (all ``B`` until :meth:`select`)."""

    p_d: np.ndarray
    """``[R, n]``: the desired positions of the last step."""

    def set_learning(self, learning: np.ndarray) -> None:
        """``bool [B]``: whether each run learns from the next steps (changes at window ends only)."""
        ...

    def step(self, u: np.ndarray, q: np.ndarray, qd: np.ndarray, active: np.ndarray) -> np.ndarray:
        """One control period of the rows: input ``u [R]``, measured ``q, qd [R, n]``, joints that may learn
        ``active [R, n]``; returns ``tau_u [R, n]``."""
        ...

    def gated(self) -> np.ndarray:
        """``int [R]``: learner samples rejected by the learning gate so far, per row."""
        ...


class LoopPlant(Protocol):
    """The plant of the ``B`` runs."""

    def step(self, tau: np.ndarray, ids: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Apply ``tau [B, n]`` to the runs ``ids`` (all when None; the others keep their state); returns every
        run's ``(q, qd) [B, n]``."""
        ...

    def saturated(self) -> np.ndarray:
        """``bool [B, n]``: the joints whose torque the last step clipped."""
        ...

    def saturations(self) -> np.ndarray:
        """``int [B]``: clipped joint-steps since the plant's reset."""
        ...


class Leaders:
    """The runs' leaders: each phase advances by ``Omega dt`` (wrapped to ``[0, 2 pi)``); the oscillator's input
    is its cosine, or the commanded ``Omega`` itself."""

    def __init__(self, phase: np.ndarray, dt: float, commanded: bool) -> None:
        self.phase, self.dt, self.commanded = phase, dt, commanded

    def advance(self, t: float, omega: np.ndarray) -> np.ndarray:
        """The input of the step starting at ``t`` (``u [B]``)."""
        self.phase += omega * self.dt
        np.remainder(self.phase, 2 * math.pi, out=self.phase)
        return omega if self.commanded else np.cos(self.phase)


@dataclass
class Clocks:
    """Each run's windows: ``n_win`` steps per record, ``total`` steps in all, ``base`` windows without
    learning (``int [B]`` each)."""

    n_win: np.ndarray
    total: np.ndarray
    base: np.ndarray

    def learning(self, steps: int, learn: bool) -> np.ndarray:
        """Which runs learn after ``steps`` steps: ``learn`` and past their baseline windows."""
        return learn & (steps // self.n_win >= self.base)


class Result(NamedTuple):
    """What :func:`closed_loop` returns: each run's records, and the time and plant state ``[B, n]`` at the end."""

    records: list[list[PeriodRecord]]
    t: float
    q: np.ndarray
    qd: np.ndarray


@dataclass
class StepHooks:
    """What a caller adds to each step (each optional).

    ``measure(q, qd) -> (q, qd)``: what the controller sees (e.g. sensor noise); ``reference(p_d) -> p_ref``:
    the tracked reference (default the P-DMP's ``p_d``); ``before_plant()``: called before each plant step;
    ``after_step(t, q, p_ref)``: called after it (e.g. a step log)."""

    measure: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None
    reference: Callable[[np.ndarray], np.ndarray] | None = None
    before_plant: Callable[[], None] | None = None
    after_step: Callable[[float, np.ndarray, np.ndarray], None] | None = None


def closed_loop(control: LoopControl, plant: LoopPlant, schedules: Sequence[Schedule], leaders: Leaders, clocks: Clocks,
                q: np.ndarray, qd: np.ndarray, t: float, dt: float, learn: bool = True, *, constant: bool = False,
                hooks: StepHooks | None = None, select: Callable[[np.ndarray], None] | None = None,
                on_record: Callable[[int, PeriodRecord], None] | None = None,
                on_finish: Callable[[int, int], None] | None = None,
                progress: Callable[[int], None] | None = None) -> Result:
    """Run the loop (module docstring) from the plant state ``q, qd [B, n]`` at time ``t``.

    ``constant``: the schedules are constant (evaluated once). ``select(rows)``: the control step keeps only
    the runs ``rows`` (indices into its current rows), called when runs finish; ``None``: every run stays in
    it. ``on_record(run, record)``: each window's record as it is made (it may add keys). ``on_finish(run,
    row)``: run ``run`` (row ``row`` of the control step) has done its last step. ``progress(k)``: ``k`` more
    windows done."""
    hooks = hooks or StepHooks()
    measure, reference, before, after = hooks.measure, hooks.reference, hooks.before_plant, hooks.after_step
    B = len(schedules)
    fk = np.array([s(t) for s in schedules])
    omega = 2 * math.pi * fk
    n_win, total = clocks.n_win, clocks.total
    sse = np.zeros(B)
    sat0, gated0 = plant.saturations().copy(), control.gated().copy()
    records: list[list[PeriodRecord]] = [[] for _ in range(B)]
    rows = slice(None)  # the runs in the control step's rows, in order (a slice: all B; an index array once
    running = None  # finished runs have left it); the runs the plant still steps (None: all)
    tau = np.zeros_like(q)  # the torques of all runs once the control step has fewer rows
    control.set_learning(clocks.learning(0, learn))  # changes at the ends of windows only
    next_end = int(n_win.min())  # the next step after which some window ends
    for k in range(int(total.max())):
        if not constant:
            fk = np.array([s(t) for s in schedules])
            omega = 2 * math.pi * fk
        u = leaders.advance(t, omega)
        qm, qdm = (q, qd) if measure is None else measure(q, qd)
        out = control.step(u[rows], qm[rows], qdm[rows], ~plant.saturated()[rows])
        ref = control.p_d if reference is None else reference(control.p_d)
        if before is not None:
            before()
        if isinstance(rows, np.ndarray):
            tau[rows] = out
            out = tau
        q, qd = plant.step(out, running)
        e = ref - q[rows]
        sse[rows] += np.einsum("ij,ij->i", e, e)
        t += dt
        if after is not None:
            after(t, q, ref)
        if k + 1 == next_end:
            ends = np.flatnonzero(((k + 1) % n_win == 0) & (k < total))
            sat_n, gat = plant.saturations(), np.zeros(B, dtype=np.int64)
            gat[rows] = control.gated()
            finished = False
            for r in ends:
                w = k // n_win[r]
                rec = PeriodRecord(t=t, freq_hz=float(fk[r]), period=int(w), learning=bool(learn and w >= clocks.base[r]),
                                   sse=float(sse[r]), saturations=int(sat_n[r] - sat0[r]), gated=int(gat[r] - gated0[r]))
                if on_record is not None:
                    on_record(int(r), rec)
                records[r].append(rec)
                sse[r], sat0[r], gated0[r] = 0.0, sat_n[r], gat[r]
                if k + 1 == total[r]:
                    finished = True
                    if on_finish is not None:
                        on_finish(int(r), int(r) if isinstance(rows, slice) else int(np.searchsorted(rows, r)))
            if finished:
                running = np.flatnonzero(total > k + 1)
                if select is not None and running.size:  # the control step computes the runs still going only
                    select(running if isinstance(rows, slice) else np.searchsorted(rows, running))
                    rows = running
            control.set_learning(clocks.learning(k + 1, learn)[rows])
            next_end = int((((k + 1) // n_win + 1) * n_win).min())
            if progress:
                progress(len(ends))
    return Result(records, t, q, qd)
