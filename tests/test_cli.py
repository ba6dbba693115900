import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.cli import main
from pcmp_torch.primitive import skill_checksum

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_learn_command_writes_skill_metrics_plots(tmp_path, capsys):
    assert main(["learn", "--robot", "lwr4", "--freq", "1.0", "--periods", "4", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "SSE" in out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    config = metrics["config"]
    assert (config["preset"], config["learner"], config["signal"], config["freq_basis"], config["backend"]) == (
        "recommended", "memory", "tau_b", "poly", "aoti")  # the product's configuration, on the AOTI path
    assert config["rate"] == 2.0 and config["oscillator"]["class"] == "PAFO" and config["ptp"]["n_phase"] == 25
    sse = [r["sse"] for r in metrics["per_period"]]
    # learning (from period 2) lowers the error: measured 81.8 -> 9.42 (ratio 0.115)
    assert len(sse) == 4 and sse[-1] < 0.3 * sse[1]
    for name in ("trajectories.png", "torques.png", "sse.png", "weights.png"):
        assert (tmp_path / name).stat().st_size > 1000
    skill = torch.load(tmp_path / "skill.pt", weights_only=True)["state_dict"]  # a PCMP.save file
    assert skill["ptp.weight"].shape == (7, 25, 3) and bool(skill["ptp.weight"].abs().sum() > 0)
    # the exported skill is usable: replay it without learning
    assert main(["replay", str(tmp_path / "skill.pt"), "--robot", "lwr4", "--freq", "1.0", "--periods", "3"]) == 0
    out = capsys.readouterr().out
    assert "better" in out and "replayed skill" in out


def test_a_preset_names_the_learning_configuration_and_each_option_overrides_its_part():
    """``--preset`` defaults to the robot's task's; each option overrides one part, and a learner given alone
    runs at its own default rate."""
    from pcmp_torch.cli import _apply_preset, _config, build_parser
    from pcmp_torch.presets import name_of

    for argv, expected, name in ((["learn"], ("memory", "tau_b", "poly", 2.0), "recommended"),
                                 (["learn", "--robot", "panda_elbow"], ("fel", "tau_b", "gaussian", 5.0), "swept"),
                                 (["learn", "--preset", "paper"], ("fel", "tau_b", "gaussian", 10.0), "paper"),
                                 (["learn", "--preset", "model-based"], ("memory", "deficit", "poly", 2.0), "model-based"),
                                 (["learn", "--preset", "paper", "--learner", "memory"],
                                  ("memory", "tau_b", "gaussian", 2.0), "custom"),
                                 (["learn", "--learner", "fel"], ("fel", "tau_b", "poly", 10.0), "custom"),
                                 (["learn", "--rate", "3"], ("memory", "tau_b", "poly", 3.0), "custom"),
                                 (["sweep", "--robot", "panda_elbow"], ("fel", "tau_b", "gaussian", 5.0), "swept"),
                                 (["deploy", "--skill", "s.pt", "--preset", "paper"], ("fel", "tau_b", "gaussian", 10.0),
                                  "paper")):
        args = build_parser().parse_args(argv)
        _apply_preset(args)
        rate = args.rate if not isinstance(args.rate, list) else args.rate[0]
        assert (args.learner, args.signal, args.freq_basis, rate) == expected, argv
        assert name_of({**_config(args), "rate": rate}) == name, argv
    with pytest.raises(SystemExit, match="^--preset: sweep learns from tau_b"):
        main(["sweep", "--preset", "model-based"])


def test_replay_refuses_bad_skill(tmp_path):
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(SystemExit, match="SKILL"):
        main(["replay", str(tmp_path / "junk.pt")])
    torch.save({"ptp.weight": torch.zeros(2, 2, 2)}, tmp_path / "other.pt")
    with pytest.raises(SystemExit, match="SKILL"):
        main(["replay", str(tmp_path / "other.pt")])


def test_replay_refuses_a_skill_of_another_robot_naming_both(tmp_path):
    panda = pc.PCMP(pc.PAFO(), pc.PDMP(7), pc.PTP(7)).save(tmp_path / "panda.pt", robot="panda")
    with pytest.raises(SystemExit, match=r"panda.pt was learned on 'panda', not 'lwr4'.*allow_other_robot"):
        main(["replay", str(panda), "--robot", "lwr4"])
    nan = pc.PCMP(pc.PAFO(), pc.PDMP(7), pc.PTP(7))
    blob = torch.load(nan.save(tmp_path / "nan.pt", robot="lwr4"), weights_only=True)
    blob["state_dict"]["ptp.weight"][0, 0, 0] = float("nan")
    blob["sha256"] = skill_checksum(blob)
    torch.save(blob, tmp_path / "nan.pt")
    with pytest.raises(SystemExit, match=r"nan.pt: state_dict\['ptp.weight'\] holds non-finite"):
        main(["replay", str(tmp_path / "nan.pt"), "--robot", "lwr4"])


def test_a_run_whose_simulation_goes_wrong_exits_naming_the_time_and_joint(tmp_path, monkeypatch):
    """MuJoCo's warnings go to the run's directory (not MUJOCO_LOG.TXT in the working directory) and end the
    command non-zero with MuJoCo's message (its time) and the joint's name."""
    import mujoco

    from pcmp_torch.cli import _checked_run
    from pcmp_torch.robots import load_model

    monkeypatch.chdir(tmp_path)
    model = load_model("lwr4")
    data = mujoco.MjData(model)
    with pytest.raises(SystemExit, match=r"QVEL at DOF 2.*Time = .*\(joint 'e1'\)"):
        with _checked_run(tmp_path / "run", "lwr4"):
            data.qvel[2] = 1e12  # a simulation blown up
            mujoco.mj_step(model, data)
    assert "QVEL" in (tmp_path / "run" / "mujoco_log.txt").read_text()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    with _checked_run(tmp_path / "clean", "lwr4"):  # a clean run: no file, no exit
        mujoco.mj_step(model, mujoco.MjData(model))
    assert not (tmp_path / "clean").exists()


def test_learn_with_measured_sensors(tmp_path):
    """``learn --sensor-noise --sensor-bits --velocity``: the run sees the robot through runtime.sensors.SensedPlant
    and records the sensors in metrics.json and the skill file's configuration; bad values are argument errors."""
    assert main(["learn", "--freq", "1.0", "--periods", "3", "--learner", "fel", "--signal", "tau_b", "--backend",
                 "reference", "--sensor-noise", "1e-4", "--sensor-bits", "20", "--velocity", "differenced",
                 "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["config"]["sensors"] == {"noise_std": 1e-4, "bits": 20, "velocity": "differenced"}
    assert all(math.isfinite(r["sse"]) for r in m["per_period"])
    assert pc.PCMP.load(tmp_path / "skill.pt", robot="lwr4").origin["config"]["sensors"]["bits"] == 20
    with pytest.raises(SystemExit, match="--sensor-noise"):
        main(["learn", "--sensor-noise", "-1"])
    with pytest.raises(SystemExit, match="--sensor-bits"):
        main(["learn", "--sensor-bits", "99"])
    for bad in (["--sensor-noise", "nan"], ["--sensor-bits", "0"]):  # the sweep's sensors, the same checks
        with pytest.raises(SystemExit, match=bad[0]):
            main(["sweep", *bad])


@pytest.mark.slow
def test_learn_follows_a_recorded_leader_and_writes_its_log(tmp_path):
    """``learn --leader FILE.csv`` (columns t, q; uneven sampling): the run lasts the recording, rounded up to whole
    SSE windows (12 s of a simulated
    knee leader at 1 Hz), log.npz holds every step's t, leader input (the recording, interpolated), phase, omega,
    engaged, q and p_d; the oscillator starts unsynchronised, and with the default criterion it has not synchronised
    within 12 s (measured on this recording at 40 s: 34.4 s), so the robot holds its start pose throughout,
    metrics.json's disengaged interval is the whole run and no window is engaged (~25 s), on learn's default back end
    (aoti). A bad file is an argument error."""
    import numpy as np

    from pcmp_torch.runtime.leader import MeasuredLeader
    from pcmp_torch.runtime.sources import RecordedSource

    ld = MeasuredLeader((0.0,), (1.0,), seed=1)
    t = np.cumsum(np.random.default_rng(0).uniform(2e-3, 6e-3, 4000))
    t = t[t < 12.0]
    path = tmp_path / "knee.csv"
    path.write_text("t,q\n" + "".join(f"{x!r},{ld.measure(x)!r}\n" for x in t.tolist()))
    out = tmp_path / "run"
    assert main(["learn", "--robot", "lwr4", "--leader", str(path), "--out", str(out)]) == 0
    log = np.load(out / "log.npz")
    n = len(log["t"])
    source = RecordedSource.from_csv(path)
    assert 0 <= n - 1000 * source.duration <= 1000  # the recording, rounded up to whole SSE windows (periods)
    assert log["q"].shape == log["p_d"].shape == (n, 7)
    assert {"leader", "phase", "omega", "engaged"} <= set(log.files) and log["engaged"].dtype == bool
    np.testing.assert_array_equal(log["leader"][::500], [source.measure(float(x)) for x in log["t"][::500]])
    m = json.loads((out / "metrics.json").read_text())
    assert m["sync_time_s"] is None and m["engaged_intervals_s"] == [] and not log["engaged"].any()
    assert m["disengaged_intervals_s"] == [[0.0, float(log["t"][-1])]]
    assert float(np.abs(log["q"] - log["q"][0]).max()) < 2e-3 and not any(r["engaged"] for r in m["per_period"])
    config = pc.PCMP.load(out / "skill.pt", robot="lwr4").origin["config"]
    assert config["leader"] == str(path) and config["backend"] == "aoti"  # learn's default back end, leader or not
    path.write_text("time,angle\n0,1\n")
    with pytest.raises(SystemExit, match="--leader: .*expected a header row naming 't'"):
        main(["learn", "--leader", str(path), "--out", str(out)])


def test_learn_validate_reports_frozen_skill_against_no_feedforward(tmp_path):
    assert main(["learn", "--freq", "1.0", "--periods", "6", "--learner", "memory", "--backend", "reference",
                 "--validate", "1.0", "0.9", "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert set(m["sse_no_ff"]) == {"1.0", "0.9"} and set(m["sse_learned_vs_no_ff"]) == {"1.0"}
    rows = {r["freq_hz"]: r for r in m["validation"]}
    assert set(rows) == {1.0, 0.9} and rows[1.0]["trained"] and not rows[0.9]["trained"]
    for r in rows.values():
        assert r["sse_no_ff"] == m["sse_no_ff"][str(r["freq_hz"])]
        assert r["ratio_to_no_ff"] == pytest.approx(r["sse_frozen"] / r["sse_no_ff"])
    # measured: 0.104 at 1.0 Hz (4 learning periods) and 0.199 at 0.9 Hz (never executed, one trained frequency)
    assert rows[1.0]["ratio_to_no_ff"] < 0.15 and rows[0.9]["ratio_to_no_ff"] < 0.3


def test_bad_cli_arguments():
    with pytest.raises(SystemExit):
        main(["learn", "--periods", "1"])
    with pytest.raises(SystemExit):
        main(["learn", "--freq", "-1"])
    with pytest.raises(SystemExit):
        main(["learn", "--validate", "9"])
    with pytest.raises(ValueError, match="backend"):
        main(["learn", "--preset", "model-based", "--backend", "eager", "--periods", "3", "--freq", "1.0"])


@pytest.mark.slow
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


def _help(argv, capsys) -> str:
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    return " ".join(capsys.readouterr().out.split())


def test_every_help_shows_the_defaults_and_every_robot(capsys, monkeypatch):
    from pcmp_torch import robots
    from pcmp_torch.tasks import TASKS

    monkeypatch.setenv("COLUMNS", "250")
    models = {d.name for d in robots.MODELS_DIR.iterdir() if any(d.glob("*.xml"))}
    assert set(TASKS) == set(robots.ROBOTS) == models == {"lwr4", "panda", "panda_elbow"}
    commands = re.search(r"\{([a-z,-]+)\}", _help([], capsys)).group(1).split(",")
    assert {"learn", "reproduce", "replay"} <= set(commands)
    for cmd in commands:
        text = _help([cmd], capsys)
        options = re.findall(r"\[(--[a-z-]+)", text.split(" options: ")[0])
        assert options, cmd
        for opt in options:  # each option's help entry (from its name to the next option) names its default
            entry = text.split(" options: ")[1].split(f" {opt} ", 1)[1].split(" --", 1)[0]
            assert "(default: " in entry, f"{cmd} {opt}: {entry}"
        if "--robot" in options:
            assert "{" + ",".join(TASKS) + "}" in text
    learn = _help(["learn"], capsys)
    assert "AOTInductor" in learn and "no C++ compiler" in learn
    assert "aoti with the signal tau_b, else reference" in learn


def test_sweep_command_writes_results_and_plot(tmp_path, capsys):
    """A 1 x 2 grid of the recommended learner's gains, local engine, eager back end: results.json has the
    documented keys, one run per grid point with learn's sse_ratio (last baseline period / last learning period),
    and the summary plot."""
    assert main(["sweep", "--robot", "lwr4", "--freq", "1.0", "--rate", "0.5", "2", "--periods", "3",
                 "--backend", "eager", "--out", str(tmp_path)]) == 0
    assert "robot-s per wall s" in capsys.readouterr().out
    res = json.loads((tmp_path / "results.json").read_text())
    assert {"runs", "robot", "freqs_hz", "rates", "periods", "engine", "backend", "wall_s", "sim_s"} <= set(res)
    assert [(r["freq_hz"], r["rate"]) for r in res["runs"]] == [(1.0, 0.5), (1.0, 2.0)] and res["learner"] == "memory"
    for r in res["runs"]:
        assert {"freq_hz", "rate", "sse_ratio", "sse_baseline", "sse_last", "per_period", "weights"} <= set(r)
        base = [p["sse"] for p in r["per_period"] if not p["learning"]]
        assert len(base) == 2 and r["sse_ratio"] == base[-1] / r["per_period"][-1]["sse"]
    assert res["runs"][1]["sse_ratio"] > res["runs"][0]["sse_ratio"] > 1.0
    assert (tmp_path / "sweep.png").stat().st_size > 1000
    with pytest.raises(SystemExit):
        main(["sweep", "--rate", "0"])


HEAVY = ("torch", "mujoco", "numpy")
# every subcommand's help, bad choices and values argparse rejects, and each check main() makes before it runs
# a subcommand
EARLY_EXITS = [
    *([cmd, "--help"] for cmd in ("learn", "sweep", "reproduce", "replay", "deploy")),
    ["learn", "--robot", "nao"], ["learn", "--learner", "rls"], ["learn", "--periods", "1"], ["learn", "--freq", "-1"],
    ["learn", "--validate", "9"], ["sweep", "--backend", "reference"], ["sweep", "--periods", "2"],
    ["sweep", "--rate", "0"], ["sweep", "--chunks", "0"], ["sweep", "--threads", "-1"], ["sweep", "--freq", "6"],
    ["reproduce", "walk"], ["replay", "s.pt", "--periods", "0"], ["replay", "s.pt", "--freq", "0"], ["deploy"],
    ["deploy", "--skill", "s.pt", "--steps", "0"], ["deploy", "--skill", "s.pt", "--freq", "-1"], [],
]
EARLY_EXIT_SCRIPT = """
import contextlib, io, json, sys
from pcmp_torch.cli import main
codes = []
for argv in json.loads(sys.argv[1]):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            main(argv)
        except SystemExit as exc:
            codes.append(exc.code)
        else:
            codes.append("ran")
print(json.dumps({"codes": codes, "imported": sorted(m for m in sys.modules if m.split(".")[0] in sys.argv[2:])}))
"""


def test_the_cli_choices_are_the_librarys():
    """The parser's choices (plain tuples, so that its help needs no torch) are the library's own values."""
    from pcmp_torch import _cli_choices as cli
    from pcmp_torch import presets
    from pcmp_torch.fused import BACKENDS
    from pcmp_torch.runtime import backends, sensors, sweep
    from pcmp_torch.tasks import TASKS
    from pcmp_torch.torque import FREQ_BASES

    assert cli.ROBOTS == tuple(TASKS)
    assert (cli.LEARNERS, cli.SIGNALS) == (backends.LEARNERS, backends.SIGNALS)
    assert cli.FUSED_BACKENDS == BACKENDS and cli.BACKENDS == tuple(backends.REGISTRY)
    assert cli.ENGINES == sweep.ENGINES and cli.FREQ_BASES == FREQ_BASES
    assert (cli.VELOCITIES, cli.MAX_BITS) == (sensors.VELOCITIES, sensors.MAX_BITS)
    assert cli.PRESETS == presets.PRESETS and cli.PRESETS["paper"] == presets.PAPER and cli.RATES == presets.RATES
    assert cli.TASK_PRESETS == {name: make().preset for name, make in TASKS.items()}
    from pcmp_torch.runtime import make_learner

    ptp = __import__("pcmp_torch").PTP(1, 5)
    assert cli.RATES == {name: make_learner(ptp, name).rate for name in backends.LEARNERS}


def test_help_and_argument_errors_import_neither_torch_mujoco_nor_numpy():
    """``python -m pcmp_torch --help``, every subcommand's help and every argument error end before the
    subcommand runs, without importing torch, MuJoCo or NumPy."""
    run = subprocess.run([sys.executable, "-X", "importtime", "-m", "pcmp_torch", "--help"], cwd=ROOT,
                         capture_output=True, text=True, check=True)
    assert "usage: python -m pcmp_torch" in run.stdout
    imported = {line.rpartition("|")[2].strip() for line in run.stderr.splitlines() if line.startswith("import time:")}
    assert "pcmp_torch.cli" in imported, run.stderr[-2000:]  # the import log is read
    assert not sorted(m for m in imported if m.split(".")[0] in HEAVY)
    run = subprocess.run([sys.executable, "-c", EARLY_EXIT_SCRIPT, json.dumps(EARLY_EXITS), *HEAVY], cwd=ROOT,
                         capture_output=True, text=True, check=True)
    res = json.loads(run.stdout)
    assert res["imported"] == []
    codes = dict(zip(map(" ".join, EARLY_EXITS), res["codes"], strict=True))
    assert all(codes[f"{cmd} --help"] == 0 for cmd in ("learn", "sweep", "reproduce", "replay", "deploy"))
    assert codes["learn --robot nao"] == codes["deploy"] == codes[""] == 2  # argparse's usage errors
    assert codes["learn --periods 1"].startswith("--periods") and codes["sweep --freq 6"].startswith("--freq")
    assert "ran" not in codes.values() and None not in codes.values(), codes


def test_the_package_face_is_lazy_and_exports_what_it_did():
    """``import pcmp_torch`` loads no torch; each export (attribute, ``from ... import``, ``*``) and each
    submodule is there on first use."""
    script = """
import sys
import pcmp_torch as pc
assert not [m for m in sys.modules if m.split(".")[0] == "torch"]
assert set(pc.__all__) <= set(dir(pc)) and pc.__version__
from pcmp_torch import PCMP
from pcmp_torch.primitive import PCMP as home
assert PCMP is home is pc.PCMP
namespace = {}
exec("from pcmp_torch import *", namespace)
assert set(namespace) - {"__builtins__"} == set(pc.__all__)
assert pc.kernels is sys.modules["pcmp_torch.kernels"] and pc.robots.robot_spec
assert not hasattr(pc, "nope") and "PCMP" in vars(pc)
"""
    subprocess.run([sys.executable, "-c", script], cwd=ROOT, check=True)
