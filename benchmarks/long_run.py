"""1,000,000 control steps (about 17 minutes of operation at 1 kHz) of P-AFO + P-DMP + on-line RLS + the P-TP's
learner (``--preset``: default the task's, recommended; ``paper``: FEL on the Gaussian P-TP).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/long_run.py [--seconds 1000] [--backend aoti] [--preset paper]
        [--out runs/long_run.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from tqdm import tqdm

from pcmp_torch.experiments import long_run


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1000.0)
    parser.add_argument("--backend", default="reference", choices=["reference", "eager", "compile", "aoti"])
    parser.add_argument("--preset", default=None, choices=["recommended", "model-based", "paper", "swept"])
    parser.add_argument("--out", default="runs/long_run.json")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    tic = time.perf_counter()
    with tqdm(total=int(args.seconds), unit="period") as bar:
        stats = long_run.run(args.seconds, progress=bar.update, backend=args.backend, preset=args.preset)
    stats["backend"] = args.backend
    stats["wall_s"] = time.perf_counter() - tic
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(stats, indent=2))
    print(json.dumps(stats, indent=2))
    return stats


if __name__ == "__main__":
    main()
