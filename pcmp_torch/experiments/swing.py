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
With ``measured=True`` (the default of ``reproduce``) the oscillators are driven by a measured leader
(:mod:`.leader`), started unsynchronised from random initial conditions, and the skill is learned with
the same kind of run (:func:`learn_from_leader`); ``measured=False`` keeps the clean-cosine figure with
hand-set AFO coefficients.

``run_frequency_change``: the frozen leader-learned skill while the leader's frequency steps or sweeps.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import torch

from ..oscillator import AFO, PAFO, PAPER_OSCILLATOR, AdaptiveOscillator
from ..primitive import PCMP
from ..runtime.leader import MeasuredLeader
from ..signals import SyncMonitor
from .afo import circular_spread
from .learning import MODEL_BASED, Runner, make_skill, validate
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
    q, qd, qdd = task.path[idx], omega * runner.demo.d1[idx], omega**2 * runner.demo.d2[idx]
    tau_id = plant.inverse_dynamics(q, qd, qdd)
    comp = torch.stack(
        [torch.from_numpy(plant.compensation_torque(qi.numpy(), qdi.numpy())) for qi, qdi in zip(q, qd, strict=True)]
    )
    return phase, tau_id - comp


def run(out: Path, quick: bool = False, learner: str = MODEL_BASED["learner"], freq_basis: str = MODEL_BASED["freq_basis"],
        signal: str = MODEL_BASED["signal"], rate: float | None = None) -> tuple[dict, dict]:
    """Figs 4-5, then skill transfer (:func:`run_transfer`). Returns ``(metrics, skills)`` with the
    learned skill per frequency. Default configuration: :data:`~pcmp_torch.presets.MODEL_BASED` (what the stored
    figures were measured with); ``rate``: the learner's (default its own, :class:`~pcmp_torch.runtime.Runner`)."""
    from . import plots

    task = swing_task()
    learn_seconds = 20.0 if quick else 40.0
    metrics: dict = {"learn_seconds_per_freq": learn_seconds, "baseline_periods": BASELINE, "learner": learner,
                     "freq_basis": freq_basis, "signal": signal, "rate": rate, "freqs": {}}
    curves, skills, profiles = {}, {}, {}
    for f in FREQS:
        omega = 2 * math.pi * f
        skill = make_skill(task, omega, freq_basis=freq_basis)
        runner = Runner(task, skill, rate, learner=learner, signal=signal)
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
    metrics["transfer"] = run_transfer(quick, learner, freq_basis, signal, rate)
    return metrics, skills


TRANSFER_VALIDATION = (0.4, 0.45, 0.5, 0.65, 0.75, 0.85, 1.0, 1.15, 1.2)


def run_transfer(quick: bool = False, learner: str = MODEL_BASED["learner"], freq_basis: str = MODEL_BASED["freq_basis"],
                 signal: str = MODEL_BASED["signal"], rate: float | None = None) -> dict:
    """Skill reuse: one P-CMP learns at 0.5, 0.75 and 1 Hz one after another (equal seconds each), then,
    with learning off, is executed at trained, intermediate and outside frequencies (:func:`validate`),
    each against the same motion without feed-forward."""
    task = swing_task()
    seconds = 8.0 if quick else 20.0
    skill = make_skill(task, 2 * math.pi * FREQS[0], freq_basis=freq_basis)
    runner = Runner(task, skill, rate, learner=learner, signal=signal)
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


