"""C++ deployment latency: 1e5 control periods of the exported safe P-CMP step in C++ against MuJoCo.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/deploy.py [--preset recommended|paper] [--steps 100000] [--out runs/deploy]

Learns a skill on the LWR-4 first (``learn``'s task at 1 Hz, 6 periods, the preset's configuration: by default
the recommended poly P-TP with MemoryFEL on ``tau_b``, or the paper's Gaussian P-TP with FEL), saves it with
``PCMP.save``, then runs ``python -m pcmp_torch deploy`` on it (the deployed step learning with the same
learner) and checks the targets: C++ step
p50 <= 10 us, p99 <= 25 us, max |q_cpp - q_python| <= 1e-9 rad (stretch: p50 <= 5 us).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import torch
from _common import machine

from pcmp_torch.deploy import deploy
from pcmp_torch.experiments import learning
from pcmp_torch.presets import PRESETS
from pcmp_torch.tasks import swing_task


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--out", default="runs/deploy")
    parser.add_argument("--preset", choices=("recommended", "paper"), default="recommended")
    args = parser.parse_args(argv)
    preset = PRESETS[args.preset]
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    task = swing_task()
    skill = learning.make_skill(task, 2 * math.pi, freq_basis=preset["freq_basis"])
    learning.run(task, skill, [1.0], periods=6, learner=preset["learner"], signal=preset["signal"])
    skill.save(out / "skill.pt", robot=task.robot, dt=1e-3, compensation=task.compensation,
               config={**preset, "periods": 6})
    r = deploy("lwr4", out / "skill.pt", 1.0, args.steps, out, build_dir=out / "build", learner=preset["learner"])
    r["preset"] = args.preset
    r["targets"] = {"p50_us <= 10": r["p50_us"] <= 10, "p99_us <= 25": r["p99_us"] <= 25,
                    "max_abs_q_diff <= 1e-9": r["max_abs_q_diff"] <= 1e-9, "stretch p50_us <= 5": r["p50_us"] <= 5}
    r["machine"] = machine()
    (out / "latency.json").write_text(json.dumps(r, indent=2))
    print(json.dumps(r, indent=2))
    return r


if __name__ == "__main__":
    main()
