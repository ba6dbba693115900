"""On-line vs gradient learning of the P-TP on the same tasks (docs/learning.md).

Methods, each learning one P-TP shared by the training frequencies:

``online``
    FEL (eq 21) during execution, one period at a time, alternating frequencies (the paper's P-TP with
    Gaussian frequency kernels, eq 18).
``memory``
    the same schedule with :data:`~pcmp_torch.presets.MODEL_BASED`: the ``"poly"`` P-TP,
    :class:`~pcmp_torch.learn.MemoryFEL`, the ``"deficit"`` signal.
``recommended``
    the same schedule with :data:`~pcmp_torch.presets.RECOMMENDED` (MemoryFEL on ``tau_b``: model-free).
``ilc``
    iterative learning control (:class:`~pcmp_torch.learn.ILC`): a phase-indexed feed-forward table
    (a one-frequency-term P-TP of :data:`ILC_KERNELS` phase kernels), updated after each executed period from
    that period's feedback torque with a phase lead and a zero-phase Q filter; each period a fresh start.
``supervised``
    iterative supervised fitting: execute one period with the current P-TP frozen, log
    ``(phase, Omega, tau_u = tau_b + tau_f)``, fit the P-TP to all logs so far
    (:func:`~pcmp_torch.learn.fit_ptp`, L-BFGS); repeat.
``gradient``
    episodic gradient descent: the tracking SSE of one period of controller + P-TP + plant
    is back-propagated through :class:`~pcmp_torch.sim.DifferentiableStep` (MuJoCo transition
    derivatives) to the P-TP weights (Adam); each iteration executes one period. Needs a
    model whose state is the robot's only, so it is not run on the closed-chain elbow.
``model``
    (reference, LWR-4 only) P-TP fitted to MuJoCo inverse dynamics minus compensation: no
    execution.

Reported per method: SSE per executed period, periods to reach the target (10% of the no-feed-forward
SSE), final SSE, wall-clock compute, and SSE at an unseen frequency afterwards (all as ratios to the
no-feed-forward SSE at that frequency).
"""

from __future__ import annotations

import math
import time

import torch

from ..control import CompliantController
from ..learn import ILC, closed_loop_loss, fit_ptp
from ..primitive import PCMP
from ..sim import DifferentiableStep
from ..torque import PTP
from .learning import MODEL_BASED, PAPER, RECOMMENDED, Runner, make_skill
from .swing import torque_target
from .tasks import Task, elbow_task, swing_task


def _episode(task: Task, skill, f: float, learn: bool = False) -> tuple[dict, Runner]:
    runner = Runner(task, skill)
    rec = runner.execute(f, periods=1, learn=learn, log_every=1)[0]
    return rec, runner


def _no_ff(task: Task, freqs) -> dict[float, float]:
    return {f: _episode(task, make_skill(task, 2 * math.pi * f), f)[0]["sse"] for f in freqs}


def _online(task, skill, freqs, iters, **runner_kwargs):
    curve = []
    runners = {f: Runner(task, skill, **runner_kwargs) for f in freqs}
    shared = runners[freqs[0]].fel  # one learner for the one P-TP: MemoryFEL's frequency memory sees every frequency
    for r in runners.values():
        r.fel = shared
    for it in range(iters):
        for f in freqs:
            rec = runners[f].execute(f, periods=1, reset=it == 0)[0]
            curve.append((f, rec["sse"]))
    return curve


ILC_KERNELS = 100
"""Phase kernels of the ILC baseline's table (the swing's P-TP has 25): a table fine enough for the harmonics
its Q filter passes."""


def ilc_skill(task: Task, skill: PCMP) -> PCMP:
    """``skill``'s oscillator and P-DMP with an empty ILC table (:data:`ILC_KERNELS` phase kernels, one
    frequency term) as its P-TP."""
    return PCMP(skill.oscillator, skill.dmp, PTP(task.n, ILC_KERNELS, 1, task.freq_range, freq_basis="poly")).double()


def _ilc(task, skill, freqs, iters):
    ilc = ILC(skill.ptp)
    curve = []
    for _ in range(iters):
        for f in freqs:
            rec, runner = _episode(task, skill, f)
            curve.append((f, rec["sse"]))
            ilc.update(torch.tensor(runner.log.phase), torch.stack(runner.log.tau_b), 1.0 / f)
    return curve


def _supervised(task, skill, freqs, iters):
    curve, phase, omega, tau = [], [], [], []
    for _ in range(iters):
        for f in freqs:
            rec, runner = _episode(task, skill, f)
            curve.append((f, rec["sse"]))
            lg = runner.log
            phase.append(torch.tensor(lg.phase))
            omega.append(torch.tensor(lg.omega))
            tau.append(torch.stack(lg.tau_b) + torch.stack(lg.tau_f))
        fit_ptp(skill.ptp, torch.cat(phase), torch.cat(omega), torch.cat(tau), iters=3, weight_decay=1e-6)
    return curve


