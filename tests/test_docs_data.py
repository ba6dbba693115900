"""Numbers in README and docs held against the JSON files that the named commands write, so that text and data
cannot drift: each test renders the sentence or table row from the file and finds it in the text. (The fault
fuzzing table: tests/experiments/test_fuzz.py.)"""

import json
import math
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _data(name: str) -> dict:
    return json.loads((ROOT / "docs" / name).read_text())


def test_readme_deployment_latency_table_is_docs_deploy_latency_json():
    """README "Deployment": the C++ latency table is ``benchmarks/deploy.py``'s ``docs/deploy_latency.json``."""
    r = _data("deploy_latency.json")
    assert r["steps"] == 100_000 and all(r["targets"][k] for k in ("p50_us <= 10", "p99_us <= 25", "max_abs_q_diff <= 1e-9"))
    rows = [f"| P-CMP step call (`loader.run`), wall-clock | {r['p50_us']:.1f} us | {r['p99_us']:.1f} us | {r['max_us']:.0f} us |",
            f"| the same, thread CPU time | {r['step_cpu_p50_us']:.1f} us | {r['step_cpu_p99_us']:.1f} us | "
            f"{r['step_cpu_max_us']:.0f} us |",
            f"`mj_step`) | {r['iter_p50_us']:.1f} us | {r['iter_p99_us']:.1f} us | {r['iter_max_us']:.0f} us |",
            f"over the 1e5 steps | | | {r['max_abs_q_diff']:.1e} rad |",
            f"acted on {r['events']['rate_limited']} steps"]
    for row in rows:
        assert row in README, row
    text = " ".join(README.split())
    assert r["events"]["saturations"] == 0  # "no actuator saturated"
    assert (f"{r['events']['overruns']} iterations overran the 1 ms period: host stalls (the wall-clock maximum "
            f"{r['iter_max_us'] / 1000:.0f} ms against {r['step_cpu_max_us']:.0f} us of the thread's CPU time") in text


def test_readme_recommended_deploy_latency_is_docs_deploy_latency_memory_json():
    """README "Deployment": the recommended preset's C++ run, ``benchmarks/deploy.py``'s ``docs/deploy_latency_memory.json``."""
    r = _data("deploy_latency_memory.json")
    text = " ".join(README.split())
    assert r["steps"] == 100_000 and r["learner"] == "memory" and r["preset"] == "recommended"
    assert (f"step call p50 {r['p50_us']:.1f} us, p99 {r['p99_us']:.1f} us (p99 <= 25 us: "
            f"{'met' if r['targets']['p99_us <= 25'] else 'not met'}; p50 <= 10 us: "
            f"{'met' if r['targets']['p50_us <= 10'] else 'not met'}") in text
    assert f"max \\|q_cpp - q_python\\| {r['max_abs_q_diff']:.1e} rad" in text and r["targets"]["max_abs_q_diff <= 1e-9"]
    e = r["events"]
    assert (f"acted on {e['rate_limited']} steps, the actuators saturated on {e['saturations']} joint-steps and "
            f"{e['overruns']} iterations overran the period (max iteration {r['iter_max_us'] / 1000:.0f} ms, a host stall: "
            f"the thread's CPU time for the worst step call {r['step_cpu_max_us']:.0f} us)") in text


def test_readme_faulted_cpp_latency_is_docs_bench_fuzz_json():
    c = _data("bench_fuzz.json")["cpp"]
    assert f"the step call took p50 {c['p50_us']:.1f} us, p99 {c['p99_us']:.1f} us" in README


def test_performance_guard_cost_is_docs_bench_guard_json():
    """docs/performance.md, "The safe step's cost": ``benchmarks/guard.py``'s ``docs/bench_guard.json``."""
    d = _data("bench_guard.json")
    text = " ".join((ROOT / "docs" / "performance.md").read_text().split())  # (the sentence wraps)
    a, e = d["aoti"], d["eager"]
    us, ratio = a["us_per_step"], a["ratio_to_unsafe"]
    default, limited, plain = (f"pcmp_torch fused, aoti{s}" for s in ("", " + lwr4 limits", " unsafe"))
    assert (f"aoti {us[default]:.1f} us (input guard) / {us[limited]:.1f} us (LWR-4 limits) / {us[plain]:.1f} us (unsafe), "
            f"{ratio[default]:.2f}x / {ratio[limited]:.2f}x") in text
    eus = e["us_per_step"]
    assert (f"eager {eus['pcmp_torch fused, eager']:.0f} / {eus['pcmp_torch fused, eager + lwr4 limits']:.0f} / "
            f"{eus['pcmp_torch fused, eager unsafe']:.0f} us, {e['ratio_to_unsafe']['pcmp_torch fused, eager']:.2f}x") in text


