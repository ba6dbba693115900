"""What a slow step is doing, said as it starts and ends (docs/performance.md, "Start-up").

A build of the fused step's ``"aoti"`` back end takes seconds (export, Inductor's code generation, a C++
compile), ``"compile"`` compiles on its first call; neither should be a silent wait. :func:`say` writes one
line to standard error, prefixed ``[pcmp_torch]``; ``PCMP_TORCH_QUIET=1`` in the environment silences it.
"""

from __future__ import annotations

import os
import sys


def say(message: str) -> None:
    """Write ``[pcmp_torch] message`` to standard error (flushed), unless ``PCMP_TORCH_QUIET`` is ``1``."""
    if os.environ.get("PCMP_TORCH_QUIET") != "1":
        print(f"[pcmp_torch] {message}", file=sys.stderr, flush=True)
