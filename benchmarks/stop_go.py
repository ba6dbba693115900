"""Re-lock after a stop and go (docs/leader.md, "Stop and go"): knee leaders that walk, stand still 3-8 s and walk
on at another stride frequency, over random starts, for the P-AFO of the measured-leader experiments (kappa 4),
the per-period one (``PER_PERIOD_OSCILLATOR``), the same without its frequency-locked loop, and the library's
default (kappa 6), each as the oscillator alone; and the first two held through the stand-still by the leader's
stop rule as a ``SourceLeader`` holds them (``held``: :mod:`pcmp_torch.runtime.stop_hold`).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/stop_go.py [--n 48] [--out runs/stop_go.json]

Protocol (:func:`pcmp_torch.experiments.lock.stop_go`): per run a knee-flexion leader (random gain, offset, start
phase, 0.5 deg noise) walks 30 s at ``f_1``, stands still a time uniform on 3-8 s, walks 40 periods at ``f_2``
(``f_1, f_2`` uniform on 0.7-1.3 Hz); the oscillator starts unsynchronised (``Omega(0)`` within 30 %). Re-locked =
within 2 % of ``f_2`` for good, in periods after the restart; the phase offset averaged over 5 periods before the
stop and at the end. One batch, explicit Euler at 1 ms.
"""

from __future__ import annotations

import argparse
import time

from _common import setup, write

import pcmp_torch as pc
from pcmp_torch.experiments.lock import stop_go
from pcmp_torch.experiments.swing import LEADER_OSCILLATOR
from pcmp_torch.oscillator import PER_PERIOD_OSCILLATOR

CONFIGS = {"leader (kappa 4)": (LEADER_OSCILLATOR, False), "per period": (PER_PERIOD_OSCILLATOR, False),
           "per period, no FLL": ({**PER_PERIOD_OSCILLATOR, "fll_gain": 0.0}, False), "default (kappa 6)": ({}, False),
           "per period, held": (PER_PERIOD_OSCILLATOR, True), "leader (kappa 4), held": (LEADER_OSCILLATOR, True)}
"""name -> (oscillator settings, whether the leader's stop rule holds the oscillator through the stand-still)."""


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=48, help="random runs per oscillator")
    parser.add_argument("--out", default="runs/stop_go.json")
    args = parser.parse_args(argv)
    setup()
    out = {}
    for name, (cfg, hold) in CONFIGS.items():
        tic = time.perf_counter()
        osc = pc.PAFO(**cfg)
        r = stop_go(osc, n=args.n, hold=hold)
        r["config"], r["wall_s"] = osc.extra_repr(), time.perf_counter() - tic
        out[name] = r
        print(f"{name}: re-locked median {r['median_periods']:.1f} periods, max {r['max_periods']:.1f}, within 5 / 8 "
              f"periods {r['within_5']:.3f} / {r['within_8']:.3f}; offset spread before {r['offset_spread_before']:.4f} "
              f"rad, at the end {r['offset_spread_after']:.4f} rad ({r['wall_s']:.0f} s)", flush=True)
    write(args.out, out)
    return out


if __name__ == "__main__":
    main()
