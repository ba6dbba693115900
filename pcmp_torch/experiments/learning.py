"""On-line execution and learning of a P-CMP on a simulated robot (Fig. 1 and section 3.3).

Per control step (1 kHz): the oscillator synchronises to the leader's input signal ``cos(Omega t)``,
the P-DMP gives ``p_d, pd_d, pdd_d``, the P-TP gives ``tau_f``, the controller ``tau_b`` (eq 20); the
plant receives ``tau_u = tau_b + tau_f`` (eq 19) plus its own-model compensation; FEL updates the P-TP
(eq 21) and, optionally, RLS keeps the P-DMP anchored to the demonstrated motion (eqs 12-15).

Choices documented here
-----------------------
* At each frequency the first ``baseline_periods`` run without learning (the "no learning" figure).
* The oscillator starts synchronised (``Omega(0)`` = the frequency, ``A_1 = 1``, other coefficients 0)
  unless an initial oscillator state is given: without it, at low frequency (``kappa |q| >> Omega``)
  the P-AFO's phase stalls while ``A_1`` adapts and the desired trajectory stops and jumps (seen at
  0.25 Hz on the Panda). With a measured leader (``Runner(leader=...)``, :mod:`.leader`) it starts
  unsynchronised instead, and the robot holds its start pose until the sync gate opens.
* Anti-windup: a joint whose torque saturated in the previous step does not learn from this one
  (``FEL.step(active=...)``); without it the P-TP of a saturated joint integrates a feedback error it
  cannot remove (seen on the Panda's 12 Nm wrist joint 6 in the elbow task).
* Per-period SSE is ``sum_k |p_ref - q|^2`` over the period's steps (rad^2), with ``p_ref`` the
  P-DMP output, or the demonstrated motion when RLS is on (then it is the task that is tracked).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from ..control import CompliantController
from ..fast import BACKENDS, FusedStep
from ..learn import FEL, RLS, MemoryFEL
from ..oscillator import PAFO, PAPER_OSCILLATOR, AdaptiveOscillator, OscillatorState
from ..primitive import PCMP
from ..sim import MujocoPlant
from ..torque import PTP
from .leader import MeasuredLeader
from .tasks import Task


@dataclass
class Log:
    """Per-step (every ``log_every`` steps) and per-period records of a run."""

    t: list[float] = field(default_factory=list)
    q: list[torch.Tensor] = field(default_factory=list)
    p_d: list[torch.Tensor] = field(default_factory=list)
    tau_b: list[torch.Tensor] = field(default_factory=list)
    tau_f: list[torch.Tensor] = field(default_factory=list)
    phase: list[float] = field(default_factory=list)
    omega: list[float] = field(default_factory=list)
    periods: list[dict] = field(default_factory=list)
    weights: list[torch.Tensor] = field(default_factory=list)


def make_skill(task: Task, omega: float, oscillator: AdaptiveOscillator | None = None,
               freq_basis: str | None = None) -> PCMP:
    """P-CMP for ``task``: P-AFO (:data:`PAPER_OSCILLATOR`), P-DMP fitted to the path, empty P-TP
    (frequency structure ``freq_basis``, default the task's; ``n_freq`` the task's for the Gaussian
    kernels of eq 18, the P-TP's default for ``"poly"``)."""
    osc = oscillator or PAFO(**PAPER_OSCILLATOR)
    basis = freq_basis or task.freq_basis
    ptp = PTP(task.n, task.n_phase, task.n_freq if basis == "gaussian" else None, task.freq_range, freq_basis=basis)
    return PCMP(osc, task.fit_dmp(omega), ptp).double()


LEARNERS = ("fel", "memory")
SIGNALS = ("tau_b", "deficit")
PAPER = {"freq_basis": "gaussian", "learner": "fel", "signal": "tau_b"}
"""The paper's configuration (eqs 18, 21): the defaults of :class:`Task`, :func:`make_skill` and :class:`Runner`."""
RECOMMENDED = {"freq_basis": "poly", "learner": "memory", "signal": "deficit"}
"""What the experiments and the ``learn`` command use, chosen from measurements on the LWR-4 swing
(docs: "Skill transfer"): the ``"poly"`` P-TP, :class:`~pcmp_torch.learn.MemoryFEL`, the ``"deficit"`` signal."""


def make_learner(ptp: PTP, learner: str, rate: float = 10.0, gate: float | None = None, **options) -> FEL | MemoryFEL:
    """The P-TP's on-line learner: ``"fel"`` (eq 21, rate ``iota``) or ``"memory"`` (:class:`MemoryFEL`, its
    defaults; ``options`` are further keyword arguments of the learner's constructor)."""
    if learner == "fel":
        return FEL(ptp, rate=rate, gate=gate, **options)
    if learner == "memory":
        return MemoryFEL(ptp, gate=gate, **options)
    raise ValueError(f"learner: expected one of {LEARNERS}, got {learner!r}")


class Runner:
    """Executes a task with a skill on a MuJoCo plant, keeping time, plant and learners between calls.

    Parameters
    ----------
    task : Task
    skill : PCMP
    rate : float
        FEL learning rate iota (paper: 10; ``learner="fel"`` only).
    dt : float
        Control period = plant step (1 ms).
    rls : bool
        Keep the P-DMP anchored to the demonstrated motion with global RLS (forgetting 0.998).
    gate : float, optional
        FEL learning gate on ``|tau_b|`` (Nm).
    commanded : bool
        Drive the phase by the commanded frequency (``PCMP.step(..., omega=...)``) instead of the
        oscillator synchronising to the leader's signal.
    backend : {"reference", "eager", "compile", "aoti"}
        ``"reference"``: the modules' public, validated API (``PCMP.step``, the controller,
        ``FEL.step``). Otherwise the fused step of :mod:`pcmp_torch.fast` with that back end (same
        math, measured equal; ``"aoti"`` is the fastest, after a compile of ~10-30 s). With a fused
        back end ``runner.state`` is brought up to date at the end of each :meth:`execute`.
    learner : {"fel", "memory"}
        The P-TP's learner (:func:`make_learner`); ``"memory"`` runs on the ``"reference"`` back end only.
    signal : {"tau_b", "deficit"}
        What the learner learns from. ``"tau_b"``: the feedback torque (eq 21). ``"deficit"`` (beyond the
        paper; ``"reference"`` back end): ``tau_b + M(q) (pdd_d - qdd)``, with ``M`` the robot's own-model
        inertia (:meth:`MujocoPlant.own_mass_matrix`, what the vendor's controller reports) and ``qdd`` the
        measured acceleration (backward difference of the velocity, low-passed at ``accel_cutoff_hz``).
        Under the compliant loop ``M e_dd + Kd e_d + Kp e = torque deficit``, so this is the deficit itself,
        where ``tau_b`` alone lags it and shrinks near and above the loop's bandwidth (on the LWR-4 at
        Kp = 50: ~0.75 Hz), which is where FEL is slow.
    accel_cutoff_hz : float
        Cut-off of the first-order low-pass on the acceleration estimate (``signal="deficit"``).
    learner_options : dict, optional
        Further keyword arguments of the learner (e.g. ``{"resolution": 1e-2}`` for :class:`MemoryFEL`).
    leader : MeasuredLeader, optional
        A measured leader (:mod:`.leader`; ``"reference"`` back end): its measurement is the oscillator's
        input instead of ``cos(leader phase)``, each reset starts the oscillator unsynchronised and the
        robot holding its start pose, and its sync gate ramps the motion in and gates FEL and RLS. Pass
        ``leader.freq_hz`` as :meth:`execute`'s ``freq_hz``.
    """

    def __init__(self, task: Task, skill: PCMP, rate: float = 10.0, dt: float = 1e-3, rls: bool = False,
                 gate: float | None = None, commanded: bool = False, backend: str = "reference",
                 learner: str = "fel", signal: str = "tau_b", accel_cutoff_hz: float = 50.0,
                 learner_options: dict | None = None, leader: MeasuredLeader | None = None) -> None:
        if backend not in ("reference", *BACKENDS):
            raise ValueError(f"backend: expected 'reference' or one of {BACKENDS}, got {backend!r}")
        if learner != "fel" and backend != "reference":
            raise ValueError(f"backend: the fused step supports the 'fel' learner only; use backend='reference' "
                             f"with learner={learner!r}")
        if signal not in SIGNALS:
            raise ValueError(f"signal: expected one of {SIGNALS}, got {signal!r}")
        if signal != "tau_b" and backend != "reference":
            raise ValueError(f"backend: signal={signal!r} needs backend='reference'")
        if leader is not None and (backend != "reference" or commanded):
            raise ValueError("leader: a measured leader needs backend='reference' and commanded=False")
        self.leader = leader
        self.signal = signal
        w = 2 * math.pi * accel_cutoff_hz * dt
        self._accel_alpha = w / (1 + w)
        self._qdd_est: np.ndarray | None = None
        self._qd_prev: np.ndarray | None = None
        self.task, self.skill, self.dt = task, skill, dt
        self.commanded = commanded
        self.backend = backend
        self.plant = MujocoPlant(task.robot, compensation=task.compensation, timestep=dt)
        self.ctrl = CompliantController(task.kp, task.kd()).double()
        self.fel = make_learner(skill.ptp, learner, rate, gate, **(learner_options or {}))
        self.rls = RLS(skill.dmp, forgetting=0.998, mode="global") if rls else None
        self.d1, self.d2 = task.derivatives()
        self.log = Log()
        self.t = 0.0
        self.leader_phase = 0.0
        self._fused: FusedStep | None = None

    def _path_index(self, phase: float) -> int:
        """Index of the task-path sample nearest to ``phase``."""
        K = self.task.path.shape[0]
        return round(phase / (2 * math.pi) * K) % K

    def _demo(self, phase: float, omega: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Demonstrated motion at the leader's phase (nearest sample of the task path)."""
        i = self._path_index(phase)
        return self.task.path[i], omega * self.d1[i], omega**2 * self.d2[i]

    @torch.no_grad()
    def execute(
        self,
        freq_hz: float | Callable[[float], float],
        periods: int | None = None,
        seconds: float | None = None,
        learn: bool = True,
        baseline_periods: int = 0,
        osc_state: OscillatorState | None = None,
        reset: bool = True,
        progress: Callable[[int], None] | None = None,
        log_every: int = 10,
        window: float | None = None,
        hook: Callable[[Runner], None] | None = None,
        noise_std: float = 0.0,
        noise_seed: int = 0,
    ) -> list[dict]:
        """Run for ``periods`` periods (or ``seconds``) at ``freq_hz`` (Hz, or a function of time for a
        sweep). ``window`` (s): length of an SSE record (default: one period of the frequency at its start).
        Returns the per-window records (also appended to ``self.log.periods``).

        Fault injection: ``hook(runner)`` is called before every plant step (e.g. to push the robot with
        ``runner.plant.set_external_wrench``); ``noise_std`` (rad, rad/s) adds Gaussian noise to the
        measured ``q, qd`` the controller and learner see. Each record counts the FEL samples rejected by
        the learning gate (``gated``)."""
        dt, skill = self.dt, self.skill
        f_of_t = freq_hz if callable(freq_hz) else (lambda _t, f=float(freq_hz): f)
        omega = 2 * math.pi * f_of_t(self.t)
        if reset:
            if self.leader is not None:
                self.leader_phase = self.leader.phase(self.t)
            y0, yd0, _ = (v.clone() for v in self._demo(self.leader_phase, omega))
            state = skill.initial_state((), phase=self.leader_phase, omega=omega, coef=0.0, y0=y0)
            if self.leader is not None:  # unsynchronised start, the robot at rest holding y0
                start = self.leader.start(skill.oscillator, self.t, y0)
                osc_state, yd0 = osc_state or start, torch.zeros_like(yd0)
            if osc_state is None:
                a = state.osc.a.clone()
                a[1] = 1.0
                osc_state = state.osc._replace(a=a)
            z0 = self.d1[self._path_index(self.leader_phase)].clone()
            self.state = state._replace(osc=osc_state, dmp=state.dmp._replace(z=z0))
            self.q, self.qd = self.plant.reset(y0, yd0)  # the robot starts on the trajectory
            self._qd_prev = self._qdd_est = None
        if seconds is None:
            if periods is None:
                raise ValueError("periods/seconds: give one")
            seconds = periods / f_of_t(self.t)
        window = window or 1.0 / f_of_t(self.t)
        n_win = round(window / dt)
        gen = torch.Generator().manual_seed(noise_seed) if noise_std > 0 else None
        control = self._control_reference if self.backend == "reference" else self._control_fused
        if self.backend != "reference":
            self._start_fused()
        q, qd = self.q.numpy().copy(), self.qd.numpy().copy()
        records = []
        for w in range(round(seconds / window)):
            sse, sat0, gated0 = 0.0, int(self.plant.saturation_count.sum()), int(self.fel.gated)
            learning = learn and w >= baseline_periods
            for _ in range(n_win):
                f = f_of_t(self.t)
                omega = 2 * math.pi * f
                self.leader_phase = (self.leader_phase + omega * dt) % (2 * math.pi) if self.leader is None \
                    else self.leader.phase(self.t + dt)
                q_meas, qd_meas = q, qd
                if gen is not None:
                    q_meas = q + noise_std * torch.randn(q.shape, generator=gen, dtype=torch.float64).numpy()
                    qd_meas = qd + noise_std * torch.randn(qd.shape, generator=gen, dtype=torch.float64).numpy()
                tau_u, p_d, tau_b, tau_f, phase, om = control(omega, learning, q_meas, qd_meas)
                if self.rls is not None and (self.leader is None or self.leader.engaged):
                    y_d, yd_d, ydd_d = self._demo(self.leader_phase, omega)
                    self.rls.step(phase, om, y_d, yd_d, ydd_d)
                    ref = y_d.numpy()
                else:
                    ref = p_d
                if hook is not None:
                    hook(self)
                q, qd = self.plant.step_array(tau_u)
                self.t += dt
                e = ref - q
                sse += float(e @ e)
                lg = self.log
                if not lg.t or self.t - lg.t[-1] >= log_every * dt - 1e-12:
                    lg.t.append(self.t)
                    lg.q.append(torch.from_numpy(q))
                    lg.p_d.append(torch.from_numpy(ref.copy()))
                    lg.tau_b.append(torch.from_numpy(tau_b.copy()))
                    lg.tau_f.append(torch.from_numpy(tau_f.copy()))
                    lg.phase.append(float(phase))
                    lg.omega.append(float(om))
            self.q, self.qd = torch.from_numpy(q), torch.from_numpy(qd)
            rec = dict(t=self.t, freq_hz=f, period=w, learning=learning, sse=sse,
                       saturations=int(self.plant.saturation_count.sum()) - sat0, gated=int(self.fel.gated) - gated0)
            if self.leader is not None:
                rec.update(engaged=self.leader.engaged, synced=self.leader.synced)
            records.append(rec)
            self.log.periods.append(rec)
            self.log.weights.append(skill.ptp.weight.detach().clone())
            if progress:
                progress(1)
        if self._fused is not None:
            self.state = self._fused.state
        return records

    def _control_reference(self, omega: float, learning: bool, q: np.ndarray, qd: np.ndarray) -> tuple:
        """One control period through the modules' public API: ``(tau_u, p_d, tau_b, tau_f)`` as arrays
        and the phase and frequency (tensors)."""
        skill, dt = self.skill, self.dt
        if self.commanded:
            self.state, h = skill.step(self.state, None, dt, omega=omega)
        else:
            u = math.cos(self.leader_phase) if self.leader is None else self.leader.measure(self.t)
            self.state, h = skill.step(self.state, torch.tensor(u, dtype=torch.float64), dt)
            if self.leader is not None:
                h, learning = self.leader.gate(self.t + dt, h, skill.oscillator.estimate(self.state.osc), u, learning)
        tau_b = self.ctrl(h.p, h.pd, h.pdd, torch.from_numpy(q), torch.from_numpy(qd))
        signal = tau_b if self.signal == "tau_b" else tau_b + self._inertial_deficit(h.pdd.numpy(), q, qd)
        if learning:
            self.fel.step(h.phase, h.omega, signal, dt, basis=h.factors, active=torch.from_numpy(~self.plant.last_saturated))
        return (tau_b + h.tau_f).numpy(), h.p.numpy(), tau_b.numpy(), h.tau_f.numpy(), h.phase, h.omega

    def _inertial_deficit(self, pdd: np.ndarray, q: np.ndarray, qd: np.ndarray) -> torch.Tensor:
        """``M(q) (pdd_d - qdd_est)`` of ``signal="deficit"`` (the acceleration estimate is updated here)."""
        raw = np.zeros_like(qd) if self._qd_prev is None else (qd - self._qd_prev) / self.dt
        self._qd_prev = qd.copy()
        self._qdd_est = raw if self._qdd_est is None else self._qdd_est + self._accel_alpha * (raw - self._qdd_est)
        return torch.from_numpy(self.plant.own_mass_matrix(q) @ (pdd - self._qdd_est))

    def _start_fused(self) -> None:
        if self._fused is None:
            self._fused = FusedStep(self.skill, self.ctrl, self.dt, self.fel,
                                    drive="omega" if self.commanded else "input", backend=self.backend)
        self._fused.reset(self.state)
        f = self._fused
        self._meas, self._flags, self._out, self._packed = f.meas.numpy(), f.flags.numpy(), f.out.numpy(), f.packed_state.numpy()

    def _control_fused(self, omega: float, learning: bool, q: np.ndarray, qd: np.ndarray) -> tuple:
        """:meth:`_control_reference` through the fused step (buffers filled in place)."""
        n, m, fl = self.plant.n, self._meas, self._flags
        m[0] = omega if self.commanded else math.cos(self.leader_phase)
        m[1 : 1 + n] = q
        m[1 + n :] = qd
        fl[0] = learning
        fl[1:] = ~self.plant.last_saturated
        self._fused.run()
        out, state = self._out, self._packed  # views of the step's in-place buffers
        return out[:n], out[3 * n :], out[n : 2 * n], out[2 * n : 3 * n], state[0], state[1]

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict:
        """Everything needed to continue the run exactly: time, leader phase, P-CMP and plant state,
        skill weights, learner states and the per-period records (the sampled trajectory log is not kept).
        Not for a run with a measured leader (``ValueError``: the gate's state is not kept)."""
        if self.leader is not None:
            raise ValueError("leader: checkpoints of runs with a measured leader are not supported")
        return {
            "robot": self.task.robot,
            "t": self.t,
            "leader_phase": self.leader_phase,
            "pcmp_state": {"osc": self.state.osc._asdict(), "dmp": self.state.dmp._asdict()},
            "q": self.q,
            "qd": self.qd,
            "skill": self.skill.state_dict(),
            "fel": self.fel.state_dict(),
            "rls": None if self.rls is None else self.rls.state_dict(),
            "plant": self.plant.state_dict(),
            "periods": list(self.log.periods),
            "weights": list(self.log.weights),
            # the "deficit" signal's estimator state
            "accel_estimate": tuple(None if v is None else torch.from_numpy(v.copy()) for v in (self._qd_prev, self._qdd_est)),
        }

    def load_state_dict(self, sd: dict) -> None:
        """Restore a :meth:`state_dict`; ``ValueError`` if it comes from another task or skill layout."""
        from ..dmp import DMPState
        from ..primitive import PCMPState

        if not isinstance(sd, dict) or sd.get("robot") != self.task.robot:
            raise ValueError(f"state_dict: checkpoint is for robot {sd.get('robot') if isinstance(sd, dict) else None!r}, "
                             f"not {self.task.robot!r}")
        if (sd["rls"] is None) != (self.rls is None):
            raise ValueError("state_dict: RLS on/off differs between the checkpoint and this runner")
        self.plant.check_state_dict(sd["plant"])  # before anything is changed
        try:
            self.skill.load_state_dict(sd["skill"])
        except RuntimeError as exc:
            raise ValueError(f"state_dict: skill does not match this runner's P-CMP: {exc}") from exc
        self.fel.load_state_dict(sd["fel"])
        if self.rls is not None:
            self.rls.load_state_dict(sd["rls"])
        self.plant.load_state_dict(sd["plant"])
        self.state = PCMPState(OscillatorState(**sd["pcmp_state"]["osc"]), DMPState(**sd["pcmp_state"]["dmp"]))
        self.t, self.leader_phase = float(sd["t"]), float(sd["leader_phase"])
        self.q, self.qd = sd["q"].clone(), sd["qd"].clone()
        self.log = Log(periods=list(sd["periods"]), weights=list(sd["weights"]))
        self._qd_prev, self._qdd_est = (None if v is None else v.numpy().copy() for v in sd.get("accel_estimate", (None, None)))


def run(task: Task, skill: PCMP, freqs_hz: Sequence[float], periods: int, learn: bool = True,
        baseline_periods: int = 2, rate: float = 10.0, progress: Callable[[int], None] | None = None,
        backend: str = "reference", learner: str = "fel", signal: str = "tau_b") -> Log:
    """The ``learn`` command: one plant, one P-TP shared across ``freqs_hz``, ``periods`` each."""
    runner = Runner(task, skill, rate=rate, backend=backend, learner=learner, signal=signal)
    for f in freqs_hz:
        runner.execute(f, periods=periods, learn=learn, baseline_periods=baseline_periods, progress=progress)
    return runner.log


def without_feedforward(skill: PCMP) -> PCMP:
    """A copy of ``skill`` with its P-TP weights zeroed: the same motion with ``tau_f = 0`` (no-FF)."""
    empty = copy.deepcopy(skill)
    with torch.no_grad():
        empty.ptp.weight.zero_()
    return empty


def frozen_sse(task: Task, skill: PCMP, freq_hz: float, settle_periods: int = 2, eval_periods: int = 4,
               backend: str = "reference", commanded: bool = False) -> dict:
    """Execute ``skill`` with learning off at ``freq_hz`` from a fresh start (oscillator synchronised, robot
    on the trajectory): ``settle_periods`` periods, then ``eval_periods`` evaluated. Returns ``{"sse":
    mean SSE per evaluated period (rad^2), "saturations": torque-limited joint-steps}``."""
    if settle_periods < 0 or eval_periods < 1:
        raise ValueError(f"settle_periods/eval_periods: expected >= 0 and >= 1, got {settle_periods}, {eval_periods}")
    recs = Runner(task, skill, backend=backend, commanded=commanded).execute(
        freq_hz, periods=settle_periods + eval_periods, learn=False)
    ev = recs[settle_periods:]
    return {"sse": sum(r["sse"] for r in ev) / len(ev), "saturations": sum(r["saturations"] for r in recs)}


def validate(task: Task, skill: PCMP, freqs_hz: Sequence[float], settle_periods: int = 2, eval_periods: int = 4,
             backend: str = "reference", commanded: bool = False) -> list[dict]:
    """Frozen reuse of a learned skill at each of ``freqs_hz`` (trained or not), against the same motion
    without feed-forward. One record per frequency: ``freq_hz``, ``sse_frozen`` and ``sse_no_ff`` (mean
    SSE per period over the evaluation periods, rad^2), ``ratio_to_no_ff``, saturations of both runs."""
    empty = without_feedforward(skill)
    rows = []
    for f in freqs_hz:
        frozen = frozen_sse(task, skill, f, settle_periods, eval_periods, backend, commanded)
        base = frozen_sse(task, empty, f, settle_periods, eval_periods, backend, commanded)
        rows.append({"freq_hz": float(f), "sse_frozen": frozen["sse"], "sse_no_ff": base["sse"],
                     "ratio_to_no_ff": frozen["sse"] / base["sse"], "settle_periods": settle_periods,
                     "eval_periods": eval_periods, "saturations_frozen": frozen["saturations"],
                     "saturations_no_ff": base["saturations"]})
    return rows
