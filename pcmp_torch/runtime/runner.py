"""On-line execution and learning of a P-CMP on a plant (Fig. 1 and section 3.3).

Per control step (1 kHz): the oscillator synchronises to the leader's input signal ``cos(Omega t)``,
the P-DMP gives ``p_d, pd_d, pdd_d``, the P-TP gives ``tau_f``, the controller ``tau_b`` (eq 20); the
plant receives ``tau_u = tau_b + tau_f`` (eq 19) (plus, on a MuJoCo plant, its own-model compensation);
FEL updates the P-TP (eq 21) and, optionally, RLS keeps the P-DMP anchored to the demonstrated motion
(eqs 12-15). The plant is anything with the :class:`~pcmp_torch.runtime.Plant` protocol; by default the
task's :class:`~pcmp_torch.sim.MujocoPlant`.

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

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import torch

from .._checks import check_count, check_positive
from ..control import CompliantController
from ..learn import FEL, RLS, MemoryFEL
from ..oscillator import OscillatorState
from ..primitive import PCMP, PCMPState
from ..safety import Limits
from ..sim import MujocoPlant
from .backends import LEARNERS, SIGNALS, check_backend
from .controller import StepController, fill_config, make_learner
from .demo import Demonstration
from .leader import SourceLeader
from .loop import Clocks, StepHooks, closed_loop
from .plant import OwnModel, Plant, PlantPort, check_plant
from .records import Log, PeriodRecord, StepRecord
from .timing import Timings

if TYPE_CHECKING:
    from ..tasks import Task

__all__ = ["LEARNERS", "SIGNALS", "Runner", "frequency_schedule", "make_learner"]


def frequency_schedule(freq_hz: float | Callable[[float], float]) -> Callable[[float], float]:
    """``freq_hz`` (Hz, or a function of time in s) as a function of time."""
    if callable(freq_hz):
        return freq_hz
    try:
        if isinstance(freq_hz, bool):
            raise TypeError
        f = float(freq_hz)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"freq_hz: expected a number (Hz) or a function of time, got {type(freq_hz).__name__}") from exc
    check_positive("freq_hz", f)
    return lambda _t: f


class _Input:
    """The runner's leader as the loop's :class:`~.loop.Leaders`: its phase advanced by ``Omega dt`` (or read from
    a measured leader), the input ``cos`` of it (or the measurement, or the commanded ``Omega``); Python floats,
    one run."""

    def __init__(self, runner: Runner) -> None:
        self.runner, self.omega = runner, 0.0

    def advance(self, t: float, omega: np.ndarray) -> np.ndarray:
        r = self.runner
        r.t = t  # the step's start: what the sync gate and a fault-injection hook read
        self.omega = om = float(omega[0])
        if r.leader is None:
            r.leader_phase = (r.leader_phase + om * r.dt) % (2 * math.pi)
        else:
            r.leader_phase = r.leader.phase(t + r.dt)
        if r.commanded:
            return np.array([om])
        return np.array([math.cos(r.leader_phase) if r.leader is None else r.leader.input(t)])


class _OneRun:
    """The step controller as the loop's control step of one run (:class:`~.loop.LoopControl`)."""

    def __init__(self, control: StepController) -> None:
        self.control, self.learning = control, True

    def set_learning(self, learning: np.ndarray) -> None:
        self.learning = bool(learning[0])

    def step(self, u: np.ndarray, q: np.ndarray, qd: np.ndarray, active: np.ndarray) -> np.ndarray:
        tau = self.control.step(float(u[0]), q[0], qd[0], self.learning, active[0])
        self.p_d = self.control.p_d[None]
        return tau[None]

    def gated(self) -> np.ndarray:
        return np.array([int(self.control.learner.gated)])