def test_step_tables_are_docs_bench_step_json():
    """README "Performance" and docs/performance.md: the step table is ``benchmarks/step.py``'s ``docs/bench_step.json``."""
    d = _data("bench_step.json")
    perf = (ROOT / "docs" / "performance.md").read_text()
    for name, seconds in d["seconds_per_step"].items():
        row = f"| {name} | {seconds * 1e6:.1f} | {d['ratios_to_mp_euler'][name]:.2f} |"
        assert row in README and row in perf, row


def test_learning_loop_tables_are_docs_bench_learn_json():
    """README "Performance" and docs/performance.md: the learning-loop table is ``benchmarks/learn.py``'s
    ``docs/bench_learn.json``."""
    d = _data("bench_learn.json")
    perf = (ROOT / "docs" / "performance.md").read_text()
    for name, v in d["backends"].items():
        row = (f"| {name} | {v['sim_s_per_wall_s']:.1f} | {v['us_per_step']:.0f} | {v['library_us']:.0f} us | "
               f"{v['plant_us']:.0f} us | {v['loop_us']:.0f} us |")
        assert row in README and row in perf, row


def test_sensor_tables_are_docs_bench_sensors_json_and_the_main_job_metrics():
    """docs/runtime.md, "Sensors" (every row) and README "The main job": ``benchmarks/sensors.py``'s
    ``docs/bench_sensors.json``, and the main job's ``metrics.json`` clean and under noise
    (``docs/main_job_metrics.json``, ``docs/main_job_noisy_metrics.json``)."""
    runtime = (ROOT / "docs" / "runtime.md").read_text()
    rows = _data("bench_sensors.json")["rows"]
    for name, v in rows.items():
        preset = "model-based (`deficit`)" if v["signal"] == "deficit" else "recommended (`tau_b`)"
        row = (f"| {name.replace(', model-based', '')} | {preset} | {v['sse_no_ff']:.1f} | {v['sse_last']:.4g} | "
               f"{v['ratio']:.4f} | {v['weight_norm']:.1f} | {v['events']['rate_limited']} | {v['saturations']} |")
        assert row in runtime, row
    text = " ".join(README.split())
    differenced = rows["1e-3 rad, 20 bits, differenced"]
    assert (f"0.1020 at 1e-3 rad, 20 bits, differenced (P-TP weight norm {differenced['weight_norm']:.0f} against "
            f"{rows['exact']['weight_norm']:.0f} clean") in text and f"{differenced['ratio']:.4f}" == "0.1020"
    for name, m in (("main_job_metrics.json", _data("main_job_metrics.json")),
                    ("main_job_noisy_metrics.json", _data("main_job_noisy_metrics.json"))):
        learned = " / ".join(f"{m['sse_learned_vs_no_ff'][f]:.4f}" for f in ("0.5", "0.75", "1.0"))
        assert f"{learned} at 0.5 / 0.75 / 1 Hz" in text, name
        frozen = " / ".join(f"{v['ratio_to_no_ff']:.4f}" for v in m["validation"])
        assert frozen in text, name
        assert m["config"]["learner"] == "memory" and m["config"]["signal"] == "tau_b"


def test_performance_learner_cost_is_docs_bench_learner_json():
    """docs/performance.md, "The recommended learner's cost": ``benchmarks/learner.py``'s ``docs/bench_learner.json``."""
    d = _data("bench_learner.json")
    text = " ".join((ROOT / "docs" / "performance.md").read_text().split())
    us = d["us_per_step"]
    assert (f"{us['recommended']:.1f} us against {us['paper']:.1f} us, {d['ratio']:.2f}x (target <= 1.5: "
            f"{'met' if d['target_met'] else 'not met'})") in text
    assert d["configs"]["recommended"] == {"freq_basis": "poly", "learner": "memory", "signal": "tau_b"}


