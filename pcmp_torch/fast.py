"""Fused control step under its older name: the implementation lives in :mod:`pcmp_torch.fused`.

``pcmp_torch.fast`` was the single module of the fused step (P-CMP + compliant controller + FEL in one
function, for 1 kHz loops: docs/performance.md). The package :mod:`pcmp_torch.fused` now has one module
per job: :mod:`~pcmp_torch.fused.layout` (packed tensors, counter names), :mod:`~pcmp_torch.fused.step`
(the pure step, :func:`make_step`, and its safe form, :func:`guard`), :mod:`~pcmp_torch.fused.stepper`
(:class:`FusedStep` and its back ends), :mod:`~pcmp_torch.fused.aoti` (the AOTInductor build) and
:mod:`~pcmp_torch.fused.memory` (:func:`keep_freed_memory`). Every name this module had is still
importable from here, so ``from pcmp_torch.fast import FusedStep`` keeps working.
"""

from __future__ import annotations

# names the single module imported for its own use, kept importable from here
import ctypes  # noqa: F401
import shutil  # noqa: F401
import tempfile  # noqa: F401
import warnings  # noqa: F401
from collections.abc import Callable  # noqa: F401
from pathlib import Path  # noqa: F401
from typing import NamedTuple  # noqa: F401

import torch  # noqa: F401

from . import package_cache  # noqa: F401
from ._checks import check_dt  # noqa: F401
from .control import CompliantController  # noqa: F401
from .dmp import DMPState  # noqa: F401
from .fused import (
    BACKENDS,
    COUNTERS,
    DRIVES,
    N_COUNTERS,
    Counters,
    FusedOutput,
    FusedStep,
    Layout,
    guard,
    keep_freed_memory,
    layout,
    make_step,
)
from .fused.aoti import load as _load  # noqa: F401
from .fused.stepper import InPlace as _InPlace  # noqa: F401
from .learn.fel import FEL  # noqa: F401
from .oscillator import OscillatorState  # noqa: F401
from .primitive import PCMP, PCMPState  # noqa: F401
from .safety import Limits, hold_torque, limit_torque, measurement_ok  # noqa: F401

__all__ = ["BACKENDS", "COUNTERS", "DRIVES", "N_COUNTERS", "Counters", "FusedOutput", "FusedStep", "Layout", "guard",
           "keep_freed_memory", "layout", "make_step"]
