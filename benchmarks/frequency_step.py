"""A step of the leader's frequency, and what MemoryFEL's resolution trades for it: the LWR-4 swing learned at
1 Hz for 6 periods, then the leader steps to 0.75 Hz (the P-AFO adapting its frequency, learning on) for 8
more; per period the SSE, against the no-feed-forward SSE at 0.75 Hz, and the saturated joint-steps. For
each MemoryFEL resolution, also the main job's transfer (0.5, 0.75, 1 Hz x 12 periods on one P-TP, then
frozen at 0.5 and 0.65 Hz against no feed-forward). The paragraph "A step of the leader's frequency" of
docs/transfer.md comes from this file's output (~6 CPU-minutes).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/frequency_step.py [--out runs/bench_frequency_step.json]
"""

from __future__ import annotations

import argparse
import math

from _common import setup, write

from pcmp_torch.experiments.learning import frozen_sse, validate, without_feedforward
from pcmp_torch.presets import PRESETS, make_skill
from pcmp_torch.runtime import Runner
from pcmp_torch.tasks import swing_task

CASES = {"recommended": ("recommended", {}), "paper": ("paper", {}),
         "recommended, resolution 1e-3": ("recommended", {"resolution": 1e-3}),
         "recommended, resolution 1e-2": ("recommended", {"resolution": 1e-2})}
"""Row name: (preset, MemoryFEL options)."""


def _runner(task, preset: str, options: dict, f0: float, backend: str) -> Runner:
    config = PRESETS[preset]
    skill = make_skill(task, 2 * math.pi * f0, freq_basis=config["freq_basis"])
    return Runner(task, skill, config["rate"], backend=backend, learner=config["learner"], signal=config["signal"],
                  learner_options=options or None)


def step_case(preset: str, options: dict) -> dict:
    """1 Hz for 6 periods, then the leader at 0.75 Hz for 8 (learning throughout, reference back end)."""
    task = swing_task()
    runner = _runner(task, preset, options, 1.0, "reference")
    before = runner.execute(1.0, periods=6)
    after = runner.execute(lambda t: 0.75, periods=8, reset=False)
    no_ff = frozen_sse(task, without_feedforward(runner.skill), 0.75)["sse"]
    return {"sse_1hz": [r["sse"] for r in before], "sse_after_step": [r["sse"] for r in after],
            "sse_no_ff_075": no_ff, "max_after_over_no_ff": max(r["sse"] for r in after) / no_ff,
            "last_over_no_ff": after[-1]["sse"] / no_ff, "saturations_after_step": sum(r["saturations"] for r in after)}


def transfer_case(preset: str, options: dict) -> dict:
    """The main job's schedule on the AOTI path, then frozen at a trained (0.5 Hz) and an unseen (0.65 Hz) one."""
    task = swing_task()
    runner = _runner(task, preset, options, 0.5, "aoti")
    for f in (0.5, 0.75, 1.0):
        runner.execute(f, periods=12, baseline_periods=2)
    return {r["freq_hz"]: r["ratio_to_no_ff"] for r in validate(task, runner.skill, [0.5, 0.65])}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/bench_frequency_step.json")
    args = parser.parse_args(argv)
    setup()
    rows = {}
    for name, (preset, options) in CASES.items():
        rows[name] = {"preset": preset, "learner_options": options, **step_case(preset, options)}
        if PRESETS[preset]["learner"] == "memory":
            rows[name]["frozen_over_no_ff"] = transfer_case(preset, options)
        r = rows[name]
        print(f"{name:32s} after the step: max {r['max_after_over_no_ff']:.3f}, last {r['last_over_no_ff']:.4f} of no-FF, "
              f"{r['saturations_after_step']} saturated; frozen {r.get('frozen_over_no_ff')}", flush=True)
    result = {"rows": rows}
    write(args.out, result)
    return result


if __name__ == "__main__":
    main()