def run_phase_shift(out: Path, skill: PCMP | None = None, freq_hz: float = 1.0, quick: bool = False,
                    measured: bool = True) -> dict:
    """Fig 6: a skill reused under AFO and P-AFO.

    ``measured=True`` (default): :func:`run_phase_shift_measured` with the skill ``skill`` or, without it,
    one learned by :func:`learn_from_leader` (quick: at ``freq_hz`` only, 3 starts reused at ``freq_hz``;
    full: :data:`LEADER_FREQS`, 20 starts at ``freq_hz`` and 0.75 Hz); the summary at ``freq_hz`` is also
    given as ``{AFO,PAFO}_mean_sse`` and ``{AFO,PAFO}_max_abs_offset_rad``. ``measured=False``: the
    clean-cosine figure: reuse ``skill`` (learned with the P-AFO at ``freq_hz``) with oscillators started
    near lock at ``freq_hz`` with hand-set Fourier coefficients."""
    from . import plots

    if measured:
        learned = None
        if skill is None:
            skill, learned = learn_from_leader(quick, freqs=(freq_hz,) if quick else LEADER_FREQS)
        m = run_phase_shift_measured(out, skill, (freq_hz,) if quick else (freq_hz, 0.75), starts=3 if quick else 20,
                                     learn_metrics=learned)
        for name in ("AFO", "PAFO"):
            ok = [r for r in m["runs"] if r["oscillator"] == name and r["freq_hz"] == freq_hz and r["sse"] is not None]
            m[f"{name}_mean_sse"] = sum(r["sse"] for r in ok) / len(ok) if ok else None
            m[f"{name}_max_abs_offset_rad"] = max(abs(r["phase_offset_rad"]) for r in ok) if ok else None
        return m
    if skill is None:
        raise ValueError("skill: the clean-cosine figure (measured=False) reuses a given skill")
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
            traces[(cls.__name__, f"coef0 = {c}")] = lg
    for name in ("AFO", "PAFO"):
        rows = [r for r in metrics["runs"] if r["oscillator"] == name]
        metrics[f"{name}_mean_sse"] = sum(r["sse_last_periods"] for r in rows) / len(rows)
        metrics[f"{name}_max_abs_offset_rad"] = max(abs(r["phase_offset_rad"]) for r in rows)
    metrics["paper_claim"] = "with the AFO the torque primitive is phase-shifted and tracking is worse than with the P-AFO"
    metrics["figures"] = [str(p) for p in plots.phase_shift_plots(traces, out)]
    return metrics


# ---------------------------------------------------------------------- measured leader (module docstring)
LEADER_FREQS = (1.0, 0.75, 0.5)
"""The leader-driven learning run's plateaus, Hz: it synchronises at the first (module :mod:`.leader`)."""
LEADER_OSCILLATOR = {"kappa": 4.0}
"""Oscillator settings of the measured-leader experiments (both AFO and P-AFO; the rest the library's
defaults): with kappa 8 (the default when this was measured) the P-AFO did not hold a lock at 0.5 Hz on
knee-flexion leaders (its frequency cycled between 0.75 and 1.33 of the leader's; docs: "Measured leaders")."""
FIG6_OSCILLATOR: dict = {}
"""Oscillator settings of the Fig 6 reuse runs at 0.75 and 1 Hz, AFO and P-AFO: the library's defaults
(kappa 8 when the figures of docs: "Measured leaders" were measured). With :data:`LEADER_OSCILLATOR`
(kappa 4) the AFO kept a 20-30 % frequency error for 60 s from 3 of 4 random starts at 1 Hz."""
FIG6_MONITOR = {"window": 2.0, "freq_tol": 0.02, "error_tol": 0.3}
"""The sync criterion of the Fig 6 reuse runs (:class:`~pcmp_torch.signals.SyncMonitor` arguments): looser
than the default, so that the 80 runs fit this machine; the evaluation starts 2 periods after the ramp."""


def _summary(values: Sequence[float]) -> dict:
    """Mean, min, max and spread (max - min) of ``values``."""
    return {"mean": sum(values) / len(values), "min": min(values), "max": max(values),
            "spread": max(values) - min(values)}


def _offset_over(runner: Runner, seconds: float) -> float:
    """The oscillator's phase offset to the leader over the last ``seconds`` of ``runner``'s log."""
    lg = runner.log
    first = next(i for i, t in enumerate(lg.t) if t >= lg.t[-1] - seconds)
    return runner.leader.offset_to(lg.t[first:], lg.phase[first:])


