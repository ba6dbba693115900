"""Experiment-level helpers of on-line learning: the ``learn`` command's run and the frozen validation of a
learned skill.

The closed loop itself (:class:`~pcmp_torch.runtime.Runner`) is library code in :mod:`pcmp_torch.runtime`, a
task's skill and the configurations (:func:`make_skill`, :data:`PAPER`, :data:`RECOMMENDED`, :data:`MODEL_BASED`) are in
:mod:`pcmp_torch.presets` and :func:`float64_default` in the library's input checks; all are re-exported here.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence

import torch

from .._checks import float64_default as float64_default
from ..presets import MODEL_BASED as MODEL_BASED
from ..presets import PAPER as PAPER
from ..presets import RECOMMENDED as RECOMMENDED
from ..presets import make_skill as make_skill
from ..primitive import PCMP
from ..runtime.plant import Plant
from ..runtime.records import Log as Log
from ..runtime.runner import LEARNERS as LEARNERS
from ..runtime.runner import SIGNALS as SIGNALS
from ..runtime.runner import Runner as Runner
from ..runtime.runner import make_learner as make_learner
from ..tasks import Task

# this module's own helpers and the presets' names; Runner, Log, make_learner, LEARNERS and SIGNALS are
# pcmp_torch.runtime's, re-exported
__all__ = ["MODEL_BASED", "PAPER", "RECOMMENDED", "float64_default", "frozen_sse", "make_skill", "run", "validate",
           "without_feedforward"]


def run(task: Task, skill: PCMP, freqs_hz: Sequence[float], periods: int, learn: bool = True,
        baseline_periods: int = 2, rate: float | None = None, progress: Callable[[int], None] | None = None,
        backend: str = "reference", learner: str | None = None, signal: str | None = None,
        plant: Plant | None = None) -> Log:
    """The ``learn`` command: one plant, one P-TP shared across ``freqs_hz``, ``periods`` each (``rate``,
    ``learner``, ``signal`` not given: the task's preset's, :func:`~pcmp_torch.presets.for_task`); ``plant``:
    the robot (default the task's MuJoCo plant; e.g. one seen through
    :class:`~pcmp_torch.runtime.sensors.SensedPlant`)."""
    runner = Runner(task, skill, rate=rate, backend=backend, learner=learner, signal=signal, plant=plant)
    for f in freqs_hz:
        runner.execute(f, periods=periods, learn=learn, baseline_periods=baseline_periods, progress=progress)
    return runner.log


def without_feedforward(skill: PCMP) -> PCMP:
    """A copy of ``skill`` with its P-TP weights zeroed: the same motion with ``tau_f = 0`` (no-FF)."""
    empty = copy.deepcopy(skill)
    with torch.no_grad():
        empty.ptp.weight.zero_()
    return empty


def frozen_sse(task: Task, skill: PCMP, freq_hz: float, settle_periods: int = 2, eval_periods: int = 4,
               backend: str = "reference", commanded: bool = False) -> dict[str, float | int]:
    """Execute ``skill`` with learning off at ``freq_hz`` from a fresh start (oscillator synchronised, robot
    on the trajectory): ``settle_periods`` periods, then ``eval_periods`` evaluated. Returns ``{"sse":
    mean SSE per evaluated period (rad^2), "saturations": torque-limited joint-steps}``."""
    if settle_periods < 0 or eval_periods < 1:
        raise ValueError(f"settle_periods/eval_periods: expected >= 0 and >= 1, got {settle_periods}, {eval_periods}")
    recs = Runner(task, skill, backend=backend, commanded=commanded).execute(
        freq_hz, periods=settle_periods + eval_periods, learn=False)
    ev = recs[settle_periods:]
    return {"sse": sum(r["sse"] for r in ev) / len(ev), "saturations": sum(r["saturations"] for r in recs)}


def validate(task: Task, skill: PCMP, freqs_hz: Sequence[float], settle_periods: int = 2, eval_periods: int = 4,
             backend: str = "reference", commanded: bool = False) -> list[dict]:
    """Frozen reuse of a learned skill at each of ``freqs_hz`` (trained or not), against the same motion
    without feed-forward. One record per frequency: ``freq_hz``, ``sse_frozen`` and ``sse_no_ff`` (mean
    SSE per period over the evaluation periods, rad^2), ``ratio_to_no_ff``, saturations of both runs."""
    empty = without_feedforward(skill)
    rows = []
    for f in freqs_hz:
        frozen = frozen_sse(task, skill, f, settle_periods, eval_periods, backend, commanded)
        base = frozen_sse(task, empty, f, settle_periods, eval_periods, backend, commanded)
        rows.append({"freq_hz": float(f), "sse_frozen": frozen["sse"], "sse_no_ff": base["sse"],
                     "ratio_to_no_ff": frozen["sse"] / base["sse"], "settle_periods": settle_periods,
                     "eval_periods": eval_periods, "saturations_frozen": frozen["saturations"],
                     "saturations_no_ff": base["saturations"]})
    return rows
