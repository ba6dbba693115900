"""The ``"aoti"`` back end of the fused step: AOTInductor build, package load and the check against eager.

The step (an in-place module of :mod:`pcmp_torch.fused.stepper`) is exported (``torch.export``) and
compiled ahead of time by AOTInductor into a shared library inside a ``.pt2`` package, called through
its C++ runner (``AOTIModelPackageLoader.run``): no guards, no Python in the step (docs/performance.md).
The package is the kind PyTorch's C++ API loads (``torch::inductor::AOTIModelPackageLoader``) for a
real-time loop: :mod:`pcmp_torch.deploy` and ``deploy/`` run it in a C++ loop against MuJoCo.

A build takes seconds, so the caller first looks in the on-disk cache of :mod:`pcmp_torch.package_cache`
(:func:`keys`, :func:`from_cache`; docs/performance.md, "Start-up"), which uses an entry only after :func:`agrees`
has run it once beside the eager step, and builds (:func:`compile_package`) only without one. The per-run step
is exported with a symbolic number of runs where its configuration allows (one package for every number of
runs), else for the number it has. Everything a build needs is passed in; the caller keeps what it returns
(:class:`Package`).
"""

from __future__ import annotations

import shutil
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import torch

from .. import package_cache
from .._progress import say


class Package(NamedTuple):
    """An ``"aoti"`` step ready to run: ``run(args)`` calls the compiled step on its argument list."""

    run: Callable[[list[torch.Tensor]], object]
    path: Path
    """The ``.pt2`` package (``package_path`` where one was given, else the cache entry or a temporary file)."""
    cached: bool
    """Whether it came from the on-disk cache."""
    symbolic: bool
    """Whether it takes any number of runs (exported with a symbolic first dimension)."""


def load(package: Path) -> Callable[[list[torch.Tensor]], object]:
    """The compiled call of an AOTInductor package: its C++ loader's ``run`` (what ``deploy/`` calls from
    C++; ``torch._inductor.aoti_load_package`` wraps the same loader after a CPU check that compiles
    probe programs, a second per load, which the package cache's key makes redundant). Called as ``boxed_run``
    on a copy of the argument list (the loader takes the list's references instead of copying each tensor
    handle: ~1 us less per call than ``run`` on the 7-DOF step, the same outputs and in-place updates)."""
    boxed = torch._C._aoti.AOTIModelPackageLoader(str(package), "model", False, 1, -1).boxed_run
    return lambda args: boxed(list(args))


CONFIGS: dict = {"post_grad_fusion_options": {"decompose_mm_pass": {}}, "memory_planning": True}
"""Inductor options of an ``"aoti"`` build when none are given: single-row matrix products decomposed into
the fused loops (no GEMM calls through the ATen dispatcher) and the intermediates planned into one pooled
buffer (without it the wrapper allocates each intermediate tensor on every call: 32 allocations in the
plain 7-DOF step, 47 in the safe one). Measured on the 7-DOF step (benchmarks/step.py ``guard_cost``,
this project's loaded 2-core machine): safe step 77.4 -> 57.3 us, plain 60.8 -> 48.6 us with the pooled
buffer alone; the C++ loop's p50 12.1 -> 9.6 us with both (README, "Deployment")."""


def export(step: torch.nn.Module, args: Sequence[torch.Tensor], forms: Sequence[bool]
           ) -> tuple[torch.export.ExportedProgram, bool]:
    """``torch.export`` of ``step`` on copies of ``args``, with a symbolic number of runs if ``forms``
    starts with True and the step allows it (a configuration whose math reads the batch size, e.g. a
    ``torch.cat`` under vmap, pins it: then for this number); returns the program and whether it is
    symbolic."""
    example = tuple(a.clone() for a in args)
    if forms[0]:
        runs = torch.export.Dim("runs", min=1, max=1 << 20)
        try:
            return torch.export.export(step, example, dynamic_shapes=tuple({0: runs} for _ in args), strict=False), True
        except torch._dynamo.exc.UserError:  # the batch size was pinned
            pass
    return torch.export.export(step, example, strict=False), False


