"""Fault fuzzing of the safe control paths: the LWR-4 swinging task at 1 Hz with FEL (or a preset's learner)
learning, in closed loop with MuJoCo, the measurement of every step corrupted by a
:func:`pcmp_torch.faults.schedule` (NaN, inf and 1e6 entries, stuck sensors, a missing input, a late state).

:func:`run` returns what a safety review asks (tests/experiments/test_fuzz.py asserts it; README "Deployment"
quotes ``benchmarks/fuzz.py``'s output): non-finite torques, states and weights; the largest torque against
the limit and the largest torque rate; the invalid samples against those the documented rule of
:mod:`pcmp_torch.safety` rejects (written out here in NumPy, independently of the step); the stuck samples
against the stuck rule's prediction, and any stuck-sensor hold before it (a false alarm).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from .. import faults, presets, safety
from ..control import CompliantController
from ..fused import FusedStep
from ..learn import FEL, MemoryFEL
from ..runtime import StepController, make_learner
from ..sim import MujocoPlant
from ..tasks import swing_task

DT = 1e-3
PATHS = ("fused-robot", "fused-default", "controller")
"""The paths :func:`run` drives: ``"fused-robot"``, the fused step with the robot's limits and Franka's 1000 Nm/s
rate limit (stricter than the LWR-4's, so that it binds); ``"fused-default"``, the fused step as built with no
limits given (the input guard); ``"controller"``, the runners' step (``StepController.for_task`` with every
default: the LWR-4's limits) on any back end, the reference one included."""


def _fused(path: str, skill, ctrl, backend: str, package_path,
           config: dict) -> tuple[FusedStep, safety.Limits, FEL | MemoryFEL]:
    fel = make_learner(skill.ptp, config["learner"], config["rate"])
    limits = safety.robot_limits("lwr4", rate_max=safety.RATE_LIMIT) if path == "fused-robot" else None
    fs = FusedStep(skill, ctrl, DT, fel, backend=backend, limits=limits, package_path=package_path)
    return fs, fs.limits, fel


def run(steps: int, path: str = "fused-robot", backend: str = "eager", seed: int = 0,
        package_path: str | Path | None = None, preset: str = "paper") -> dict:
    """``steps`` control periods of ``path`` (:data:`PATHS`) on ``backend`` with the faults of
    ``faults.schedule(steps, 7, seed)``, learning with ``preset`` (a name of :data:`~pcmp_torch.presets.PRESETS`;
    default the paper's FEL on the Gaussian P-TP, what the stored figures were measured with); returns the
    figures (module docstring) as plain values."""
    if path not in PATHS:
        raise ValueError(f"path: expected one of {PATHS}, got {path!r}")
    config = presets.preset(preset)
    if config["signal"] != "tau_b":
        raise ValueError(f"preset: the fused paths learn from tau_b, {preset!r} from {config['signal']}")
    task = swing_task()
    n = task.n
    skill = presets.make_skill(task, 2 * math.pi, freq_basis=config["freq_basis"])
    ctrl = CompliantController(task.kp, task.kd()).double()
    state = skill.initial_state((), omega=2 * math.pi, y0=task.path[0])
    state = state._replace(osc=state.osc._replace(a=torch.tensor([0.0, 1.0, 0, 0, 0], dtype=torch.float64)))
    if path == "controller":
        ctl = StepController.for_task(task, skill, config, backend=backend)
        lim, fel = ctl.limits, ctl.learner
        ctl.reset(state)

        def step(m):
            return ctl.step(m[0], m[1 : 1 + n], m[1 + n :])

        def packed():
            s = ctl.state
            return torch.cat([t.reshape(-1) for t in (*s.osc, *s.dmp) if t is not None])

        def events():
            return ctl.events
    else:
        fs, lim, fel = _fused(path, skill, ctrl, backend, package_path, config)
        fs.reset(state)
        meas, out = fs.meas.numpy(), fs.out.numpy()

        def step(m):
            meas[:] = m
            fs.run()
            return out[:n]

        def packed():
            return fs.packed_state

        def events():
            return fs.events
    plant = MujocoPlant("lwr4", compensation="full")
    q, qd = (t.numpy() for t in plant.reset(task.path[0], 2 * math.pi * task.derivatives()[0][0]))
    schedule = faults.schedule(steps, n, seed)
    code, inject = schedule[:, 0], faults.Injector(schedule)
    taus = np.empty((steps, n))
    held, valid = np.zeros(steps, dtype=bool), np.zeros(steps, dtype=bool)
    bad_state = bad_w = injected = true_invalid = expected = 0
    lo = np.concatenate([[lim.u_min.item()], lim.q_min.numpy()])
    hi = np.concatenate([[lim.u_max.item()], lim.q_max.numpy()])
    qd_max = lim.qd_max.numpy()
    for k in range(steps):
        u = math.cos(2 * math.pi * k * DT)
        m = np.concatenate([[u], q, qd])
        true_invalid += not bool(safety.measurement_ok(torch.tensor(u), torch.from_numpy(q), torch.from_numpy(qd), lim))
        injected += inject(k, m) not in (0, 4)
        # what the step must call invalid, by the documented rule written out here in NumPy
        with np.errstate(invalid="ignore"):
            valid[k] = (np.isfinite(m).all() and (m[: 1 + n] >= lo).all() and (m[: 1 + n] <= hi).all()
                        and (np.abs(m[1 + n :]) <= qd_max).all())
        expected += not valid[k]
        before = events()["invalid"]
        taus[k] = step(m)
        held[k] = events()["invalid"] > before
        if k % 97 == 0 or k == steps - 1:
            bad_state += not bool(torch.isfinite(packed()).all())
            bad_w += not bool(torch.isfinite(skill.ptp.weight).all())
        q, qd = plant.step_array(taus[k].copy())
    rate = np.abs(np.diff(np.vstack([np.zeros(n), taus]), axis=0)) / DT
    # the stuck rule: a stuck segment whose repeated reading is valid is held from its STUCK-th repeat on (some
    # joint's p_d always moves faster than the rule's 0.01 rad/s in this task), and not before; a segment whose
    # reading is itself invalid (the robot had left the plausible range) is held throughout as invalid
    stuck_after = lim.stuck_steps(DT)
    seg_pos = np.zeros(steps, dtype=int)  # position in the stuck segment (0: its first, fresh reading)
    for k in range(1, steps):
        seg_pos[k] = seg_pos[k - 1] + 1 if code[k] == 4 and code[k - 1] == 4 else 0
    in_stuck = (code == 4) & valid
    return {
        "path": path, "backend": backend, "steps": steps, "seed": seed, "preset": preset,
        "injected": {name: int((code == c).sum()) for c, name in enumerate(faults.FAULTS) if c},
        "injected_invalid": injected, "true_invalid": true_invalid, "expected_invalid": expected,
        "events": events(), "non_finite_torques": int((~np.isfinite(taus)).sum()),
        "non_finite_state_checks": bad_state, "non_finite_weight_checks": bad_w,
        "max_tau_over_limit": float(np.max(np.abs(taus) / lim.tau_max.numpy())),
        "max_rate_nm_s": float(rate.max()), "rate_max": float(lim.rate_max.max()), "updates": int(fel.updates),
        "stuck_steps": int((code == 4).sum()), "stuck_expected": int((in_stuck & (seg_pos >= stuck_after)).sum()),
        "stuck_held_early": int((held & in_stuck & (seg_pos < stuck_after)).sum()),
        "q_final_finite": bool(np.isfinite(q).all()),
    }


LABELS = {"fused-robot": "`FusedStep`, the robot's limits (1000 Nm/s)", "fused-default": "`FusedStep`, no limits given",
          "controller": "`StepController.for_task` (the runners' step)"}
"""Row names of :func:`table` per path."""


def table(result: dict) -> str:
    """The markdown table of ``benchmarks/fuzz.py``'s output ``result`` (README, "Deployment"): one row per
    path of :func:`run` and one for the C++ loop."""
    rows = ["| path, back end | corrupted or missing samples / stuck steps injected | held (of them stuck) | "
            "held by the NumPy rule + stuck predicted | non-finite torques, states, weights | max \\|tau_u\\| / limit | "
            "max \\|d tau_u / dt\\| (limit) |", "|---|---:|---:|---:|---:|---:|---:|"]
    for r in result["paths"].values():
        e = r["events"]
        preset = "" if r.get("preset", "paper") == "paper" else f", {r['preset']} preset"
        rows.append(f"| {LABELS[r['path']]}, {r['backend']}{preset} | {r['injected_invalid']} / {r['stuck_steps']} | "
                    f"{e['invalid']} ({e['stuck']}) | {r['expected_invalid']} + {r['stuck_expected']} | "
                    f"{r['non_finite_torques']}, {r['non_finite_state_checks']}, {r['non_finite_weight_checks']} | "
                    f"{r['max_tau_over_limit']:.4f} | {r['max_rate_nm_s']:.1f} ({r['rate_max']:.0f}) Nm/s |")
    c = result.get("cpp")
    if c is not None:
        e, inj = c["events"], c["injected"]
        corrupted = sum(v for k, v in inj.items() if k != "stuck")
        rows.append(f"| C++ loop (`deploy --faults 0`), the exported safe step | {corrupted} / {inj['stuck']} | "
                    f"{e['invalid']} ({e['stuck']}) | | {c['non_finite_torques']} torques | "
                    f"{c['max_abs_tau']:.1f} Nm (limit 176) | |")
    return "\n".join(rows)
