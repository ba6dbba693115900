"""What a run records: per-period records are JSON-ready dicts with the PeriodRecord keys and types; the
Log's step columns hold StepRecords every ``log_every`` steps."""

import json
import math
import typing

import pytest
import torch

from pcmp_torch.presets import make_skill
from pcmp_torch.runtime import Log, MeasuredLeader, PeriodRecord, Runner, StepRecord
from pcmp_torch.runtime.records import sse_ratio

from .torch_plant import point_task, torch_plant


@pytest.fixture(scope="module")
def run():
    task = point_task()
    runner = Runner(task, make_skill(task, 4 * math.pi), plant=torch_plant())
    recs = runner.execute(2.0, periods=3, baseline_periods=1, log_every=7)
    return runner, recs


def test_period_records_are_typed_dicts(run):
    runner, recs = run
    types = typing.get_type_hints(PeriodRecord)
    required = ["t", "freq_hz", "period", "learning", "sse", "saturations", "gated"]
    assert sorted(PeriodRecord.__required_keys__) == sorted(required)
    assert sorted(PeriodRecord.__optional_keys__) == ["engaged", "synced"]  # measured-leader runs only
    for i, rec in enumerate(recs):
        assert type(rec) is dict and list(rec) == required
        for key, value in rec.items():
            assert type(value) is types[key], key
        assert rec["period"] == i and rec["learning"] == (i >= 1)
        assert rec["t"] == pytest.approx(0.5 * (i + 1))
    assert json.loads(json.dumps(recs)) == recs
    assert runner.log.periods == recs and len(runner.log.weights) == 3


def test_steps_are_logged_every_log_every_steps(run):
    runner, _ = run
    lg = runner.log
    assert len(lg.t) == math.ceil(1500 / 7)
    assert all(len(getattr(lg, name)) == len(lg.t) for name in StepRecord._fields)
    torch.testing.assert_close(torch.diff(torch.tensor(lg.t)), torch.full((len(lg.t) - 1,), 7e-3), rtol=0, atol=1e-9)
    step = lg.step(-1)
    assert isinstance(step, StepRecord) and step.t == lg.t[-1]
    for name in ("q", "p_d", "tau_b", "tau_f"):
        value = getattr(step, name)
        assert value.shape == (2,) and value.dtype == torch.float64
    assert type(step.phase) is float and 0.0 <= step.phase < 2 * math.pi and step.omega == pytest.approx(4 * math.pi, rel=0.05)


def test_log_append_and_due():
    lg = Log()
    assert lg.due(0.0, 1.0)
    rec = StepRecord(0.5, torch.zeros(2), torch.ones(2), torch.zeros(2), torch.zeros(2), 0.1, 6.0)
    lg.append(rec)
    assert lg.step(0) == rec and lg.phase == [0.1]
    assert not lg.due(1.4, 1.0) and lg.due(1.5, 1.0)


def test_sse_ratio_is_the_last_baseline_window_over_the_last_window():
    recs = [{"sse": s, "learning": learn} for s, learn in ((9.0, False), (8.0, False), (4.0, True), (2.0, True))]
    assert sse_ratio(recs) == 4.0
    assert sse_ratio(recs[2:]) is None  # no baseline window


def test_a_commanded_run_takes_no_leader():
    """``commanded=True`` drives the phase by the commanded frequency: it runs, and refuses a measured leader."""
    task = point_task()
    runner = Runner(task, make_skill(task, 4 * math.pi), plant=torch_plant(), commanded=True)
    assert len(runner.execute(2.0, periods=1)) == 1
    leader = MeasuredLeader()
    with pytest.raises(ValueError, match="leader"):
        Runner(task, make_skill(task, 4 * math.pi), plant=torch_plant(), commanded=True, leader=leader)
