"""The baseline a control engineer would pick: iterative learning control (``learn.ILC``, a phase-indexed
table learned between periods with a phase lead and a zero-phase Q filter) beside the recommended P-CMP
(poly P-TP, MemoryFEL on ``tau_b``) on the LWR-4 swing, on two schedules of
``pcmp_torch.experiments.compare.compare_task``:

1. a fixed frequency, 1 Hz, 12 periods (ILC's home ground: one period length, repeated);
2. 0.5 and 1 Hz alternating, 12 periods each (a frequency change every period);

each followed by the frozen skill at every training frequency and at the unseen 0.75 Hz. SSE per period as a
ratio to no feed-forward at that frequency (docs/learning.md, "The ILC baseline"; ~5 CPU-minutes).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/ilc.py [--out docs/bench_ilc.json]
"""

from __future__ import annotations

import argparse

from _common import setup, write

from pcmp_torch.experiments.compare import compare_task
from pcmp_torch.tasks import swing_task

SCHEDULES = {"fixed 1 Hz": ((1.0,), 12), "0.5 / 1 Hz alternating": ((0.5, 1.0), 12)}
METHODS = ("ilc", "recommended")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/bench_ilc.json")
    args = parser.parse_args(argv)
    setup()
    result = {}
    for name, (freqs, iters) in SCHEDULES.items():
        res = compare_task(swing_task(), freqs, 0.75, iters, METHODS)
        result[name] = res
        for m in METHODS:
            r = res[m]
            rms = [round(s ** 0.5, 4) for _, s in r["curve"]]
            print(f"{name:24s} {m:12s} final {r['final_sse_ratio']} unseen {r['unseen_sse_ratio']:.4f} "
                  f"to 10%: {r['periods_to_target']}  RMS ratio per period {rms}", flush=True)
    write(args.out, {"schedules": result})
    return result


if __name__ == "__main__":
    main()
