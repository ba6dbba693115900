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
    assert abs(s["omega_min"] - 2 * math.pi) < 0.05 * 2 * math.pi and abs(s["omega_max"] - 2 * math.pi) < 0.05 * 2 * math.pi
    assert s["rls_max_abs_P"] <= 25 * s["rls_max_covariance"]  # mean-diagonal guard bounds every entry
    assert s["ptp_max_abs_weight"] < 200 and s["dmp_max_abs_weight"] < 1e4
    assert s["sse_last"] < 0.2 * s["sse_first"]
    assert s["sse_last"] <= 1.5 * s["sse_mid"]
    assert s["saturations"] == 0
