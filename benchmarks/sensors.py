"""The recommended learning configuration (and its model-based variant) as a robot measures: the LWR-4 swing at 1 Hz seen through
``runtime.sensors.SensedPlant`` (position noise, 20-bit quantisation, differenced or filtered velocity),
8 learning periods from a fresh start; the last period's SSE against no feed-forward under the same
sensors, and the P-TP weight norm. The table of docs/runtime.md ("Sensors: what a robot measures") and the
README's main-job paragraph come from this file's output (~4 CPU-minutes).

    .venv/bin/python benchmarks/sensors.py [--out runs/bench_sensors.json]
"""

from __future__ import annotations

import argparse
import math

from _common import setup, write

from pcmp_torch.experiments.learning import without_feedforward
from pcmp_torch.presets import MODEL_BASED, RECOMMENDED, make_skill
from pcmp_torch.runtime import Runner, SensedPlant
from pcmp_torch.sim import MujocoPlant
from pcmp_torch.tasks import swing_task

SENSORS = {
    "exact": {},
    "1e-4 rad, true velocity": {"noise_std": 1e-4},
    "1e-4 rad, 20 bits, differenced": {"noise_std": 1e-4, "bits": 20, "velocity": "differenced"},
    "1e-3 rad, 20 bits, filtered at 100 Hz": {"noise_std": 1e-3, "bits": 20, "velocity": "filtered"},
    "1e-3 rad, 20 bits, differenced": {"noise_std": 1e-3, "bits": 20, "velocity": "differenced"},
}
CASES = {**{name: (options, RECOMMENDED["signal"]) for name, options in SENSORS.items()},
         **{f"{name}, model-based": (SENSORS[name], MODEL_BASED["signal"])
            for name in ("exact", "1e-4 rad, 20 bits, differenced", "1e-3 rad, 20 bits, differenced")}}


def case(options: dict, signal: str, periods: int = 8) -> dict:
    """One row: no-FF SSE (same sensors, weights zero, mean of periods 3-6 of 6), the last learning period's SSE,
    their ratio, the P-TP weight norm and the torque-clipped joint-steps."""
    task = swing_task()

    def plant() -> SensedPlant:
        return SensedPlant(MujocoPlant(task.robot, compensation=task.compensation), **options)

    skill = make_skill(task, 2 * math.pi, freq_basis=RECOMMENDED["freq_basis"])
    base = Runner(task, without_feedforward(skill), plant=plant()).execute(1.0, periods=6, learn=False)
    no_ff = sum(r["sse"] for r in base[2:]) / 4
    runner = Runner(task, skill, learner=RECOMMENDED["learner"], signal=signal, plant=plant())
    recs = runner.execute(1.0, periods=periods)
    return {"sensors": options, "signal": signal, "sse_no_ff": no_ff, "sse_last": recs[-1]["sse"],
            "ratio": recs[-1]["sse"] / no_ff, "weight_norm": float(skill.ptp.weight.detach().norm()),
            "saturations": sum(r["saturations"] for r in recs), "events": runner.control.events}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/bench_sensors.json")
    args = parser.parse_args(argv)
    setup()
    rows = {}
    print(f"{'sensors':48s} {'no-FF':>8s} {'last':>10s} {'ratio':>8s} {'|W|':>8s}")
    for name, (options, signal) in CASES.items():
        rows[name] = r = case(options, signal)
        print(f"{name:48s} {r['sse_no_ff']:8.1f} {r['sse_last']:10.4g} {r['ratio']:8.4f} {r['weight_norm']:8.1f}", flush=True)
    write(args.out, {"rows": rows})
    return rows


if __name__ == "__main__":
    main()
