"""The Panda elbow stretching of section 4.3 led by a measured leader (beyond the paper, whose elbow frequency is
commanded): the patient's other, healthy elbow sets the pace (bilateral, "mirror" therapy), measured by a
sensor, and the robot moves the impaired forearm in synchrony with it.

The leader is :data:`~pcmp_torch.signals.ELBOW_FLEXION` (a synthetic elbow-flexion profile, 0.5 deg sensor noise, random amplitude
factor, mean offset and start phase) whose pace goes through the rehabilitation range of the commanded
experiment (:mod:`.elbow`, 0.1-0.45 Hz) in sets: each *pass* holds every pace of :data:`PACES` for ``periods``
periods (steps between them: a person changes pace at once). The skill's oscillator is the per-period P-AFO
(:data:`~pcmp_torch.oscillator.PER_PERIOD_OSCILLATOR`: its rates and time constants in periods, ``omega_min``
0.05 Hz: the default's 0.2 Hz bars a 0.1 Hz leader) and the sync criterion counts periods too
(:data:`MONITOR`): at 0.1 Hz the default 5 s window is half a period. Everything else is the commanded elbow
experiment's: the task, the SWEPT preset (Gaussian P-TP, FEL at iota 5 on ``tau_b``), the Franka's gravity
compensation.

One run, never reset: a lead-in at the first pace (the oscillator starts unsynchronised, the robot holds its pose
until the gate opens, :class:`~pcmp_torch.runtime.SourceLeader`), then (1) one pass without feed-forward, (2) two
passes learning on-line (FEL learns only while the monitor reports synchronised: after each pace change it pauses
until the oscillator has re-locked), (3) one pass frozen (validation). Reported per stage and pace: the mean SSE
per period over the second half of the plateau (rad^2; against the P-DMP output at the oscillator's phase), the
share of the plateau the monitor reported synchronised and the oscillator's phase offset to the leader's
fundamental over the plateau's second half (its circular mean and the spread of those means over the passes).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import torch

from ..oscillator import PAFO, PER_PERIOD_OSCILLATOR
from ..presets import make_skill
from ..runtime.leader import SourceLeader
from ..runtime.runner import Runner
from ..runtime.sources import SyntheticSource
from ..signals import ELBOW_FLEXION, SyncMonitor, circular_deviation
from .tasks import elbow_task

PACES = (0.45, 0.3, 0.2, 0.1, 0.2, 0.3)
"""One pass's paces, Hz, each held for ``periods`` periods: down through the range of the commanded sweep and up."""

QUICK_PACES = (0.3, 0.2)
"""One pass's paces of the quick form (``quick=True``): two of :data:`PACES`, a step of a third each way."""

MONITOR = {"window": 1.5, "per_period": True}
"""The sync criterion (:class:`~pcmp_torch.signals.SyncMonitor` arguments): a 1.5-period window, the default
tolerances. After a step of pace from 0.45 to 0.3 Hz it reported synchronised again 11 periods later with this window,
17 with 3 periods (measured once, seed 0, the loop's floor then 1e-6; the oscillator itself is within 2 % after about
5: docs/leader.md, "Changes of pace")."""

STAGES = ("no feed-forward", "learning", "learning", "frozen")
"""What each pass does: stage 1, two passes of stage 2, stage 3."""


def schedule(periods: int, lead_in: float, paces: Sequence[float] = PACES,
             passes: int = len(STAGES)) -> tuple[list[float], list[float], list[tuple[float, float]]]:
    """The leader's pace: ``knots`` and ``freqs_hz`` (:func:`~pcmp_torch.signals.frequency_phase`) and the
    ``(start, end)`` of every plateau, s: the lead-in of ``lead_in`` s at ``paces[0]``, then ``passes`` passes of
    ``periods`` periods at each pace, each change of pace a step at the plateau's start."""
    if periods < 1 or not lead_in > 0:
        raise ValueError(f"periods/lead_in: expected >= 1 and > 0, got {periods}, {lead_in}")
    knots, freqs, plateaus, t = [0.0], [paces[0]], [], lead_in
    for _ in range(passes):
        for f in paces:
            if f != freqs[-1]:
                knots += [t, t]
                freqs += [freqs[-1], f]
            plateaus.append((t, t + periods / f))
            t += periods / f
    return knots, freqs, plateaus


