"""Oscillator lock rates over input amplitudes 0.1-10 and random initial conditions: the default P-AFO
(input normalisation, Omega >= 0.2 Hz) beside the paper-faithful one (neither).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/lock_rates.py [--n 100] [--seconds 100] [--out runs/lock_rates.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

import pcmp_torch as pc
from pcmp_torch.experiments.lock import lock_rates

CONFIGS = {
    "default": {},
    "paper": {"omega_min": None, "normalize": False},
}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100, help="initial conditions per amplitude and input")
    parser.add_argument("--seconds", type=float, default=100.0)
    parser.add_argument("--out", default="runs/lock_rates.json")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    out = {}
    for name, kw in CONFIGS.items():
        tic = time.perf_counter()
        osc = pc.PAFO(order=4, kappa=20.0, eta=2.0, **kw).double()
        out[name] = lock_rates(osc, n=args.n, seconds=args.seconds)
        out[name]["config"] = osc.extra_repr()
        out[name]["wall_s"] = time.perf_counter() - tic
        print(name, json.dumps(out[name]["by_signal"]), json.dumps(out[name]["rates"]), flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