def test_ilc_table_is_docs_bench_ilc_json():
    """docs/learning.md, "The ILC baseline": ``benchmarks/ilc.py``'s ``docs/bench_ilc.json``, and the claims read
    from it: ILC wins at one frequency, the recommended P-CMP where the frequency changes and at the unseen one."""
    d = _data("bench_ilc.json")["schedules"]
    text = (ROOT / "docs" / "learning.md").read_text()
    for sched, res in d.items():
        for m in ("ilc", "recommended"):
            r = res[m]
            final = ", ".join(f"{f} Hz {v:.4f}" for f, v in r["final_sse_ratio"].items())
            row = (f"| {sched} | {m} | {r['periods_executed']} | {r['periods_to_target'] or '-'} | {final} | "
                   f"{r['unseen_sse_ratio']:.4f} | {r['curve'][-1][1] ** 0.5:.4f} |")
            assert row in text, row
    fixed, alt = d["fixed 1 Hz"], d["0.5 / 1 Hz alternating"]
    assert fixed["ilc"]["final_sse_ratio"]["1.0"] < fixed["recommended"]["final_sse_ratio"]["1.0"]
    assert alt["recommended"]["final_sse_ratio"]["0.5"] < 0.01 < 1.0 < alt["ilc"]["final_sse_ratio"]["0.5"]
    assert alt["recommended"]["unseen_sse_ratio"] < 0.01 < 0.5 < alt["ilc"]["unseen_sse_ratio"]
    readme = " ".join(README.split())
    assert (f"final SSE {fixed['ilc']['final_sse_ratio']['1.0']:.4f} of no feed-forward against the recommended P-CMP's "
            f"{fixed['recommended']['final_sse_ratio']['1.0']:.4f}") in readme
    assert (f"{alt['ilc']['final_sse_ratio']['0.5']:.2f}x no feed-forward at 0.5 Hz against "
            f"{alt['recommended']['final_sse_ratio']['0.5']:.4f}; unseen 0.75 Hz: {alt['ilc']['unseen_sse_ratio']:.3f} "
            f"against {alt['recommended']['unseen_sse_ratio']:.4f}") in readme


def test_model_error_table_is_docs_bench_model_error_json():
    """docs/runtime.md, "A wrong own model": ``benchmarks/model_error.py``'s ``docs/bench_model_error.json``."""
    d = _data("bench_model_error.json")
    text = (ROOT / "docs" / "runtime.md").read_text()
    for k, v in d["rows"].items():
        row = (f"| x{k} | {v['sse_no_ff']:.1f} | {v['sse_per_period'][-1]:.4g} | {v['ratio']:.4f} | {v['weight_norm']:.1f} | "
               f"{v['saturations']} |")
        assert row in text, row
    exact = d["rows"]["1"]
    assert all(abs(v["weight_norm"] / exact["weight_norm"] - 1) < 0.06 and v["ratio"] < 1.5 * exact["ratio"]
               for v in d["rows"].values())  # "bounded": the claims of the paragraph


def test_the_recommended_learning_loop_figures_are_docs_bench_learn_recommended_json():
    """docs/performance.md, "The learning loop": ``benchmarks/learn.py --preset recommended``'s
    ``docs/bench_learn_recommended.json``, its configuration the preset's."""
    d = _data("bench_learn_recommended.json")
    b = d["backends"]
    text = " ".join((ROOT / "docs" / "performance.md").read_text().split())
    a = b["aoti"]
    assert (f"aoti {a['sim_s_per_wall_s']:.1f}x real time, {a['us_per_step']:.1f} us per step (library "
            f"{a['library_us']:.1f} us, plant {a['plant_us']:.1f} us, loop {a['loop_us']:.1f} us; target >= 20x: "
            f"{'met' if a['sim_s_per_wall_s'] >= 20 else 'not met'})") in text
    assert (f"reference {b['reference']['sim_s_per_wall_s']:.2f}x ({b['reference']['us_per_step']:.0f} us), eager "
            f"{b['eager']['sim_s_per_wall_s']:.2f}x ({b['eager']['us_per_step']:.0f} us)") in text
    assert f"to {a['max_rel_sse_diff_to_reference']:.1e}" in text
    from pcmp_torch.presets import RECOMMENDED

    assert d["preset"] == "recommended" and d["config"] == RECOMMENDED


def test_the_frequency_step_table_is_docs_bench_frequency_step_json():
    """docs/transfer.md, "A step of the leader's frequency": ``benchmarks/frequency_step.py``'s
    ``docs/bench_frequency_step.json``, and the claims read from it."""
    rows = _data("bench_frequency_step.json")["rows"]
    text = (ROOT / "docs" / "transfer.md").read_text()
    for name, r in rows.items():
        fz = r.get("frozen_over_no_ff")
        frozen = "-" if fz is None else f"{fz['0.5']:.4f} / {fz['0.65']:.4f}"
        row = (f"| {name} | {r['max_after_over_no_ff']:.3f} | {r['last_over_no_ff']:.4f} | "
               f"{r['saturations_after_step']} | {frozen} |")
        assert row in text, row
    rec, coarse = rows["recommended"], rows["recommended, resolution 1e-2"]
    assert rec["max_after_over_no_ff"] > 1 and rec["saturations_after_step"] > 0  # above no-FF in the transition
    assert coarse["max_after_over_no_ff"] < 0.2 and coarse["frozen_over_no_ff"]["0.5"] > 1  # fixed, transfer lost
    assert rows["paper"]["max_after_over_no_ff"] < 1


