"""Command-line interface: ``python -m pcmp_torch learn ...``."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path


def _learn(args: argparse.Namespace) -> int:
    import torch
    from tqdm import tqdm

    from .experiments import learning, plots
    from .experiments.tasks import TASKS

    torch.set_num_threads(1)
    task = TASKS[args.robot]()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    skill = learning.make_skill(task, 2 * math.pi * args.freq[0])
    total = len(args.freq) * args.periods
    tic = time.perf_counter()
    with tqdm(total=total, unit="period", desc=f"learning on {args.robot}", file=sys.stderr) as bar:
        log = learning.run(task, skill, args.freq, args.periods, rate=args.rate, progress=bar.update)
    wall = time.perf_counter() - tic
    print(f"{'freq [Hz]':>9} {'period':>6} {'learning':>8} {'SSE [rad^2]':>12} {'saturations':>11}")
    for r in log.periods:
        print(f"{r['freq_hz']:>9.3g} {r['period']:>6d} {str(r['learning']):>8} {r['sse']:>12.4g} {r['saturations']:>11d}")
    metrics = {"robot": args.robot, "freqs_hz": args.freq, "periods": args.periods, "wall_s": wall,
               "sim_s": log.t[-1], "per_period": log.periods, "sse_ratio": {}}
    for f in args.freq:
        rows = [r for r in log.periods if r["freq_hz"] == f]
        base = [r["sse"] for r in rows if not r["learning"]]
        if base:
            metrics["sse_ratio"][str(f)] = base[-1] / rows[-1]["sse"]
    for f, ratio in metrics["sse_ratio"].items():
        print(f"{f} Hz: SSE without learning / after learning = {ratio:.1f}x")
    print(f"simulated {log.t[-1]:.1f} s in {wall:.1f} s wall ({log.t[-1] / wall:.2f}x real time)")
    torch.save(skill.state_dict(), out / "skill.pt")
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    for path in plots.learning_plots(log, out):
        print(f"wrote {path}")
    print(f"wrote {out / 'skill.pt'} and {out / 'metrics.json'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m pcmp_torch", description="P-CMP experiments on MuJoCo robots")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("learn", help="learn a P-CMP on-line on a simulated robot")
    p.add_argument("--robot", choices=("lwr4", "panda_elbow"), default="lwr4")
    p.add_argument("--freq", type=float, nargs="+", default=[0.5, 0.75, 1.0], help="motion frequencies in Hz")
    p.add_argument("--periods", type=int, default=12, help="periods per frequency (the first 2 without learning)")
    p.add_argument("--rate", type=float, default=10.0, help="FEL learning rate iota (eq 21)")
    p.add_argument("--out", default="runs/learn", help="output directory")
    p.set_defaults(func=_learn)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "periods", 1) < 3:
        raise SystemExit("--periods: must be >= 3 (2 baseline periods, then learning)")
    if any(not (0 < f <= 5) for f in getattr(args, "freq", [1.0])):
        raise SystemExit("--freq: each frequency must be in (0, 5] Hz")
    return args.func(args)
