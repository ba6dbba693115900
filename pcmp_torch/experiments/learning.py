"""On-line learning of a P-CMP on a simulated robot (the loop of Fig. 1 and section 3.3).

Per control step (1 kHz): the P-AFO synchronises to the leader's input signal ``cos(Omega t)``, the
P-DMP gives ``p_d, pd_d, pdd_d``, the P-TP gives ``tau_f``, the controller ``tau_b`` (eq 20); the plant
receives ``tau_u = tau_b + tau_f`` (eq 19) plus its own-model compensation; FEL updates the P-TP
(eq 21). At each frequency the first ``baseline_periods`` run without learning (the "no learning"
figure); the P-TP is shared across frequencies (its frequency kernels are what make that possible).
At each frequency the oscillator starts synchronised (``Omega(0)`` = the frequency, ``A_1 = 1``, other
coefficients 0): without it, at low frequency (``kappa |q| >> Omega``) the P-AFO's phase stalls while
``A_1`` adapts and the desired trajectory stops and jumps (seen at 0.25 Hz on the Panda).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import torch

from ..control import CompliantController
from ..learn import FEL
from ..oscillator import PAFO, AdaptiveOscillator
from ..primitive import PCMP
from ..sim import MujocoPlant
from ..torque import PTP
from .tasks import Task


@dataclass
class Log:
    """Per-step and per-period records of a run."""

    t: list[float] = field(default_factory=list)
    q: list[torch.Tensor] = field(default_factory=list)
    p_d: list[torch.Tensor] = field(default_factory=list)
    tau_b: list[torch.Tensor] = field(default_factory=list)
    tau_f: list[torch.Tensor] = field(default_factory=list)
    phase: list[float] = field(default_factory=list)
    omega: list[float] = field(default_factory=list)
    periods: list[dict] = field(default_factory=list)


def make_skill(task: Task, omega: float, oscillator: AdaptiveOscillator | None = None) -> PCMP:
    """P-CMP for ``task``: P-AFO (m=4, kappa=20, eta=2), P-DMP fitted to the path, empty P-TP."""
    osc = oscillator or PAFO(order=4, kappa=20.0, eta=2.0)
    ptp = PTP(task.n, task.n_phase, task.n_freq, task.freq_range)
    return PCMP(osc, task.fit_dmp(omega), ptp).double()


@torch.no_grad()
def run(
    task: Task,
    skill: PCMP,
    freqs_hz: Sequence[float],
    periods: int,
    learn: bool = True,
    baseline_periods: int = 2,
    rate: float = 10.0,
    dt: float = 1e-3,
    progress: Callable[[int], None] | None = None,
    log_every: int = 10,
) -> Log:
    """Execute ``task`` with ``skill`` at each frequency for ``periods`` periods (learning after the
    baseline periods if ``learn``). Returns a :class:`Log`; per-period SSE is ``sum_k |p_d - q|^2``
    over the period's steps (rad^2)."""
    plant = MujocoPlant(task.robot, compensation=task.compensation, timestep=dt)
    ctrl = CompliantController(task.kp, task.kd()).double()
    fel = FEL(skill.ptp, rate=rate)
    log = Log()
    t = 0.0
    for f in freqs_hz:
        omega = 2 * math.pi * f
        phase0 = (omega * t) % (2 * math.pi)
        y0 = _path_at(task, phase0)
        state = skill.initial_state((), phase=phase0, omega=omega, coef=0.0, y0=y0)
        # start synchronised to the leader's cos(Omega t): A_1 = 1, so q_hat = q at t = 0
        a = state.osc.a.clone()
        a[1] = 1.0
        state = state._replace(osc=state.osc._replace(a=a), dmp=state.dmp._replace(z=_path_slope_at(task, phase0)))
        q, qd = plant.reset(y0)
        n_per = round(2 * math.pi / omega / dt)
        for p in range(periods):
            sse, sat0 = 0.0, int(plant.saturation_count.sum())
            learning = learn and p >= baseline_periods
            for _ in range(n_per):
                q_in = torch.tensor(math.cos(omega * t), dtype=torch.float64)
                state, h = skill.step(state, q_in, dt)
                tau_b = ctrl(h.p, h.pd, h.pdd, q, qd)
                tau_u = tau_b + h.tau_f
                if learning:
                    fel.step(h.phase, h.omega, tau_b, dt)
                q, qd = plant.step(tau_u.detach())
                t += dt
                sse += float((h.p - q).pow(2).sum())
                if len(log.t) == 0 or t - log.t[-1] >= log_every * dt - 1e-12:
                    log.t.append(t)
                    log.q.append(q)
                    log.p_d.append(h.p.detach())
                    log.tau_b.append(tau_b.detach())
                    log.tau_f.append(h.tau_f.detach())
                    log.phase.append(float(h.phase))
                    log.omega.append(float(h.omega))
            log.periods.append(
                dict(freq_hz=f, period=p, learning=learning, sse=sse, saturations=int(plant.saturation_count.sum()) - sat0)
            )
            if progress:
                progress(1)
    return log


def _path_at(task: Task, phase: float) -> torch.Tensor:
    K = task.path.shape[0]
    return task.path[round(phase / (2 * math.pi) * K) % K].clone()


def _path_slope_at(task: Task, phase: float) -> torch.Tensor:
    """``z = yd / Omega = dq/dphi`` at ``phase`` (the P-DMP's scaled velocity)."""
    K = task.path.shape[0]
    return task.derivatives()[0][round(phase / (2 * math.pi) * K) % K].clone()