def learn_from_leader(quick: bool = False, freqs: Sequence[float] = LEADER_FREQS, oscillator: AdaptiveOscillator | None = None,
                      seed: int = 0, start_seed: int = 0, learner: str = MODEL_BASED["learner"],
                      freq_basis: str = MODEL_BASED["freq_basis"], signal: str = MODEL_BASED["signal"]) -> tuple[PCMP, dict]:
    """Learn the swing skill in one oscillator run driven by a measured leader: the oscillator
    (default ``PAFO(**LEADER_OSCILLATOR)``) starts unsynchronised, the robot holds its pose until the sync gate opens,
    then learns at each plateau of ``freqs`` (frequency steps between them; learning pauses while the
    oscillator re-synchronises). Plateaus: ``sync_budget + seconds`` at the first, ``resync + seconds``
    at the others (``sync_budget`` 40 s, ``resync`` 15 s, ``seconds`` 8 s quick / 20 s full).
    Returns ``(skill, metrics)``: sync time, per plateau the seconds learned (1 s windows ending synced
    and engaged), the last window's SSE and the phase offset to the leader over the plateau's last 2 s."""
    task = swing_task()
    seconds, sync_budget, resync = (8.0 if quick else 20.0), 40.0, 15.0
    ends, t = [], sync_budget + seconds
    for _ in freqs:
        ends.append(t)
        t += resync + seconds
    knots = [k for e in ends[:-1] for k in (e, e)]
    fr = [f for f0, f1 in zip(freqs, freqs[1:], strict=False) for f in (f0, f1)]
    leader = MeasuredLeader(knots or (0.0,), fr or (freqs[0],), seed=seed, start_seed=start_seed)
    skill = make_skill(task, 2 * math.pi * freqs[0], oscillator or PAFO(**LEADER_OSCILLATOR), freq_basis=freq_basis)
    runner = Runner(task, skill, learner=learner, signal=signal, leader=leader)
    plateaus, start = {}, 0.0
    for f, end in zip(freqs, ends, strict=True):
        recs = runner.execute(leader.freq_hz, seconds=end - runner.t, window=1.0, reset=not runner.log.t)
        plateaus[str(f)] = {"from_s": start, "to_s": end,
                            "seconds_learned": sum(1.0 for r in recs if r["synced"] and r["engaged"]),
                            "sse_last_window": recs[-1]["sse"], "phase_offset_rad": _offset_over(runner, 2.0)}
        start = end
    metrics = {"freqs_hz": list(freqs), "seconds_per_freq": seconds, "sync_time_s": leader.sync_time,
               "leader_gain": leader.gain, "leader_offset_rad": leader.offset, "plateaus": plateaus,
               "oscillator": type(skill.oscillator).__name__, "oscillator_config": skill.oscillator.config()}
    return skill, metrics


def with_oscillator(skill: PCMP, oscillator: AdaptiveOscillator) -> PCMP:
    """A copy of ``skill`` (P-DMP and P-TP) driven by ``oscillator`` instead of its own."""
    return PCMP(oscillator, copy.deepcopy(skill.dmp), copy.deepcopy(skill.ptp)).to(skill.ptp.weight)


def reuse_with_leader(skill: PCMP, leader: MeasuredLeader, rls: bool = False, settle_periods: int = 2,
                      eval_periods: int = 4, max_sync_seconds: float = 60.0, keep_log: bool = False) -> dict:
    """Frozen reuse of ``skill`` (learning off) driven by ``leader`` from the oscillator's unsynchronised
    start: period by period until the gate has ramped the motion in (at most ``max_sync_seconds``), then
    ``settle_periods`` + ``eval_periods`` periods. ``rls``: anchor the P-DMP to the demonstrated motion
    (Fig 6's two-layer system; the SSE is then against that motion). Returns ``sse`` (mean per evaluated
    period, rad^2; ``None`` if it never synchronised), ``sync_time_s``, the phase offset to the leader
    over the evaluated periods and the saturations."""
    task = swing_task()
    runner = Runner(task, skill, rls=rls, leader=leader)
    runner.execute(leader.freq_hz, periods=1, learn=False)
    while not leader.engaged and runner.t < max_sync_seconds:
        runner.execute(leader.freq_hz, periods=1, learn=False, reset=False)
    out = {"sync_time_s": leader.sync_time, "sse": None, "phase_offset_rad": None}
    if leader.engaged:
        recs = runner.execute(leader.freq_hz, periods=settle_periods + eval_periods, learn=False, reset=False)
        ev = recs[settle_periods:]
        out.update(sse=sum(r["sse"] for r in ev) / len(ev), phase_offset_rad=_offset_over(runner, ev[-1]["t"] - ev[0]["t"]
                                                                                           + 1 / ev[0]["freq_hz"]))
    out["saturations"] = sum(r["saturations"] for r in runner.log.periods)
    if keep_log:
        out["log"] = runner.log
    return out


