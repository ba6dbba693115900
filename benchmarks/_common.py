"""Shared helpers of the benchmark scripts: one thread, warm-up, medians, machine description, JSON."""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import torch


def setup() -> None:
    """One thread (the 1 kHz loop runs on one core) and float64 by default."""
    torch.set_num_threads(1)
    torch.set_default_dtype(torch.float64)


def per_call(fn: Callable[[], object], calls: int, repeats: int = 7, warmup: int | None = None) -> float:
    """Median over ``repeats`` of the mean seconds per call of ``fn`` over ``calls`` calls."""
    for _ in range(warmup if warmup is not None else max(calls // 10, 3)):
        fn()
    times = []
    for _ in range(repeats):
        tic = time.perf_counter()
        for _ in range(calls):
            fn()
        times.append((time.perf_counter() - tic) / calls)
    return statistics.median(times)


def interleaved(fns: dict[str, Callable[[], object]], seconds: float = 0.05, rounds: int = 15) -> dict[str, float]:
    """Median seconds per call of each of ``fns``, measured side by side: ``rounds`` rounds in each of which
    every function runs in turn for about ``seconds`` (its number of calls set once from a short timing), so
    that a change of the host's load hits every entry alike."""
    calls = {}
    for name, fn in fns.items():
        for _ in range(5):
            fn()
        tic = time.perf_counter()
        for _ in range(10):
            fn()
        calls[name] = max(10, round(seconds * 10 / max(time.perf_counter() - tic, 1e-9)))
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            n = calls[name]
            tic = time.perf_counter()
            for _ in range(n):
                fn()
            times[name].append((time.perf_counter() - tic) / n)
    return {name: statistics.median(v) for name, v in times.items()}


def machine() -> dict:
    """What the numbers were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
            "python": platform.python_version()}


def write(out: str | Path, result: dict) -> None:
    """Write ``result`` (plus the machine) as JSON and print where."""
    result = {"machine": machine(), **result}
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2))
    print(f"wrote {path}")


N_DOF, N_KERNELS, N_PHASE, N_FREQ, DT = 7, 25, 25, 6, 1e-3


def system(seed: int = 0):
    """The benchmarked 7-DOF P-CMP: default P-AFO (m 4), P-DMP with 25 kernels, P-TP 25 x 6, compliant
    controller (Kp 50, Kd 5), FEL (iota 10); random non-zero weights. The P-TP has the paper's Gaussian
    frequency kernels (eq 18), which the NumPy twin of `step.py` implements."""
    import pcmp_torch as pc
    from pcmp_torch.learn import FEL

    gen = torch.Generator().manual_seed(seed)
    skill = pc.PCMP(pc.PAFO(), pc.PDMP(N_DOF, N_KERNELS), pc.PTP(N_DOF, N_PHASE, N_FREQ, freq_basis="gaussian"))
    with torch.no_grad():
        skill.dmp.weight.copy_(torch.randn(skill.dmp.weight.shape, generator=gen))
        skill.ptp.weight.copy_(torch.randn(skill.ptp.weight.shape, generator=gen))
    ctrl = pc.CompliantController(50.0, 5.0)
    return skill, ctrl, FEL(skill.ptp, rate=10.0)


GRAD_MODES = {"no_grad": torch.no_grad, "inference_mode": torch.inference_mode, "autograd on": torch.enable_grad}
"""How a Python loop may run the reference step: without autograd, in inference mode (no autograd and no
version counters), or as written with no context (the weights are Parameters: every step records a graph)."""


def reference_step(skill, ctrl, fel, state, u: torch.Tensor, q: torch.Tensor, qd: torch.Tensor, mode: str = "no_grad"):
    """The step through the modules' public API (``PCMP.step``, controller, ``FEL.step``) as a callable
    that advances its own copy of ``state`` and returns ``tau_u``; the inputs are read at each call;
    ``mode`` is one of :data:`GRAD_MODES`."""
    box = [state]
    context = GRAD_MODES[mode]

    def step() -> torch.Tensor:
        with context():
            s, h = skill.step(box[0], u, DT)
            tau_b = ctrl(h.p, h.pd, h.pdd, q, qd)
            fel.step(h.phase, h.omega, tau_b, DT, basis=h.factors)
        box[0] = s
        return tau_b + h.tau_f

    return step
