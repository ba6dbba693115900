"""The C++ route: a skill's safe fused step exported by AOTInductor and run in a C++ loop against MuJoCo.

:func:`deploy` (``python -m pcmp_torch deploy``) does everything:

1. exports the safe fused control step of the skill (:class:`~pcmp_torch.fused.FusedStep` with
   :func:`~pcmp_torch.safety.robot_limits`, learning on: by default the task's preset's learner and rate,
   :func:`~pcmp_torch.presets.for_task`, e.g. :data:`~pcmp_torch.presets.RECOMMENDED`'s
   :class:`~pcmp_torch.learn.MemoryFEL` with its covariance in the packed state, or FEL) as an
   AOTInductor package ``DIR/step.pt2`` and
   writes the manifest ``DIR/manifest.txt`` beside it (below);
2. builds the CMake project ``deploy/`` against the libtorch of the installed torch wheel
   (``torch/share/cmake/Torch``) and the ``libmujoco`` and headers of the installed mujoco wheel (nothing
   downloaded; the build directory is kept and reused while the sources and versions are unchanged);
3. runs ``steps`` control periods in C++ (``pcmp_deploy``: the package through
   ``torch::inductor::AOTIModelPackageLoader``, MuJoCo through its C API, with the same model file,
   own-model compensation and clipping as :class:`~pcmp_torch.sim.MujocoPlant`) and the same periods
   in Python (the same safe fused step in eager mode, i.e. the modules' own methods, against
   :class:`~pcmp_torch.sim.MujocoPlant`);
4. writes ``DIR/latency.json``: percentiles of the C++ step call and loop iteration, the largest
   joint-position difference between the C++ and the Python trajectories, the step's event counters
   (invalid, rate- and torque-limited, stuck samples), the injected faults by kind and the overruns
   (iterations longer than the control period).

The loop is the one of :class:`pcmp_torch.runtime.Runner` (leader input
``cos(phi_leader)``, the robot starting on the task path, oscillator synchronised), with the safe step.
With ``faults`` (a :func:`pcmp_torch.faults.schedule`), both loops corrupt the measurement of each step
as :class:`pcmp_torch.faults.Injector` does (NaN, inf and 1e6 entries, a stuck sensor, a missing input or
a late state handed to the step as NaN) and the Python side is the documented user loop of
:class:`~pcmp_torch.runtime.StepController` (the runner's step) instead of the runner.

The manifest
------------
A text file, one entry per line, ``key value...``, numbers in round-trip decimal. The first line is
``pcmp_torch-deploy-manifest VERSION`` (:data:`MANIFEST_VERSION`; the C++ loop refuses another). Then
``package``, ``robot``, ``n_dof``, ``model``, ``own_model``, ``compensation``, ``dt``, ``steps``, ``omega``,
``leader_phase``, ``learning``, the plant's start ``qpos`` and ``qvel``, ``faults`` (the path of an
``int64 [steps, 2]`` file of fault codes and entries, :mod:`pcmp_torch.faults`, or ``none``);
``offset NAME START LENGTH`` for
each quantity the loop reads or writes in the step's buffers (``meas.u``, ``meas.q``, ``meas.qd``,
``flags.learn``, ``flags.active``, ``out.tau_u``, ``counters.updates`` ... ``counters.stuck``: the
:class:`~pcmp_torch.fused.Layout`'s and :data:`~pcmp_torch.fused.COUNTERS`' positions); and ``arg NAME
DTYPE NDIM SHAPE... VALUES...`` for each tensor argument of the step in call order
(:attr:`~pcmp_torch.fused.FusedStep.argument_names`). The C++ side finds every buffer and position by name.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import torch

from .control import CompliantController
from .faults import Injector
from .fused import COUNTERS, FusedStep, aoti
from .presets import describe
from .primitive import PCMP, PCMPState
from .robots import model_path
from .runtime import Runner, StepController, make_learner
from .runtime.controller import fill_config
from .runtime.demo import Demonstration
from .safety import robot_limits
from .sim import MujocoPlant
from .sim.plant import own_model

INDUCTOR_CONFIGS: dict = aoti.CONFIGS
"""Inductor options of the exported package: the ``"aoti"`` default (:data:`pcmp_torch.fused.aoti.CONFIGS`),
single-row matrix products decomposed into the fused loops and the intermediates planned into one pooled
buffer. Measured on the LWR-4 step (20000 steps, this project's loaded 2-core machine): p50 12.1 us with
Inductor's defaults, 10.6 us with the decomposition, 9.6 us with both (README, "Deployment")."""

MANIFEST, MANIFEST_VERSION = "pcmp_torch-deploy-manifest", 2
"""First line of the manifest the C++ loop reads (``deploy/pcmp_deploy.cpp`` refuses another format or version)."""

SOURCE_DIR = Path(__file__).resolve().parents[1] / "deploy"
"""The CMake project (in the source tree; not part of an installed wheel)."""


def _start(skill: PCMP, task, omega: float) -> tuple[PCMPState, np.ndarray, np.ndarray]:
    """The initial P-CMP state and robot state of the loop at phase 0 (as :meth:`pcmp_torch.runtime.Runner.reset`)."""
    state, q0, qd0 = Demonstration.from_task(task).start(skill, 0.0, omega)
    return state, q0.numpy(), qd0.numpy()


def _fmt(t: torch.Tensor) -> str:
    flat = t.detach().reshape(-1).tolist()
    return " ".join(repr(float(v)) if t.is_floating_point() else str(int(v)) for v in flat)


def _offsets(fs: FusedStep) -> list[str]:
    """The manifest's ``offset NAME START LENGTH`` lines: where the C++ loop reads and writes each quantity in
    the step's buffers (the Layout's and the counters' names; no offset is written by hand on either side)."""
    lay = fs.layout
    named = {"meas.u": lay.u, "meas.q": lay.q, "meas.qd": lay.qd, "flags.learn": lay.learn, "flags.active": lay.active,
             "out.tau_u": lay.tau_u, **{f"counters.{k}": v for k, v in COUNTERS._asdict().items()}}
    lines = []
    for name, at in named.items():
        start, length = (at, 1) if isinstance(at, int) else (at.start, at.stop - at.start)
        lines.append(f"offset {name} {start} {length}")
    return lines


def export(skill_path: str | Path, task, freq_hz: float, steps: int, out: Path, dt: float = 1e-3,
           inductor_configs: dict | None = None, allow_other_robot: bool = False, faults: np.ndarray | None = None,
           learner: str | None = None, rate: float | None = None) -> Path:
    """Step 1 of the module docstring; returns the path of the manifest ``manifest.txt`` (module docstring,
    "The manifest"). The skill must have been learned on ``task.robot`` (:meth:`PCMP.load`'s ``robot=``;
    ``allow_other_robot``: the expert's override). ``faults``: a fault schedule ``[steps, 2]``
    (:func:`pcmp_torch.faults.schedule`), written to ``out/faults.bin``. ``learner``: the step's learner
    (:func:`~pcmp_torch.runtime.make_learner`; ``None``: the task's preset's, :func:`~pcmp_torch.presets.for_task`)
    at ``rate`` (default: the preset's rate when it is the preset's learner, else the learner's own); a
    MemoryFEL's covariance travels in the ``state`` argument."""
    fault_file = "none"
    if faults is not None:
        Injector(faults)  # checks it
        if faults.shape[0] != steps:
            raise ValueError(f"faults: expected {steps} rows (one per step), got {faults.shape[0]}")
        fault_file = out / "faults.bin"
        np.ascontiguousarray(faults, dtype=np.int64).tofile(fault_file)
    skill = PCMP.load(skill_path, robot=task.robot, allow_other_robot=allow_other_robot)
    omega = 2 * math.pi * freq_hz
    ctrl = CompliantController(task.kp, task.kd()).double()
    learner, _, rate = fill_config(task, learner, "tau_b", rate)
    fs = FusedStep(skill, ctrl, dt, make_learner(skill.ptp, learner, rate), backend="aoti",
                   package_path=out / "step.pt2", limits=robot_limits(task.robot),
                   inductor_configs=INDUCTOR_CONFIGS if inductor_configs is None else inductor_configs)
    state, q0, qd0 = _start(skill, task, omega)
    fs.reset(state)  # compiles the package
    plant = MujocoPlant(task.robot, compensation=task.compensation, timestep=dt)
    plant.reset(q0, qd0)
    codes = {torch.float64: "f64", torch.int64: "i64", torch.bool: "bool"}
    lines = [f"{MANIFEST} {MANIFEST_VERSION}", f"package {fs.package}", f"robot {task.robot}", f"n_dof {fs.layout.n_dof}",
             f"model {model_path(task.robot)}", f"own_model {model_path(own_model(task.robot))}",
             f"compensation {task.compensation}", f"dt {dt!r}", f"steps {steps}", f"omega {omega!r}", "leader_phase 0.0",
             "learning 1", f"qpos {_fmt(torch.from_numpy(plant.data.qpos))}", f"qvel {_fmt(torch.from_numpy(plant.data.qvel))}",
             f"faults {fault_file}", *_offsets(fs)]
    for name, a in zip(fs.argument_names, fs.arguments(), strict=True):
        lines.append(f"arg {name} {codes[a.dtype]} {a.dim()} {' '.join(map(str, a.shape))} {_fmt(a)}")
    path = out / "manifest.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


def python_loop(skill_path: str | Path, task, freq_hz: float, steps: int, dt: float = 1e-3,
                allow_other_robot: bool = False, faults: np.ndarray | None = None,
                learner: str | None = None, rate: float | None = None) -> np.ndarray:
    """Step 3's Python run: joint positions after each step, ``[steps, n]``. The same safe step in eager mode
    in the library's closed loop (:class:`~pcmp_torch.runtime.Runner` with the robot's limits, learning from
    the first step, every step logged); with ``faults``, in the user loop of its step controller with the
    faults injected (module docstring)."""
    skill = PCMP.load(skill_path, robot=task.robot, allow_other_robot=allow_other_robot)
    if faults is None:
        learner, _, rate = fill_config(task, learner, "tau_b", rate)
        runner = Runner(task, skill, rate, dt=dt, backend="eager", learner=learner, limits=robot_limits(task.robot))
        runner.execute(freq_hz, seconds=steps * dt, window=steps * dt, log_every=1)
        return torch.stack(runner.log.q).numpy()
    omega, inject = 2 * math.pi * freq_hz, Injector(faults)
    learner, _, rate = fill_config(task, learner, "tau_b", rate)
    ctl = StepController(skill, CompliantController(task.kp, task.kd()).double(), dt, backend="eager",
                         learner=learner, rate=rate, limits=robot_limits(task.robot))
    state, q, qd = _start(skill, task, omega)
    ctl.reset(state)
    plant = MujocoPlant(task.robot, compensation=task.compensation, timestep=dt)
    q, qd = (t.numpy() for t in plant.reset(q, qd))
    phase, n, log = 0.0, task.n, np.empty((steps, task.n))
    for k in range(steps):
        phase = math.fmod(phase + omega * dt, 2 * math.pi)  # as the C++ loop
        m = np.concatenate([[math.cos(phase)], q, qd])
        inject(k, m)
        tau = ctl.step(m[0], m[1 : 1 + n], m[1 + n :], active=~plant.last_saturated)
        q, qd = plant.step_array(tau.copy())
        log[k] = q
    return log


def build(build_dir: Path) -> Path:
    """Step 2: configure and build ``deploy/`` in ``build_dir`` (reused when the sources, the torch and
    mujoco versions and the interpreter are unchanged); returns the executable."""
    import mujoco

    if not (SOURCE_DIR / "CMakeLists.txt").is_file():
        raise FileNotFoundError(f"the C++ project {SOURCE_DIR} is missing (it ships with the source tree, not the wheel)")
    key = hashlib.sha256()
    for f in sorted(SOURCE_DIR.iterdir()):
        if f.is_file():
            key.update(f.name.encode() + f.read_bytes())
    key.update(f"{torch.__version__} {mujoco.__version__} {torch.__file__}".encode())
    stamp, exe = build_dir / "pcmp-source.sha256", build_dir / "pcmp_deploy"
    if exe.is_file() and stamp.is_file() and stamp.read_text() == key.hexdigest():
        return exe
    build_dir.mkdir(parents=True, exist_ok=True)
    gen = ["-G", "Ninja"] if shutil.which("ninja") else []
    cmake = ["cmake", "-S", str(SOURCE_DIR), "-B", str(build_dir), *gen, "-DCMAKE_BUILD_TYPE=Release",
             f"-DTorch_DIR={Path(torch.__file__).parent / 'share' / 'cmake' / 'Torch'}",
             f"-DMUJOCO_ROOT={Path(mujoco.__file__).parent}"]
    for cmd in (cmake, ["cmake", "--build", str(build_dir), "-j", "2"]):
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode:
            raise RuntimeError(f"C++ build failed: {' '.join(cmd)}\n{r.stdout[-4000:]}\n{r.stderr[-4000:]}")
    stamp.write_text(key.hexdigest())
    return exe


def _percentiles(ns: np.ndarray) -> dict[str, float]:
    us = ns / 1e3
    return {"p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max())}


def deploy(robot: str, skill_path: str | Path, freq_hz: float, steps: int, out: str | Path,
           build_dir: str | Path | None = None, inductor_configs: dict | None = None,
           allow_other_robot: bool = False, faults: np.ndarray | None = None,
           learner: str | None = None, rate: float | None = None) -> dict:
    """Steps 1-4 of the module docstring; returns (and writes to ``out/latency.json``) the figures.
    ``ValueError`` for a skill file learned on another robot than ``robot`` (:meth:`PCMP.load`) unless
    ``allow_other_robot``. ``faults``: inject a :func:`pcmp_torch.faults.schedule` in both loops; the C++
    loop's torques are then also checked (``non_finite_torques``). ``learner``, ``rate``: as :func:`export`;
    ``latency.json``'s ``config`` records the step's whole configuration (:func:`~pcmp_torch.presets.describe`)."""
    from .tasks import TASKS

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    task = TASKS[robot]()
    manifest = export(skill_path, task, freq_hz, steps, out, inductor_configs=inductor_configs,
                      allow_other_robot=allow_other_robot, faults=faults, learner=learner, rate=rate)
    exe = build(Path(build_dir) if build_dir else out / "build")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    r = subprocess.run([str(exe), str(manifest), str(out)], capture_output=True, text=True, env=env)
    if r.returncode:
        raise RuntimeError(f"pcmp_deploy failed ({r.returncode}): {r.stderr[-4000:]}")
    n = task.n
    q_cpp = np.fromfile(out / "q.bin", dtype=np.float64).reshape(steps, n)
    q_py = python_loop(skill_path, task, freq_hz, steps, allow_other_robot=allow_other_robot, faults=faults,
                       learner=learner, rate=rate)
    tau_cpp = np.fromfile(out / "tau.bin", dtype=np.float64).reshape(steps, n)
    step, it, cpu = (np.fromfile(out / f"{name}_ns.bin", dtype=np.int64) for name in ("step", "iter", "step_cpu"))
    events = dict(line.split() for line in (out / "events.txt").read_text().splitlines())
    learner, _, rate = fill_config(task, learner, "tau_b", rate)
    skill = PCMP.load(skill_path, robot=task.robot, allow_other_robot=allow_other_robot)
    config = describe({"freq_basis": skill.ptp.freq_basis, "learner": learner, "signal": "tau_b", "rate": rate},
                      skill, backend="aoti", dt=1e-3, limits=f"robot_limits({task.robot!r})")
    result = {"robot": robot, "freq_hz": freq_hz, "steps": steps, "learner": learner, "config": config,
              **_percentiles(step),
              **{f"iter_{k}": v for k, v in _percentiles(it).items()},
              **{f"step_cpu_{k}": v for k, v in _percentiles(cpu).items()},
              "max_abs_q_diff": float(np.abs(q_cpp - q_py).max()), "events": {k: int(v) for k, v in events.items()},
              "non_finite_torques": int((~np.isfinite(tau_cpp)).sum()), "max_abs_tau": float(np.abs(tau_cpp).max()),
              "python_side": "FusedStep eager (the modules' own methods) + MujocoPlant", "torch": torch.__version__}
    (out / "latency.json").write_text(json.dumps(result, indent=2))
    return result
