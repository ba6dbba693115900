"""The tasks: every robot in models/ has one, inside its joint limits, and the Panda task learns."""

import math

import pytest
import torch

from pcmp_torch import robots
from pcmp_torch.presets import make_skill
from pcmp_torch.runtime import Runner
from pcmp_torch.tasks import TASKS, panda_task


# the elbow task's IK takes seconds
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n == "panda_elbow" else n for n in sorted(TASKS)])
def test_task_paths_stay_inside_the_joint_limits(name):
    task = TASKS[name]()
    m = robots.load_model(task.robot)
    lo, hi = (torch.from_numpy(m.jnt_range[: task.n, i].copy()) for i in (0, 1))
    assert task.path.shape[1] == m.nu == task.n
    assert bool((task.path.min(0).values > lo + 0.1).all() and (task.path.max(0).values < hi - 0.1).all())
    assert bool((task.kd() > 0).all())


@pytest.mark.slow
def test_panda_task_uses_the_panda_interface_and_learns():
    """The plain Panda: gravity-compensating interface, Kp = 20 (the paper's Panda gains); on-line FEL
    at 0.5 Hz lowers the tracking error after the baseline periods."""
    task = panda_task()
    assert (task.robot, task.compensation, task.kp) == ("panda", "gravity", 20.0)
    runner = Runner(task, make_skill(task, math.pi), backend="eager")
    recs = runner.execute(0.5, periods=5, baseline_periods=2)
    sse = [r["sse"] for r in recs]
    print("Panda SSE per period at 0.5 Hz (2 baseline, then FEL):", [f"{s:.3g}" for s in sse])
    assert sse[-1] < 0.3 * sse[1]  # measured 232 -> 37 (6.2x) after 3 periods with learning (learn --robot panda)
    assert sum(r["saturations"] for r in recs) == 0
