"""Lock onto the fundamental from 0.1 to 2 Hz, on inputs whose 2nd harmonic dominates (ratio 1.2-2.5): the
P-AFO with rates and time constants per period (``PER_PERIOD_OSCILLATOR``), the same without its frequency-locked
loop, and the default one (per second: eqs 2-7 as printed, kappa 6, a 5 s scale filter), all with the 0.05 Hz
frequency floor.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/lock_frequency.py [--n 40] [--periods 60] \\
        [--out runs/lock_frequency.json]

Protocol (:func:`pcmp_torch.experiments.lock.frequency_lock`): per frequency ``n`` runs with random amplitude
(0.1-10), offset, harmonic ratio and phase, 1 % noise, the input switched on in the first 2 periods, a random
start (``Omega(0)`` off by up to 30 %); locked = within 2 % of the fundamental for good within 30 periods of
the input appearing, judged over each run's first 60 periods; one batch, explicit Euler at 1 ms.
"""

from __future__ import annotations

import argparse
import math
import time

from _common import setup, write

import pcmp_torch as pc
from pcmp_torch.experiments.lock import frequency_lock
from pcmp_torch.oscillator import PER_PERIOD_OSCILLATOR

FREQS = (0.1, 0.15, 0.2, 0.3, 0.5, 0.7, 1.0, 1.4, 2.0)
CONFIGS = {
    "per_period": PER_PERIOD_OSCILLATOR,
    "per_period_no_fll": {**PER_PERIOD_OSCILLATOR, "fll_gain": 0.0},  # the same without its frequency-locked loop
    "per_second": {"omega_min": PER_PERIOD_OSCILLATOR["omega_min"]},  # the defaults, with the same floor
}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=40, help="random runs per frequency")
    parser.add_argument("--periods", type=float, default=60.0)
    parser.add_argument("--configs", nargs="*", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--out", default="runs/lock_frequency.json")
    args = parser.parse_args(argv)
    setup()
    out = {"freqs_hz": list(FREQS), "omega_min_hz": PER_PERIOD_OSCILLATOR["omega_min"] / (2 * math.pi)}
    for name in args.configs:
        tic = time.perf_counter()
        osc = pc.PAFO(**CONFIGS[name])
        r = frequency_lock(osc, FREQS, n=args.n, periods=args.periods)
        r["config"] = osc.extra_repr()
        r["wall_s"] = time.perf_counter() - tic
        out[name] = r
        rates = " ".join(f"{f}:{v['locked']:.3f}" for f, v in r["by_freq"].items())
        print(f"{name}: locked {r['locked']:.4f} of {r['runs']}, median {r['median_periods']:.1f} periods, "
              f"max {r['max_periods']:.1f}; {rates} ({r['wall_s']:.0f} s)", flush=True)
    write(args.out, out)
    return out


if __name__ == "__main__":
    main()
