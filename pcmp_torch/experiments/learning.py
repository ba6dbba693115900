"""Experiment-level helpers of on-line learning; the closed loop itself is :mod:`pcmp_torch.runtime`."""

from ..runtime.runner import (
    LEARNERS,
    PAPER,
    RECOMMENDED,
    SIGNALS,
    Log,
    Runner,
    frozen_sse,
    make_learner,
    make_skill,
    run,
    validate,
    without_feedforward,
)

__all__ = ["LEARNERS", "PAPER", "RECOMMENDED", "SIGNALS", "Log", "Runner", "frozen_sse", "make_learner", "make_skill",
           "run", "validate", "without_feedforward"]
