"""Cost of the safe step's guard: the default fused step (input guard), with the LWR-4's limits and the plain
``unsafe=True`` step, side by side in interleaved rounds (docs/performance.md, "The guard's cost").

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/guard.py [--rounds 21] [--out docs/bench_guard.json]

The benchmarked 7-DOF step of ``_common.system`` (FEL on), one call at a time through ``FusedStep.run``; each
round runs each variant in turn for ``SECONDS`` of its back end, so that a change of the machine's load hits all three
alike, and the median over the rounds is reported with its ratio to the plain step.
"""

from __future__ import annotations

import argparse

from _common import interleaved, setup, write
from step import fused_steps

SECONDS = {"aoti": 0.06, "eager": 0.25}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=21)
    parser.add_argument("--out", default="docs/bench_guard.json")
    args = parser.parse_args(argv)
    setup()
    result = {}
    for backend, seconds in SECONDS.items():
        times = interleaved(fused_steps(backend), seconds, args.rounds)
        plain = next(v for k, v in times.items() if k.endswith("unsafe"))
        result[backend] = {"seconds_per_round": seconds, "rounds": args.rounds,
                           "us_per_step": {k: v * 1e6 for k, v in times.items()},
                           "ratio_to_unsafe": {k: v / plain for k, v in times.items()}}
        for k, v in times.items():
            print(f"{k:48s} {v * 1e6:8.2f} us  {v / plain:5.2f}x")
    write(args.out, result)
    return result


if __name__ == "__main__":
    main()
