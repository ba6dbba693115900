"""Learning rules: on-line, optimizer-like (:class:`RLS`, :class:`FEL`)."""

from .fel import FEL
from .rls import RLS, forgetting_from_time_constant

__all__ = ["FEL", "RLS", "forgetting_from_time_constant"]