def run(out: Path | None, quick: bool = False, seed: int = 0, backend: str = "aoti",
        progress: Callable[[str], None] | None = None, paces: Sequence[float] | None = None,
        periods: int | None = None) -> dict:
    """Run the experiment (module docstring); write its figure into ``out`` (None: no figure); return the
    metrics. ``quick``: :data:`QUICK_PACES`, 15 periods per pace and a 40 s lead-in (in full :data:`PACES`, 20
    periods and 60 s; ``paces`` and ``periods`` override either). ``seed`` draws the leader and the oscillator's
    start; ``backend``: the runner's (:class:`~pcmp_torch.runtime.Runner`, every back end gives the same run;
    ``"aoti"`` is the fastest)."""
    default_paces, default, lead_in = (QUICK_PACES, 15, 40.0) if quick else (PACES, 20, 60.0)
    paces = default_paces if paces is None else tuple(paces)
    periods = default if periods is None else periods
    knots, freqs, plateaus = schedule(periods, lead_in, paces)
    task = elbow_task()
    source = SyntheticSource(knots, freqs, seed=seed, shape=ELBOW_FLEXION)
    leader = SourceLeader(source, start_seed=seed, monitor=SyncMonitor(**MONITOR))
    skill = make_skill(task, 2 * math.pi * paces[0], PAFO(**PER_PERIOD_OSCILLATOR))
    runner = Runner(task, skill, leader=leader, backend=backend)
    runner.execute(leader.freq_hz, seconds=lead_in, window=lead_in / 8, learn=False)
    rows = []
    for k, (start, end) in enumerate(plateaus):
        stage = STAGES[k // len(paces)]
        f = paces[k % len(paces)]
        n_log = len(runner.log.t)
        recs = runner.execute(leader.freq_hz, seconds=end - runner.t, window=1 / f, learn=stage == "learning",
                              reset=False)
        half = recs[len(recs) // 2:]
        t_log, phase_log = runner.log.t[n_log:], runner.log.phase[n_log:]
        tail = [i for i, t in enumerate(t_log) if t >= (start + end) / 2]
        rows.append({"pass": k // len(paces), "stage": stage, "pace_hz": f, "from_s": start, "to_s": end,
                     "sse": sum(r["sse"] for r in half) / len(half),
                     "synced_share": sum(r["synced"] for r in recs) / len(recs),
                     "engaged_share": sum(r["engaged"] for r in recs) / len(recs),
                     "offset_rad": leader.offset_to([t_log[i] for i in tail], [phase_log[i] for i in tail]),
                     "saturations": sum(r["saturations"] for r in recs)})
        if progress:
            r = rows[-1]
            progress(f"pass {r['pass'] + 1} ({stage}), {f} Hz: SSE per period {r['sse']:.3g} rad^2, synced "
                     f"{100 * r['synced_share']:.0f} % of the plateau")
    metrics = summarise(rows)
    metrics.update(quick=quick, seed=seed, backend=backend, periods_per_pace=periods, lead_in_s=lead_in,
                   paces_hz=list(paces), sync_time_s=leader.sync_time, leader_gain=source.gain,
                   leader_offset_rad=source.offset, plateaus=rows, monitor=MONITOR,
                   oscillator_config=skill.oscillator.config())
    if out is not None:
        from . import plots

        metrics["figures"] = [str(plots.elbow_leader_plot(rows, runner.log, leader, out))]
    return metrics


def summarise(rows: list[dict]) -> dict:
    """Per stage and pace, from the plateau rows of :func:`run`: the mean SSE per period (rad^2), the frozen pass
    over the no-feed-forward one (``validation_over_no_feedforward``) and over the last learning pass
    (``validation_over_end_of_learning``), the synced share while learning, the circular spread of the phase
    offsets (rad, over every plateau of every pass)."""
    def mean_sse(stage: str, f: float, last: bool = False) -> float:
        sel = [r for r in rows if r["stage"] == stage and r["pace_hz"] == f]
        if last:
            sel = [r for r in sel if r["pass"] == max(x["pass"] for x in sel)]
        return sum(r["sse"] for r in sel) / len(sel)

    paces = sorted({r["pace_hz"] for r in rows})
    per_pace = {}
    for f in paces:
        base, end, frozen = mean_sse("no feed-forward", f), mean_sse("learning", f, last=True), mean_sse("frozen", f)
        per_pace[str(f)] = {"sse_no_feedforward": base, "sse_end_of_learning": end, "sse_validation": frozen,
                            "validation_over_no_feedforward": frozen / base,
                            "validation_over_end_of_learning": frozen / end}

    def stage_sse(stage: str) -> float:
        return sum(r["sse"] for r in rows if r["stage"] == stage) / sum(r["stage"] == stage for r in rows)

    learning = [r for r in rows if r["stage"] == "learning"]
    offsets = [r["offset_rad"] for r in rows if r["offset_rad"] is not None]
    return {"per_pace": per_pace, "sse_no_feedforward": stage_sse("no feed-forward"),
            "sse_validation": stage_sse("frozen"),
            "validation_over_no_feedforward": stage_sse("frozen") / stage_sse("no feed-forward"),
            "synced_share_learning": sum(r["synced_share"] for r in learning) / len(learning),
            "offset_spread_rad": _spread(offsets),
            "saturations": sum(r["saturations"] for r in rows)}


def _spread(offsets: list[float]) -> float | None:
    """``max - min`` of the offsets about their circular mean, rad (None: no offsets, a source without a phase)."""
    if not offsets:
        return None
    d = circular_deviation(torch.tensor(offsets, dtype=torch.float64))
    return float(d.max() - d.min())