def test_leader_lock_table_is_docs_bench_lock_frequency_json():
    """docs/leader.md, "Lock from 0.1 to 2 Hz": ``benchmarks/lock_frequency.py``'s ``docs/bench_lock_frequency.json``."""
    d = _data("bench_lock_frequency.json")
    text = (ROOT / "docs" / "leader.md").read_text()
    flat = " ".join(text.split())
    per, sec = d["per_period"], d["per_second"]
    for f, a in per["by_freq"].items():
        b = sec["by_freq"][f]
        row = (f"| {float(f):g} Hz | {a['locked']:.1%} | {a['median_periods']:.1f} / {a['max_periods']:.1f} | {b['locked']:.1%} | "
               f"{b['median_periods']:.1f} / {b['max_periods']:.1f} |")
        assert row in text, row
    late = round((1 - per["locked"]) * per["runs"])
    later = f"{late} of {per['runs']} runs locked later, all of them" if late else "every run"
    assert (f"Over all {per['runs']} runs: {per['locked']:.1%} locked within 30 periods with the rates per period (target 99 %: "
            f"{'met' if per['locked'] >= 0.99 else 'not met'}, {later} within {math.ceil(per['max_periods'])} periods), "
            f"{sec['locked']:.1%} with them per second") in flat
    off = d["per_period_no_fll"]  # the same without its frequency-locked loop
    assert (f"without it {off['locked']:.1%} locked within 30 periods (median {off['median_periods']:.1f}, worst "
            f"{off['max_periods']:.1f} periods;") in flat
    assert f"with it every run, median {per['median_periods']:.1f} periods, worst {per['max_periods']:.1f}." in flat
    assert per["locked"] == 1.0 and "fll_gain=0.5" in per["config"] and "fll_gain=0.0" in off["config"]
    assert all(abs(r - 1) < 0.02 for v in per["by_freq"].values() for r in v["final_ratio_unlocked"])  # "locked later"
    assert "per_period=True" in per["config"] and "per_period=False" in sec["config"]
    readme = " ".join(README.split())
    assert (f"locks onto the fundamental of inputs whose second harmonic dominates at every frequency of 0.1-2 Hz: "
            f"{per['locked']:.1%} of {per['runs']} runs within 30 periods, the default {sec['locked']:.1%} "
            "(none below 0.7 Hz") in readme
    assert all(v["locked"] == 0 for f, v in sec["by_freq"].items() if float(f) < 0.7)  # "none below 0.7 Hz"
    pace = _data("bench_pace_step.json")["per period"]
    assert (f"after a step of a leader's pace by 0.5x-2x it is within 2 % again in {pace['median_periods']:.1f} periods "
            f"median, {pace['max_periods']:.1f} worst") in readme


