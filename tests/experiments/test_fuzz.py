"""Fault fuzzing of the default safe paths (pcmp_torch.experiments.fuzz): 0 non-finite torques, states or
weights; every corrupted, missing or late sample held and counted, and a stuck sensor from the documented time
on, with no false alarm."""

import json
from pathlib import Path

import pytest

from pcmp_torch.experiments import fuzz

ROOT = Path(__file__).resolve().parents[2]


def _assert_fuzz(r, learns=0.5):
    """The safety review's checks; ``learns``: the least share of steps the learner updated on."""
    assert r["non_finite_torques"] == 0 and r["non_finite_state_checks"] == 0 and r["non_finite_weight_checks"] == 0
    assert r["max_tau_over_limit"] <= 1.0
    assert r["max_rate_nm_s"] <= r["rate_max"] * (1 + 1e-9)  # (rounding of the difference of two torques)
    # every corrupted sample caught, and the true measurement when it leaves the plausible range; a stuck sensor
    # from its 100th repeated reading of commanded motion on, and no other sample: no false alarm
    e = r["events"]
    assert e["invalid"] - e["stuck"] == r["expected_invalid"] >= r["injected_invalid"] > 0
    # stuck: never more than the rule predicts, never early, and at most 0.1% fewer (a stretch where no joint's
    # p_d moved faster than 0.01 rad/s counts later; measured over 1e5 steps: 4 of 9576 and 1 of 10000 fewer)
    assert 0 <= r["stuck_expected"] - e["stuck"] <= max(5, r["stuck_expected"] // 1000) and e["stuck"] > 0
    assert r["stuck_held_early"] == 0
    assert r["updates"] > learns * r["steps"] and r["q_final_finite"]


@pytest.mark.parametrize(("path", "backend", "preset"), [
    ("fused-robot", "eager", "paper"), ("fused-default", "eager", "paper"), ("controller", "reference", "paper"),
    ("controller", "eager", "paper"), ("controller", "eager", "recommended"), ("fused-robot", "eager", "recommended")])
def test_fuzz_short(path, backend, preset):
    """5000 steps (5 s) of each default safe path in closed loop with injected faults, learning with the paper's
    FEL or the recommended MemoryFEL (which learns on fewer steps: measured 40% on the fused path with the 1000
    Nm/s rate limit, 81% on the runners' step; see the README table's test below)."""
    _assert_fuzz(fuzz.run(5000, path, backend, preset=preset), learns=0.5 if preset == "paper" else 0.3)


@pytest.mark.slow
@pytest.mark.parametrize("path", ["fused-robot", "fused-default"])
def test_fuzz_1e5_steps_aoti(tmp_path, path):
    """The full 1e5-step fuzz run through the AOTInductor-compiled safe step (~1 min each)."""
    _assert_fuzz(fuzz.run(100_000, path, "aoti", package_path=tmp_path / "safe.pt2"))


def test_fuzz_refuses_an_unknown_path():
    with pytest.raises(ValueError, match="^path: expected one of"):
        fuzz.run(10, "cpp")


def test_the_readme_table_is_the_recorded_benchmark_and_passes_these_checks():
    """README "Deployment" prints ``fuzz.table`` of ``docs/bench_fuzz.json`` (``benchmarks/fuzz.py``, 1e5 steps per
    path), and every recorded run passes the checks above; the C++ loop's too (no non-finite torque, none beyond
    the LWR-4's largest limit of 176 Nm, its trajectory the Python loop's to 1e-9 rad)."""
    result = json.loads((ROOT / "docs" / "bench_fuzz.json").read_text())
    assert fuzz.table(result) in (ROOT / "README.md").read_text()
    for r in result["paths"].values():
        assert r["steps"] == 100_000
        # the recommended preset (MemoryFEL) learns on fewer steps: after stuck and late stretches its fast learning
        # winds the arm outside the plausible range, where every sample is held (measured: updated on 41% of the
        # controller path's steps, the arm held outside the range on 50%; FEL 78%, 12%; README "Deployment")
        _assert_fuzz(r, learns=0.5 if r["preset"] == "paper" else 0.3)
    c = result["cpp"]
    assert c["steps"] == 100_000 and c["non_finite_torques"] == 0 and c["max_abs_tau"] <= 176.0
    assert c["max_abs_q_diff"] <= 1e-9 and c["events"]["stuck"] > 0
