"""The glibc allocator setting of batched CPU steps: :func:`keep_freed_memory` (docs/performance.md, "tuned").

A module of its own because it is no part of the step's math: it changes how the C library serves
memory, for the whole process, and only where the caller asks for it.
"""

from __future__ import annotations

import ctypes
import ctypes.util


def keep_freed_memory(threshold_mb: int = 32) -> bool:
    """Opt-in, process-wide: make glibc keep freed CPU blocks up to ``threshold_mb`` in the heap.

    By default glibc serves large allocations with ``mmap`` and returns them to the kernel when freed,
    so a batched step that allocates megabyte-sized intermediates page-faults them back in on every
    call (measured: ~30% of a batch-4096 step in kernel page-fault handling). This raises glibc's
    ``M_MMAP_THRESHOLD`` and ``M_TRIM_THRESHOLD`` (``mallopt``); memory then stays with the process.
    Returns ``False`` (and changes nothing) where the C library is not glibc.
    """
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    size = int(threshold_mb) * 1024 * 1024
    return bool(mallopt(-3, size)) and bool(mallopt(-1, 8 * size))  # M_MMAP_THRESHOLD, M_TRIM_THRESHOLD