def test_phase_offset_figures_are_docs_phase_offset_json():
    """README "Status" and docs/design.md (the detector table and 'Input normalisation'): the knee leaders'
    phase-offset spread, ``benchmarks/phase_offset.py --n 6 --peer-n 3``'s ``docs/phase_offset.json``."""
    d = _data("phase_offset.json")
    design = " ".join((ROOT / "docs" / "design.md").read_text().split())
    readme = " ".join(README.split())
    default, kappa8, paper, peer = d["default"], d["kappa8"], d["paper"], d["peer"]
    runs = default["runs"]

    def on(r):
        return round(r["locked"] * r["runs"])

    grid = "| 50/50 | 50/50 | 50/50 | 50/50 |"
    assert f"| default (kappa 6, detector) {grid} {default['spread']:.4f} rad, {on(default)}/{runs} |" in design
    assert f"| kappa 8, detector {grid} {kappa8['spread']:.3f} rad, {on(kappa8)}/{runs} |" in design
    assert f"| paper-faithful | 30/50 | 31/50 | 7/50 | 5/50 | {paper['spread']:.3f} rad, {on(paper)}/{runs} |" in design
    per = d["per_period"]
    lock = _data("lock_rates.json")
    cells = {name: " | ".join(f"{round(lock[name]['by_signal'][s] * 50)}/50" for s in ("cosine", "harmonics", "dominant_2nd",
                                                                                      "knee")) for name in lock}
    assert (f"| per period (`PER_PERIOD_OSCILLATOR`: kappa 4, detector, frequency-locked loop) | {cells['per_period']} | "
            f"{per['spread']:.4f} rad, {on(per)}/{runs} |") in design
    assert f"| per period, no frequency-locked loop | {cells['per_period_no_fll']} | |" in design
    assert f"offset spread is {per['spread']:.4f} rad against the default's {default['spread']:.4f}" in design
    for name, row in (("default", "default (kappa 6, detector)"), ("kappa8", "kappa 8, detector"),
                      ("no_detector", "kappa 6, no detector"), ("kappa20_no_detector", "kappa 20, no detector"),
                      ("paper", "paper-faithful")):
        assert f"| {row} | {cells[name]} |" in design, name
    stuck = lock["per_period_no_fll"]["unlocked_final_hz"]["knee"]
    assert len(stuck) == 1 and f"one knee-profile run ends at {stuck[0]:.2f} Hz" in design
    per_freq = default["spread_per_freq"]
    assert (f"it is {min(per_freq):.4f}-{max(per_freq):.4f} rad at every frequency and {default['spread']:.4f} rad over all "
            f"{runs} runs") in design
    assert f"one number to {default['spread']:.4f} rad over {runs} runs after 60 s" in readme
    assert (f"{peer['spread']:.3f} rad over {peer['runs']} runs); paper-faithful {paper['spread']:.3f} rad, "
            f"{on(paper)} of {runs}") in readme
    assert max(abs(m) for m in default["mean_per_freq"]) <= 0.0003  # "within 0.0003 rad of the common one"


def test_quick_start_timings_are_docs_bench_quickstart_json():
    """README "Quick start": the first and the cached run and the per-step costs are ``benchmarks/quickstart.py``'s
    ``docs/bench_quickstart.json`` (the first run within the 15 s it is meant to take)."""
    d = _data("bench_quickstart.json")
    fr, lp = d["first_run"], d["loop"]["us_per_step"]
    text = " ".join(README.split())
    first, warm = fr["runs"]
    assert first["cache"] == "empty" and warm["cache"] == "warm" and first["wall_s"] <= 15.0
    assert any("in the background" in line for line in first["progress"])
    for phrase in (f"this takes {first['wall_s']:.1f} s the first time", f"background {fr['background_build_done_s']:.0f} s after",
                   f"and {warm['wall_s']:.1f} s once the package is cached",
                   f"the loop above {lp['user loop (Quick start)']:.0f} us",
                   f"on `\"aoti\"` {lp['FusedStep(aoti)']:.1f} us, on `\"eager\"` {lp['FusedStep(eager)']:.0f} us"):
        assert phrase in text, phrase
    perf = " ".join((ROOT / "docs" / "performance.md").read_text().split())
    for phrase in (f"({d['loop']['aoti_build_s']:.1f} s for the Quick start's step",
                   f"user runs it, {first['wall_s']:.1f} s wall the first time (empty cache; the background build done "
                   f"{fr['background_build_done_s']:.0f} s after the start) and {warm['wall_s']:.1f} s the second"):
        assert phrase in perf, phrase
    step = _data("bench_step.json")["seconds_per_step"]
    ref = "pcmp_torch reference (modules, eager, {})"
    slower = step[ref.format("autograd on")] / step[ref.format("inference_mode")]
    assert f"{slower:.1f}x slower on the 7-DOF step" in text


def test_pace_step_table_is_docs_bench_pace_step_json():
    """docs/leader.md, "Changes of pace": the re-lock table and its totals are ``benchmarks/pace_step.py``'s
    ``docs/bench_pace_step.json``."""
    d = _data("bench_pace_step.json")
    text = (ROOT / "docs" / "leader.md").read_text()
    on, off = d["per period"], d["per period, no FLL"]
    for shape, by in on["by_shape"].items():
        for r, a in by.items():
            b = off["by_shape"][shape][r]
            row = f"| {shape} | {float(r):g}x | {a['median']:.1f} / {a['max']:.1f} | {b['median']:.1f} / {b['max']:.1f} |"
            assert row in text, row
    flat = " ".join(text.split())
    assert (f"Over all {on['runs']} runs: median {on['median_periods']:.1f} and worst {on['max_periods']:.1f} periods with the "
            f"loop, {off['median_periods']:.1f} and {off['max_periods']:.1f} without it.") in flat
    assert f"{on['runs'] // 18} per shape and step" in flat and on["locked_at_step"] == on["runs"]
    assert "fll_gain=0.5" in on["config"] and "fll_gain=0.0" in off["config"]


