"""Re-lock after a step of the leader's pace (docs/leader.md, "Changes of pace"): the per-period P-AFO
(``PER_PERIOD_OSCILLATOR``) with and without its frequency-locked loop, knee / elbow / dominant-2nd-harmonic leaders
at 0.3 Hz whose pace steps by 0.5x-2x.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/pace_step.py [--n 4] [--out runs/pace_step.json]

Protocol (:func:`pcmp_torch.experiments.lock.pace_step`): per shape, ratio and seed a leader (random gain, offset,
start phase, 0.5 deg noise) at 0.3 Hz for 20 periods, then at the new pace for 30 periods (of the new pace); the
oscillator starts at 0.3 Hz. Re-locked = within 2 % of the new frequency for good, in periods after the step. One
batch per oscillator, explicit Euler at 1 ms.
"""

from __future__ import annotations

import argparse
import time

from _common import setup, write

import pcmp_torch as pc
from pcmp_torch.experiments.lock import pace_step
from pcmp_torch.oscillator import PER_PERIOD_OSCILLATOR

CONFIGS = {"per period": PER_PERIOD_OSCILLATOR, "per period, no FLL": {**PER_PERIOD_OSCILLATOR, "fll_gain": 0.0}}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=4, help="random leaders per shape and ratio")
    parser.add_argument("--out", default="runs/pace_step.json")
    args = parser.parse_args(argv)
    setup()
    out = {}
    for name, cfg in CONFIGS.items():
        tic = time.perf_counter()
        osc = pc.PAFO(**cfg).double()
        r = pace_step(osc, n=args.n)
        r["config"], r["wall_s"] = osc.extra_repr(), time.perf_counter() - tic
        out[name] = r
        worst = {s: max(v["max"] for v in by.values()) for s, by in r["by_shape"].items()}
        print(f"{name}: re-locked median {r['median_periods']:.1f} periods, max {r['max_periods']:.1f} (worst per shape "
              f"{worst}; {r['locked_at_step']} of {r['runs']} locked at the step; {r['wall_s']:.0f} s)", flush=True)
    write(args.out, out)
    return out


if __name__ == "__main__":
    main()
