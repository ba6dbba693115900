"""Command-line interface: ``python -m pcmp_torch learn ...``, ``python -m pcmp_torch sweep ...``.

The help and the argument errors (everything :func:`main` checks before it runs a subcommand) answer at once:
this module imports no torch, MuJoCo or NumPy (the package face, ``pcmp_torch/__init__.py``, is lazy), the
parser's choices are the plain tuples of :mod:`pcmp_torch._cli_choices` (tests/test_cli.py holds them equal to
the library's own), and each subcommand imports what it runs inside its function.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import math
import sys
import time
from pathlib import Path

from ._cli_choices import (
    BACKENDS,
    ENGINES,
    FREQ_BASES,
    FUSED_BACKENDS,
    LEARNERS,
    MAX_BITS,
    PRESETS,
    RATES,
    ROBOTS,
    SIGNALS,
    TASK_PRESETS,
    VELOCITIES,
)


@contextlib.contextmanager
def _checked_run(out: Path, robot: str | None):
    """Run the block with MuJoCo's warnings going to ``out/mujoco_log.txt``; then exit non-zero naming the
    time and the joint (of ``robot``'s model) when the simulation went wrong
    (:class:`~pcmp_torch.sim.log.SimulatorLog`)."""
    from .robots import load_model
    from .sim.log import SimulatorLog

    with SimulatorLog(out / "mujoco_log.txt") as log:
        yield
    problem = log.problem(None if robot is None else load_model(robot))
    if problem:
        raise SystemExit(f"the simulation went wrong: {problem}")


def _check_finite(rows: list[dict], what: str) -> None:
    """Exit non-zero naming the first record (its time) whose SSE is not finite."""
    for r in rows:
        if not math.isfinite(r["sse"]):
            raise SystemExit(f"{what}: non-finite tracking error in the period ending at t={r['t']:.3f} s "
                             f"({r['freq_hz']} Hz, period {r['period']})")


def _apply_preset(args: argparse.Namespace) -> None:
    """Fill in the parts of ``--preset`` (default: the robot's task's, :data:`TASK_PRESETS`) that no option gave:
    learner, signal, P-TP structure and rate; a learner given without ``--rate`` runs at its own default rate
    (:data:`RATES`), not at the preset's learner's."""
    if args.preset is None:
        args.preset = TASK_PRESETS[args.robot]
    preset = PRESETS[args.preset]
    if not hasattr(args, "rate"):
        args.rate = preset["rate"] if getattr(args, "learner", preset["learner"]) == preset["learner"] else None
    for key, value in preset.items():
        if getattr(args, key, None) is None:
            setattr(args, key, value if key != "rate" else RATES[args.learner])


def _config(args: argparse.Namespace) -> dict:
    """The run's learning configuration (the parts of a preset) from the parsed options."""
    return {k: getattr(args, k) for k in PRESETS["paper"]}


def _learn(args: argparse.Namespace) -> int:
    import torch
    from tqdm import tqdm

    from .experiments import learning, plots
    from .presets import describe
    from .runtime.records import sse_ratio
    from .tasks import TASKS

    torch.set_num_threads(1)
    task = TASKS[args.robot]()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.leader is not None:
        return _learn_from_leader(args, task, out)
    skill = learning.make_skill(task, 2 * math.pi * args.freq[0], freq_basis=args.freq_basis)
    total = len(args.freq) * args.periods
    tic = time.perf_counter()
    if args.backend in ("compile", "aoti"):
        print(f"compiling the fused control step ({args.backend}) ...", file=sys.stderr)
    with _checked_run(out, task.robot), tqdm(total=total, unit="period", desc=f"learning on {args.robot}",
                                             file=sys.stderr) as bar:
        log = learning.run(task, skill, args.freq, args.periods, rate=args.rate, progress=bar.update,
                           backend=args.backend, learner=args.learner, signal=args.signal, plant=_sensed_plant(args, task))
    _check_finite(log.periods, "learn")
    wall = time.perf_counter() - tic
    print(f"{'freq [Hz]':>9} {'period':>6} {'learning':>8} {'SSE [rad^2]':>12} {'saturations':>11}")
    for r in log.periods:
        print(f"{r['freq_hz']:>9.3g} {r['period']:>6d} {str(r['learning']):>8} {r['sse']:>12.4g} {r['saturations']:>11d}")
    metrics = {"robot": args.robot, "freqs_hz": args.freq, "periods": args.periods, "wall_s": wall,
               "sim_s": log.t[-1], "per_period": log.periods, "sse_ratio": {}}
    for f in args.freq:
        ratio = sse_ratio([r for r in log.periods if r["freq_hz"] == f])
        if ratio is not None:
            metrics["sse_ratio"][str(f)] = ratio
    for f, ratio in metrics["sse_ratio"].items():
        print(f"{f} Hz: SSE without learning / after learning = {ratio:.1f}x")
    with _checked_run(out, task.robot):
        _no_ff_and_validation(args, task, skill, log, metrics)
    print(f"simulated {log.t[-1]:.1f} s in {wall:.1f} s wall ({log.t[-1] / wall:.2f}x real time, "
          f"back end {args.backend}, compile included)")
    metrics["config"] = describe(_config(args), skill, backend=args.backend, dt=1e-3, sensors=_sensed(args))
    skill.save(out / "skill.pt", robot=task.robot, dt=1e-3, compensation=task.compensation, config=metrics["config"])
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    for path in plots.learning_plots(log, out, freq_basis=args.freq_basis):
        print(f"wrote {path}")
    print(f"wrote {out / 'skill.pt'} and {out / 'metrics.json'}")
    return 0


def _learn_from_leader(args: argparse.Namespace, task, out: Path) -> int:
    """``learn --leader FILE.csv``: the runner driven by a recorded leader (:class:`~pcmp_torch.runtime.sources.RecordedSource`,
    :class:`~pcmp_torch.runtime.leader.SourceLeader`) for the recording's length, learning once synchronised; writes
    the skill, ``metrics.json`` (sync time, engaged and disengaged intervals, per-window records), ``log.npz`` (per step
    ``t``, ``leader``, ``phase``, ``omega``, ``engaged``, ``q``, ``p_d``) and the plots."""
    import numpy as np
    import torch
    from tqdm import tqdm

    from .experiments import learning, plots, swing
    from .oscillator import PAFO
    from .presets import describe
    from .runtime import Runner
    from .runtime.leader import SourceLeader
    from .runtime.sources import RecordedSource

    try:
        source = RecordedSource.from_csv(args.leader)
    except (OSError, ValueError) as exc:
        raise SystemExit(f"--leader: {exc}") from None
    leader = SourceLeader(source)
    f0 = leader.freq_hz(0.0)
    # the oscillator of the library's measured-leader experiments (pcmp_torch.experiments.swing.LEADER_OSCILLATOR)
    skill = learning.make_skill(task, 2 * math.pi * f0, PAFO(**swing.LEADER_OSCILLATOR), freq_basis=args.freq_basis)
    tic = time.perf_counter()
    with _checked_run(out, task.robot):
        runner = Runner(task, skill, rate=args.rate, backend=args.backend, learner=args.learner, signal=args.signal,
                        leader=leader, plant=_sensed_plant(args, task))
        with tqdm(total=round(source.duration * f0), unit="window", desc=f"following {Path(args.leader).name}",
                  file=sys.stderr) as bar:
            runner.execute(leader.freq_hz, seconds=source.duration, log_every=1, progress=bar.update)
    log = runner.log
    _check_finite(log.periods, "learn")
    wall = time.perf_counter() - tic
    t = np.asarray(log.t)
    sync = leader.sync_time
    engaged = t >= sync if sync is not None else np.zeros(len(t), dtype=bool)
    end = float(t[-1])
    np.savez(out / "log.npz", t=t, leader=np.array([source.measure(float(x)) for x in t]), phase=np.asarray(log.phase),
             omega=np.asarray(log.omega), engaged=engaged, q=torch.stack(log.q).numpy(), p_d=torch.stack(log.p_d).numpy())
    config = describe(_config(args), skill, leader=str(args.leader), backend=args.backend, dt=1e-3,
                      sensors=_sensed(args))
    metrics = {"robot": args.robot, "leader": str(args.leader), "leader_freq_hz": f0, "duration_s": source.duration,
               "wall_s": wall, "sync_time_s": sync,
               "engaged_intervals_s": [] if sync is None else [[sync, end]],
               "disengaged_intervals_s": [[0.0, end if sync is None else sync]], "per_period": log.periods,
               "config": config}
    print(f"{'t [s]':>7} {'freq [Hz]':>9} {'learning':>8} {'SSE [rad^2]':>12}")
    for r in log.periods:
        print(f"{r['t']:>7.2f} {r['freq_hz']:>9.3g} {str(r['learning']):>8} {r['sse']:>12.4g}")
    print("synchronised at " + (f"{sync:.2f} s" if sync is not None else "no time: never (the robot held its start pose)"))
    skill.save(out / "skill.pt", robot=task.robot, dt=1e-3, compensation=task.compensation, config=config)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    for path in plots.learning_plots(log, out, freq_basis=args.freq_basis):
        print(f"wrote {path}")
    print(f"wrote {out / 'skill.pt'}, {out / 'metrics.json'} and {out / 'log.npz'}")
    return 0


def _sensed(args: argparse.Namespace) -> dict | None:
    """The ``--sensor-*`` options as sensor options, or ``None`` when none is given (the exact state)."""
    if args.sensor_noise == 0.0 and args.sensor_bits is None and args.velocity == "true":
        return None
    return {"noise_std": args.sensor_noise, "bits": args.sensor_bits, "velocity": args.velocity}


def _sensed_plant(args: argparse.Namespace, task):
    """The task's MuJoCo plant seen through the ``--sensor-*`` options (:class:`~pcmp_torch.runtime.sensors.SensedPlant`),
    or ``None`` (the plant's exact state) when none is given."""
    if _sensed(args) is None:
        return None
    from .runtime.sensors import SensedPlant
    from .sim import MujocoPlant

    plant = MujocoPlant(task.robot, compensation=task.compensation, timestep=1e-3)
    return SensedPlant(plant, **_sensed(args))


def _no_ff_and_validation(args: argparse.Namespace, task, skill, log, metrics: dict) -> None:
    """``metrics["sse_no_ff"]`` for every training and validation frequency, the last learning period's SSE
    against it, and (``--validate``) the frozen skill's SSE at each validation frequency. These short frozen
    runs use the reference back end (a fused back end would compile a step for each)."""
    from .experiments import learning

    rows = learning.validate(task, skill, args.validate)  # frozen and no-FF at each validation frequency
    metrics["sse_no_ff"] = {str(r["freq_hz"]): r["sse_no_ff"] for r in rows}
    empty = learning.without_feedforward(skill)
    for f in args.freq:
        if str(f) not in metrics["sse_no_ff"]:
            metrics["sse_no_ff"][str(f)] = learning.frozen_sse(task, empty, f)["sse"]
    metrics["sse_learned_vs_no_ff"] = {}
    for f in args.freq:
        last = [r for r in log.periods if r["freq_hz"] == f][-1]["sse"]
        metrics["sse_learned_vs_no_ff"][str(f)] = last / metrics["sse_no_ff"][str(f)]
        print(f"{f} Hz: last learning period SSE / no feed-forward = {metrics['sse_learned_vs_no_ff'][str(f)]:.4f}")
    if args.validate:
        for r in rows:
            r["trained"] = r["freq_hz"] in args.freq
            print(f"validation {r['freq_hz']} Hz (learning off): SSE {r['sse_frozen']:.4g} = "
                  f"{r['ratio_to_no_ff']:.4f} of no feed-forward")
        metrics["validation"] = rows


def _sweep(args: argparse.Namespace) -> int:
    import torch
    from tqdm import tqdm

    from .runtime import sweep
    from .tasks import TASKS

    torch.set_num_threads(1)
    n = len(args.freq) * len(args.rate)
    if args.backend == "compile":
        print("compiling the per-run fused control step (torch.compile) ...", file=sys.stderr)
    with _checked_run(Path(args.out), TASKS[args.robot]().robot), \
            tqdm(total=n * args.periods, unit="period", desc=f"sweep of {n} runs on {args.robot}", file=sys.stderr) as bar:
        res = sweep.sweep(args.robot, args.freq, args.rate, args.periods, engine=args.engine, chunks=args.chunks,
                          backend=args.backend, freq_basis=args.freq_basis, nthread=args.threads, progress=bar.update,
                          learner=args.learner, sensors=_sensed(args))
    bad = [r for r in res["runs"] if not math.isfinite(r["sse_ratio"])]
    if bad:
        raise SystemExit(f"sweep: non-finite SSE ratio in {len(bad)} run(s), first at {bad[0]['freq_hz']} Hz, "
                         f"rate {bad[0]['rate']}")
    print(f"{'freq [Hz]':>9} {'rate' if args.learner == 'memory' else 'rate [1/s]':>10} {'SSE ratio':>10} {'saturations':>11}")
    for r in res["runs"]:
        print(f"{r['freq_hz']:>9.3g} {r['rate']:>10.3g} {r['sse_ratio']:>10.3g} {r['saturations']:>11d}")
    print(f"simulated {res['sim_s']:.1f} robot-s in {res['wall_s']:.1f} s wall ({res['sim_s'] / res['wall_s']:.1f} "
          f"robot-s per wall s, {args.engine}, back end {args.backend}, start-up included)")
    for path in sweep.write(res, Path(args.out)):
        print(f"wrote {path}")
    return 0


EXPERIMENTS = ("afo", "swing", "phase-shift", "elbow", "elbow-leader")


def _reproduce(args: argparse.Namespace) -> int:
    import torch

    from .experiments import afo, elbow, elbow_leader, swing
    from .tasks import swing_task

    torch.set_num_threads(1)
    names = EXPERIMENTS if args.experiment == "all" else (args.experiment,)
    out = Path(args.out)
    results = {}
    for name in names:
        config = {} if args.preset is None else dict(PRESETS[args.preset])
        sub = out / name
        sub.mkdir(parents=True, exist_ok=True)
        tic = time.perf_counter()
        print(f"== {name}{' (quick)' if args.quick else ''}", flush=True)
        with _checked_run(sub, None):
            if name == "afo":
                m = afo.run(sub, quick=args.quick)
            elif name == "swing":
                m, skills = swing.run(sub, quick=args.quick, **config)
                task = swing_task()
                config = {"experiment": "swing", **{k: m[k] for k in ("learner", "signal", "freq_basis", "rate")}}
                for f, skill in skills.items():
                    skill.save(sub / f"skill_{f}hz.pt", robot=task.robot, dt=1e-3, compensation=task.compensation,
                               config=config)
            elif name == "phase-shift":
                m = swing.run_phase_shift(sub, quick=args.quick)  # measured leader: learns its own skill
            elif name == "elbow-leader":  # the leader sets the pace; the elbow task's own configuration
                m = elbow_leader.run(sub, quick=args.quick, progress=lambda line: print(line, flush=True))
            else:
                m = elbow.run(sub, quick=args.quick, **config)
        m["preset"] = args.preset or "the experiment's own"
        m["wall_s"] = time.perf_counter() - tic
        m["quick"] = args.quick
        (sub / "metrics.json").write_text(json.dumps(m, indent=2))
        results[name] = m
        print(json.dumps({k: v for k, v in m.items() if k != "figures"}, indent=1))
    (out / "metrics.json").write_text(json.dumps(results, indent=2))
    print(f"wrote {out / 'metrics.json'}")
    return 0


def _replay(args: argparse.Namespace) -> int:
    import torch

    from .experiments import learning
    from .tasks import TASKS

    torch.set_num_threads(1)
    task = TASKS[args.robot]()
    skill = _read_skill(args.skill, task, args.allow_other_robot)
    runner = learning.Runner(task, skill)
    with _checked_run(Path(args.out), task.robot):
        recs = runner.execute(args.freq, periods=args.periods, learn=False)
        empty = learning.without_feedforward(skill)  # the same motion with tau_f = 0
        base = learning.Runner(task, empty).execute(args.freq, periods=args.periods, learn=False)
    _check_finite(recs, "replay")
    print(f"{'period':>6} {'SSE [rad^2]':>12} {'saturations':>11}")
    for r in recs:
        print(f"{r['period']:>6d} {r['sse']:>12.4g} {r['saturations']:>11d}")
    ratio = base[-1]["sse"] / recs[-1]["sse"]
    print(f"replayed skill: last-period SSE {recs[-1]['sse']:.4g} vs {base[-1]['sse']:.4g} without feed-forward "
          f"({ratio:.1f}x better)")
    return 0


def _read_skill(path: str, task, allow_other_robot: bool):
    """A :meth:`PCMP.save` file (the whole skill rebuilt from it) learned on ``task``'s robot, or exit non-zero
    naming the file and what is wrong with it."""
    from .primitive import PCMP

    try:
        skill = PCMP.load(path, robot=task.robot, allow_other_robot=allow_other_robot)
    except (ValueError, FileNotFoundError) as exc:
        raise SystemExit(f"SKILL: cannot use {path}: {exc}") from None
    if skill.n_dof != task.n:
        raise SystemExit(f"SKILL: {path} is a {skill.n_dof}-joint skill, the robot has {task.n} joints")
    return skill


def _deploy(args: argparse.Namespace) -> int:
    import torch

    from .deploy import deploy
    from .tasks import TASKS

    torch.set_num_threads(1)
    task = TASKS[args.robot]()
    _read_skill(args.skill, task, args.allow_other_robot)  # a readable skill for this robot, or exit
    faults = None
    if args.faults is not None:
        from .faults import schedule

        faults = schedule(args.steps, task.n, seed=args.faults)
    with _checked_run(Path(args.out), task.robot):
        r = deploy(args.robot, args.skill, args.freq, args.steps, args.out, build_dir=args.build_dir,
                   allow_other_robot=args.allow_other_robot, faults=faults, learner=args.learner, rate=args.rate)
    print(f"C++ P-CMP step: p50 {r['p50_us']:.1f} us, p99 {r['p99_us']:.1f} us, max {r['max_us']:.1f} us; "
          f"loop iteration: p50 {r['iter_p50_us']:.1f} us, p99 {r['iter_p99_us']:.1f} us, max {r['iter_max_us']:.1f} us")
    print(f"max |q_cpp - q_python| = {r['max_abs_q_diff']:.3g} rad over {r['steps']} steps; events {r['events']}; "
          f"{r['non_finite_torques']} non-finite torques")
    print(f"wrote {Path(args.out) / 'latency.json'}")
    return 0


def _sensor_options(p: argparse.ArgumentParser) -> None:
    """The ``--sensor-*`` and ``--velocity`` options: the robots seen through their sensors."""
    p.add_argument("--sensor-noise", type=float, default=0.0, metavar="RAD",
                   help="std of the Gaussian noise on the measured joint positions (rad; runtime.sensors.SensedPlant)")
    p.add_argument("--sensor-bits", type=int, default=None, metavar="BITS",
                   help="quantise the measured positions to 2**BITS levels per turn (e.g. 20: 6e-6 rad)")
    p.add_argument("--velocity", choices=VELOCITIES, default="true",
                   help="measured velocity: true (the plant's), differenced (of the measured positions) or filtered "
                   "(the difference low-passed at 100 Hz)")


def _preset_option(p: argparse.ArgumentParser, parts: str) -> None:
    """``--preset`` of a subcommand that learns (``parts``: what its other options override)."""
    p.add_argument("--preset", choices=tuple(PRESETS), default=None,
                   help="learning configuration (default: the robot's task's, recommended for lwr4 and panda, swept "
                   "for panda_elbow): recommended (poly P-TP, MemoryFEL gain 2, signal tau_b: model-free, every back "
                   "end), model-based (the same with the deficit signal: needs the own model's inertia and a measured "
                   "acceleration), paper (Gaussian P-TP, FEL iota 10, tau_b: eqs 18, 21) or swept (Gaussian P-TP, "
                   f"FEL iota 5, tau_b: for a continuous frequency sweep); {parts}")


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand; building it imports nothing heavy.

    Returns
    -------
    argparse.ArgumentParser
        ``python -m pcmp_torch``'s parser: each subcommand's ``func`` default is the function that runs it.
    """
    parser = argparse.ArgumentParser(prog="python -m pcmp_torch", description="P-CMP experiments on MuJoCo robots")
    # every subcommand's --help shows the defaults of its options
    sub = parser.add_subparsers(dest="command", required=True, parser_class=functools.partial(
        argparse.ArgumentParser, formatter_class=argparse.ArgumentDefaultsHelpFormatter))
    p = sub.add_parser("learn", help="learn a P-CMP on-line on a simulated robot",
                       description="Learn a P-CMP on-line on a simulated robot. Default: the robot's task's preset "
                       "(recommended for lwr4 and panda: the poly P-TP, MemoryFEL and the feedback torque tau_b as its "
                       "signal, model-free; swept for panda_elbow, whose frequency is swept continuously: Gaussian P-TP, "
                       "FEL at iota 5), through the fused path compiled ahead of time by AOTInductor (--backend aoti: "
                       "~7 s to compile once per configuration and machine, then loaded from the package cache; needs a "
                       "C++ compiler). --preset paper is the paper's configuration (eqs 18, 21), --preset model-based "
                       "learns from the deficit signal (the own model's inertia; reference back end).")
    p.add_argument("--robot", choices=ROBOTS, default="lwr4", help="robot and its task")
    p.add_argument("--freq", type=float, nargs="+", default=[0.5, 0.75, 1.0], help="motion frequencies in Hz")
    p.add_argument("--periods", type=int, default=12, help="periods per frequency (the first 2 without learning)")
    _preset_option(p, "the learner, signal, frequency-structure and rate options below override its parts")
    p.add_argument("--rate", type=float, default=argparse.SUPPRESS,
                   help="the learner's rate: MemoryFEL's gain per period or FEL's iota in 1/s (eq 21) (default: the "
                   "preset's, or the learner's own: 2 for memory, 10 for fel)")
    p.add_argument("--learner", choices=LEARNERS, default=argparse.SUPPRESS,
                   help="P-TP learner: memory (MemoryFEL: gain per period, frequency memory) or fel (eq 21 at the rate "
                        "iota per second, the paper's) (default: the preset's)")
    p.add_argument("--signal", choices=SIGNALS, default=argparse.SUPPRESS,
                   help="learning signal: tau_b (eq 21) or deficit (tau_b + M(q)(pdd_d - qdd), the own model's inertia) "
                   "(default: the preset's)")
    p.add_argument("--freq-basis", choices=FREQ_BASES, default=argparse.SUPPRESS,
                   help="P-TP frequency structure: poly (1, Omega, Omega^2) or gaussian (eq 18, the paper's) "
                   "(default: the preset's)")
    p.add_argument("--leader", default=None, metavar="FILE.csv",
                   help="follow a recorded leader (a CSV with columns t in s and q in rad) for its length, instead of "
                        "the frequencies and periods above; writes log.npz too (reference back end)")
    p.add_argument("--validate", type=float, nargs="*", default=[], metavar="F",
                   help="after learning, execute the frozen skill at these frequencies (Hz) and report SSE vs no feed-forward")
    _sensor_options(p)
    p.add_argument("--out", default="runs/learn", help="output directory")
    p.add_argument("--backend", default=None, choices=BACKENDS,
                   help="control-step path (pcmp_torch.fused): aoti compiles the fused step with AOTInductor (needs a C++ "
                   "compiler, ~7 s once, then cached on disk; ~20x real time); compile uses torch.compile; eager runs "
                   "the fused step uncompiled; reference runs the modules' public API (no compilation and no C++ "
                   "compiler, ~3x real time, same numbers). Default (None): aoti with the signal tau_b, else reference "
                   "(the fused step learns from tau_b only)")
    p.set_defaults(func=_learn)
    p = sub.add_parser("sweep", help="learn on a grid of frequencies x learning rates, all runs batched",
                       description="Learn a P-CMP (the fused step, the robot's task's preset) at every point of the grid "
                       "of motion frequencies x learning rates (MemoryFEL gains or FEL iotas): one learning run per "
                       "point, all stepped together in one batched simulation (engine local) or in chunks as Ray tasks "
                       "(engine ray), through the robots' exact state or their sensors. Writes results.json (per run: "
                       "freq_hz, rate, sse_ratio = last baseline period SSE / last learning period SSE, as learn's "
                       "metrics.json; config: the whole configuration) and sweep.png.")
    p.add_argument("--robot", choices=ROBOTS, default="lwr4", help="robot and its task")
    p.add_argument("--freq", type=float, nargs="+", default=[0.5, 0.75, 1.0], help="motion frequencies in Hz")
    _preset_option(p, "the sweep learns from tau_b; the learner, rate and frequency-structure options override its parts")
    p.add_argument("--learner", choices=LEARNERS, default=argparse.SUPPRESS,
                   help="P-TP learner on tau_b: memory (MemoryFEL; the rates are its gain per period) or fel (eq 21; "
                   "the rates are iota in 1/s) (default: the preset's)")
    p.add_argument("--rate", type=float, nargs="+", default=argparse.SUPPRESS,
                   help="learning rates: MemoryFEL gains or FEL iotas (default: the preset's, or the learner's own: 2 "
                   "for memory, 10 for fel)")
    p.add_argument("--periods", type=int, default=12, help="periods per run (the first 2 without learning)")
    p.add_argument("--out", default="runs/sweep", help="output directory")
    p.add_argument("--engine", choices=ENGINES, default="local",
                   help="local: one batched simulation in this process; ray: chunks of the grid as Ray tasks (the "
                   "ray extra; a local Ray cluster is started)")
    p.add_argument("--chunks", type=int, default=None,
                   help="number of Ray tasks (engine ray); None: the Ray cluster's CPUs")
    p.add_argument("--backend", choices=FUSED_BACKENDS, default="aoti",
                   help="fused-step back end (pcmp_torch.fused): aoti (AOTInductor, needs a C++ compiler; ~15-20 s to "
                   "build once per robot and machine, then loaded from the package cache) steps the batch fastest "
                   "and was the fastest including start-up in benchmarks/sweep.py; compile uses torch.compile; eager "
                   "needs no compiler but is ~3x slower")
    p.add_argument("--freq-basis", choices=FREQ_BASES, default=argparse.SUPPRESS,
                   help="P-TP frequency structure: poly (1, Omega, Omega^2) or gaussian (eq 18, the paper's) "
                   "(default: the preset's)")
    p.add_argument("--threads", type=int, default=1, help="threads of the MuJoCo batch (0: all CPUs)")
    _sensor_options(p)
    p.set_defaults(func=_sweep)
    p = sub.add_parser("reproduce", help="run the paper's experiments (section 4)")
    p.add_argument("experiment", choices=(*EXPERIMENTS, "all"), help="experiment to run")
    p.add_argument("--quick", action="store_true", help="reduced version (CI, notebooks)")
    p.add_argument("--out", default="runs/reproduce", help="output directory")
    p.add_argument("--preset", choices=tuple(PRESETS), default=None,
                   help="the learning configuration of the swing and elbow experiments (default: each one's own, "
                   "what its stored figures were measured with: model-based for swing, swept for elbow; afo, "
                   "phase-shift and elbow-leader keep theirs)")
    p.set_defaults(func=_reproduce)
    p = sub.add_parser("replay", help="execute a saved skill (no learning) and report tracking error")
    p.add_argument("skill", help="a skill.pt written by learn or reproduce")
    p.add_argument("--robot", choices=ROBOTS, default="lwr4", help="robot and task the skill was learned for")
    p.add_argument("--freq", type=float, default=1.0, help="frequency in Hz")
    p.add_argument("--periods", type=int, default=4, help="periods to execute")
    p.add_argument("--out", default="runs/replay", help="output directory (mujoco_log.txt, when MuJoCo warns)")
    p.add_argument("--allow-other-robot", action="store_true",
                   help="replay a skill learned on another robot or model version (refused by default)")
    p.set_defaults(func=_replay)
    p = sub.add_parser("deploy", help="export a skill, build the C++ loop (deploy/), run it and the same loop in Python")
    p.add_argument("--robot", choices=ROBOTS, default="lwr4", help="robot and its task")
    p.add_argument("--skill", required=True, help="a skill.pt written by learn (PCMP.save); required")
    p.add_argument("--freq", type=float, default=1.0, help="frequency in Hz")
    p.add_argument("--steps", type=int, default=10000, help="control periods (1 ms each)")
    p.add_argument("--out", default="runs/deploy", help="output directory (latency.json, step.pt2, build/)")
    p.add_argument("--build-dir", default=None, help="C++ build directory, reused while unchanged (default OUT/build)")
    p.add_argument("--allow-other-robot", action="store_true",
                   help="deploy a skill learned on another robot or model version (refused by default)")
    p.add_argument("--faults", type=int, default=None, metavar="SEED",
                   help="inject measurement faults (NaN, inf, spikes, stuck, missing, late) drawn with this seed "
                        "into both loops (pcmp_torch.faults)")
    _preset_option(p, "the deployed step learns from tau_b; the learner option overrides the preset's learner")
    p.add_argument("--learner", choices=LEARNERS, default=argparse.SUPPRESS,
                   help="the deployed step's P-TP learner on tau_b: memory (MemoryFEL) or fel (eq 21) (default: the "
                   "preset's)")
    p.set_defaults(func=_deploy)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse and check ``argv``, then run its subcommand.

    Parameters
    ----------
    argv : list of str, optional
        The arguments; ``None``: ``sys.argv[1:]``.

    Returns
    -------
    int
        The subcommand's exit status (0).

    Raises
    ------
    SystemExit
        On a bad argument (before torch is imported), and when a run goes wrong.
    """
    args = build_parser().parse_args(argv)
    if args.command in ("learn", "sweep", "deploy"):
        _apply_preset(args)
    if args.command in ("sweep", "deploy") and args.signal != "tau_b":
        raise SystemExit(f"--preset: {args.command} learns from tau_b on the fused step; --preset {args.preset} "
                         f"learns from {args.signal}")
    if args.command == "learn" and args.backend is None:
        args.backend = "aoti" if args.signal == "tau_b" else "reference"
    sensed = args.command in ("learn", "sweep")
    if sensed and not (math.isfinite(args.sensor_noise) and args.sensor_noise >= 0):
        raise SystemExit("--sensor-noise: must be a finite std >= 0 (rad)")
    if sensed and args.sensor_bits is not None and not 1 <= args.sensor_bits <= MAX_BITS:
        raise SystemExit(f"--sensor-bits: must be in [1, {MAX_BITS}]")
    if args.command == "learn" and args.periods < 3:
        raise SystemExit("--periods: must be >= 3 (2 baseline periods, then learning)")
    if args.command == "replay" and args.periods < 1:
        raise SystemExit("--periods: must be >= 1")
    if args.command == "deploy" and args.steps < 1:
        raise SystemExit("--steps: must be >= 1")
    if args.command == "sweep":
        args.rate = args.rate if isinstance(args.rate, list) else [args.rate]
        if args.periods < 3:
            raise SystemExit("--periods: must be >= 3 (2 baseline periods, then learning)")
        if any(not (r > 0 and math.isfinite(r)) for r in args.rate):
            raise SystemExit("--rate: each learning rate must be > 0")
        if args.chunks is not None and args.chunks < 1:
            raise SystemExit("--chunks: must be >= 1")
        if args.threads < 0:
            raise SystemExit("--threads: must be >= 0")
    freqs = ([*args.freq, *args.validate] if args.command == "learn"
             else [args.freq] if args.command in ("replay", "deploy") else args.freq if args.command == "sweep" else [])
    if any(not (0 < f <= 5) for f in freqs):
        raise SystemExit("--freq: each frequency must be in (0, 5] Hz")
    return args.func(args)
