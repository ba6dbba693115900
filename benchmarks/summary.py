"""Markdown tables (as in the README's Performance section) from the benchmarks' JSON outputs.

    .venv-bench/bin/python benchmarks/summary.py [--dir runs]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main(argv=None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", default="runs")
    args = parser.parse_args(argv)
    d = Path(args.dir)
    lines = []
    step = json.loads((d / "bench_step.json").read_text())
    for name, s in step["seconds_per_step"].items():
        lines.append(f"| {name} | {s * 1e6:.1f} | {step['ratios_to_mp_euler'][name]:.2f} |")
    lines.append("")
    batch = json.loads((d / "bench_batch.json").read_text())
    for key, by_batch in batch["dof_steps_per_s"].items():
        lines.append(f"| {key} | " + " | ".join(f"{by_batch[b] / 1e6:.2f}" for b in ("1", "64", "4096") if b in by_batch) + " |")
    lines.append("")
    learn = json.loads((d / "bench_learn.json").read_text())
    for backend, r in learn["backends"].items():
        lines.append(f"| {backend} | {r['sim_s_per_wall_s']:.1f} | {r['us_per_step']:.0f} | {r['library_us']:.0f} us | "
                     f"{r['plant_us']:.0f} us | {r['loop_us']:.0f} us |")
    text = "\n".join(lines)
    print(text)
    return text


if __name__ == "__main__":
    main()
