"""Section 4.2, Figs 4-6: learning the LWR-4 swinging task, and reusing the skill under AFO vs P-AFO.

``run`` (Figs 4-5): for each frequency a fresh P-CMP executes the swinging task (Kp = 50 Nm/rad,
iota = 10, the robot's own rigid-body model compensated as by the KUKA controller): baseline periods
without learning, then FEL for an equal *time* at every frequency (eq 21 is a rate per second;
docs/design.md, section 'FEL learning rate per second'). Reported: SSE per period without / with
learning, periods and seconds to 90% of the reduction, periods until the torque profile is within 10% of
its final shape, and the learned ``tau_f`` against what it should learn, ``ID(q_d, qd_d, qdd_d) -
compensation(q_d, qd_d)`` from MuJoCo inverse dynamics.

``run_phase_shift`` (Fig 6): the skill learned at one frequency is reused (P-TP frozen) with an AFO or a
P-AFO started from several initial conditions; the P-DMP is kept anchored to the demonstrated motion
by on-line RLS (the two-layer imitation system), so an oscillator phase offset shifts only the torque
primitive relative to the motion. Reported: tracking SSE vs the demonstrated motion and phase offset.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

from ..oscillator import AFO, PAFO, PAPER_OSCILLATOR
from .learning import Runner, make_skill, validate
from .tasks import swing_task

FREQS = (0.5, 0.75, 1.0)
BASELINE = 2


def _first_at_least(values: list[float], threshold: float) -> int | None:
    """Index of the first value >= threshold (None if none)."""
    return next((i for i, x in enumerate(values) if x >= threshold), None)


def torque_target(runner: Runner, omega: float, samples: int = 100) -> tuple[torch.Tensor, torch.Tensor]:
    """``(phase [S], tau_target [S, n])``: the torque the P-TP should supply on the task at ``omega``."""
    task, plant = runner.task, runner.plant
    K = task.path.shape[0]
    idx = torch.arange(samples) * K // samples
    phase = idx.double() * 2 * math.pi / K
    q, qd, qdd = task.path[idx], omega * runner.d1[idx], omega**2 * runner.d2[idx]
    tau_id = plant.inverse_dynamics(q, qd, qdd)
    comp = torch.stack(
        [torch.from_numpy(plant.compensation_torque(qi.numpy(), qdi.numpy())) for qi, qdi in zip(q, qd, strict=True)]
    )
    return phase, tau_id - comp


def run(out: Path, quick: bool = False, learner: str = "memory", freq_basis: str = "poly",
        signal: str = "deficit") -> tuple[dict, dict]:
    """Figs 4-5, then skill transfer (:func:`run_transfer`). Returns ``(metrics, skills)`` with the
    learned skill per frequency."""
    from . import plots

    task = swing_task()
    learn_seconds = 20.0 if quick else 40.0
    metrics: dict = {"learn_seconds_per_freq": learn_seconds, "baseline_periods": BASELINE, "learner": learner,
                     "freq_basis": freq_basis, "signal": signal, "freqs": {}}
    curves, skills, profiles = {}, {}, {}
    for f in FREQS:
        omega = 2 * math.pi * f
        skill = make_skill(task, omega, freq_basis=freq_basis)
        runner = Runner(task, skill, learner=learner, signal=signal)
        runner.execute(f, periods=BASELINE, learn=False)
        runner.execute(f, seconds=learn_seconds, reset=False)
        sse = [r["sse"] for r in runner.log.periods]
        base = sum(sse[:BASELINE]) / BASELINE
        final = sse[-1]
        reduction = [1 - s / base for s in sse[BASELINE:]]
        p90 = _first_at_least(reduction, 0.9 * (1 - final / base))
        p10 = _first_at_least(reduction, 0.9)  # the baseline of a fresh P-CMP is the no-feed-forward SSE
        phase, target = torque_target(runner, omega)
        basis = skill.ptp.basis(phase, torch.full_like(phase, omega))
        prof = [torch.einsum("smk,dmk->sd", basis, w) for w in runner.log.weights[BASELINE:]]
        final_prof = prof[-1]
        closeness = [-float((p - final_prof).norm() / final_prof.norm()) for p in prof]
        conv = _first_at_least(closeness, -0.1)
        rel_target = float((final_prof - target).norm() / target.norm())
        metrics["freqs"][str(f)] = {
            "sse_no_learning": base,
            "sse_final": final,
            "sse_ratio": base / final,
            "periods_to_90pct_of_reduction": None if p90 is None else p90 + 1,
            "seconds_to_90pct_of_reduction": None if p90 is None else (p90 + 1) / f,
            "learning_periods_to_10pct_of_no_ff": None if p10 is None else p10 + 1,
            "sse_per_learning_period_vs_no_ff": [s_ / base for s_ in sse[BASELINE:BASELINE + 8]],
            "periods_until_torques_within_10pct_of_final": None if conv is None else conv + 1,
            "tau_f_vs_inverse_dynamics_rel_error": rel_target,
            "saturations": sum(r["saturations"] for r in runner.log.periods),
        }
        curves[f] = sse
        skills[f] = skill
        profiles[f] = (phase, final_prof, target)
        if f == 1.0:
            log_1hz = runner.log
    metrics["paper_claim"] = ("tracking error significantly reduced at every frequency; torques converge after "
                              "about four periods; learning rate does not depend on frequency")
    metrics["figures"] = [str(p) for p in plots.swing_plots(task, curves, profiles, log_1hz, BASELINE, out)]
    metrics["transfer"] = run_transfer(quick, learner, freq_basis, signal)
    return metrics, skills


TRANSFER_VALIDATION = (0.4, 0.45, 0.5, 0.65, 0.75, 0.85, 1.0, 1.15, 1.2)


def run_transfer(quick: bool = False, learner: str = "memory", freq_basis: str = "poly",
                 signal: str = "deficit") -> dict:
    """Skill reuse: one P-CMP learns at 0.5, 0.75 and 1 Hz one after another (equal seconds each), then,
    with learning off, is executed at trained, intermediate and outside frequencies (:func:`validate`),
    each against the same motion without feed-forward."""
    task = swing_task()
    seconds = 8.0 if quick else 20.0
    skill = make_skill(task, 2 * math.pi * FREQS[0], freq_basis=freq_basis)
    runner = Runner(task, skill, learner=learner, signal=signal)
    learned = {}
    for f in FREQS:
        recs = runner.execute(f, seconds=seconds)  # each frequency starts on the trajectory
        learned[str(f)] = recs[-1]["sse"]
    freqs = (0.65, 1.2) if quick else TRANSFER_VALIDATION
    rows = validate(task, skill, freqs)
    for r in rows:
        r["trained"] = r["freq_hz"] in FREQS
    return {"seconds_per_freq": seconds, "train_freqs_hz": list(FREQS), "sse_last_learning_period": learned,
            "validation": rows, "claim": "a skill learned at some frequencies is reused, learning off, at others"}


def run_phase_shift(out: Path, skill, freq_hz: float = 1.0, quick: bool = False) -> dict:
    """Fig 6: reuse ``skill`` (learned with the P-AFO at ``freq_hz``) under AFO and P-AFO."""
    from . import plots

    task = swing_task()
    seconds = 8.0 if quick else 20.0
    omega = 2 * math.pi * freq_hz
    inits = [0.5, -0.5, 0.25] if quick else [0.5, -0.5, 0.25, -0.25, 0.4, -0.4]
    metrics: dict = {"freq_hz": freq_hz, "seconds": seconds, "runs": []}
    traces = {}
    for cls in (AFO, PAFO):
        for c in inits:
            reused = make_skill(task, omega, cls(**PAPER_OSCILLATOR), freq_basis=skill.ptp.freq_basis)
            reused.ptp.load_state_dict(skill.ptp.state_dict())
            runner = Runner(task, reused, rls=True)
            osc0 = reused.oscillator.initial_state((), phase=0.0, omega=omega, coef=c)
            a = osc0.a.clone()
            a[1] = 1.0  # start near lock; the free sine/cos terms set where the AFO locks
            recs = runner.execute(freq_hz, seconds=seconds, learn=False, osc_state=osc0._replace(a=a))
            lg = runner.log
            n_last = round(1 / freq_hz / (lg.t[1] - lg.t[0]))
            leader = torch.tensor([(omega * t) % (2 * math.pi) for t in lg.t[-n_last:]])
            offset = torch.atan2(torch.sin(torch.tensor(lg.phase[-n_last:]) - leader),
                                 torch.cos(torch.tensor(lg.phase[-n_last:]) - leader)).mean()
            last = [r["sse"] for r in recs[-2:]]
            metrics["runs"].append({"oscillator": cls.__name__, "coef0": c, "sse_last_periods": sum(last) / len(last),
                                    "phase_offset_rad": float(offset)})
            traces[(cls.__name__, c)] = lg
    for name in ("AFO", "PAFO"):
        rows = [r for r in metrics["runs"] if r["oscillator"] == name]
        metrics[f"{name}_mean_sse"] = sum(r["sse_last_periods"] for r in rows) / len(rows)
        metrics[f"{name}_max_abs_offset_rad"] = max(abs(r["phase_offset_rad"]) for r in rows)
    metrics["paper_claim"] = "with the AFO the torque primitive is phase-shifted and tracking is worse than with the P-AFO"
    metrics["figures"] = [str(p) for p in plots.phase_shift_plots(traces, out)]
    return metrics
