"""Input validation shared by every public function, and the float64 block in which skills are built.

Every check raises a :class:`ValueError` or :class:`TypeError` whose message starts with the
argument's name, so that a user sees *which* input was wrong and what was expected.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence

import torch

Tensorish = torch.Tensor | float | int | Sequence[float]


@contextlib.contextmanager
def float64_default() -> Iterator[None]:
    """torch's default dtype float64 inside the block, the caller's again after it: what is built there
    (tasks, skills, controllers) is the same in a float32-default process (the ``learn`` command, a Ray
    worker) as in a float64 one."""
    default = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        yield
    finally:
        torch.set_default_dtype(default)


def as_tensor(name: str, value: Tensorish, like: torch.Tensor | None = None) -> torch.Tensor:
    """Convert ``value`` to a floating tensor (on ``like``'s device/dtype) and check it is finite."""
    if isinstance(value, bool):
        raise TypeError(f"{name}: expected a number or tensor, got bool")
    if isinstance(value, torch.Tensor):
        t = value
        if like is not None and (t.dtype != like.dtype or t.device != like.device):
            t = t.to(device=like.device, dtype=like.dtype)
        elif not t.is_floating_point():
            t = t.to(torch.get_default_dtype())
    else:
        try:
            t = torch.as_tensor(
                value,
                dtype=like.dtype if like is not None else torch.get_default_dtype(),
                device=like.device if like is not None else None,
            )
        except (TypeError, ValueError, RuntimeError) as exc:
            raise TypeError(f"{name}: expected a number or tensor, got {type(value).__name__}") from exc
    check_finite(name, t)
    return t


def check_finite(name: str, t: torch.Tensor) -> None:
    """Raise ``ValueError`` if ``t`` holds NaN or infinity (skipped while tracing/compiling)."""
    if not isinstance(t, torch.Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(t).__name__}")
    if torch.compiler.is_compiling() or _is_functorch_wrapped(t):
        return
    # one reduction in the common case (none for a single value): a sum is finite only if every element is; a
    # non-finite sum (NaN or infinity present, or finite values that overflow) is settled by the element-wise test
    if not math.isfinite(float(t.sum() if t.dim() else t)) and not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name}: contains NaN or infinite values")


def is_traced(t: torch.Tensor) -> bool:
    """True while ``t`` is being compiled, exported or transformed by torch.func (no data-dependent
    Python control flow allowed)."""
    return torch.compiler.is_compiling() or _is_functorch_wrapped(t)


def _is_functorch_wrapped(t: torch.Tensor) -> bool:
    # Under torch.func.vmap/grad, data-dependent Python control flow is not allowed.
    return torch._C._functorch.is_functorch_wrapped_tensor(t)


def check_positive(name: str, value: float | torch.Tensor, *, allow_zero: bool = False) -> None:
    """Raise ``ValueError`` unless ``value`` (scalar or tensor) is finite and > 0 (>= 0)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
            raise ValueError(f"{name}: must be finite and {'>= 0' if allow_zero else '> 0'}, got {value}")
        return
    t = torch.as_tensor(value)
    if torch.compiler.is_compiling() or (isinstance(value, torch.Tensor) and _is_functorch_wrapped(value)):
        return
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name}: must be finite, got {value}")
    ok = bool((t >= 0).all()) if allow_zero else bool((t > 0).all())
    if not ok:
        raise ValueError(f"{name}: must be {'>= 0' if allow_zero else '> 0'}, got {value}")


def check_count(name: str, value: int, minimum: int = 1) -> int:
    """Raise unless ``value`` is an ``int`` >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name}: expected an int, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name}: must be >= {minimum}, got {value}")
    return value


def check_last_dim(name: str, t: torch.Tensor, size: int) -> None:
    """Raise ``ValueError`` unless ``t`` has shape ``[..., size]``."""
    if t.dim() == 0 or t.shape[-1] != size:
        raise ValueError(f"{name}: expected shape [..., {size}], got {tuple(t.shape)}")


def check_dt(dt: float | torch.Tensor) -> None:
    """The integration step must be a finite positive number."""
    check_positive("dt", dt)
