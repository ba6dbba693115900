"""The on-line vs gradient comparison benchmark runs in its --quick mode and writes its outputs."""

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_online_vs_gradient_quick(tmp_path):
    spec = importlib.util.spec_from_file_location("online_vs_gradient", ROOT / "benchmarks" / "online_vs_gradient.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    results = mod.main(["--quick", "--out", str(tmp_path)])
    lwr = results["lwr4"]
    for name in ("online", "supervised", "gradient", "model"):
        assert name in lwr
    # every learning route improves on no feed-forward at the training frequencies
    for name in ("online", "supervised", "gradient", "model"):
        assert all(v < 1.0 for v in lwr[name]["final_sse_ratio"].values()), name
    assert json.loads((tmp_path / "results.json").read_text())["lwr4"]["online"]["periods_executed"] == 4
    assert (tmp_path / "table.md").read_text().count("| lwr4 |") == 4
    assert (tmp_path / "sse_vs_periods.png").stat().st_size > 5000
