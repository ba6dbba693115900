"""Safe checkpoint files: write-then-rename, with a content checksum verified on load.

A checkpoint is a ``torch.save`` of ``{"format": ..., "sha256": ..., "payload": bytes}`` where the
payload is itself a ``torch.save`` of the user's dict. A file is written to ``<path>.tmp``, flushed and
fsynced, then atomically renamed, so a crash never leaves a half-written checkpoint under ``path``.
"""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path
from typing import Any

import torch

FORMAT = "pcmp_torch-checkpoint-1"


def save(obj: dict[str, Any], path: str | Path) -> Path:
    """Write ``obj`` atomically to ``path``."""
    path = Path(path)
    buf = io.BytesIO()
    torch.save(obj, buf)
    payload = buf.getvalue()
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        torch.save({"format": FORMAT, "sha256": hashlib.sha256(payload).hexdigest(), "payload": payload}, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def load(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save`; ``ValueError`` if it is corrupted or not one."""
    path = Path(path)
    try:
        outer = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise
    except Exception as exc:  # torch raises many types for garbage input
        raise ValueError(f"path: {path} is not a readable checkpoint ({exc.__class__.__name__})") from exc
    if not isinstance(outer, dict) or outer.get("format") != FORMAT:
        raise ValueError(f"path: {path} is not a {FORMAT} file")
    payload = outer.get("payload")
    if not isinstance(payload, bytes) or hashlib.sha256(payload).hexdigest() != outer.get("sha256"):
        raise ValueError(f"path: {path} is corrupted (checksum mismatch)")
    return torch.load(io.BytesIO(payload), map_location="cpu", weights_only=True)