def run_phase_shift_measured(out: Path | None, skill: PCMP | None = None, freqs: Sequence[float] = (1.0, 0.75),
                             starts: int = 20, quick: bool = False, learn_metrics: dict | None = None,
                             progress: Callable[[dict], None] | None = None) -> dict:
    """Fig 6 as the paper means it: the skill (default: :func:`learn_from_leader`) is reused, learning off,
    with an AFO and a P-AFO (:data:`FIG6_OSCILLATOR`) started from ``starts`` random initial
    conditions each (random phase, ``Omega(0)`` off by up to 30 %, zero coefficients; each start with its
    own leader of random gain, offset and start phase), at each of ``freqs``, the P-DMP anchored to the
    demonstrated motion by RLS. Reported per oscillator and frequency: SSE (mean / min / max / spread),
    phase offsets to the leader (circular spread) and sync times. The runs go start by start (both
    frequencies and oscillators each); ``progress(row)`` is called after each."""
    from . import plots

    if skill is None:
        skill, learn_metrics = learn_from_leader(quick)
    metrics: dict = {"starts": starts, "freqs_hz": list(freqs), "learning": learn_metrics, "runs": [], "summary": {}}
    traces = {}
    for i in range(starts):
        for f in freqs:
            for cls in (AFO, PAFO):
                leader = MeasuredLeader((0.0,), (f,), seed=1000 + i, start_seed=2000 + i, monitor=SyncMonitor(**FIG6_MONITOR))
                r = reuse_with_leader(with_oscillator(skill, cls(**FIG6_OSCILLATOR).double()), leader, rls=True,
                                      keep_log=i < 3)
                lg = r.pop("log", None)
                if lg is not None and f == freqs[0]:
                    traces[(cls.__name__, f"start {i}")] = lg
                metrics["runs"].append({"oscillator": cls.__name__, "freq_hz": f, "start": i, **r})
                if progress:
                    progress(metrics["runs"][-1])
    metrics["summary"] = fig6_summary(metrics["runs"])
    metrics["paper_claim"] = "with the AFO the torque primitive is phase-shifted and tracking is worse than with the P-AFO"
    if out is not None:
        metrics["figures"] = [str(p) for p in plots.phase_shift_plots(traces, out)]
    return metrics


def fig6_summary(runs: list[dict]) -> dict:
    """Per ``"oscillator/freq"``: runs synchronised, SSE and sync-time summaries, phase offsets' mean and
    circular spread (largest deviation from the circular mean)."""
    summary = {}
    for key in dict.fromkeys(f"{r['oscillator']}/{r['freq_hz']}" for r in runs):
        rows = [r for r in runs if f"{r['oscillator']}/{r['freq_hz']}" == key]
        ok = [r for r in rows if r["sse"] is not None]
        summ = {"runs": len(rows), "synced": len(ok)}
        if ok:
            summ["sse"] = _summary([r["sse"] for r in ok])
            summ["phase_offset_spread_rad"] = circular_spread(torch.tensor([r["phase_offset_rad"] for r in ok]))
            summ["phase_offset_mean_rad"] = sum(r["phase_offset_rad"] for r in ok) / len(ok)
            summ["sync_time_s"] = _summary([r["sync_time_s"] for r in ok])
        summary[key] = summ
    return summary


