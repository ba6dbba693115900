"""Learning rules: on-line, optimizer-like (:class:`RLS`, :class:`FEL`, :class:`MemoryFEL`), gradient-based fits,
a P-DMP from a recorded demonstration (:func:`fit_demonstration`), and the iterative-learning-control baseline
(:class:`ILC`)."""

from .demo import DemoEstimate, fit_demonstration
from .fel import FEL
from .fit import closed_loop_loss, fit_dmp_rollout, fit_ptp
from .ilc import ILC
from .memory_fel import MemoryFEL
from .rls import RLS, forgetting_from_time_constant

__all__ = [
    "FEL",
    "ILC",
    "MemoryFEL",
    "RLS",
    "DemoEstimate",
    "closed_loop_loss",
    "fit_demonstration",
    "fit_dmp_rollout",
    "fit_ptp",
    "forgetting_from_time_constant",
]
