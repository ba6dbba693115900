"""The control step's back ends, what each supports, and the one argument check every runner makes.

``"reference"`` is the modules' public, validated API (``PCMP.step``, the controller, the learner's
``step``): every learner, learning signal and measured leader, one run at a time; the fused back ends run
measured leaders too (the leader's ramp is part of their measurement). The fused back ends
(:class:`~pcmp_torch.fused.FusedStep`: ``"eager"``, ``"compile"``, ``"aoti"``) run the same math as one
function of packed tensors (FEL, eq 21, or :class:`~pcmp_torch.learn.MemoryFEL`, on the feedback torque
``tau_b``), batched over runs.
"""

from __future__ import annotations

from typing import NamedTuple

from ..fused import BACKENDS as FUSED
from ..presets import LEARNERS as LEARNERS  # the learners and signals of a configuration (pcmp_torch.presets)
from ..presets import SIGNALS as SIGNALS


class Backend(NamedTuple):
    """What one back end supports."""

    learners: tuple[str, ...]
    signals: tuple[str, ...]
    leader: bool  # a measured leader (:class:`~pcmp_torch.runtime.MeasuredLeader`) drives the oscillator
    batched: bool  # several runs in one step (:class:`~pcmp_torch.runtime.batched.BatchedRunner`)
    fused: bool  # a :class:`~pcmp_torch.fused.FusedStep`


REGISTRY: dict[str, Backend] = {
    "reference": Backend(LEARNERS, SIGNALS, leader=True, batched=False, fused=False),
    **{name: Backend(LEARNERS, ("tau_b",), leader=True, batched=True, fused=True) for name in FUSED},
}
"""Every back end by name, with what it supports."""


def check_backend(backend: str, *, learner: str = "fel", signal: str = "tau_b", leader: bool = False,
                  batched: bool = False) -> Backend:
    """The entry of ``backend``; ``ValueError`` naming the argument when it is unknown or does not support
    the ``learner``, the ``signal``, a measured ``leader`` or a ``batched`` run, with the back ends that do."""
    if learner not in LEARNERS:
        raise ValueError(f"learner: expected one of {LEARNERS}, got {learner!r}")
    if signal not in SIGNALS:
        raise ValueError(f"signal: expected one of {SIGNALS}, got {signal!r}")
    entry = REGISTRY.get(backend)
    if entry is None:
        raise ValueError(f"backend: expected one of {tuple(REGISTRY)}, got {backend!r}")
    wanted = [(learner in entry.learners, f"learner={learner!r}", lambda b: learner in b.learners),
              (signal in entry.signals, f"signal={signal!r}", lambda b: signal in b.signals),
              (entry.leader or not leader, "a measured leader", lambda b: b.leader),
              (entry.batched or not batched, "batched runs", lambda b: b.batched)]
    for ok, what, supports in wanted:
        if not ok:
            able = tuple(name for name, b in REGISTRY.items() if supports(b))
            raise ValueError(f"backend: {backend!r} does not support {what}; back ends that do: {able}")
    return entry
