"""Fused control step: P-CMP + compliant controller + FEL in one function, for 1 kHz loops (docs/performance.md).

The step computes ``tau_u = tau_b + tau_f`` (eq 19) from the feedback torque ``tau_b`` (eq 20) and the
feed-forward torque ``tau_f`` (eq 16), and applies the FEL update of eq 21, with the modules' own
step methods (one source of truth for the math) on a few packed tensors. One job per module:

* :mod:`~pcmp_torch.fused.layout`: where each quantity sits in the packed tensors (:class:`Layout`,
  :func:`layout`) and the names of the counter columns (:class:`Counters`, :data:`N_COUNTERS`);
* :mod:`~pcmp_torch.fused.step`: the pure step (:func:`make_step`), its safe form (:func:`guard`,
  :mod:`pcmp_torch.safety`) and :class:`FusedOutput`;
* :mod:`~pcmp_torch.fused.stepper`: :class:`FusedStep`, which keeps the buffers between calls and runs
  the step with one of the :data:`BACKENDS` (``"eager"``, ``"compile"``, ``"aoti"``);
* :mod:`~pcmp_torch.fused.aoti`: the AOTInductor build, package load and check against the eager step;
* :mod:`~pcmp_torch.fused.memory`: :func:`keep_freed_memory`, a process-wide glibc setting for batched
  CPU steps.

:mod:`pcmp_torch.fast` is the same API under its older name. Equality with the reference
(``PCMP.step`` + ``CompliantController`` + ``FEL.step``): tests/test_fast.py (every back end, float64, 1e-12).
"""

from .layout import COUNTERS, N_COUNTERS, Counters, Layout, layout
from .memory import keep_freed_memory
from .step import DRIVES, FusedOutput, guard, make_step
from .stepper import BACKENDS, FusedStep

__all__ = ["BACKENDS", "COUNTERS", "DRIVES", "N_COUNTERS", "Counters", "FusedOutput", "FusedStep", "Layout", "guard",
           "keep_freed_memory", "layout", "make_step"]