def test_elbow_leader_table_is_docs_elbow_leader_metrics_json():
    """docs/leader.md, "The elbow led by a leader": ``reproduce elbow-leader``'s ``metrics.json``, stored as
    ``docs/elbow_leader_metrics.json``."""
    m = _data("elbow_leader_metrics.json")
    flat = " ".join((ROOT / "docs" / "leader.md").read_text().split())
    assert not m["quick"] and m["paces_hz"] == [0.45, 0.3, 0.2, 0.1, 0.2, 0.3]
    for f, v in m["per_pace"].items():
        row = (f"| {f} Hz | {v['sse_no_feedforward']:.4g} | {v['sse_end_of_learning']:.3g} | {v['sse_validation']:.3g} | "
               f"{v['validation_over_no_feedforward']:.2g} |")
        assert row in flat, row
    for phrase in (f"gain {m['leader_gain']:.2f}, offset {m['leader_offset_rad']:.3f} rad",
                   f"{m['periods_per_pace']} periods each", f"synchronised after {m['sync_time_s']:.1f} s",
                   f"Over the frozen pass: {m['validation_over_no_feedforward']:.2g} of the pass without feed-forward",
                   f"synchronised {m['synced_share_learning']:.0%} of the learning passes' time",
                   f"one number to {m['offset_spread_rad']:.4f} rad over all {len(m['plateaus'])} plateaus",
                   f"{m['saturations']} steps saturated", f"{m['wall_s']:.0f} s on this machine",
                   f"{m['per_pace']['0.45']['validation_over_no_feedforward']:.1%} of no feed-forward"):
        assert phrase in flat, phrase
    others = [v["validation_over_no_feedforward"] for f, v in m["per_pace"].items() if f != "0.45"]
    assert max(others) < 1e-5  # "where the others are below 1e-5"
    first = m["plateaus"][len(m["paces_hz"]):2 * len(m["paces_hz"])]  # the first learning pass
    assert sum(r["saturations"] for r in first) == m["saturations"]  # "all in the first learning pass"
    assert m["oscillator_config"]["fll_gain"] == 0.5 and m["monitor"] == {"window": 1.5, "per_period": True}
    readme = " ".join(README.split())
    assert f"the frozen pass tracks at {m['validation_over_no_feedforward']:.2g} of the pass without feed-forward" in readme


def test_stop_go_table_is_docs_bench_stop_go_json():
    """docs/leader.md, "Stop and go": the re-lock table is ``benchmarks/stop_go.py``'s ``docs/bench_stop_go.json``."""
    d = _data("bench_stop_go.json")
    text = (ROOT / "docs" / "leader.md").read_text()
    for name in ("leader (kappa 4)", "per period", "per period, no FLL", "default (kappa 6)", "per period, held",
                 "leader (kappa 4), held"):
        r = d[name]
        row = (f"| {name} | {r['median_periods']:.1f} | {r['max_periods']:.1f} | {r['within_5']:.3f} | {r['within_8']:.3f} | "
               f"{r['offset_spread_before']:.4f} | {r['offset_spread_after']:.4f} |")
        assert row in text, row
    assert f"{d['default (kappa 6)']['runs']} runs per oscillator" in " ".join(text.split())
    r = d["per period, held"]
    assert (f"re-locks in {r['median_periods']:.1f} periods median (target 5: {'met' if r['median_periods'] <= 5 else 'not met'}), "
            f"worst {r['max_periods']:.1f} (target 8: {'met' if r['max_periods'] <= 8 else 'not met'}; {r['within_8']:.1%} of runs "
            "within 8)") in " ".join(text.split())


def test_performance_step_targets_are_docs_bench_step_json():
    """docs/performance.md, "One control step": the ratios stated against the targets are ``docs/bench_step.json``'s."""
    d = _data("bench_step.json")["ratios_to_mp_euler"]
    text = " ".join((ROOT / "docs" / "performance.md").read_text().split())
    ref = "pcmp_torch reference (modules, eager{})"
    for phrase in (f"the default AOTInductor step is {d['pcmp_torch fused, aoti']:.2f}x",
                   f"one {d['pcmp_torch fused, aoti unsafe']:.2f}x (target <= 1.0",
                   f"modules {d[ref.format('')]:.2f}x under `no_grad`, {d[ref.format(', inference_mode')]:.2f}x under"):
        assert phrase in text, phrase


