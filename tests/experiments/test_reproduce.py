"""The paper's experiments, quick versions, run through the notebooks (so these cannot rot either):
each notebook calls ``python -m pcmp_torch reproduce <experiment> --quick``; together they are
``reproduce all --quick``. The qualitative claims of section 4 are asserted on the metrics they write."""

import json
import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

pytestmark = pytest.mark.slow  # long tests (pytest --durations=0): not in the inner loop

ROOT = Path(__file__).resolve().parents[2]
ORDER = ("afo", "swing", "phase_shift", "elbow", "elbow_leader")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    old = os.environ.get("PCMP_NOTEBOOK_OUT")
    os.environ["PCMP_NOTEBOOK_OUT"] = str(out)
    try:
        for name in ORDER:
            nb = nbformat.read(ROOT / "notebooks" / f"{name}.ipynb", as_version=4)
            NotebookClient(nb, timeout=1800, kernel_name="python3", resources={"metadata": {"path": str(out)}}).execute()
    finally:
        if old is None:
            os.environ.pop("PCMP_NOTEBOOK_OUT")
        else:
            os.environ["PCMP_NOTEBOOK_OUT"] = old
    names = ("afo", "swing", "phase-shift", "elbow", "elbow-leader")
    return {name: json.loads((out / name / "metrics.json").read_text()) for name in names}


def test_pafo_offset_spread_much_smaller_than_afo(results):
    m = results["afo"]
    for inp in ("sinusoid", "non-sinusoidal"):
        pafo, afo = m[f"PAFO/{inp}"], m[f"AFO/{inp}"]
        assert pafo["locked_fraction"] == 1.0
        # measured (quick): P-AFO 6.5e-6 / 2.6e-8 rad, AFO 0.77 / 1.07 rad (sinusoid / non-sinusoidal)
        assert pafo["offset_spread_rad"] < 2e-5 and afo["offset_spread_rad"] > 0.3
        assert afo["offset_spread_rad"] > 10 * pafo["offset_spread_rad"]


def test_swing_learning_reduces_sse_tenfold_at_every_frequency(results):
    freqs = results["swing"]["freqs"]
    assert len(freqs) >= 3
    for f, m in freqs.items():
        assert m["sse_ratio"] >= 550, f  # measured (quick): 4225 / 2476 / 1669 at 0.5 / 0.75 / 1 Hz
        assert m["saturations"] == 0


def test_swing_learns_within_four_periods_and_learns_the_task_torque(results):
    """Defaults (poly P-TP, MemoryFEL, deficit signal): <= 10% of the no-feed-forward SSE within 4 learning
    periods at every frequency, and tau_f within 10% of inverse dynamics minus compensation."""
    for f, m in results["swing"]["freqs"].items():
        # measured (quick): 2 / 3 / 3 periods, tau_f 2.2 / 3.2 / 4.2 % off inverse dynamics at 0.5 / 0.75 / 1 Hz
        assert m["learning_periods_to_10pct_of_no_ff"] is not None and m["learning_periods_to_10pct_of_no_ff"] <= 4, f
        assert m["tau_f_vs_inverse_dynamics_rel_error"] <= 0.1, f


def test_swing_skill_transfers_with_learning_off(results):
    """Frozen after 0.5, 0.75, 1 Hz, at 0.65 Hz (between) and 1.2 Hz (20% beyond): the targets were 5% and
    10% of no-FF; measured (quick) 0.037% and 0.087%, held here within 3x of that."""
    rows = {r["freq_hz"]: r for r in results["swing"]["transfer"]["validation"]}
    assert not rows[0.65]["trained"] and not rows[1.2]["trained"]
    assert rows[0.65]["ratio_to_no_ff"] <= 0.0012
    assert rows[1.2]["ratio_to_no_ff"] <= 0.0027


def test_reused_skill_tracks_worse_with_afo(results):
    m = results["phase-shift"]
    # measured (quick): mean SSE 220 (AFO) vs 0.40 (P-AFO), 546x; max |offset| 1.15 vs 0.0068 rad
    assert m["AFO_mean_sse"] > 180 * m["PAFO_mean_sse"]
    assert m["PAFO_max_abs_offset_rad"] < 0.02 and m["AFO_max_abs_offset_rad"] > 0.4


def test_elbow_validation_stays_near_end_of_learning(results):
    """The elbow (targets: frozen <= 1.5x the end of learning and <= 5% of no-FF), on the quick sweep: measured
    0.345x and 1.47% (under the Panda's default limits as before without them), held within 3x; no joint
    saturates after the first learning sweep (measured: joint 6, 1084 steps, in the first sweep only)."""
    m = results["elbow"]
    assert m["validation_over_end_of_learning"] <= 1.0
    assert m["sse_end_of_learning"] < 0.13 * m["sse_no_feedforward"]  # measured 40.0 / 940.7 = 0.043
    assert m["validation_over_no_feedforward"] <= 0.045
    assert m["saturations_per_joint_per_sweep"][2:] == [[0] * 7] * 2


def test_the_elbow_led_by_a_leader_learns_while_synchronised_and_keeps_it_frozen(results):
    """The elbow task led by an elbow-flexion leader stepping 0.3 -> 0.2 -> 0.3 Hz (quick: 15 periods per pace), the
    per-period P-AFO with its frequency-locked loop: the frozen pass's SSE per period a small fraction of the pass
    without feed-forward at both paces (measured 0.0015 / 7.8e-6 at 0.3 / 0.2 Hz, over both 5.9e-4), FEL learning
    only while synchronised (synced 27-33 % of each plateau after the lead-in: the re-sync after each step takes ~10
    periods), one phase offset to the leader (spread 0.0043 rad over the plateaus)."""
    m = results["elbow-leader"]
    assert m["quick"] and m["paces_hz"] == [0.3, 0.2]
    assert m["validation_over_no_feedforward"] <= 2e-3
    assert all(v["validation_over_no_feedforward"] <= 5e-3 for v in m["per_pace"].values()), m["per_pace"]
    assert 0.1 <= m["synced_share_learning"] < 0.6
    assert m["offset_spread_rad"] < 0.013


def test_figures_written(results):
    for m in results.values():
        for fig in m["figures"]:
            assert Path(fig).stat().st_size > 5000
