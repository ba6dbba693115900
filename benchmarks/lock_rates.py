"""Oscillator lock rates over input amplitudes 0.1-10 and random initial conditions, on a cosine, a signal
with weak harmonics, inputs whose 2nd harmonic is 2.5 times the fundamental and the knee flexion profile
(1 % noise): the default P-AFO (kappa 6, harmonic-lock detector, two-stage input normalisation, Omega >= 0.2 Hz)
beside it with kappa 8, without the detector (kappa 6 and 20), the paper-faithful one, and the rates per period
(``PER_PERIOD_OSCILLATOR``, with and without its frequency-locked loop).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/lock_rates.py [--n 20] [--seconds 100] [--out runs/lock_rates.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

import pcmp_torch as pc
from pcmp_torch.experiments.lock import lock_rates
from pcmp_torch.oscillator import PAPER_OSCILLATOR, PER_PERIOD_OSCILLATOR

CONFIGS = {
    "default": {},
    "kappa8": {"kappa": 8.0},
    "no_detector": {"subharmonic": False},
    "kappa20_no_detector": {"kappa": 20.0, "subharmonic": False},
    "paper": {**PAPER_OSCILLATOR, "omega_min": None},
    "per_period": PER_PERIOD_OSCILLATOR,
    "per_period_no_fll": {**PER_PERIOD_OSCILLATOR, "fll_gain": 0.0},
}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20, help="initial conditions per amplitude and input")
    parser.add_argument("--seconds", type=float, default=100.0)
    parser.add_argument("--configs", nargs="*", default=list(CONFIGS))
    parser.add_argument("--out", default="runs/lock_rates.json")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    out = {}
    for name in args.configs:
        tic = time.perf_counter()
        osc = pc.PAFO(**CONFIGS[name]).double()
        out[name] = lock_rates(osc, n=args.n, seconds=args.seconds)
        out[name]["config"] = osc.extra_repr()
        out[name]["wall_s"] = time.perf_counter() - tic
        print(name, json.dumps(out[name]["by_signal"]), json.dumps(out[name]["rates"]), flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