def _sweep_figures() -> tuple[list[str], dict]:
    """The rows of the sweep tables (README "Sweeps", docs/sweeps.md) rendered from ``docs/sweep_scaling.json``
    and its part-1 records by name."""
    d = _data("sweep_scaling.json")
    names = {("eager", ""): "eager", ("compile", ""): "compile",
             ("aoti", "cold"): "aoti, empty package cache (first sweep: the step is built)",
             ("aoti", "warm"): "aoti, package cached (every later sweep of this configuration)"}
    part1 = {f"{r['backend']} {r['cache']}".strip(): r for r in d["sweep_32"]}
    rows = [f"| {names[(r['backend'], r['cache'])]} | {r['wall_s']:.1f} | {r['robot_s_per_wall_s']:.1f} |"
            for r in d["sweep_32"]]
    rows += [f"| {r['batch']} | {r['start_s']:.1f} | {r['us_per_step']:.0f} | {r['robot_s_per_wall_s']:.1f} | "
             f"{r['per_run_real_time']:.2f} |" for r in d["scaling"]]
    a, b = d["load_average_1min"]
    rows.append(f"Load average (1 min) at the start and the end of the benchmark: {a:.1f}, {b:.1f}")
    assert {r["learner"] for r in d["sweep_32"]} == {"memory"}  # the LWR-4's default, as the text says
    return rows, part1


def test_sweep_tables_and_targets_are_docs_sweep_scaling_json():
    """README "Sweeps", docs/sweeps.md "Throughput" and docs/performance.md: ``benchmarks/sweep.py``'s
    ``docs/sweep_scaling.json`` (tables, the target statements and the figures they quote)."""
    rows, p = _sweep_figures()
    sweeps = (ROOT / "docs" / "sweeps.md").read_text()
    for row in rows:
        assert row in README and row in sweeps, row
    cold, warm = p["aoti cold"], p["aoti warm"]
    met = "met" if warm["robot_s_per_wall_s"] >= 100 else "not met"
    claim = (f"with the step's package cached {warm['robot_s_per_wall_s']:.1f} ({met}), a configuration's first sweep "
             f"{cold['robot_s_per_wall_s']:.1f} (not met)")
    assert cold["robot_s_per_wall_s"] < 100
    build = cold["wall_s"] - warm["wall_s"]
    cost = f"the build, ~{build:.0f} s, is {build / warm['wall_s']:.0f}x the cached sweep's {warm['wall_s']:.1f} s"
    perf = " ".join((ROOT / "docs" / "performance.md").read_text().split())
    for text in (" ".join(README.split()), " ".join(sweeps.split())):
        assert claim in text and cost in text
    assert (f"the 32-run sweep takes {cold['wall_s']:.1f} s with an empty cache ({cold['robot_s_per_wall_s']:.1f} "
            f"robot-s per wall second) and {warm['wall_s']:.1f} s with the package of the first sweep "
            f"({warm['robot_s_per_wall_s']:.1f})") in perf


def _g(x: float) -> str:
    """Three significant digits, as the Fig 6 table writes them."""
    return f"{float(f'{x:.3g}'):g}"


def test_fig6_table_and_claim_are_the_full_runs_phase_shift_entry():
    """docs/leader.md, "Fig 6 as the paper means it" (every row) and README's Fig 6 claim: entry ``phase-shift`` of
    ``docs/full_run_metrics.json`` (``python -m pcmp_torch reproduce phase-shift``)."""
    m = _data("full_run_metrics.json")["phase-shift"]
    assert not m["quick"] and m["starts"] == 20 and m["freqs_hz"] == [1.0, 0.75]
    leader = " ".join((ROOT / "docs" / "leader.md").read_text().split())
    readme = " ".join(README.split())
    for key, s in m["summary"].items():
        osc, f = key.split("/")
        name = ("P-AFO" if osc == "PAFO" else "AFO") + f" / {f}" + (" (trained)" if f == "1.0" else "")
        e, t = s["sse"], s["sync_time_s"]
        row = (f"| {name} | {s['runs']} | {s['synced']} | {_g(e['mean'])} | {_g(e['min'])} | {_g(e['max'])} | "
               f"{_g(e['max'] / e['min'])} | {s['phase_offset_mean_rad']:.3f} | {s['phase_offset_spread_rad']:.3f} | "
               f"{t['min']:.1f}-{t['max']:.1f} |")
        assert row in leader, row
    p = [r["phase_offset_rad"] for r in m["runs"] if r["oscillator"] == "PAFO" and r["freq_hz"] == 1.0]
    a = [r["phase_offset_rad"] for r in m["runs"] if r["oscillator"] == "AFO" and r["freq_hz"] == 1.0 and r["sse"] is not None]
    s1 = m["summary"]["PAFO/1.0"]
    assert (f"SSE per period at 1 Hz P-AFO {_g(s1['sse']['min'])}-{_g(s1['sse']['max'])} (all {s1['synced']} synchronised, "
            f"offsets {min(p):.3f} to {max(p):.3f} rad), AFO {_g(m['summary']['AFO/1.0']['sse']['min'])}-"
            f"{_g(m['summary']['AFO/1.0']['sse']['max'])} ({m['summary']['AFO/1.0']['synced']} of 20 synchronised, offsets "
            f"{min(a):.2f} to {max(a):.2f} rad)") in readme
    assert s1["synced"] == 20 and max(abs(v) for v in p) < 0.05  # "synchronises from every start", the unique phase


