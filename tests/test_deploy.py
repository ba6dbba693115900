"""The C++ route (pcmp_torch.deploy, deploy/): build against the installed wheels, run, agree with Python."""

import json
import math
import subprocess

import pytest

from pcmp_torch import presets
from pcmp_torch.cli import main
from pcmp_torch.deploy import MANIFEST, MANIFEST_VERSION, build
from pcmp_torch.tasks import swing_task


@pytest.mark.slow
def test_deploy_builds_runs_and_agrees_with_python(tmp_path, capsys):
    """``python -m pcmp_torch deploy`` on the LWR-4 (500 steps, MemoryFEL on, its covariance in the packed state):
    the C++ loop's joint trajectory
    equals the Python one to 1e-9 rad, latency.json holds the documented figures, and a second build
    reuses the first (~1.5 min: AOTInductor compile and the C++ build)."""
    skill = presets.make_skill(swing_task(), 2 * math.pi)
    skill.save(tmp_path / "skill.pt", robot="lwr4")
    out, build_dir = tmp_path / "out", tmp_path / "build"
    assert main(["deploy", "--robot", "lwr4", "--skill", str(tmp_path / "skill.pt"), "--freq", "1.0", "--steps", "500",
                 "--out", str(out), "--build-dir", str(build_dir)]) == 0
    assert "max |q_cpp - q_python|" in capsys.readouterr().out
    r = json.loads((out / "latency.json").read_text())
    assert r["steps"] == 500 and r["max_abs_q_diff"] <= 1e-9 and r["learner"] == "memory"  # the recommended learner
    for key in ("p50_us", "p99_us", "max_us", "iter_p50_us", "iter_p99_us", "iter_max_us"):
        assert 0 < r[key] < 1e6, key
    assert r["p50_us"] <= r["p99_us"] <= r["max_us"] and r["p50_us"] <= r["iter_p50_us"]
    assert r["events"]["updates"] == 500 and r["events"]["invalid"] == 0  # the step learned at every period
    assert r["events"]["stuck"] == 0 and r["events"]["injected_stuck"] == 0 and r["non_finite_torques"] == 0
    exe = build_dir / "pcmp_deploy"
    mtime = exe.stat().st_mtime_ns
    assert build(build_dir) == exe and exe.stat().st_mtime_ns == mtime  # cached
    # the C++ loop finds everything by the manifest's names and refuses another format version or a lost offset
    manifest = (out / "manifest.txt").read_text()
    assert manifest.startswith(f"{MANIFEST} {MANIFEST_VERSION}\n") and "offset meas.q 1 7\n" in manifest
    for bad, message in ((manifest.replace(f"{MANIFEST} {MANIFEST_VERSION}", f"{MANIFEST} 99", 1), "manifest version 99"),
                         ("\n".join(x for x in manifest.splitlines() if not x.startswith("offset out.tau_u")),
                          "lacks offset out.tau_u")):
        (tmp_path / "bad.txt").write_text(bad)
        r = subprocess.run([str(exe), str(tmp_path / "bad.txt"), str(tmp_path)], capture_output=True, text=True)
        assert r.returncode == 1 and message in r.stderr, r.stderr


@pytest.mark.slow
def test_deploy_with_faults_holds_and_agrees_with_python(tmp_path, capsys):
    """``deploy --faults SEED``, 20000 steps: the C++ loop injects the schedule of pcmp_torch.faults (NaN, inf and
    1e6 entries, stuck sensors, missing inputs, late states) exactly as the Python user loop does; no torque is
    non-finite or beyond the LWR-4's limits, every injected missing or corrupted sample and every stuck stretch
    is counted, and the two loops' trajectories agree to 1e-9 rad."""
    from pcmp_torch import faults

    skill = presets.make_skill(swing_task(), 2 * math.pi)
    skill.save(tmp_path / "skill.pt", robot="lwr4")
    out, steps = tmp_path / "out", 20_000
    # FEL: with MemoryFEL the two loops part after ~12000 of these steps (1.5e-3 rad at 20000; the same between the
    # eager and aoti steps in Python): a rounding difference crosses the torque limit's edge under the faults
    assert main(["deploy", "--robot", "lwr4", "--skill", str(tmp_path / "skill.pt"), "--steps", str(steps),
                 "--out", str(out), "--faults", "3", "--learner", "fel"]) == 0
    r = json.loads((out / "latency.json").read_text())
    codes = faults.schedule(steps, 7, seed=3)[:, 0]
    e = r["events"]
    assert r["non_finite_torques"] == 0 and r["max_abs_tau"] <= 176.0 and r["max_abs_q_diff"] <= 1e-9
    assert [e[f"injected_{name}"] for name in faults.FAULTS[1:]] == [int((codes == c).sum()) for c in range(1, 7)]
    missing = sum(e[f"injected_{name}"] for name in ("nan", "inf", "spike", "input_missing", "state_missing"))
    assert e["invalid"] - e["stuck"] >= missing > 0 and e["stuck"] > 0


def test_deploy_refuses_a_skill_of_another_robot(tmp_path, capsys):
    import pcmp_torch as pc

    pc.PCMP(pc.PAFO(), pc.PDMP(7), pc.PTP(7)).save(tmp_path / "panda.pt", robot="panda")
    with pytest.raises(SystemExit, match="learned on 'panda', not 'lwr4'"):
        main(["deploy", "--robot", "lwr4", "--skill", str(tmp_path / "panda.pt"), "--out", str(tmp_path / "o")])
    pc.PCMP(pc.PAFO(), pc.PDMP(3), pc.PTP(3)).save(tmp_path / "three.pt")
    with pytest.raises(SystemExit, match="records no robot"):
        main(["deploy", "--robot", "lwr4", "--skill", str(tmp_path / "three.pt"), "--out", str(tmp_path / "o")])
    with pytest.raises(SystemExit, match="3-joint skill"):  # the expert's override still needs the joint count
        main(["deploy", "--robot", "lwr4", "--skill", str(tmp_path / "three.pt"), "--out", str(tmp_path / "o"),
              "--allow-other-robot"])