class _OnePlant:
    """The runner's plant port as the loop's plant of one run (:class:`~.loop.LoopPlant`)."""

    def __init__(self, port: PlantPort) -> None:
        self.port = port

    def step(self, tau: np.ndarray, ids: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        q, qd = self.port.step(tau[0])
        return q[None], qd[None]

    def saturated(self) -> np.ndarray:
        return self.port.saturated()[None]

    def saturations(self) -> np.ndarray:
        return np.array([self.port.saturations()])


class _LeaderGate:
    """The runner's measured leader as its step controller's :class:`~.controller.SyncGate`: the leader's
    :meth:`~.leader.SourceLeader.ramp` and :meth:`~.leader.SourceLeader.observe` at the time of the step's end."""

    def __init__(self, runner: Runner) -> None:
        self.runner = runner

    def ramp(self, learning: bool) -> tuple[torch.Tensor, torch.Tensor, tuple[float, float, float], bool]:
        r = self.runner
        weights, learn = r.leader.ramp(r.t + r.dt, learning)
        return r.leader.hold, r.leader.anchor, weights, learn

    def observe(self, phase: float, omega: float, q_hat: torch.Tensor, p: torch.Tensor, u: float) -> tuple[float, float] | None:
        r = self.runner
        return r.leader.observe(r.t + r.dt, phase, omega, q_hat, p, u)


class Runner:
    """Executes a task with a skill on a plant, keeping time, plant and learners between calls.

    Parameters
    ----------
    task : Task
        The demonstrated motion (:class:`Demonstration`), the controller's gains and, by default, the plant.
    skill : PCMP
    rate : float, optional
        The learner's rate: FEL's iota (1/s; paper: 10) or MemoryFEL's gain per period. Default: the task's
        preset's (:func:`~pcmp_torch.presets.for_task`), or the learner's own when ``learner`` is given.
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
        What each supports: :data:`~pcmp_torch.runtime.backends.REGISTRY`. ``"reference"``: the modules'
        public, validated API (``PCMP.step``, the controller, ``FEL.step``). Otherwise the fused step of
        :mod:`pcmp_torch.fused` with that back end (same math, measured equal; ``"aoti"`` is the fastest,
        after a compile of ~10-30 s). Either way one :class:`StepController` (``runner.control``) runs the
        step, and ``runner.state`` is its current state.
    learner : {"fel", "memory"}, optional
        The P-TP's learner (:func:`make_learner`), on every back end (the fused step packs MemoryFEL's
        covariance). Default: the task's preset's (:func:`~pcmp_torch.presets.for_task`:
        ``"memory"`` for the swings, ``"fel"`` for the elbow sweep).
    signal : {"tau_b", "deficit"}, optional
        What the learner learns from (default: the task's preset's, ``"tau_b"``). ``"tau_b"``: the feedback
        torque (eq 21). ``"deficit"`` (beyond the
        paper; ``"reference"`` back end; a plant with :class:`OwnModel`): ``tau_b + M(q) (pdd_d - qdd)``
        (:mod:`pcmp_torch.runtime.deficit`), with ``M`` the robot's own-model inertia (on a
        :class:`~pcmp_torch.sim.MujocoPlant` what the vendor's controller reports) and ``qdd`` the
        measured acceleration (backward difference of the velocity, low-passed at ``accel_cutoff_hz``).
        Under the compliant loop ``M e_dd + Kd e_d + Kp e = torque deficit``, so this is the deficit itself,
        where ``tau_b`` alone lags it and shrinks near and above the loop's bandwidth (on the LWR-4 at
        Kp = 50: ~0.75 Hz), which is where FEL is slow.
    accel_cutoff_hz : float
        Cut-off of the first-order low-pass on the acceleration estimate (``signal="deficit"``).
    learner_options : dict, optional
        Further keyword arguments of the learner (e.g. ``{"resolution": 1e-2}`` for :class:`MemoryFEL`).
    plant : Plant, optional
        The robot (:class:`Plant`: ``task.n`` joints, control period ``dt``). Default: a
        :class:`~pcmp_torch.sim.MujocoPlant` of ``task.robot`` with ``task.compensation``.
    leader : SourceLeader, optional
        A measured leader (:mod:`.leader`: a :class:`MeasuredLeader`, or a :class:`SourceLeader` of a
        recorded or live signal; ``"reference"`` back end): its measurement is the oscillator's
        input instead of ``cos(leader phase)``, each reset starts the oscillator unsynchronised and the
        robot holding its start pose, and its sync gate ramps the motion in and gates FEL and RLS. Pass
        ``leader.freq_hz`` as :meth:`execute`'s ``freq_hz``.
    limits : Limits, optional
        The safe step's bounds (:class:`StepController`, :mod:`pcmp_torch.safety`): an invalid measurement
        gives the hold torque and changes nothing, ``tau_u`` is rate- and torque-limited;
        ``runner.control.events`` counts both. Default: :func:`~pcmp_torch.safety.robot_limits` of
        ``task.robot`` (the input guard for a task on no model of ``models/``).
    unsafe : bool
        Run the plain step (no guard, no limits): the explicit choice, which warns. Default False.
    """

    def __init__(self, task: Task, skill: PCMP, rate: float | None = None, dt: float = 1e-3, rls: bool = False,
                 gate: float | None = None, commanded: bool = False, backend: str = "reference",
                 learner: str | None = None, signal: str | None = None, accel_cutoff_hz: float = 50.0,
                 learner_options: dict | None = None, plant: Plant | None = None,
                 leader: SourceLeader | None = None, limits: Limits | None = None, unsafe: bool = False) -> None:
        learner, signal, rate = fill_config(task, learner, signal, rate)
        check_backend(backend, learner=learner, signal=signal, leader=leader is not None)
        if leader is not None and commanded:
            raise ValueError("leader: a measured leader drives the oscillator's input; it needs commanded=False")
        check_positive("dt", dt)
        if skill.n_dof != task.n:
            raise ValueError(f"skill: has {skill.n_dof} DOF, the task {task.n}")
        if plant is None:
            plant = MujocoPlant(task.robot, compensation=task.compensation, timestep=dt)
        check_plant(plant, task.n, dt)
        if signal == "deficit" and not isinstance(plant, OwnModel):
            raise ValueError(f"plant: signal='deficit' needs the plant's own_mass_matrix (runtime.OwnModel); "
                             f"{type(plant).__name__} has none")
        self.leader = leader
        self.signal = signal
        self.task, self.skill, self.dt = task, skill, dt
        self.commanded = commanded
        self.backend = backend
        self.plant = plant
        self._port = PlantPort(plant)
        self.ctrl = CompliantController(task.kp, task.kd()).double()
        self.control = StepController(
            skill, self.ctrl, dt, backend=backend, learner=learner, signal=signal, rate=rate, gate=gate,
            learner_options=learner_options, commanded=commanded, accel_cutoff_hz=accel_cutoff_hz,
            mass_matrix=self._port.own_mass_matrix if signal == "deficit" else None,
            sync_gate=None if leader is None else _LeaderGate(self), unsafe=unsafe, limits=limits, robot=task.robot)
        self.accel = self.control.accel
        self.rls = RLS(skill.dmp, forgetting=0.998, mode="global") if rls else None
        self.demo = Demonstration.from_task(task)
        self.log = Log()
        self.t = 0.0
        self.leader_phase = 0.0

    @property
    def fel(self) -> FEL | MemoryFEL:
        """The P-TP's learner (:attr:`StepController.learner`; assign to share one between runners)."""
        return self.control.learner

    @fel.setter
    def fel(self, value: FEL | MemoryFEL) -> None:
        self.control.learner = value

    @property
    def state(self) -> PCMPState:
        """The P-CMP's state (the step controller's)."""
        return self.control.state

    @state.setter
    def state(self, value: PCMPState) -> None:
        self.control.reset(value)

    def reset(self, freq_hz: float, osc_state: OscillatorState | None = None) -> None:
        """A fresh start at the leader's phase: the robot on the demonstrated motion at ``freq_hz``, the
        P-DMP on it, the oscillator synchronised (``Omega`` = the frequency, ``A_1 = 1``) unless
        ``osc_state`` is given, the acceleration estimate cleared. Time and learners are kept."""
        omega = 2 * math.pi * freq_hz
        if self.leader is not None:
            self.leader_phase = self.leader.phase(self.t)
        state, y0, yd0 = self.demo.start(self.skill, self.leader_phase, omega)
        if self.leader is not None:  # unsynchronised start, the robot at rest holding y0
            start = self.leader.start(self.skill.oscillator, self.t, y0)
            osc_state, yd0 = osc_state or start, torch.zeros_like(yd0)
        self.state = state if osc_state is None else state._replace(osc=osc_state)
        self.q, self.qd = self._port.reset(y0, yd0)  # the robot starts on the trajectory
        self.accel.reset()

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
        timings: Timings | None = None,
    ) -> list[PeriodRecord]:
        """Run for ``periods`` periods (or ``seconds``) at ``freq_hz`` (Hz, or a function of time for a
        sweep). ``window`` (s): length of an SSE record (default: one period of the frequency at its start).
        Returns the per-window records (also appended to ``self.log.periods``); every ``log_every`` steps
        a :class:`StepRecord` goes to ``self.log``.

        ``reset``: start afresh (:meth:`reset`, with ``osc_state``) instead of continuing. Fault injection:
        ``hook(runner)`` is called before every plant step (e.g. to push the robot with
        ``runner.plant.set_external_wrench``); ``noise_std`` (rad, rad/s) adds Gaussian noise to the
        measured ``q, qd`` the controller and learner see. Each record counts the FEL samples rejected by
        the learning gate (``gated``). ``timings``: accumulate the wall time of the control and plant
        steps there (:class:`Timings`)."""
        f_of_t = frequency_schedule(freq_hz)
        # a measured leader may stand still (frequency 0) where a run continues; then give seconds and window
        f0 = f_of_t(self.t)
        check_positive("freq_hz", f0, allow_zero=self.leader is not None and None not in (seconds, window))
        n_windows, n_steps = self._windows(f0, periods, seconds, window)
        check_count("baseline_periods", baseline_periods, 0)
        check_count("log_every", log_every, 1)
        check_positive("noise_std", noise_std, allow_zero=True)
        for name, fn in (("progress", progress), ("hook", hook)):
            if fn is not None and not callable(fn):
                raise TypeError(f"{name}: expected a callable or None, got {type(fn).__name__}")
        if reset:
            self.reset(f_of_t(self.t), osc_state)
        control, plant = _OneRun(self.control), _OnePlant(self._port)
        if timings is not None:
            control.step, plant.step = timings.timed("control", control.step), timings.timed("plant", plant.step)
        leader = _Input(self)
        result = closed_loop(control, plant, [f_of_t], leader, Clocks(*(np.array([v]) for v in (n_steps, n_windows * n_steps,
                                                                                              baseline_periods))),
                             self.q.numpy()[None], self.qd.numpy()[None], self.t, self.dt, learn,
                             hooks=self._hooks(leader, log_every * self.dt, hook, noise_std, noise_seed),
                             on_record=self._record, progress=progress)
        self.t, self.q, self.qd = result.t, torch.from_numpy(result.q[0]), torch.from_numpy(result.qd[0])
        return result.records[0]

    def _hooks(self, leader: _Input, log_interval: float, hook: Callable[[Runner], None] | None, noise_std: float,
               noise_seed: int) -> StepHooks:
        """The runner's additions to each step of the loop: sensor noise, the RLS anchor (eqs 12-15: the tracked
        reference is then the demonstrated motion), the fault-injection hook and the step log."""
        hooks = StepHooks(before_plant=None if hook is None else lambda: hook(self))
        if noise_std > 0:
            gen = torch.Generator().manual_seed(noise_seed)

            def measure(q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                return tuple(x + noise_std * torch.randn(x.shape, generator=gen, dtype=torch.float64).numpy() for x in (q, qd))

            hooks.measure = measure
        if self.rls is not None:
            def reference(p_d: np.ndarray) -> np.ndarray:
                if self.leader is not None and not self.leader.engaged:
                    return p_d
                return self._anchor(self.control.phase, self.control.omega, leader.omega)[None]

            hooks.reference = reference
        lg, c = self.log, self.control

        def log(t: float, q: np.ndarray, ref: np.ndarray) -> None:
            if lg.due(t, log_interval):
                lg.append(StepRecord(t, torch.from_numpy(q[0]), torch.from_numpy(ref[0].copy()), torch.from_numpy(c.tau_b.copy()),
                                     torch.from_numpy(c.tau_f.copy()), float(c.phase), float(c.omega)))

        hooks.after_step = log
        return hooks

    def _record(self, _run: int, rec: PeriodRecord) -> None:
        """A window's record: the sync state of a measured leader added, kept in :attr:`log` with the weights."""
        if self.leader is not None:
            rec.update(engaged=self.leader.engaged, synced=self.leader.synced)
        self.log.periods.append(rec)
        self.log.weights.append(self.skill.ptp.weight.detach().clone())

    def _windows(self, freq_hz: float, periods: int | None, seconds: float | None,
                 window: float | None) -> tuple[int, int]:
        """``(windows, steps per window)`` of a run of ``periods`` (or ``seconds``) starting at ``freq_hz``."""
        if (periods is None) == (seconds is None):
            raise ValueError(f"periods/seconds: give exactly one, got periods={periods}, seconds={seconds}")
        if seconds is None:
            seconds = check_count("periods", periods, 1) / freq_hz
        check_positive("seconds", seconds)
        if window is not None:
            check_positive("window", window)
        window = window or 1.0 / freq_hz
        n_windows, n_steps = round(seconds / window), round(window / self.dt)
        if n_windows < 1 or n_steps < 1:
            raise ValueError(f"seconds/window: {seconds} s in windows of {window} s at dt = {self.dt} s "
                             f"makes {n_windows} windows of {n_steps} steps")
        return n_windows, n_steps

    def _anchor(self, phase, om, omega: float) -> np.ndarray:
        """RLS step towards the demonstrated motion at the leader's phase (eqs 12-15); returns it (the
        tracked reference)."""
        y_d, yd_d, ydd_d = self.demo.at(self.leader_phase, omega)
        self.rls.step(phase, om, y_d, yd_d, ydd_d)
        return y_d.numpy()

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict:
        """Everything needed to continue the run exactly: time, leader phase, P-CMP and plant state,
        skill weights, learner states, the safe step's last applied torque and the per-period records (the
        sampled trajectory log is not kept); with a measured leader, its gate's state (:meth:`SourceLeader.state_dict`)."""
        try:
            state = self.state
        except RuntimeError:
            raise RuntimeError("Runner.state_dict: nothing to checkpoint before the first reset() or execute()") from None
        return {
            "robot": self.task.robot,
            "t": self.t,
            "leader_phase": self.leader_phase,
            "pcmp_state": {"osc": state.osc._asdict(), "dmp": state.dmp._asdict()},
            "q": self.q,
            "qd": self.qd,
            "skill": self.skill.state_dict(),
            "fel": self.fel.state_dict(),
            "rls": None if self.rls is None else self.rls.state_dict(),
            "plant": self.plant.state_dict(),
            "periods": list(self.log.periods),
            "weights": list(self.log.weights),
            "accel_estimate": self.accel.state(),  # the "deficit" signal's estimator state
            "guard": self.control.guard,  # the safe step's guard state (last torque, last reading, stuck counts)
            "leader": None if self.leader is None else self.leader.state_dict(),
        }

    def load_state_dict(self, sd: dict) -> None:
        """Restore a :meth:`state_dict`; ``ValueError`` if it comes from another task or skill layout."""
        from ..dmp import DMPState

        if not isinstance(sd, dict) or sd.get("robot") != self.task.robot:
            raise ValueError(f"state_dict: checkpoint is for robot {sd.get('robot') if isinstance(sd, dict) else None!r}, "
                             f"not {self.task.robot!r}")
        if (sd["rls"] is None) != (self.rls is None):
            raise ValueError("state_dict: RLS on/off differs between the checkpoint and this runner")
        if (sd.get("leader") is None) != (self.leader is None):
            raise ValueError("state_dict: a measured leader on/off differs between the checkpoint and this runner")
        previous = self.plant.state_dict()
        self.plant.load_state_dict(sd["plant"])  # first: a foreign plant state is refused before anything changes
        try:
            self.skill.load_state_dict(sd["skill"])
        except RuntimeError as exc:
            self.plant.load_state_dict(previous)
            raise ValueError(f"state_dict: skill does not match this runner's P-CMP: {exc}") from exc
        self.fel.load_state_dict(sd["fel"])
        if self.rls is not None:
            self.rls.load_state_dict(sd["rls"])
        self.control.reset(PCMPState(OscillatorState(**sd["pcmp_state"]["osc"]), DMPState(**sd["pcmp_state"]["dmp"])),
                           guard=sd.get("guard"))
        self.t, self.leader_phase = float(sd["t"]), float(sd["leader_phase"])
        self.q, self.qd = sd["q"].clone(), sd["qd"].clone()
        self.log = Log(periods=list(sd["periods"]), weights=list(sd["weights"]))
        self.accel.load_state(sd.get("accel_estimate", (None, None)))
        if self.leader is not None:
            self.leader.load_state_dict(sd["leader"])