def test_reproduce_all_time_is_the_full_runs_wall_times():
    """README "Reproducing the paper": the minutes of ``reproduce all`` are the sum of its experiments' ``wall_s`` in
    ``docs/full_run_metrics.json`` and ``docs/elbow_leader_metrics.json`` (one run's ``metrics.json``)."""
    full, el = _data("full_run_metrics.json"), _data("elbow_leader_metrics.json")
    parts = [full[k] for k in ("afo", "swing", "phase-shift", "elbow")] + [el]
    assert not any(p["quick"] for p in parts)
    total = sum(p["wall_s"] for p in parts)
    assert f"reproduce all --out runs/full     # {total / 60:.0f} min on 2 cores, timed as one run" in README


def test_mutation_table_and_readme_score_are_docs_mutation_json():
    """docs/mutation.md's per-module table and the README's score: ``benchmarks/mutation.py``'s ``docs/mutation.json``
    (one pass; killed includes timeouts; a module's "mutants" are all of it, "judged" those the run reached)."""
    d = _data("mutation.json")
    text = (ROOT / "docs" / "mutation.md").read_text()
    assert d["command"].startswith("OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/mutation.py --out ")  # all modules
    uncovered: dict[str, int] = {}
    for m in d["mutants"]:
        uncovered[m["module"]] = uncovered.get(m["module"], 0) + (m["stage"] == "uncovered")
        assert m["outcome"] in ("killed", "survived", "timeout") and not m["rerun"]  # one pass: nothing judged again
    assert len(d["mutants"]) == d["run"]
    for mod, r in d["per_module"].items():
        killed, n = r["killed"] + r["timeout"], r["killed"] + r["timeout"] + r["survived"]
        row = (f"| {mod.removeprefix('pcmp_torch/')} | {d['mutants_per_module'][mod]} | {n} | {killed} | {r['survived']} | "
               f"{uncovered[mod]} | {100 * r['score']:.1f}% |")
        assert row in text, row
    survived = sum(r["survived"] for r in d["per_module"].values())
    total = (f"| **{len(d['per_module'])} modules** | {sum(d['mutants_per_module'][m] for m in d['per_module'])} | {d['run']} | "
             f"{d['killed']} | {survived} | {sum(uncovered.values())} | {100 * d['score']:.1f}% |")
    assert total in text, total
    for mod, n in {**d["not_mutated"], **{m: n for m, n in d["mutants_per_module"].items() if m not in d["per_module"]}}.items():
        assert f"`{mod.removeprefix('pcmp_torch/')}` ({n})" in text, mod
    minutes = f"{d['elapsed_seconds'] / 60:.0f} minutes"
    readme = " ".join(README.split())
    assert f"{d['killed']} of {d['run']} judged mutants killed ({100 * d['score']:.1f}%)" in readme and minutes in readme
    assert minutes in " ".join(text.split())


def test_mutation_after_the_run_table_is_docs_mutation_after_json():
    """docs/mutation.md, "After the run": the modules judged again with the tests added during the run."""
    d = _data("mutation_after.json")
    text = (ROOT / "docs" / "mutation.md").read_text()
    assert d["command"].startswith("OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/mutation.py --out ")
    assert all(not m["rerun"] for m in d["mutants"]) and len(d["mutants"]) == d["run"]
    before = _data("mutation.json")["per_module"]
    for mod, r in d["per_module"].items():
        killed, n = r["killed"] + r["timeout"], r["killed"] + r["timeout"] + r["survived"]
        assert n == d["mutants_per_module"][mod]  # every mutant of the module
        uncovered = sum(m["module"] == mod and m["stage"] == "uncovered" for m in d["mutants"])
        row = (f"| {mod.removeprefix('pcmp_torch/')} | {n} | {killed} | {r['survived']} | {uncovered} | "
               f"{100 * before[mod]['score']:.1f}% | {100 * r['score']:.1f}% |")
        assert row in text, row