def agrees(step: Callable[..., object], run: Callable[[list[torch.Tensor]], object], args: Sequence[torch.Tensor]) -> bool:
    """Whether the compiled ``run`` computes what the eager ``step`` computes from ``args`` (on copies;
    floating point to ``rtol`` 1e-7, or 1e-3 below float64)."""
    mine, ref = [a.clone() for a in args], [a.clone() for a in args]
    try:
        run(mine)
    except Exception:  # a package for other shapes or devices
        return False
    with torch.no_grad():
        step(*ref)
    for a, b in zip(mine, ref, strict=True):
        if a.is_floating_point():
            tol = 1e-7 if a.dtype == torch.float64 else 1e-3
            if not torch.allclose(a, b, rtol=tol, atol=tol, equal_nan=True):
                return False
        elif not torch.equal(a, b):
            return False
    return True


def keys(config: tuple, inputs: list[torch.Tensor], args: list[torch.Tensor], inductor_configs: dict,
         per_run: bool, cache: bool) -> dict[bool, str | None]:
    """The cache keys of the step's package forms, the symbolic number of runs first (the per-run step), then the
    fixed one: ``{symbolic: key}`` (:func:`pcmp_torch.package_cache.key`; ``None`` without the cache or for a
    configuration that cannot be pickled)."""
    forms = [True, False] if per_run else [False]
    return {d: package_cache.key(config, inputs, args, inductor_configs, d) if cache else None for d in forms}


def from_cache(step: Callable[..., object], args: list[torch.Tensor], keys: dict[bool, str | None],
               package_path: str | Path | None) -> Package | None:
    """The cached package of one of ``keys`` that :func:`agrees` with the eager ``step`` (copied to
    ``package_path`` when one is given), or ``None``; an entry that disagrees is reported (``RuntimeWarning``)."""
    path = Path(package_path) if package_path else None
    for k in keys.values():
        if k is not None and package_cache.entry(k).is_file():
            run = load(package_cache.entry(k))
            if agrees(step, run, args):
                if path is not None:
                    path.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(package_cache.entry(k), path)
                return Package(run, path or package_cache.entry(k), True, k == keys.get(True))
            warnings.warn(f"the cached package {package_cache.entry(k)} does not compute this step; rebuilding it",
                          RuntimeWarning, stacklevel=4)
    return None


def compile_package(step: torch.nn.Module, args: list[torch.Tensor], keys: dict[bool, str | None],
                    package_path: str | Path | None, inductor_configs: dict) -> Package:
    """Export ``step`` on ``args``, compile it with AOTInductor, load it and store it in the cache under the key
    of the form it was exported in; each stage is reported (:func:`pcmp_torch._progress.say`). Raises
    ``RuntimeError`` where AOTInductor cannot build the step (no working C++ compiler)."""
    path = Path(package_path) if package_path else Path(tempfile.mkdtemp(prefix="pcmp_aoti_")) / "step.pt2"
    start = time.perf_counter()
    say("building the fused step's aoti package (once per configuration; export, then Inductor's C++ code "
        "and its compile, 10-20 s on 2 cores) ...")
    try:
        ep, dynamic = export(step, args, list(keys))
        exported = time.perf_counter()
        say(f"  exported in {exported - start:.1f} s; generating and compiling C++ ...")
        options = dict(inductor_configs)  # (Inductor adds its own entries to the dict it is given)
        package = Path(torch._inductor.aoti_compile_and_package(ep, package_path=str(path), inductor_configs=options))
        run = load(package)
    except Exception as exc:  # compiler missing or failing: say which back ends need none
        raise RuntimeError(f"backend 'aoti': AOTInductor could not build the step ({type(exc).__name__}: {exc}); "
                           "it needs a working C++ compiler; backend='eager' needs none") from exc
    where = ""
    if keys[dynamic] is not None:
        where = f", cached as {package_cache.store(keys[dynamic], package)}"
    say(f"  built in {time.perf_counter() - start:.1f} s{where}")
    return Package(run, package, False, dynamic)
