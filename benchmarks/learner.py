"""The recommended preset's fused step beside the paper's: one LWR-4 control step at batch 1 through
``FusedStep.run`` (aoti, the robot's limits), with the recommended configuration (``"poly"`` P-TP 25 x 3,
MemoryFEL, its 3 x 3 covariance in the packed state) and the paper's (Gaussian P-TP 25 x 6, FEL iota 10),
side by side in interleaved rounds (docs/performance.md, "The recommended learner's cost").

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/learner.py [--rounds 21] [--out docs/bench_learner.json]

Each round times ``calls`` calls of each configuration in turn (so that a change of the machine's load hits both
alike); the median over the rounds is reported, with the ratio recommended / paper (target <= 1.5).
"""

from __future__ import annotations

import argparse
import math
import statistics

import torch
from _common import DT, per_call, setup, write

from pcmp_torch import CompliantController
from pcmp_torch.fast import FusedStep
from pcmp_torch.presets import PAPER, RECOMMENDED, make_skill
from pcmp_torch.runtime import Demonstration, make_learner
from pcmp_torch.tasks import swing_task

CONFIGS = {"recommended": RECOMMENDED, "paper": PAPER}


def steps(backend: str = "aoti") -> dict[str, FusedStep]:
    """The two configurations' safe fused steps on the LWR-4 swing at 1 Hz, reset on the task path, learning on."""
    task = swing_task()
    out = {}
    for name, preset in CONFIGS.items():
        skill = make_skill(task, 2 * math.pi, freq_basis=preset["freq_basis"])
        fs = FusedStep(skill, CompliantController(task.kp, task.kd()).double(), DT,
                       make_learner(skill.ptp, preset["learner"]), backend=backend, robot=task.robot)
        state, q0, qd0 = Demonstration.from_task(task).start(skill, 0.0, 2 * math.pi)
        fs.reset(state)
        lay = fs.layout
        fs.meas[lay.u], fs.meas[lay.q], fs.meas[lay.qd] = 1.0, q0 + 0.01, qd0
        out[name] = fs
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=21)
    parser.add_argument("--calls", type=int, default=3000)
    parser.add_argument("--out", default="docs/bench_learner.json")
    args = parser.parse_args(argv)
    setup()
    torch.set_num_threads(1)
    fused = steps()
    times: dict[str, list[float]] = {k: [] for k in fused}
    for _ in range(args.rounds):
        for k, fs in fused.items():
            times[k].append(per_call(fs.run, args.calls, repeats=1))
    us = {k: statistics.median(v) * 1e6 for k, v in times.items()}
    ratio = us["recommended"] / us["paper"]
    for k, v in us.items():
        print(f"{k:12s} {v:8.2f} us per step")
    print(f"recommended / paper = {ratio:.2f} (target <= 1.5)")
    result = {"us_per_step": us, "ratio": ratio, "target_met": ratio <= 1.5, "rounds": args.rounds, "calls": args.calls,
              "configs": CONFIGS}
    write(args.out, result)
    return result


if __name__ == "__main__":
    main()
