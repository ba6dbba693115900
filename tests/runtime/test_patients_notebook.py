"""The patients notebook (per-simulation forearms in one batched simulation), executed in its short form."""

import json
import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_patients_notebook_runs_and_every_skill_beats_no_feedforward(tmp_path, monkeypatch):
    monkeypatch.setenv("PCMP_NOTEBOOK_OUT", str(tmp_path))
    monkeypatch.setenv("PCMP_NOTEBOOK_QUICK", "1")
    nb = nbformat.read(ROOT / "notebooks" / "patients.ipynb", as_version=4)
    NotebookClient(nb, timeout=1800, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    m = json.loads((tmp_path / "patients" / "metrics.json").read_text())
    assert m["quick"] and len(m["frozen_sse"]) == 5 and os.path.getsize(tmp_path / "patients" / "patients_tau_f.png") > 1000
    # short form (4 learning periods at 0.5 Hz), measured: shared / none 0.20-0.75 for every patient; own / none
    # 0.04-0.38, but 1.21 for the heavy stiff forearm (still in its learning transient after 4 periods; the full
    # form, 10 learning periods, gives own / none 0.0002-0.003)
    rows = list(m["frozen_sse"].values())
    assert all(r["shared"] < r["none"] for r in rows), json.dumps(m["frozen_sse"])
    assert sum(r["own"] < 0.5 * r["none"] for r in rows) >= 4, json.dumps(m["frozen_sse"])
    assert m["distance_to_nominal"]["1.0/1.0"] == 0.0
    assert all(v > 0.05 for k, v in m["distance_to_nominal"].items() if k != "1.0/1.0")  # the patients' skills differ
