"""Long operation, reduced length (the full 1M-step run is benchmarks/long_run.py): the task's preset (the
product's configuration) and the paper's."""

import math

import pytest

from pcmp_torch.experiments import long_run

pytestmark = pytest.mark.slow  # long tests (pytest --durations=0): not in the inner loop


def _assert_bounded(s):
    assert s["steps"] == 30000
    assert 0.0 <= s["phase_min"] and s["phase_max"] < 2 * math.pi
    # measured: omega in [6.28290, 6.28851] (at most 0.0052 rad/s from 2 pi), with either learner
    assert abs(s["omega_min"] - 2 * math.pi) < 0.02 and abs(s["omega_max"] - 2 * math.pi) < 0.02
    assert s["rls_max_abs_P"] <= 25 * s["rls_max_covariance"]  # the mean-diagonal guard's bound on every entry
    assert s["rls_max_abs_P"] < 1.0  # measured 0.353
    assert s["dmp_max_abs_weight"] < 20  # measured 9.74
    assert s["sse_last"] <= 0.7 * s["sse_mid"]  # measured 0.32 (recommended), 0.34 (paper)
    assert s["saturations_second_half"] == 0


def test_everything_stays_bounded_and_tracking_stays_learned():
    """The task's preset (MemoryFEL on the poly P-TP): measured SSE 79.6 in the first period (it learns from the
    first step), 0.689 mid-run, 0.223 at the end (0.0028 of the first); 10 saturated steps of the shoulder in
    the 4th period (the fast learner's overshoot), none after; largest P-TP weight 57.3."""
    s = long_run.run(30.0)
    print(s)
    _assert_bounded(s)
    assert s["config"]["learner"] == "memory"
    assert s["ptp_max_abs_weight"] < 150
    assert s["sse_last"] < 0.008 * s["sse_first"]
    assert s["saturations"] <= 30


def test_the_papers_configuration_stays_bounded_too():
    """FEL on the Gaussian P-TP (eq 21): measured SSE 207.2 -> 15.86 mid-run -> 5.47 (0.026 of the first), no
    saturation, largest P-TP weight 114.6."""
    s = long_run.run(30.0, preset="paper")
    _assert_bounded(s)
    assert s["ptp_max_abs_weight"] < 200
    assert s["sse_last"] < 0.06 * s["sse_first"]
    assert s["saturations"] == 0
