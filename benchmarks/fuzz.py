"""Fault fuzzing of every default safe path, 1e5 control periods each (README "Deployment", docs/deployment.md).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/fuzz.py [--steps 100000] [--out docs/bench_fuzz.json]

The LWR-4 swinging task at 1 Hz with FEL (the paper's configuration; the last rows: the recommended preset, MemoryFEL),
the measurement of every step corrupted by
``pcmp_torch.faults.schedule(steps, 7, seed=0)`` (NaN, inf and 1e6 entries, stuck sensors, missing inputs,
late states), through ``pcmp_torch.experiments.fuzz.run`` on: the AOTInductor-compiled fused step with the
robot's limits and with no limits given (the input guard), and the runners' step (``StepController.for_task``,
every default) on the reference and the eager back end; then the C++ loop (``deploy --faults 0``, the exported
safe step) against the same loop in Python. ~10 CPU-minutes.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

from _common import setup, write

from pcmp_torch import faults, presets
from pcmp_torch.deploy import deploy
from pcmp_torch.experiments import fuzz
from pcmp_torch.tasks import swing_task

PATHS = (("fused-robot", "aoti", "paper"), ("fused-default", "aoti", "paper"), ("controller", "reference", "paper"),
         ("controller", "eager", "paper"), ("fused-robot", "aoti", "recommended"), ("controller", "eager", "recommended"))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--out", default="docs/bench_fuzz.json")
    args = parser.parse_args(argv)
    setup()
    result: dict = {"steps": args.steps, "paths": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for path, backend, preset in PATHS:
            tic = time.perf_counter()
            r = fuzz.run(args.steps, path, backend, package_path=Path(tmp) / f"{path}-{preset}.pt2", preset=preset)
            r["wall_s"] = time.perf_counter() - tic
            result["paths"][f"{path}, {backend}" + ("" if preset == "paper" else f", {preset}")] = r
            print(path, backend, r["events"], f"{r['non_finite_torques']} non-finite torques, {r['wall_s']:.0f} s")
        task = swing_task()
        skill_path = Path(tmp) / "skill.pt"
        presets.make_skill(task, 2 * math.pi, freq_basis=presets.PAPER["freq_basis"]).save(skill_path, robot=task.robot)
        schedule = faults.schedule(args.steps, task.n, seed=0)
        r = deploy("lwr4", skill_path, 1.0, args.steps, Path(tmp) / "deploy", faults=schedule,
                   learner=presets.PAPER["learner"], rate=presets.PAPER["rate"])
        r["injected"] = {name: int((schedule[:, 0] == c).sum()) for c, name in enumerate(faults.FAULTS) if c}
        result["cpp"] = r
        print("C++", r["events"], f"p50 {r['p50_us']:.1f} us, p99 {r['p99_us']:.1f} us")
    write(args.out, result)
    print(fuzz.table(result))
    return result


if __name__ == "__main__":
    main()