def _gradient(task, skill, freqs, iters, lr=5.0):
    runner = Runner(task, skill)  # for the plant, gains and the P-DMP reference
    step = DifferentiableStep(runner.plant)
    ctrl = CompliantController(task.kp, task.kd()).double()
    refs, pd0 = {}, {}
    for f in freqs:
        omega = 2 * math.pi * f
        n = round(1 / f / runner.dt)
        phase = (torch.arange(1, n + 1, dtype=torch.float64) * runner.dt * omega) % (2 * math.pi)
        y0, yd0, _ = runner.demo.at(0.0, omega)
        st = skill.dmp.initial_state(y0)._replace(z=yd0 / omega)
        with torch.no_grad():
            tr = skill.dmp.rollout(phase, omega, runner.dt, st)
        refs[f] = (y0, tr.y, tr.yd, tr.ydd, phase, torch.full_like(phase, omega))
        pd0[f] = yd0
    opt = torch.optim.Adam([skill.ptp.weight], lr=lr)
    curve = []
    for _ in range(iters):
        for f in freqs:
            y0, p, pd, pdd, phase, om = refs[f]
            opt.zero_grad()
            loss = closed_loop_loss(skill.ptp, ctrl, step, y0, pd0[f], p, pd, pdd, phase, om)
            loss.backward()
            opt.step()
            curve.append((f, float(loss.detach())))
    return curve


def _model(task, skill, freqs):
    runner = Runner(task, skill)
    data = [torque_target(runner, 2 * math.pi * f, samples=200) for f in freqs]
    phase = torch.cat([d[0] for d in data])
    omega = torch.cat([torch.full_like(d[0], 2 * math.pi * f) for d, f in zip(data, freqs, strict=True)])
    fit_ptp(skill.ptp, phase, omega, torch.cat([d[1] for d in data]), iters=10, weight_decay=1e-6)
    return []


METHODS = ("online", "memory", "recommended", "ilc", "supervised", "gradient", "model")
_PRESETS = {"online": PAPER, "memory": MODEL_BASED, "recommended": RECOMMENDED}
"""The on-line methods' configurations (:mod:`pcmp_torch.presets`)."""


def compare_task(task: Task, freqs, unseen: float, iters: int, methods) -> dict:
    """Run every method on ``task``; return a dict of results per method."""
    base = _no_ff(task, (*freqs, unseen))
    target = {f: 0.1 * base[f] for f in freqs}
    out = {"freqs_hz": list(freqs), "unseen_hz": unseen, "sse_no_feedforward": {str(k): v for k, v in base.items()}}
    for name in methods:
        preset = _PRESETS.get(name, PAPER)  # the methods beyond the on-line rules use the paper's P-TP
        skill = make_skill(task, 2 * math.pi * freqs[0], freq_basis=preset["freq_basis"])
        if name == "ilc":
            skill = ilc_skill(task, skill)
        tic = time.perf_counter()
        if name == "model":
            curve = _model(task, skill, freqs)
        elif name in _PRESETS:
            curve = _online(task, skill, freqs, iters, learner=preset["learner"], signal=preset["signal"],
                            rate=preset["rate"])
        else:
            curve = {"supervised": _supervised, "gradient": _gradient, "ilc": _ilc}[name](task, skill, freqs, iters)
        wall = time.perf_counter() - tic
        reached = next((i + 1 for i in range(len(curve))
                        if {g for g, s in curve[: i + 1] if s <= target[g]} == set(freqs)), None)
        final = {str(f): _episode(task, skill, f)[0]["sse"] / base[f] for f in freqs}
        out[name] = {
            "periods_executed": len(curve),
            "periods_to_target": reached,
            "final_sse_ratio": final,
            "unseen_sse_ratio": _episode(task, skill, unseen)[0]["sse"] / base[unseen],
            "compute_wall_s": wall,
            "curve": [(f, s / base[f]) for f, s in curve],
        }
    return out


def run(quick: bool = False) -> dict:
    """Both tasks. ``quick``: a few iterations (CI)."""
    iters = 2 if quick else 12
    results = {"lwr4": compare_task(swing_task(), (0.5, 1.0), 0.75, iters,
                                    ("online", "memory", "supervised", "gradient", "model"))}
    if not quick:
        # no "gradient" (the closed chain's state is not the robot's alone) and no "model": mj_inverse of the
        # closed chain with the forearm held at its current state is not the torque the task needs
        results["panda_elbow"] = compare_task(elbow_task(), (0.2, 0.4), 0.3, iters, ("online", "memory", "supervised"))
    return results
