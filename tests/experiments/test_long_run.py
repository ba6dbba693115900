"""Long operation, reduced length (the full 1M-step run is benchmarks/long_run.py)."""

import math

import pytest

from pcmp_torch.experiments import long_run

pytestmark = pytest.mark.slow  # long tests (pytest --durations=0): not in the inner loop


def test_everything_stays_bounded_and_tracking_stays_learned():
    s = long_run.run(30.0)
    print(s)
    assert s["steps"] == 30000
    assert 0.0 <= s["phase_min"] and s["phase_max"] < 2 * math.pi
    # measured: omega in [6.28290, 6.28851] (at most 0.0052 rad/s from 2 pi)
    assert abs(s["omega_min"] - 2 * math.pi) < 0.02 and abs(s["omega_max"] - 2 * math.pi) < 0.02
    assert s["rls_max_abs_P"] <= 25 * s["rls_max_covariance"]  # the mean-diagonal guard's bound on every entry
    assert s["rls_max_abs_P"] < 1.0  # measured 0.353
    assert s["ptp_max_abs_weight"] < 200  # measured 114.6
    assert s["dmp_max_abs_weight"] < 20  # measured 9.74
    assert s["sse_last"] < 0.06 * s["sse_first"]  # measured 5.47 / 207.2 = 0.026
    assert s["sse_last"] <= 0.7 * s["sse_mid"]  # measured 5.47 / 15.86 = 0.34
    assert s["saturations"] == 0
