"""Sweep throughput: simulated robot-seconds per wall second of batched learning runs on the LWR-4.

1. A sweep of 32 runs (8 frequencies 0.5-1.0 Hz x 4 rates of the LWR-4's default learner, the recommended
   preset's MemoryFEL, 12 periods each, the first 2 without learning: ``pcmp_torch.runtime.sweep.sweep``,
   engine local), wall time from the call (skills fitted,
   plant built, step compiled or loaded: start-up included), once per fused back end; target >= 100
   robot-s per wall second. ``aoti`` twice: ``cold`` with an empty package cache (the step is built, as
   on a machine's first sweep; :mod:`pcmp_torch.package_cache`) and ``warm`` (the package of the cold
   run is loaded, as in every later sweep of this configuration). Inductor's own cache is an empty
   directory too, so ``compile`` compiles as on a machine's first run.
2. Scaling: B = 1, 8, 32, 128 runs at 1 Hz with ``--scaling-backend`` (default aoti, the cheapest per
   step: benchmarks/batch.py), each ``--seconds`` simulated seconds per run after a one-period warm-up
   (compile excluded here, reported apart): robot-s per wall s (all runs) and per run (the real-time
   factor of each run), side by side in this run.

    bash .ci/setup && OMP_NUM_THREADS=1 .venv/bin/python benchmarks/sweep.py [--out docs/sweep_scaling.json]
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time

import torch
from _common import setup, write

RATES = [2.5, 5.0, 10.0, 20.0]
"""The sweep's four rates: gains of the LWR-4's default learner (the recommended preset's MemoryFEL, its gain per
period) as a user's ``sweep --rate`` gives them."""


def sweep_32(backend: str, periods: int, cache: str = "") -> dict:
    """Part 1 with one back end: wall time including start-up, simulated robot-seconds."""
    from pcmp_torch.runtime.sweep import sweep

    freqs = [0.5 + 0.5 * i / 7 for i in range(8)]
    tic = time.perf_counter()
    res = sweep("lwr4", freqs, RATES, periods, backend=backend)
    wall = time.perf_counter() - tic
    stepped = len(res["runs"]) * max(r["sim_s"] for r in res["runs"])  # every run is stepped until the longest ends
    return {"backend": backend, "cache": cache, "runs": len(res["runs"]), "learner": res["learner"],
            "wall_s": wall, "sim_s": res["sim_s"],
            "stepped_s": stepped, "robot_s_per_wall_s": res["sim_s"] / wall,
            "median_sse_ratio": sorted(r["sse_ratio"] for r in res["runs"])[16]}


def scaling(batch: int, backend: str, seconds: int, nthread: int) -> dict:
    """Part 2 for one batch size."""
    from pcmp_torch.presets import for_task, make_skill
    from pcmp_torch.runtime.batched import BatchedRunner
    from pcmp_torch.tasks import TASKS

    task = TASKS["lwr4"]()
    tic = time.perf_counter()
    skills = [make_skill(task, 2 * math.pi, freq_basis="poly") for _ in range(batch)]
    runner = BatchedRunner(task, skills, rates=[2.5 * (1 + i % 8) for i in range(batch)], backend=backend, nthread=nthread)
    runner.execute(1.0, periods=1)  # compiles the step (compile; aoti: built once per batch size, then cached)
    start = time.perf_counter() - tic
    tic = time.perf_counter()
    runner.execute(1.0, periods=seconds, baseline_periods=1)
    wall = time.perf_counter() - tic
    return {"batch": batch, "learner": for_task(task)["learner"], "start_s": start, "wall_s": wall,
            "robot_s_per_wall_s": batch * seconds / wall,
            "per_run_real_time": seconds / wall, "us_per_step": wall / (1000 * seconds) * 1e6}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backends", nargs="+", default=["eager", "compile", "aoti"])
    parser.add_argument("--periods", type=int, default=12)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 8, 32, 128])
    parser.add_argument("--seconds", type=int, default=4)
    parser.add_argument("--nthread", type=int, default=1, help="threads of the MuJoCo batch")
    parser.add_argument("--scaling-backend", default="aoti")
    parser.add_argument("--out", default="runs/sweep_scaling.json")
    args = parser.parse_args(argv)
    setup()
    load = [os.getloadavg()[0]]  # the machine is shared: its load beside the figures
    os.environ["PCMP_TORCH_CACHE"] = tempfile.mkdtemp(prefix="pcmp_bench_cache_")  # empty: the first aoti sweep builds
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = tempfile.mkdtemp(prefix="pcmp_bench_inductor_")  # compile cold too
    part1 = []
    for backend, cache in [(b, c) for b in args.backends for c in (("cold", "warm") if b == "aoti" else ("",))]:
        r = sweep_32(backend, args.periods, cache)
        part1.append(r)
        name = f"{backend} {cache}".strip()
        print(f"sweep of {r['runs']} runs, {name:10s}: {r['sim_s']:.0f} robot-s in {r['wall_s']:.1f} s wall "
              f"(start-up included) = {r['robot_s_per_wall_s']:.1f} robot-s per wall s (target >= 100)", flush=True)
    top = max(part1, key=lambda r: r["robot_s_per_wall_s"])
    best = top["backend"]
    print(f"fastest back end including start-up: {best} {top['cache']}".rstrip())
    part2 = []
    print(f"scaling with back end {args.scaling_backend}")
    print(f"{'B':>4} {'start [s]':>9} {'us/step':>9} {'robot-s/wall-s':>15} {'per run (x real time)':>22}")
    for b in args.batches:
        r = scaling(b, args.scaling_backend, args.seconds, args.nthread)
        part2.append(r)
        print(f"{b:>4d} {r['start_s']:>9.1f} {r['us_per_step']:>9.0f} {r['robot_s_per_wall_s']:>15.1f} "
              f"{r['per_run_real_time']:>22.2f}", flush=True)
    load.append(os.getloadavg()[0])
    result = {"load_average_1min": load, "sweep_32": part1, "best_backend": best, "scaling_backend": args.scaling_backend,
              "scaling": part2, "seconds_per_run": args.seconds,
              "nthread": args.nthread, "mujoco_threads_note": "MuJoCo batch threads; torch on one thread"}
    write(args.out, result)
    return result


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
