"""The recommended learning configuration with a wrong own model: the LWR-4 swing at 1 Hz whose compensation
(the controller's own rigid-body model, ``MujocoPlant.own_model``) has every link's mass and inertia scaled by
0.8 or 1.2 while the simulated robot keeps its own; 8 learning periods from a fresh start, the last period's
SSE against no feed-forward under the same wrong model, the P-TP weight norm, saturations and the safe step's
events (docs/runtime.md, "A wrong own model"; ~2 CPU-minutes).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/model_error.py [--out docs/bench_model_error.json]
"""

from __future__ import annotations

import argparse
import math

import mujoco
from _common import setup, write

from pcmp_torch.experiments.learning import without_feedforward
from pcmp_torch.presets import RECOMMENDED, make_skill
from pcmp_torch.runtime import Runner
from pcmp_torch.sim import MujocoPlant
from pcmp_torch.tasks import swing_task

SCALES = (1.0, 0.8, 1.2)


def plant(task, scale: float) -> MujocoPlant:
    """The task's plant with its own model's link masses and inertias times ``scale``."""
    p = MujocoPlant(task.robot, compensation=task.compensation)
    own = p.own_model
    own.body_mass[:] *= scale
    own.body_inertia[:] *= scale
    mujoco.mj_setConst(own, mujoco.MjData(own))
    return p


def case(scale: float, periods: int = 8) -> dict:
    task = swing_task()
    skill = make_skill(task, 2 * math.pi, freq_basis=RECOMMENDED["freq_basis"])
    base = Runner(task, without_feedforward(skill), plant=plant(task, scale)).execute(1.0, periods=6, learn=False)
    no_ff = sum(r["sse"] for r in base[2:]) / 4
    runner = Runner(task, skill, learner=RECOMMENDED["learner"], signal=RECOMMENDED["signal"], plant=plant(task, scale))
    recs = runner.execute(1.0, periods=periods)
    return {"scale": scale, "sse_no_ff": no_ff, "sse_per_period": [r["sse"] for r in recs], "ratio": recs[-1]["sse"] / no_ff,
            "weight_norm": float(skill.ptp.weight.detach().norm()), "saturations": sum(r["saturations"] for r in recs),
            "events": runner.control.events}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/bench_model_error.json")
    args = parser.parse_args(argv)
    setup()
    rows = {}
    for s in SCALES:
        rows[f"{s:g}"] = r = case(s)
        print(f"own-model masses x{s:g}: no-FF {r['sse_no_ff']:.1f}, last {r['sse_per_period'][-1]:.4g}, ratio "
              f"{r['ratio']:.4f}, |W| {r['weight_norm']:.1f}, saturations {r['saturations']}", flush=True)
    write(args.out, {"config": RECOMMENDED, "rows": rows})
    return rows


if __name__ == "__main__":
    main()
