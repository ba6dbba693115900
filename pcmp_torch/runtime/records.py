"""What a run records: a :class:`StepRecord` every ``log_every`` control steps and a :class:`PeriodRecord`
per SSE window, collected in a :class:`Log`."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, TypedDict

import torch


class _WindowRecord(TypedDict):
    """The keys every :class:`PeriodRecord` has."""

    t: float
    """Time at the window's end, s."""
    freq_hz: float
    """The leader's frequency at the window's last step, Hz."""
    period: int
    """Index of the window within its ``execute`` call."""
    learning: bool
    """Whether the learners ran (off during the baseline periods)."""
    sse: float
    """``sum_k |p_ref - q|^2`` over the window's steps, rad^2."""
    saturations: int
    """Torque-clipped joint-steps in the window."""
    gated: int
    """FEL samples the learning gate rejected in the window."""


class PeriodRecord(_WindowRecord, total=False):
    """One SSE window of :meth:`~pcmp_torch.runtime.Runner.execute` (a plain dict: JSON as it is): the keys
    of every window (``t, freq_hz, period, learning, sse, saturations, gated``) and, with a measured leader
    only, ``engaged`` and ``synced``."""

    engaged: bool
    """Whether the motion has been engaged (the sync gate opened)."""
    synced: bool
    """Whether the sync criterion held at the window's end."""


def sse_ratio(records: Sequence[PeriodRecord]) -> float | None:
    """The improvement of one learning run: SSE of its last window without learning over the SSE of its
    last window (``None`` without a baseline window); ``sse_ratio`` of ``learn``'s ``metrics.json`` and of
    ``sweep``'s ``results.json``."""
    base = [r["sse"] for r in records if not r["learning"]]
    return base[-1] / records[-1]["sse"] if base else None


class StepRecord(NamedTuple):
    """One logged control step (after the plant step)."""

    t: float
    """Time, s."""
    q: torch.Tensor
    """Joint positions after the step ``[n]``, rad."""
    p_d: torch.Tensor
    """The tracked reference ``[n]``: the P-DMP output, or the demonstrated motion with RLS on."""
    tau_b: torch.Tensor
    """Feedback torque ``[n]`` (eq 20), Nm."""
    tau_f: torch.Tensor
    """Feed-forward torque ``[n]`` (P-TP, eq 16), Nm."""
    phase: float
    """The skill's phase ``phi``, rad in ``[0, 2 pi)``."""
    omega: float
    """The skill's frequency ``Omega``, rad/s."""


@dataclass
class Log:
    """The records of a run: :class:`StepRecord` fields as columns (``t``, ``q``, ... one entry per logged
    step), the per-window :class:`PeriodRecord` list ``periods`` and the P-TP weights after each window."""

    t: list[float] = field(default_factory=list)
    q: list[torch.Tensor] = field(default_factory=list)
    p_d: list[torch.Tensor] = field(default_factory=list)
    tau_b: list[torch.Tensor] = field(default_factory=list)
    tau_f: list[torch.Tensor] = field(default_factory=list)
    phase: list[float] = field(default_factory=list)
    omega: list[float] = field(default_factory=list)
    periods: list[PeriodRecord] = field(default_factory=list)
    weights: list[torch.Tensor] = field(default_factory=list)

    def due(self, t: float, interval: float) -> bool:
        """Whether a step at time ``t`` is to be logged: the first, then ``interval`` seconds apart."""
        return not self.t or t - self.t[-1] >= interval - 1e-12

    def append(self, step: StepRecord) -> None:
        """Add one logged step to the columns."""
        for name, value in zip(StepRecord._fields, step, strict=True):
            getattr(self, name).append(value)

    def step(self, i: int) -> StepRecord:
        """The ``i``-th logged step."""
        return StepRecord(*(getattr(self, name)[i] for name in StepRecord._fields))
