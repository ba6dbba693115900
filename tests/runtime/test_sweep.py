"""Sweeps: the grid as one batched simulation equals the grid in chunks on Ray, and each run equals a
single run of the public single-run API."""

import math

import pytest

from pcmp_torch import presets
from pcmp_torch.runtime import Runner, sweep
from pcmp_torch.tasks import TASKS

FREQS, RATES, PERIODS = [1.0, 2.0], [5.0, 20.0], 3


@pytest.fixture(scope="module")
def local():
    return sweep.sweep("lwr4", FREQS, RATES, PERIODS, baseline_periods=1, learner="fel")


def test_grid_and_chunks():
    assert sweep.grid([1, 2], [3, 4, 5]) == [(1.0, 3.0), (1.0, 4.0), (1.0, 5.0), (2.0, 3.0), (2.0, 4.0), (2.0, 5.0)]
    pieces = sweep.chunked(list(range(7)), 3)
    assert pieces == [[0, 1, 2], [3, 4], [5, 6]] and sweep.chunked([1], 4) == [[1]]


@pytest.mark.slow
def test_local_sweep_equals_single_runs(local):
    """Every grid point's per-period SSE and sse_ratio equal the single Runner's (learn's definition)."""
    assert [(r["freq_hz"], r["rate"]) for r in local["runs"]] == sweep.grid(FREQS, RATES)
    task = TASKS["lwr4"]()
    for run in local["runs"][1:3]:  # a different rate and a different frequency from the first
        skill = presets.make_skill(task, 2 * math.pi * run["freq_hz"], freq_basis="poly")
        ref = Runner(task, skill, rate=run["rate"], backend="eager", learner="fel").execute(
            run["freq_hz"], periods=PERIODS, baseline_periods=1)
        assert [p["sse"] for p in run["per_period"]] == pytest.approx([p["sse"] for p in ref], rel=1e-9)
        assert run["sse_ratio"] == pytest.approx(ref[0]["sse"] / ref[-1]["sse"], rel=1e-9)
    ratios = [r["sse_ratio"] for r in local["runs"]]
    # iota 20 lowers the error more than iota 5 in 2 learning periods: measured 3.55 vs 1.68 at 1 Hz, 3.83 vs 3.34 at
    # 2 Hz (FEL normalised on the poly P-TP; eq 21 as printed overshot at 2 Hz with iota 20: 0.73 vs 2.04)
    assert ratios[1] > 2 * ratios[0] and ratios[3] > 1.1 * ratios[2] > 1.5
    assert local["sim_s"] == pytest.approx(2 * PERIODS / 1.0 + 2 * PERIODS / 2.0)


@pytest.mark.slow
def test_ray_sweep_equals_local(local):
    """The grid in two Ray tasks on a local two-CPU cluster gives the local results."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        done = []
        res = sweep.sweep("lwr4", FREQS, RATES, PERIODS, baseline_periods=1, engine="ray", progress=done.append,
                          learner="fel")
    finally:
        ray.shutdown()
    assert res["chunks"] == 2 and sum(done) == 4 * PERIODS
    for a, b in zip(res["runs"], local["runs"], strict=True):
        assert (a["freq_hz"], a["rate"]) == (b["freq_hz"], b["rate"])
        assert a["sse_ratio"] == pytest.approx(b["sse_ratio"], rel=1e-9)
        assert [p["sse"] for p in a["per_period"]] == pytest.approx([p["sse"] for p in b["per_period"]], rel=1e-9)


def test_sweep_refuses_bad_arguments():
    with pytest.raises(ValueError, match="engine"):
        sweep.sweep("lwr4", [1.0], [1.0], engine="spark")
    with pytest.raises(ValueError, match="baseline"):
        sweep.sweep("lwr4", [1.0], [1.0], periods=2, baseline_periods=2)
    with pytest.raises(ValueError, match="freqs_hz"):
        sweep.sweep("lwr4", [], [1.0])


def test_a_sweep_through_noisy_differenced_sensors_learns_and_records_them():
    """``sweep(..., sensors=)``: the batch seen through :class:`~pcmp_torch.runtime.SensedBatchedPlant`; the
    options recorded in ``config``; the recommended learner still lowers the error (measured at 2 Hz, 1e-3 rad,
    20 bits, differenced: last baseline / last learning period 3.11; exact sensors 2.02)."""
    opts = {"noise_std": 1e-3, "bits": 20, "velocity": "differenced"}
    res = sweep.sweep("lwr4", [2.0], periods=3, baseline_periods=1, sensors=opts)
    assert res["config"]["sensors"] == opts and res["config"]["preset"] == "recommended"
    run = res["runs"][0]
    assert math.isfinite(run["sse_ratio"]) and run["sse_ratio"] > 1.5, run["sse_ratio"]