def run_frequency_change(skill: PCMP, quick: bool = False, f0: float = 0.5, f1: float = 1.0, t_change: float = 45.0,
                         chirp_seconds: float = 20.0, oscillator: AdaptiveOscillator | None = None, seed: int = 0,
                         monitor: dict | None = None, changes: Sequence[str] = ("step", "chirp"),
                         hold: float | None = None, settle: float = 10.0) -> dict:
    """The frozen ``skill`` (learning off, P-DMP not anchored: SSE against its output) under a leader that
    moves from ``f0`` to ``f1``: a step at ``t_change`` and a linear chirp over ``chirp_seconds`` from
    ``t_change``, each run started unsynchronised at ``f0``; against the stationary frozen SSE at ``f1``
    (the same kind of run with the leader at ``f1`` throughout). SSE per 1 / ``f1`` window; reported: the
    stationary SSE, and per change the mean and max SSE over the windows from ``settle`` s after the
    change's end to ``hold`` = 15 s (quick) / 20 s after it, their ratio to stationary, the worst window
    during the change, ``relock_s`` (when, after the change's end, the oscillator's frequency last left
    1 % of ``f1``), and the oscillator's frequency and phase offset at the end. ``settle`` = 10 s: after a
    step the P-AFO first sits at ``f1 / 2`` (the input is reproduced by its 2nd harmonic) until the
    harmonic-lock detector doubles it, 4-7 s later (its residual-power filter, ``detect_time`` 3 s,
    still remembers the step's transient; docs: "Measured leaders"). ``monitor``:
    :class:`~pcmp_torch.signals.SyncMonitor` arguments (default its defaults); ``hold`` overrides the
    seconds after the change; ``changes`` selects the runs."""
    osc = oscillator or PAFO(**LEADER_OSCILLATOR)
    hold = hold or (15.0 if quick else 20.0)
    if not 0 <= settle < hold:
        raise ValueError(f"settle: expected 0 <= settle < hold = {hold} s, got {settle}")

    def leader(knots: Sequence[float], freqs: Sequence[float]) -> MeasuredLeader:
        return MeasuredLeader(knots, freqs, seed=seed, monitor=SyncMonitor(**(monitor or {})))

    stationary = reuse_with_leader(with_oscillator(skill, copy.deepcopy(osc).double()), leader((0.0,), (f1,)),
                                   eval_periods=round(hold * f1))
    metrics: dict = {"f0_hz": f0, "f1_hz": f1, "stationary_sse": stationary["sse"],
                     "stationary_sync_time_s": stationary["sync_time_s"], "oscillator_config": osc.config()}
    for name, knots in (("step", (t_change, t_change)), ("chirp", (t_change, t_change + chirp_seconds))):
        if name not in changes:
            continue
        ld = leader(knots, (f0, f1))
        runner = Runner(swing_task(), with_oscillator(skill, copy.deepcopy(osc).double()), leader=ld)
        end = knots[1]
        recs = runner.execute(ld.freq_hz, seconds=end + hold, learn=False, window=1.0 / f1)
        during = [r["sse"] for r in recs if knots[0] < r["t"] <= end + settle]
        after = [r["sse"] for r in recs if r["t"] > end + settle]
        row = {"change_s": list(knots), "sync_time_s": ld.sync_time,
               "engaged_before_change": bool(ld.sync_time is not None and ld.sync_time + ld.ramp_seconds < knots[0]),
               "sse_after_mean": sum(after) / len(after), "sse_after_max": max(after),
               "sse_during_max": max(during) if during else None,
               "final_freq_hz": runner.log.omega[-1] / (2 * math.pi), "phase_offset_rad": _offset_over(runner, 2.0)}
        off = [t for t, w in zip(runner.log.t, runner.log.omega, strict=True)
               if t > knots[0] and abs(w / (2 * math.pi) - f1) > 0.01 * f1]
        row["relock_s"] = (off[-1] if off else knots[0]) - end
        row["settle_s"] = settle
        if stationary["sse"]:
            row["ratio_after_mean"] = row["sse_after_mean"] / stationary["sse"]
            row["ratio_after_max"] = row["sse_after_max"] / stationary["sse"]
        metrics[name] = row
    metrics["target"] = "frozen SSE after the change within 2x of the stationary frozen SSE at the end frequency"
    return metrics
