"""The on-line vs gradient comparison benchmark, in its --quick mode, run through its notebook."""

import json
import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_online_vs_gradient_quick(tmp_path, monkeypatch):
    monkeypatch.setenv("PCMP_NOTEBOOK_OUT", str(tmp_path))
    monkeypatch.setenv("PCMP_ROOT", str(ROOT))
    nb = nbformat.read(ROOT / "notebooks" / "online_vs_gradient.ipynb", as_version=4)
    NotebookClient(nb, timeout=1800, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    out = tmp_path / "compare"
    lwr = json.loads((out / "results.json").read_text())["lwr4"]
    # every learning route improves on no feed-forward at the training frequencies, each within ~3x of what it
    # measured (quick, final SSE / no-FF at 0.5 / 1 Hz): online 0.169 / 0.627, memory 0.0014 / 0.0084,
    # supervised 0.122 / 0.233, gradient 0.647 / 0.231, model 0.00017 / 0.00009 (bounds capped at 1)
    bounds = {"online": (0.5, 1.0), "memory": (0.0042, 0.025), "supervised": (0.37, 0.7), "gradient": (1.0, 0.7),
              "model": (5e-4, 3e-4)}
    for name, (at_half, at_one) in bounds.items():
        final = lwr[name]["final_sse_ratio"]
        assert final["0.5"] < at_half and final["1.0"] < at_one, (name, final)
    assert lwr["online"]["periods_executed"] == lwr["memory"]["periods_executed"] == 4
    # one MemoryFEL shared by both frequencies' runners keeps 0.5 Hz while learning 1 Hz (measured 0.001 / 0.008,
    # unseen 0.75 Hz 0.005; with a learner per runner, 0.86 at 0.5 Hz)
    assert all(v < 0.05 for v in lwr["memory"]["final_sse_ratio"].values())
    assert lwr["memory"]["unseen_sse_ratio"] < 0.05
    assert (out / "table.md").read_text().count("| lwr4 |") == 5
    assert (out / "sse_vs_periods.png").stat().st_size > 5000
    assert os.environ["PCMP_ROOT"] == str(ROOT)
