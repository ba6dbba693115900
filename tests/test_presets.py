"""The learning configurations: each task's preset, the checks on a configuration, what a run records, and
that every entry point that runs a task takes the task's preset for each part it is not given."""

import json
import math

import pytest

from pcmp_torch import PTP, presets
from pcmp_torch.learn import FEL, MemoryFEL
from pcmp_torch.runtime import Runner, StepController, make_learner, sweep
from pcmp_torch.runtime.batched import BatchedRunner
from pcmp_torch.tasks import TASKS, swing_task

from .runtime.torch_plant import point_task, torch_plant


def test_each_task_names_its_preset_and_every_preset_is_complete():
    assert {name: presets.for_task(make()) for name, make in TASKS.items()} == {
        "lwr4": presets.RECOMMENDED, "panda": presets.RECOMMENDED, "panda_elbow": presets.SWEPT}
    for name, config in presets.PRESETS.items():
        assert presets.preset(name) == config and presets.preset(name) is not config  # a copy
        assert presets.name_of(config) == name and set(config) == set(presets.PAPER)
        assert config["rate"] > 0 and config["learner"] in presets.LEARNERS and config["signal"] in presets.SIGNALS
    assert presets.name_of({**presets.RECOMMENDED, "rate": 3.0}) == "custom"
    # the learners' own default rates, from their constructors
    assert presets.RATES == {name: make_learner(PTP(1, 5), name).rate for name in presets.LEARNERS} == {
        "fel": 10.0, "memory": 2.0}


def test_a_bad_configuration_is_refused_naming_its_part():
    task = swing_task()
    task.preset = "fast"
    with pytest.raises(ValueError, match=r"^task.preset: expected one of \('recommended'"):
        presets.for_task(task)
    with pytest.raises(TypeError, match="^preset: expected a preset's name"):
        type(task)(task.robot, task.compensation, task.kp, task.path, task.freq_range, preset=None)
    for bad, match in (("fast", "^preset: expected one of"), ({"learner": "fel"}, "^preset: expected a name of"),
                       ({**presets.PAPER, "learner": "rls"}, "^preset: learner must be one of"),
                       ({**presets.PAPER, "signal": "tau_u"}, "^preset: signal must be one of"),
                       ({**presets.PAPER, "freq_basis": "fourier"}, "^preset: freq_basis must be one of"),
                       ({**presets.PAPER, "rate": 0.0}, "^preset: rate must be a finite number > 0"),
                       ({**presets.PAPER, "rate": math.nan}, "^preset: rate must be a finite number > 0")):
        with pytest.raises(ValueError, match=match):
            presets.preset(bad)
    with pytest.raises(ValueError, match=r"^learner_options: the learner's rate is the rate argument, not "
                                         r"learner_options\['gain'\]"):
        make_learner(PTP(1, 5), "memory", gain=3.0)


def test_every_entry_point_takes_the_tasks_preset():
    """make_skill, Runner, BatchedRunner, StepController.for_task: the task's preset's P-TP structure, learner
    and rate when none is given; a learner given alone runs at its own default rate."""
    task = point_task()
    skill = presets.make_skill(task, 2 * math.pi)
    assert skill.ptp.freq_basis == "poly"
    runner = Runner(task, skill, plant=torch_plant())
    assert isinstance(runner.fel, MemoryFEL) and runner.fel.gain == 2.0 and runner.signal == "tau_b"
    assert isinstance(Runner(task, skill, learner="fel", plant=torch_plant()).fel, FEL)
    assert Runner(task, skill, learner="fel", plant=torch_plant()).fel.rate == 10.0  # FEL's own, not the gain 2
    assert Runner(task, skill, rate=0.5, plant=torch_plant()).fel.gain == 0.5
    elbow = TASKS["panda_elbow"]()
    gaussian = presets.make_skill(elbow, 2 * math.pi * 0.1)
    assert gaussian.ptp.freq_basis == "gaussian"
    control = StepController.for_task(elbow, gaussian)
    assert isinstance(control.learner, FEL) and control.learner.rate == 5.0  # the swept preset's iota
    batched = BatchedRunner(swing_task(), [presets.make_skill(swing_task(), 2 * math.pi)])
    assert batched.rates == [2.0]
    shared = BatchedRunner(swing_task(), presets.make_skill(swing_task(), 2 * math.pi), runs=2)
    assert shared.rates == [10.0, 10.0]  # a shared skill learns with FEL, at its own rate


def test_describe_records_the_whole_configuration_as_json():
    skill = presets.make_skill(swing_task(), 2 * math.pi)
    record = presets.describe(presets.RECOMMENDED, skill, backend="aoti", dt=1e-3)
    assert json.loads(json.dumps(record)) == record | {"ptp": json.loads(json.dumps(record["ptp"])),
                                                       "oscillator": json.loads(json.dumps(record["oscillator"]))}
    assert record["preset"] == "recommended" and record["rate"] == 2.0 and record["backend"] == "aoti"
    assert record["oscillator"]["class"] == "PAFO" and record["ptp"]["freq_basis"] == "poly"
    assert record["dmp"]["n_kernels"] == 25


def test_a_sweep_runs_the_tasks_preset_and_records_it():
    res = sweep.sweep("lwr4", [2.0], periods=2, baseline_periods=1)
    assert (res["learner"], res["freq_basis"], res["rates"]) == ("memory", "poly", [2.0])
    assert res["config"]["preset"] == "recommended" and res["config"]["backend"] == "eager"
    assert res["runs"][0]["sse_last"] < res["runs"][0]["sse_baseline"]  # it learned
