"""Fault fuzzing of the default safe paths (pcmp_torch.experiments.fuzz): 0 non-finite torques, states or
weights; every corrupted, missing or late sample held and counted, and a stuck sensor from the documented time
on, with no false alarm."""

import pytest

from pcmp_torch.experiments import fuzz


def _assert_fuzz(r):
    assert r["non_finite_torques"] == 0 and r["non_finite_state_checks"] == 0 and r["non_finite_weight_checks"] == 0
    assert r["max_tau_over_limit"] <= 1.0
    assert r["max_rate_nm_s"] <= r["rate_max"] * (1 + 1e-9)  # (rounding of the difference of two torques)
    # every corrupted sample caught, and the true measurement when it leaves the plausible range; a stuck sensor
    # from its STUCK-th repeated reading on (a joint whose p_d moves faster than 0.01 rad/s; here some always
    # does), and no other sample: no false alarm
    e = r["events"]
    assert e["invalid"] - e["stuck"] == r["expected_invalid"] >= r["injected_invalid"] > 0
    assert e["stuck"] == r["stuck_expected"] > 0 and r["stuck_held_early"] == 0
    assert r["updates"] > 0.5 * r["steps"] and r["q_final_finite"]


@pytest.mark.parametrize(("path", "backend"), [("fused-robot", "eager"), ("fused-default", "eager"),
                                             ("controller", "reference"), ("controller", "eager")])
def test_fuzz_short(path, backend):
    """5000 steps (5 s) of each default safe path in closed loop with injected faults."""
    _assert_fuzz(fuzz.run(5000, path, backend))


@pytest.mark.slow
@pytest.mark.parametrize("path", ["fused-robot", "fused-default"])
def test_fuzz_1e5_steps_aoti(tmp_path, path):
    """The full 1e5-step fuzz run through the AOTInductor-compiled safe step (~1 min each)."""
    _assert_fuzz(fuzz.run(100_000, path, "aoti", package_path=tmp_path / "safe.pt2"))


def test_fuzz_refuses_an_unknown_path():
    with pytest.raises(ValueError, match="^path: expected one of"):
        fuzz.run(10, "cpp")
