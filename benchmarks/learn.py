"""The LWR-4 on-line learning run (swing at 1 Hz, learning on, MuJoCo plant with "full" own-model
compensation): simulated seconds per wall-clock second for each Runner back end, measured side by side,
and where the time goes (plant / library / loop overhead).

    bash benchmarks/setup && .venv-bench/bin/python benchmarks/learn.py [--seconds 20] [--preset paper|recommended]
        [--out runs/bench_learn.json]

``--preset``: the learning configuration (:data:`pcmp_torch.presets.PRESETS`): ``paper`` (default; Gaussian
P-TP, FEL iota 10: the table of docs/performance.md) or ``recommended`` (poly P-TP, MemoryFEL on ``tau_b``).
"""

from __future__ import annotations

import argparse
import math
import time

from _common import setup, write


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per back end")
    parser.add_argument("--backends", nargs="+", default=["reference", "eager", "compile", "aoti"])
    parser.add_argument("--out", default="runs/bench_learn.json")
    parser.add_argument("--preset", choices=("paper", "recommended"), default="paper")
    args = parser.parse_args(argv)
    setup()
    from pcmp_torch.presets import PRESETS, make_skill
    from pcmp_torch.runtime import Runner, Timings
    from pcmp_torch.tasks import swing_task

    task = swing_task()
    preset = PRESETS[args.preset]
    res: dict[str, dict] = {}
    sse: dict[str, list[float]] = {}
    for backend in args.backends:
        runner = Runner(task, make_skill(task, 2 * math.pi, freq_basis=preset["freq_basis"]), backend=backend,
                        learner=preset["learner"], signal=preset["signal"])
        tic = time.perf_counter()
        runner.execute(1.0, periods=1, learn=False)  # includes compiling the step
        first = time.perf_counter() - tic
        tic = time.perf_counter()
        recs = runner.execute(1.0, seconds=args.seconds, reset=False)
        wall = time.perf_counter() - tic
        sse[backend] = [r["sse"] for r in recs]
        # where the time goes: a second, timed stretch (timing adds ~1 us per part and step)
        timings = Timings()
        prof_s = min(5.0, args.seconds)
        tic = time.perf_counter()
        runner.execute(1.0, seconds=prof_s, reset=False, timings=timings)
        prof_wall = time.perf_counter() - tic
        steps = round(prof_s / runner.dt)
        us = timings.per_call_us()
        split = {"library_us": us["control"], "plant_us": us["plant"]}
        split["loop_us"] = prof_wall / steps * 1e6 - split["library_us"] - split["plant_us"]
        res[backend] = {"sim_s_per_wall_s": args.seconds / wall, "us_per_step": wall / round(args.seconds / runner.dt) * 1e6,
                        "first_period_wall_s": first, **split}
        r = res[backend]
        print(f"{backend:9s} {r['sim_s_per_wall_s']:6.2f}x real time  {r['us_per_step']:6.1f} us/step  "
              f"(library {r['library_us']:.1f}, plant {r['plant_us']:.1f}, loop {r['loop_us']:.1f} us; "
              f"first period incl. compile {first:.1f} s)", flush=True)
    ref = sse[args.backends[0]]
    for b in args.backends[1:]:
        d = max(abs(x - y) / max(abs(y), 1e-300) for x, y in zip(sse[b], ref, strict=True))
        res[b]["max_rel_sse_diff_to_" + args.backends[0]] = d
        print(f"{b}: per-period SSE equals {args.backends[0]}'s to {d:.1e} (relative)")
    best = max(res, key=lambda b: res[b]["sim_s_per_wall_s"])
    print(f"fastest: {best}, {res[best]['sim_s_per_wall_s']:.1f}x real time (target >= 20x)")
    write(args.out, {"seconds": args.seconds, "preset": args.preset, "config": preset, "backends": res})
    return res


if __name__ == "__main__":
    main()
