"""B independent learning runs of one task in one closed loop: the per-run fused step on MuJoCo's batch.

Each run is what :class:`pcmp_torch.runtime.Runner` does with ``signal="tau_b"``, a fused back end and
``learner="fel"`` or ``"memory"`` (section 3.3: the P-AFO synchronised to the leader's
``cos(Omega t)``, ``tau_u = tau_b + tau_f`` (eq 19) plus the robot's own-model compensation, FEL (eq 21)
or :class:`~pcmp_torch.learn.MemoryFEL` with anti-windup on saturated joints), with its own skill, frequency
schedule, number of periods and learning rate (FEL's iota, MemoryFEL's gain; a MemoryFEL run keeps its own
covariance between :meth:`BatchedRunner.execute` calls, as the single runner's learner does), and optionally
its own model parameters (:attr:`BatchedRunner.plant`,
:class:`~pcmp_torch.sim.BatchedMujocoPlant`). One loop steps all runs: the control step is
:class:`~pcmp_torch.fused.FusedStep` with ``runs=B`` (the modules' own math, vmapped over the runs) and the
plant is MuJoCo's thread pool. Results equal ``B`` single runs (tests/runtime/test_batched.py: per-period
SSE and learned weights to 1e-9).

Choices documented here
-----------------------
* All runs start at the same time and step together until the longest has finished. A run that has
  finished keeps its plant state (MuJoCo no longer steps it) and leaves the control step
  (:meth:`FusedStep.select`: the step computes the runs still going only; the ``"aoti"`` package of the
  per-run step takes any number of runs, so no second build. With ``"compile"``, which would compile
  again for each size, and with an ``"aoti"`` package whose configuration pins the number of runs
  (:attr:`FusedStep.flexible_runs`), the finished rows are still computed, unused). Its learned P-TP weights are
  copied into its skill at the end of its own last period.
* A run's records are windows of one period of its frequency at the start (as the single runner's),
  ``sse = sum_k |p_d - q|^2`` over the window (rad^2).
* One skill learned across the runs (``BatchedRunner(task, skill, runs=B)``, e.g. across patients) is the
  fused step's shared form: one P-TP, FEL's update the average of the runs' (:meth:`FEL.increment` over the
  batch); a joint saturated in any run does not learn from that step (the mask of :meth:`FEL.step`). FEL
  only: MemoryFEL's covariance sees one sample at a time, which the batch of a shared P-TP is not.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from ..control import CompliantController
from ..dmp import DMPState
from ..fused import COUNTERS, FusedStep
from ..learn import FEL
from ..oscillator import OscillatorState
from ..primitive import PCMP, PCMPState
from ..safety import Limits
from ..sim import BatchedMujocoPlant
from .backends import check_backend
from .controller import fill_config, make_learner
from .demo import Demonstration
from .loop import Clocks, Leaders, closed_loop
from .plant import BatchedPlant, BatchPort, check_batched_plant
from .records import PeriodRecord

if TYPE_CHECKING:
    from ..tasks import Task

_PER_RUN = ("ptp.weight", "dmp.weight", "dmp.goal")  # what may differ between the runs' skills

INDUCTOR_CONFIGS: dict = {"cpp.simdlen": 1, "memory_planning": True}
"""Inductor options of the batched ``"aoti"`` step: scalar C++ loops, intermediates in one pooled buffer.
The step's inner dimensions are small (3-25: harmonics, kernels, joints), and Inductor's AVX-512 code runs
them as masked 16-wide vectors with tail copies; the scalar loops are faster at every batch size and build
faster. Measured on the LWR-4 step in the closed loop (this project's 2-core machine, 1 torch thread;
docs/sweeps.md): per call 9 / 24 / 78 / 298 us at B = 1 / 8 / 32 / 128 against 11 / 30 / 97 / 352 us with
Inductor's defaults. The pooled buffer (no allocation per intermediate and call): the safe 7-DOF step at
B = 4 102.9 -> 90.6 us per call (loaded machine, interleaved rounds)."""
Schedule = float | Callable[[float], float]


def stack_states(states: Sequence[PCMPState]) -> PCMPState:
    """One :class:`~pcmp_torch.PCMPState` of batch shape ``(len(states),)`` from unbatched states."""
    osc = OscillatorState(*(None if v[0] is None else torch.stack(v) for v in zip(*(s.osc for s in states), strict=True)))
    return PCMPState(osc, DMPState(*(torch.stack(v) for v in zip(*(s.dmp for s in states), strict=True))))


def _same(a, b, shape_only: bool) -> bool:
    """Two state-dict entries of skills of one structure (tensors: equal, or of one shape for per-run ones)."""
    if isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor):
        return a.shape == b.shape if shape_only else a.shape == b.shape and torch.equal(a, b)
    return a == b


def _per_run(name: str, value, runs: int, kind: type) -> list:
    values = list(value) if isinstance(value, (list, tuple)) else [value] * runs
    if len(values) != runs:
        raise ValueError(f"{name}: expected one value or {runs} (one per run), got {len(values)}")
    return [v if kind is object else kind(v) for v in values]


class _FusedRuns:
    """The batched fused step as the loop's control step (:class:`~pcmp_torch.runtime.loop.LoopControl`): per-run
    flags, or with one shared skill (``fel`` given) one learning flag and a joint learning only where it is
    saturated in no run (the mask of :meth:`FEL.step`)."""

    def __init__(self, fused: FusedStep, fel: FEL | None) -> None:
        self.fused, self.fel, self.lay = fused, fel, fused.layout
        self._bind()

    def _bind(self) -> None:
        f = self.fused  # views of the step's in-place buffers
        self.meas, self.flags, self.out = f.meas.numpy(), f.flags.numpy(), f.out.numpy()

    def set_learning(self, learning: np.ndarray) -> None:
        if self.fel is not None:
            self.flags[self.lay.learn] = bool(learning[0])
        else:
            self.flags[:, self.lay.learn] = learning

    def step(self, u: np.ndarray, q: np.ndarray, qd: np.ndarray, active: np.ndarray) -> np.ndarray:
        lay, m = self.lay, self.meas
        m[:, lay.u], m[:, lay.q], m[:, lay.qd] = u, q, qd
        if self.fel is not None:
            np.logical_and.reduce(active, 0, out=self.flags[lay.active])
        else:
            self.flags[:, lay.active] = active
        self.fused.run()
        self.p_d = self.out[:, lay.p_d]
        return self.out[:, lay.tau_u]

    def gated(self) -> np.ndarray:
        if self.fel is not None:
            return np.full(self.meas.shape[0], int(self.fel.gated))
        return self.fused.counters[:, COUNTERS.gated].numpy()

    def select(self, rows: np.ndarray) -> None:
        self.fused.select(rows)
        self._bind()


class BatchedRunner:
    """``B`` learning runs of ``task`` stepped together (module docstring).

    Parameters
    ----------
    task : Task
    skills : sequence of PCMP, or one PCMP
        One skill per run, all of one structure (the first one's oscillator, kernels and settings are
        the compiled step's; only P-TP weights, P-DMP weights and goal may differ). Trained in place.
        One PCMP (with ``runs``): one skill learned across the ``runs`` simulations (e.g. patients), FEL's
        update the average of theirs (eq 21 over the batch, :meth:`FEL.increment`); the runs must then
        have one length.
    rates : float or sequence of float, optional
        Learning rate per run, > 0: FEL's iota (1/s) or MemoryFEL's per-period gain; one value for a shared
        skill. Default: the task's preset's (:func:`~pcmp_torch.presets.for_task`), or the learner's own
        default (FEL 10, MemoryFEL 2) when ``learner`` is another.
    dt : float
        Control period = plant step (1 ms).
    backend : {"eager", "compile", "aoti"}
        The fused step's back end (:mod:`pcmp_torch.fused`).
    commanded : bool
        Drive the phase by the commanded frequency instead of the oscillator's input.
    nthread : int
        Threads of the MuJoCo batch.
    runs : int, optional
        Number of simulations of a shared skill (``skills`` one PCMP); ``None`` otherwise.
    inductor_configs : dict, optional
        Inductor options of the ``"aoti"`` build (:class:`~pcmp_torch.fused.FusedStep`; default
        :data:`INDUCTOR_CONFIGS`).
    plant : BatchedPlant, optional
        The ``B`` robots (:class:`~pcmp_torch.runtime.BatchedPlant`: a user's torch or NumPy plant, ``task.n``
        joints, control period ``dt``). Default: a :class:`~pcmp_torch.sim.BatchedMujocoPlant` of
        ``task.robot`` with ``task.compensation`` and ``nthread`` threads.
    limits : Limits, optional
        The safe step's bounds (:mod:`pcmp_torch.safety`; per run: a bad sample holds that run only).
        Default: :func:`~pcmp_torch.safety.robot_limits` of ``task.robot`` (the input guard for a task on
        no model of ``models/``). :meth:`events` counts what the guard did.
    unsafe : bool
        Run the plain step (no guard, no limits): the explicit choice, which warns. Default False.
    learner : {"fel", "memory"}, optional
        The P-TP's learner on ``tau_b`` (:func:`~pcmp_torch.runtime.make_learner`; ``"memory"``: one run per
        skill). Default: the task's preset's (:func:`~pcmp_torch.presets.for_task`), ``"fel"`` for a shared
        skill (MemoryFEL's covariance sees one sample at a time).
    """

    def __init__(self, task: Task, skills: Sequence[PCMP] | PCMP, rates: float | Sequence[float] | None = None,
                 dt: float = 1e-3, backend: str = "eager", commanded: bool = False, nthread: int = 1,
                 runs: int | None = None, inductor_configs: dict | None = None,
                 plant: BatchedPlant | None = None, limits: Limits | None = None, unsafe: bool = False,
                 learner: str | None = None) -> None:
        self.shared = isinstance(skills, PCMP)
        if learner is None and self.shared:
            learner = "fel"
        learner, _, rate = fill_config(task, learner, "tau_b", None)
        check_backend(backend, learner=learner, batched=True)
        if self.shared and learner == "memory":
            raise ValueError("learner: 'memory' learns one skill per run (its covariance sees one sample at a time); "
                             "a skill shared by the runs takes 'fel'")
        if self.shared:
            if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
                raise ValueError(f"runs: expected an int >= 1 with one shared skill, got {runs!r}")
            if isinstance(rates, (list, tuple)):
                raise ValueError("rates: a shared skill has one learning rate")
            skills = [skills] * runs
        elif runs is not None:
            raise ValueError("runs: only with one shared skill (the number of skills is the number of runs)")
        skills = list(skills)
        if not skills or not all(isinstance(s, PCMP) for s in skills):
            raise TypeError("skills: expected a non-empty sequence of PCMP")
        first = skills[0].state_dict()
        for i, s in enumerate(skills[1:], 1):
            sd = s.state_dict()
            if sd.keys() != first.keys() or any(not _same(sd[k], first[k], k in _PER_RUN) for k in sd):
                raise ValueError(f"skills: skill {i} differs from skill 0 in more than {_PER_RUN}")
        self.runs = len(skills)
        fel = make_learner(skills[0].ptp, learner, rate)  # the preset's rate or the learner's own, which rates=None keeps
        self.rates = _per_run("rates", fel.rate if rates is None else rates, self.runs, float)
        if not all(r > 0 and math.isfinite(r) for r in self.rates):
            raise ValueError(f"rates: expected finite values > 0, got {self.rates}")
        if learner == "fel":
            fel.rate = self.rates[0]
        else:
            fel.gain = self.rates[0]
        self.task, self.skills, self.dt, self.commanded = task, skills, dt, commanded
        if plant is None:
            plant = BatchedMujocoPlant(task.robot, self.runs, compensation=task.compensation, timestep=dt, nthread=nthread)
        check_batched_plant(plant, self.runs, task.n, dt)
        self.plant = plant
        self._port = BatchPort(plant)
        ctrl = CompliantController(task.kp, task.kd()).double()
        self.fel = fel
        self.covariances = [fel.C.clone() for _ in skills] if learner == "memory" else None
        """MemoryFEL's covariance per run (``[K, K]`` each; ``None`` with FEL), kept between :meth:`execute` calls."""
        self.fused = FusedStep(skills[0], ctrl, dt, fel, drive="omega" if commanded else "input", backend=backend,
                               runs=None if self.shared else self.runs, unsafe=unsafe, limits=limits, robot=task.robot,
                               inductor_configs=INDUCTOR_CONFIGS if inductor_configs is None else inductor_configs)
        self.demo = Demonstration.from_task(task)
        self.t = 0.0
        self.leader_phase = np.zeros(self.runs)
        self.records: list[list[PeriodRecord]] = [[] for _ in range(self.runs)]

    @property
    def events(self) -> dict[str, int]:
        """The safe step's counts over every run since construction: ``invalid`` samples (hold torque),
        ``rate_limited`` and ``torque_limited`` samples, ``stuck`` ones (among ``invalid``; empty with ``unsafe=True``)."""
        return self.fused.events

    def _start(self, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every run from a fresh start at its leader phase: the oscillator synchronised (``A_1 = 1``),
        the P-DMP and the robot on the task path (nearest sample)."""
        states, q0, qd0 = zip(*(self.demo.start(skill, float(p), float(w))
                                for skill, p, w in zip(self.skills, self.leader_phase, omega, strict=True)), strict=True)
        f = self.fused
        if not self.shared:  # the runs' own weights into the step's per-run buffers
            if f.runs != self.runs:  # selected down by the last execute
                f.resize(self.runs)
            for r, skill in enumerate(self.skills):
                f.ptp_weight[r], f.dmp_weight[r], f.goal[r] = (p.detach() for p in (skill.ptp.weight, skill.dmp.weight,
                                                                                    skill.dmp.goal))
            f.rate.copy_(torch.tensor(self.rates, dtype=f.rate.dtype))
        f.reset(stack_states(states))
        if self.covariances is not None:  # each run's own covariance (the reset packed the learner's)
            f.packed_state[:, f.layout.learner] = torch.stack(self.covariances).flatten(1)
        return self._port.reset(torch.stack(q0), torch.stack(qd0))

    @torch.no_grad()
    def execute(self, freq_hz: Schedule | Sequence[Schedule], periods: int | Sequence[int],
                baseline_periods: int | Sequence[int] = 0, learn: bool = True,
                progress: Callable[[int], None] | None = None) -> list[list[PeriodRecord]]:
        """Run every run ``r`` for ``periods[r]`` periods at ``freq_hz[r]`` (Hz, or a function of time), the
        first ``baseline_periods[r]`` without learning, from a fresh start. Returns the per-period records
        of each run (``t, freq_hz, period, learning, sse, saturations, gated``, as the single runner's),
        also appended to :attr:`records`; ``progress(k)`` is called with the number of periods finished."""
        B, dt = self.runs, self.dt
        sched = _per_run("freq_hz", freq_hz, B, object)
        n_per = _per_run("periods", periods, B, int)
        n_base = _per_run("baseline_periods", baseline_periods, B, int)
        if min(n_per) < 1 or min(n_base) < 0:
            raise ValueError(f"periods/baseline_periods: expected >= 1 and >= 0, got {n_per}, {n_base}")
        fns = [s if callable(s) else (lambda _t, f=float(s): f) for s in sched]
        f0 = np.array([fn(self.t) for fn in fns])
        if not np.all((f0 > 0) & np.isfinite(f0)):
            raise ValueError(f"freq_hz: expected frequencies > 0, got {f0.tolist()}")
        q, qd = self._start(2 * math.pi * f0)
        n_win = np.array([round(1.0 / f / dt) for f in f0])  # steps per record
        clocks = Clocks(n_win, n_win * np.array(n_per), np.array(n_base))
        if self.shared and len(set(clocks.total.tolist())) > 1:
            raise ValueError("periods/freq_hz: the runs of a shared skill must have one length")
        control = _FusedRuns(self.fused, self.fel if self.shared else None)
        shrink = not self.shared and self.fused.flexible_runs  # (not with torch.compile, which would compile each new size)

        def finish(run: int, row: int) -> None:  # its learned weights into its skill (a shared one is trained in place)
            if not self.shared:
                self.skills[run].ptp.weight.copy_(self.fused.ptp_weight[row])
            if self.covariances is not None:
                self.covariances[run] = self.fused.packed_state[row, self.fused.layout.learner].reshape(
                    self.covariances[run].shape).clone()

        result = closed_loop(control, self._port, fns, Leaders(self.leader_phase, dt, self.commanded), clocks,
                             q, qd, self.t, dt, learn, constant=not any(callable(s) for s in sched),
                             select=control.select if shrink else None, on_finish=finish, progress=progress)
        self.t, new = result.t, result.records
        for r in range(B):
            self.records[r].extend(new[r])
        return new
