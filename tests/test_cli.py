import json
import re
from pathlib import Path

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_learn_command_writes_skill_metrics_plots(tmp_path, capsys):
    assert main(["learn", "--robot", "lwr4", "--freq", "1.0", "--periods", "4", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "SSE" in out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    sse = [r["sse"] for r in metrics["per_period"]]
    # learning (from period 2) lowers the error: measured 193.6 -> 142.3 (ratio 0.735)
    assert len(sse) == 4 and sse[-1] < 0.85 * sse[1]
    for name in ("trajectories.png", "torques.png", "sse.png", "weights.png"):
        assert (tmp_path / name).stat().st_size > 1000
    skill = torch.load(tmp_path / "skill.pt")
    assert skill["ptp.weight"].shape == (7, 25, 6) and bool(skill["ptp.weight"].abs().sum() > 0)
    # the exported skill is usable: replay it without learning
    assert main(["replay", str(tmp_path / "skill.pt"), "--robot", "lwr4", "--freq", "1.0", "--periods", "3"]) == 0
    out = capsys.readouterr().out
    assert "better" in out and "replayed skill" in out


def test_replay_refuses_bad_skill(tmp_path):
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(SystemExit, match="SKILL"):
        main(["replay", str(tmp_path / "junk.pt")])
    torch.save({"ptp.weight": torch.zeros(2, 2, 2)}, tmp_path / "other.pt")
    with pytest.raises(SystemExit, match="SKILL"):
        main(["replay", str(tmp_path / "other.pt")])


def test_bad_cli_arguments():
    with pytest.raises(SystemExit):
        main(["learn", "--periods", "1"])
    with pytest.raises(SystemExit):
        main(["learn", "--freq", "-1"])


def test_readme_code_examples_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert len(blocks) >= 2
    namespaces = []
    for code in blocks:
        namespace: dict = {}
        exec(compile(code, "README.md", "exec"), namespace)
        namespaces.append(namespace)
    assert (tmp_path / "skill.pt").exists()
    assert isinstance(namespaces[0]["cmp"], pc.PCMP)
