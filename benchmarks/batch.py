"""Batched throughput: DOF-steps per second of the full 7-DOF P-CMP control step with FEL (one shared
P-TP, updates averaged over the batch) at batch 1, 64 and 4096, in every execution path, one run.

    bash benchmarks/setup && .venv-bench/bin/python benchmarks/batch.py [--out runs/bench_batch.json]
"""

from __future__ import annotations

import argparse

import torch
from _common import DT, N_DOF, per_call, reference_step, setup, system, write


def measure(batch: int, path: str, calls: int, dtype: torch.dtype) -> float:
    """Seconds per batched step."""
    from pcmp_torch.fast import FusedStep
    from pcmp_torch.learn import FEL

    skill, ctrl, fel = system()
    skill, ctrl = skill.to(dtype), ctrl.to(dtype)
    fel = FEL(skill.ptp, rate=fel.rate)
    gen = torch.Generator().manual_seed(batch)
    state = skill.initial_state((batch,), phase=2 * torch.pi * torch.rand(batch, generator=gen), coef=0.1)
    q = 0.01 * torch.randn(batch, N_DOF, generator=gen, dtype=dtype)
    qd = torch.zeros(batch, N_DOF, dtype=dtype)
    u = torch.cos(state.osc.phase)
    if path == "reference":
        return per_call(reference_step(skill, ctrl, fel, state, u, q, qd), calls)
    fs = FusedStep(skill, ctrl, DT, fel, backend=path)
    fs.reset(state)
    fs.meas[:, fs.layout.u], fs.meas[:, fs.layout.q] = u, q
    return per_call(fs.run, calls)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64, 4096])
    parser.add_argument("--paths", nargs="+", default=["reference", "eager", "compile", "aoti"])
    parser.add_argument("--out", default="runs/bench_batch.json")
    args = parser.parse_args(argv)
    setup()
    from pcmp_torch.fast import keep_freed_memory

    res: dict[str, dict[str, float]] = {}
    print(f"{'runtime':8s} {'dtype':8s} {'path':10s} {'batch':>6s} {'us/step':>10s} {'M DOF-steps/s':>14s}")
    # first with the process as it starts, then tuned: glibc keeps freed blocks (no page faults for
    # the large intermediates) and denormals are flushed (float32 kernels underflow in exp)
    for runtime, dtypes in (("default", ["float64"]), ("tuned", ["float64", "float32"])):
        if runtime == "tuned":
            keep_freed_memory()
            torch.set_flush_denormal(True)
        for dtype in dtypes:
            for batch in args.batches:
                for path in args.paths:
                    calls = max(10, min(2000, 200_000 // batch))
                    s = measure(batch, path, calls, getattr(torch, dtype))
                    rate = batch * N_DOF / s
                    res.setdefault(f"{runtime} {dtype} {path}", {})[str(batch)] = rate
                    print(f"{runtime:8s} {dtype:8s} {path:10s} {batch:6d} {s * 1e6:10.1f} {rate / 1e6:14.3f}", flush=True)
    best_key, best = max(((k, max(v.values())) for k, v in res.items()), key=lambda kv: kv[1])
    print(f"best: {best / 1e6:.2f} M DOF-steps/s ({best_key}; target >= 10 M on one core)")
    for key in res:
        if key.endswith(" eager") and key.replace("eager", "compile") in res:
            e, c = res[key], res[key.replace("eager", "compile")]
            print(f"{key[:-6]}: compiled / eager = " + ", ".join(f"batch {b} {c[b] / e[b]:.2f}x" for b in e))
    write(args.out, {"dof_steps_per_s": res, "best": best, "best_path": best_key})
    return res


if __name__ == "__main__":
    main()
