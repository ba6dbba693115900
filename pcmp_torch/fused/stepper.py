"""The fused step's runner: :class:`FusedStep` keeps its buffers and runs it with one of three back ends.

:class:`FusedStep` holds the packed state, measurement, flag and output buffers of the pure step of
:mod:`pcmp_torch.fused.step` between calls, for 1 kHz loops (docs/performance.md), and writes the
learned P-TP weights (eq 21) and FEL counters back into the modules. The step writes its results into
its input buffers (:class:`InPlace`), so the compiled call allocates and returns nothing. Back ends
(:data:`BACKENDS`):

``"eager"``
    the pure function in PyTorch eager mode (no validation, no autograd);
``"compile"``
    ``torch.compile(fullgraph=True, dynamic=False)`` (Inductor C++ kernels; its Python guards and
    wrappers cost tens of microseconds per call, which dominates at batch 1);
``"aoti"``
    the function exported (``torch.export``) and compiled ahead of time by AOTInductor into a shared
    library, called through its C++ runner: no guards, no Python in the step. The package
    (:attr:`FusedStep.package`) is the kind PyTorch's C++ API loads for a real-time loop
    (:mod:`pcmp_torch.fused.aoti`, :mod:`pcmp_torch.deploy`, ``deploy/``).

Kernel centres, widths and gains are constants of the compiled step; weights, the goal and all state
are inputs, so on-line learning (FEL) and weight changes from elsewhere (RLS, gradient fitting,
``load_state_dict``) are seen by every back end. Rebuild the step after changing a module's
configuration, dtype or device.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import torch

from .._progress import say
from ..control import CompliantController
from ..learn.fel import FEL
from ..learn.memory_fel import MemoryFEL
from ..primitive import PCMP, PCMPState
from ..safety import Limits, guard_parts, guard_state, resolve
from . import aoti
from .layout import COUNTERS, EVENTS, N_COUNTERS, N_LEARNER_COUNTERS, layout
from .step import FusedOutput, make_step

BACKENDS = ("eager", "compile", "aoti")
ARGUMENTS = ("state", "ptp_weight", "counters", "dmp_weight", "goal", "meas", "flags", "out")
"""The names of the step's first tensor arguments, in call order (:attr:`FusedStep.argument_names`)."""
"""The back ends of :class:`FusedStep` (module docstring)."""


class InPlace(torch.nn.Module):
    """The pure step writing its results into its input buffers (state, P-TP weights, counters, out):
    the compiled call then allocates and returns nothing (each output costs about a microsecond).
    ``extra``: the safe step's ``guard`` (updated in place), then the per-run step's ``rate``."""

    def __init__(self, fn: Callable[..., tuple[torch.Tensor, ...]], learns: bool, guarded: bool) -> None:
        super().__init__()
        self.fn, self.learns, self.guarded = fn, learns, guarded

    def forward(self, state, ptp_weight, counters, dmp_weight, goal, meas, flags, out, first=None, second=None
                ) -> tuple[()]:
        # (named, not *extra: torch.export matches dynamic shapes to the parameters one by one)
        extra = [t for t in (first, second) if t is not None]
        new, w, c, o, *held = self.fn(state, ptp_weight, counters, dmp_weight, goal, meas, flags, *extra)
        state.copy_(new)
        out.copy_(o)
        if self.learns:
            ptp_weight.copy_(w)
        if self.learns or self.guarded:
            counters.copy_(c)
        if self.guarded:
            extra[0].copy_(held[0])
        return ()


class FusedStep:
    """Stateful convenience around :func:`make_step`: keeps the packed state and measurement buffers
    between calls and writes the learned P-TP weights and FEL counters back into the modules.

    Parameters
    ----------
    skill, controller, dt, fel, drive
        As :func:`make_step`. ``fel=None`` executes without learning. With a :class:`~pcmp_torch.learn.MemoryFEL`
        its covariance ``C`` is part of the packed state (``fel.C`` becomes a view of it, as the counters do;
        one-run step: an unbatched state) and :attr:`rate` per run is its gain.
    backend : {"eager", "compile", "aoti"}
        See the module docstring. ``"compile"`` and ``"aoti"`` compile on the first step (seconds).
    package_path : str or Path, optional
        Where the ``"aoti"`` back end writes its ``.pt2`` package (default: a temporary directory).
    limits : Limits, optional
        The bounds of the safe step of :func:`guard` (:mod:`pcmp_torch.safety`): invalid samples give the
        hold torque and change nothing, ``tau_u`` is rate- and torque-limited; :attr:`events` counts both,
        :attr:`guard` is the guard's state ``[..., 4 n]`` (:func:`~pcmp_torch.safety.guard_state`), :attr:`tau_prev` the
        last applied torque in it (zero after :meth:`reset` unless ``tau0`` is given) and :attr:`out` has
        two more columns (invalid, limited). Default (``None``): the safe step with
        :func:`~pcmp_torch.safety.input_guard` (the step knows no robot; give
        :func:`~pcmp_torch.safety.robot_limits` for a robot's torque and rate limits).
    robot : str, optional
        The robot the step is built for: with ``limits=None``, a model of ``models/`` with ``n_dof`` joints
        gets its :func:`~pcmp_torch.safety.robot_limits` instead of the input guard (:func:`~pcmp_torch.safety.resolve`).
    unsafe : bool
        Run the plain step instead (no guard, no limits; a NaN measurement then reaches ``tau_u`` and the
        weights): the explicit choice, which warns (:class:`~pcmp_torch.safety.UnsafeWarning`). Default False.
    inductor_configs : dict, optional
        Inductor options of the ``"aoti"`` build (``torch._inductor.aoti_compile_and_package``).
    runs : int, optional
        ``R`` independent runs in one step (``make_step(..., runs=True)``): :attr:`ptp_weight`
        ``[R, n, M, K]``, :attr:`dmp_weight` ``[R, n, N]``, :attr:`goal` ``[R, n]``, :attr:`rate` ``[R]``
        (FEL's iota per run) and :attr:`counters` ``[R, 6]`` (FEL ``[updates, gated]`` and the guard's events per
        run; ``[R, 2]`` with ``unsafe=True``) are the
        step's own buffers, initialised from the modules (write per-run values into them in place); the
        modules' parameters are not changed. :meth:`reset` takes a state of batch shape ``(R,)``;
        :meth:`select` keeps some of the runs, :meth:`resize` starts over with another number. The
        ``"aoti"`` package of the per-run step is exported with a symbolic number of runs: one build
        serves every ``R``.
        ``None`` (default): one P-TP shared by the batch (the FEL update is the batch average).
    cache : bool
        ``"aoti"``: take the package from the on-disk cache of :mod:`pcmp_torch.package_cache` when it
        holds one of this configuration (checked against the eager step on first use; :attr:`cached`
        says whether it did) and put a new build there. The package is copied to ``package_path`` when
        one is given. Default True.
    ramped : bool
        The step takes a leader's ramp ``[r, r', r'', hold, anchor]`` after ``[u, q, qd]`` in :attr:`meas` (write it in
        place before each call; :func:`make_step`), as a :class:`~pcmp_torch.runtime.Runner` with a measured leader
        does; :meth:`reset` sets ``r = 1`` (the plain step's output). Default False.
    background : bool
        ``"aoti"`` without a cached package: build it in a separate process (``python -m
        pcmp_torch.fused.stepper``, detached: it finishes and fills the cache even if this process ends first)
        and run the eager step meanwhile, the same function (``tests/test_fast.py`` holds the two equal to
        1e-12); the first call after the package is in the cache (looked for every :data:`POLL_EVERY` calls)
        loads it, checks it against the eager step and switches (:attr:`pending` tells whether it has not yet).
        For notebooks and simulation: the switch is a pause of a few milliseconds and the eager step is not a
        1 kHz step, so a robot's loop builds first (the default, False). Needs ``cache`` and ``runs=None``.

    Notes
    -----
    Use :meth:`reset` with a :class:`~pcmp_torch.PCMPState`, then :meth:`__call__` once per control
    period (or fill :attr:`meas` and :attr:`flags` in place, call :meth:`run` and read :attr:`out`, the
    lowest-overhead form); :attr:`state` returns the current :class:`~pcmp_torch.PCMPState`. The step
    writes its results in place: the packed state, the P-TP weights (the parameter's own storage), the
    FEL counters (``fel.updates`` / ``fel.gated`` become views of one buffer) and :attr:`out`.

    The P-TP and P-DMP weights (through views taken at :meth:`reset`) and the FEL counters are read
    at every call, so in-place changes made to them between calls (``load_state_dict``, RLS, an
    optimizer step) take effect; call :meth:`reset` again after replacing a parameter tensor.
    """

    def __init__(
        self,
        skill: PCMP,
        controller: CompliantController,
        dt: float,
        fel: FEL | MemoryFEL | None = None,
        *,
        drive: str = "input",
        backend: str = "eager",
        package_path: str | Path | None = None,
        limits: Limits | None = None,
        robot: str | None = None,
        unsafe: bool = False,
        inductor_configs: dict | None = None,
        runs: int | None = None,
        cache: bool = True,
        background: bool = False,
        ramped: bool = False,
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
        if background and (backend != "aoti" or not cache or runs is not None):
            raise ValueError("background: builds the 'aoti' package into the cache for one run: needs backend='aoti', "
                             f"cache=True and runs=None (got {backend!r}, cache={cache}, runs={runs})")
        if runs is not None and (isinstance(runs, bool) or not isinstance(runs, int) or runs < 1):
            raise ValueError(f"runs: expected None or an int >= 1, got {runs!r}")
        self.skill, self.fel, self.backend, self.runs = skill, fel, backend, runs
        self.layout = layout(skill, fel, ramped)
        self.limits = limits = resolve(limits, unsafe, skill.n_dof, "FusedStep", robot)
        self._step = InPlace(make_step(skill, controller, dt, fel, drive, limits, runs is not None, ramped), fel is not None,
                             limits is not None)
        # what the compiled step is made of (the per-run step's package takes any number of runs)
        self._config = (skill, controller, fel, float(dt), drive, limits, runs is not None) + ((True,) if ramped else ())
        self._package_path, self._cache = package_path, cache
        self._inductor_configs = aoti.CONFIGS if inductor_configs is None else inductor_configs
        self._background = background
        self._pending: _Pending | None = None  # the background build being waited for
        self._options = {"drive": drive, "limits": limits, "unsafe": limits is None, "runs": runs,
                         "inductor_configs": inductor_configs, "ramped": ramped}  # what a background builder rebuilds
        self._controller, self._dt = controller, float(dt)
        self.package: Path | None = None  # the AOTInductor .pt2, once built
        self.cached = False  # the "aoti" package came from the on-disk cache
        self._symbolic = False  # the "aoti" package takes any number of runs
        self._run: Callable | None = None
        self._state: torch.Tensor | None = None
        like = skill.ptp.weight.detach()
        lead = () if runs is None else (runs,)
        self.flags = torch.ones(*lead, self.layout.flags, dtype=torch.bool, device=like.device)
        self._counters = torch.zeros(*lead, self._n_counters, dtype=torch.int64, device=like.device)
        self._views: tuple[torch.Tensor | None, ...] = (None, None)  # the FEL counters as views of _counters
        self._cov: torch.Tensor | None = None  # MemoryFEL's covariance as a view of the packed state
        self._arglist: list[torch.Tensor] | None = None
        if runs is not None:
            self.resize(runs)

    def reset(self, state: PCMPState, tau0: torch.Tensor | None = None) -> None:
        """Start from ``state``; allocates :attr:`meas` ``[..., 1 + 2 n_dof]`` and :attr:`out`
        ``[..., 4 n_dof]`` (``+ 2`` with limits) for its batch shape, and starts the guard's state
        (:attr:`guard`). ``tau0``: the torque applied before the first step (rate-limit start, default 0;
        with limits only)."""
        skill, n, lay = self.skill, self.layout.n_dof, self.layout
        batch = state.osc.phase.shape
        if self.runs is not None and tuple(batch) != (self.runs,):
            raise ValueError(f"state: expected batch shape ({self.runs},) (one state per run), got {tuple(batch)}")
        if lay.n_learn and self.runs is None and tuple(batch) != ():
            raise ValueError(f"state: MemoryFEL in the fused step learns from one sample per primitive (C sees the samples "
                             f"in order): expected an unbatched state, or runs=R, got batch shape {tuple(batch)}")
        self._state = lay.pack(state, skill.oscillator.input_scale, self.fel.C if lay.n_learn else None)
        self._cov = None
        self.meas = self._state.new_zeros(*batch, self.layout.meas)
        if lay.ramped:  # the plain step's output until a ramp is written: r = 1, r' = r'' = 0
            self.meas[..., lay.ramp.start] = 1.0
        self.out = self._state.new_zeros(*batch, self.layout.out + (0 if self.limits is None else 2))
        zero = self._state.new_zeros(*batch, n)
        self.guard = guard_state(zero if tau0 is None else zero + torch.as_tensor(tau0).to(zero))
        # detached views share the parameters' storage (valid while they are updated in place)
        params = (skill.ptp.weight, skill.dmp.weight, skill.dmp.goal) if self.runs is None else \
            (self.ptp_weight, self.dmp_weight, self.goal)
        self._ptp_w, self._dmp_w, self._goal = (p.detach() for p in params)
        self._arglist = None  # new buffers
        if self._run is None:
            self._run = self._compile()

    def resize(self, runs: int) -> None:
        """Per-run step: new per-run buffers for ``runs`` runs (:attr:`ptp_weight`, :attr:`dmp_weight`,
        :attr:`goal` from the modules, :attr:`rate` FEL's, :attr:`counters` zero, :attr:`flags` set), as at
        construction; call :meth:`reset` with a state of ``runs`` runs next."""
        if self.runs is None:
            raise RuntimeError("FusedStep.resize: only the per-run step (runs=R) has a number of runs")
        if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
            raise ValueError(f"runs: expected an int >= 1, got {runs!r}")
        skill, like = self.skill, self.skill.ptp.weight.detach()
        per_run = (p.detach().expand(runs, *p.shape).clone() for p in (skill.ptp.weight, skill.dmp.weight, skill.dmp.goal))
        self.ptp_weight, self.dmp_weight, self.goal = per_run
        rate = self.fel.rate if self.fel is not None else 0.0
        self.rate = torch.full((runs,), rate, dtype=like.dtype, device=like.device)
        self.flags = torch.ones(runs, self.layout.flags, dtype=torch.bool, device=like.device)
        self._counters = self.counters = torch.zeros(runs, self._n_counters, dtype=torch.int64, device=like.device)
        self.runs, self._state, self._arglist = runs, None, None
        if not self.flexible_runs:
            self._run = None  # an "aoti" package of a fixed number of runs: the next reset builds (or loads) another

    @property
    def _n_counters(self) -> int:
        return N_LEARNER_COUNTERS if self.limits is None else N_COUNTERS

    @property
    def flexible_runs(self) -> bool:
        """Whether the step, once compiled, takes another number of runs without being compiled again:
        eager, and an ``"aoti"`` package exported with a symbolic number of runs (the per-run step where
        its configuration allows; :meth:`select`). ``"compile"``: False (torch.compile compiles again)."""
        return self.backend == "eager" or (self.backend == "aoti" and (self._run is None or self._symbolic))

    def select(self, rows) -> None:
        """Keep only the runs ``rows`` (sorted or not; the new run ``i`` is the old run ``rows[i]``) of the
        per-run step (``runs=R``): the packed state, :attr:`meas`, :attr:`flags`, :attr:`out`,
        :attr:`ptp_weight`, :attr:`dmp_weight`, :attr:`goal`, :attr:`rate` and :attr:`counters` become new
        tensors of those rows (take new references to them) and :attr:`runs` their number. The compiled
        step is kept: the ``"aoti"`` package of the per-run step takes any number of runs (``"compile"``
        compiles again for the new size)."""
        if self.runs is None:
            raise RuntimeError("FusedStep.select: only the per-run step (runs=R) has runs to select")
        if self._state is None:
            raise RuntimeError("FusedStep: call reset(state) first")
        if self.backend == "aoti" and not self._symbolic:
            raise RuntimeError(f"FusedStep.select: this aoti package was built for {self.runs} runs (its configuration "
                               "pins the number); resize and reset instead")
        idx = torch.as_tensor(rows, dtype=torch.long).reshape(-1)
        if idx.numel() < 1 or int(idx.min()) < 0 or int(idx.max()) >= self.runs or idx.unique().numel() != idx.numel():
            raise ValueError(f"rows: expected distinct run indices in [0, {self.runs}), at least one, got {idx.tolist()}")
        self._state, self.meas, self.out, self.flags, self.guard = (
            t[idx] for t in (self._state, self.meas, self.out, self.flags, self.guard))
        self.ptp_weight, self.dmp_weight, self.goal, self.rate = (t[idx] for t in (self.ptp_weight, self.dmp_weight,
                                                                                   self.goal, self.rate))
        self._counters = self.counters = self._counters[idx]
        self._ptp_w, self._dmp_w, self._goal = self.ptp_weight, self.dmp_weight, self.goal
        self.runs = int(idx.numel())
        self._arglist = None

    @property
    def tau_prev(self) -> torch.Tensor:
        """The last applied torque ``[..., n]``: a view of :attr:`guard` (the safe step; reset first)."""
        if self.limits is None or self._state is None:
            raise RuntimeError("FusedStep.tau_prev: only the safe step has one, after reset(state)")
        return guard_parts(self.guard)[0]

    @property
    def state(self) -> PCMPState:
        """The current P-CMP state (a copy)."""
        return self.layout.unpack(self.packed_state.clone())

    @property
    def packed_state(self) -> torch.Tensor:
        """The packed state buffer ``[..., layout.state]`` the step updates in place (not a copy)."""
        if self._state is None:
            raise RuntimeError("FusedStep: call reset(state) first")
        return self._state

    def arguments(self) -> list[torch.Tensor]:
        """The step's tensor arguments in call order (named by :attr:`argument_names`): the in-place buffers
        a C++ caller of :attr:`package` passes to ``AOTIModelPackageLoader::run`` (see ``deploy/``)."""
        if self._state is None:
            raise RuntimeError("FusedStep: call reset(state) first")
        return self._args()

    @property
    def argument_names(self) -> tuple[str, ...]:
        """The names of :meth:`arguments`, in call order: ``state, ptp_weight, counters, dmp_weight, goal,
        meas, flags, out``, then ``guard`` (the safe step) and ``rate`` (the per-run step)."""
        return ARGUMENTS + tuple(name for name, _ in self._extra())

    def _extra(self) -> list[tuple[str, torch.Tensor]]:
        """The arguments after :data:`ARGUMENTS`: the safe step's ``guard``, the per-run step's ``rate``."""
        return ([("guard", self.guard)] if self.limits is not None else []) + \
            ([("rate", self.rate)] if self.runs is not None else [])

    def _args(self) -> list[torch.Tensor]:
        fel = self.fel
        if fel is not None and self.runs is None and not (fel.updates is self._views[0] and fel.gated is self._views[1]):
            # (re)bind the FEL counters to views of the one buffer the step updates in place
            self._counters = torch.cat([torch.stack([fel.updates, fel.gated]), self._counters[COUNTERS.events]])
            self._views = fel.updates, fel.gated = self._counters[COUNTERS.learner].unbind()
            self._arglist = None
        if self.layout.n_learn and self.runs is None and fel.C is not self._cov:
            # (re)bind MemoryFEL's covariance to a view of the packed state the step updates in place
            self._state[self.layout.learner] = fel.C.reshape(-1)
            k = self.skill.ptp.n_freq
            self._cov = fel.C = self._state[self.layout.learner].view(k, k)
        if self._arglist is None:
            self._arglist = [self._state, self._ptp_w, self._counters, self._dmp_w, self._goal, self.meas, self.flags,
                             self.out] + [t for _, t in self._extra()]
        return self._arglist

    @property
    def events(self) -> dict[str, int]:
        """Safe-step event counts since construction (summed over the runs of the per-run step):
        ``invalid`` samples (hold torque, nothing learned or updated), ``rate_limited`` and
        ``torque_limited`` samples, and ``stuck`` ones (invalid for a stuck sensor, among ``invalid``;
        empty with ``unsafe=True``)."""
        if self.limits is None:
            return {}
        counts = self._counters[..., COUNTERS.events].reshape(-1, len(EVENTS)).sum(0)
        return dict(zip(EVENTS, counts.tolist(), strict=True))

    @property
    def pending(self) -> bool:
        """Whether a background build (``background=True``) is still being waited for: the step runs eager until then."""
        return self._pending is not None

    def _compile(self) -> Callable:
        if self.backend == "aoti":
            args = self._args()  # (first: it binds the FEL counters to views, which are inputs)
            skill, fel = self.skill, self.fel
            inputs = [skill.ptp.weight, skill.dmp.weight, skill.dmp.goal] + ([] if fel is None else [fel.updates, fel.gated])
            inputs += [fel.C] if self.layout.n_learn else []  # (state: its values are no part of the package)
            keys = aoti.keys(self._config, inputs, args, self._inductor_configs, self.runs is not None, self._cache)
            built = aoti.from_cache(self._step, args, keys, self._package_path)
            if built is None and self._background and self._pending is None and keys[False] is not None:
                self._pending = _Pending.start(self, keys)
            if self._pending is not None:
                return self._eager()
            if built is None:
                built = aoti.compile_package(self._step, args, keys, self._package_path, self._inductor_configs)
            return self._use(built)
        if self.backend == "compile":
            say("compiling the fused step with torch.compile on its first call (seconds) ...")
            return self._eager(torch.compile(self._step, fullgraph=True, dynamic=False))
        return self._eager()

    def _use(self, built: aoti.Package) -> Callable:
        self.package, self._symbolic = built.path, built.symbolic
        self.cached = self.cached or built.cached  # (set by a cache hit, not cleared by a later build)
        return built.run

    def _eager(self, fn: Callable | None = None) -> Callable:
        """The step run eagerly (or ``fn``, its compiled form) under ``no_grad``, as a call on the argument list."""
        fn = self._step if fn is None else fn

        def run(args: list[torch.Tensor]) -> tuple[()]:
            with torch.no_grad():
                return fn(*args)

        return run

    def run(self) -> torch.Tensor:
        """One control period from the current :attr:`meas` and :attr:`flags`; returns :attr:`out`,
        the packed ``[tau_u, tau_b, tau_f, p_d]`` ``[..., 4 n_dof]`` (:meth:`__call__` splits it)."""
        if self._run is None or self._state is None:
            raise RuntimeError("FusedStep: call reset(state) first")
        if self._pending is not None:
            self._pending.poll(self)
        self._run(self._args())
        return self.out

    def __call__(
        self,
        u: torch.Tensor | float,
        q: torch.Tensor,
        qd: torch.Tensor,
        learning: bool = True,
        active: torch.Tensor | None = None,
    ) -> FusedOutput:
        """One control period: ``tau_u = tau_b + tau_f`` (eq 19), its parts and ``p_d``.

        ``u``: oscillator input or commanded frequency (batch shape); ``q, qd``: measured joint state
        ``[..., n_dof]``; ``learning``: apply FEL; ``active``: boolean ``[n_dof]`` anti-windup mask
        (default all joints). Shapes are checked by the buffer assignment only (fast path).
        """
        if self._run is None:
            raise RuntimeError("FusedStep: call reset(state) first")
        lay, m = self.layout, self.meas
        m[..., lay.u] = u
        m[..., lay.q] = q
        m[..., lay.qd] = qd
        self.flags[..., lay.learn] = learning
        self.flags[..., lay.active] = True if active is None else active
        return FusedOutput(*self.run()[..., : lay.out].clone().split(lay.n_dof, -1))


POLL_EVERY = 500
"""Calls between two looks for a background build's package (:class:`FusedStep`, ``background=True``)."""


class _Pending:
    """A background build of a :class:`FusedStep`'s ``"aoti"`` package: the builder process, the keys its package
    is stored under, its log, and a countdown to the next look."""

    def __init__(self, proc: subprocess.Popen, keys: dict[bool, str | None], log: Path) -> None:
        self.proc, self.keys, self.log = proc, keys, log
        self.started, self.calls, self.countdown = time.perf_counter(), 0, POLL_EVERY

    @classmethod
    def start(cls, fs: FusedStep, keys: dict[bool, str | None]) -> _Pending:
        """Start the builder of ``fs``'s step (detached), on a file with everything it rebuilds the step from."""
        folder = Path(tempfile.mkdtemp(prefix="pcmp_background_"))
        spec, log = folder / "spec.pt", folder / "build.log"
        torch.save({"skill": fs.skill, "controller": fs._controller, "dt": fs._dt, "fel": fs.fel, **fs._options,
                    "state": fs.state, "keys": keys, "dtype": torch.get_default_dtype()}, spec)
        with open(log, "wb") as out:
            proc = subprocess.Popen([sys.executable, "-m", "pcmp_torch.fused.stepper", str(spec)], stdin=subprocess.DEVNULL,
                                    stdout=out, stderr=subprocess.STDOUT, start_new_session=True, env=dict(os.environ))
        say(f"building the fused step's aoti package in the background (process {proc.pid}, log {log}); "
            "running the eager step until it is ready")
        return cls(proc, keys, log)

    def poll(self, fs: FusedStep) -> None:
        """Every :data:`POLL_EVERY` calls: switch ``fs`` to the package once it is in the cache; stop waiting (with a
        ``RuntimeWarning`` naming the log) if the builder ended without one."""
        self.calls += 1
        self.countdown -= 1
        if self.countdown > 0:
            return
        self.countdown = POLL_EVERY
        ended = self.proc.poll() is not None  # (before the look: a package written before the end is seen)
        built = aoti.from_cache(fs._step, fs._args(), self.keys, fs._package_path)
        if built is not None:
            fs._pending, fs._run = None, fs._use(built)
            say(f"switched to the aoti package after {self.calls} eager steps ({time.perf_counter() - self.started:.1f} s)")
        elif ended:
            fs._pending = None
            tail = self.log.read_text(errors="replace")[-2000:] if self.log.is_file() else ""
            warnings.warn(f"FusedStep: the background build ended without a package (exit code {self.proc.returncode}); "
                          f"staying on the eager step. Log {self.log}:\n{tail}", RuntimeWarning, stacklevel=4)


def _build_in_background(spec_path: str) -> None:
    """The builder process of ``background=True``: rebuild the step from the file :class:`_Pending` wrote and store
    its package in the cache under the keys the file names (the parent's)."""
    spec = torch.load(spec_path, weights_only=False)  # (a file this package wrote, in a folder of its own)
    Path(spec_path).unlink()
    torch.set_default_dtype(spec["dtype"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (an unsafe step's warning was the parent's to give)
        fs = FusedStep(spec["skill"], spec["controller"], spec["dt"], spec["fel"], drive=spec["drive"],
                       limits=spec["limits"], unsafe=spec["unsafe"], inductor_configs=spec["inductor_configs"],
                       ramped=spec["ramped"])
    fs.reset(spec["state"])
    aoti.compile_package(fs._step, fs._args(), spec["keys"], None, fs._inductor_configs)


if __name__ == "__main__":
    _build_in_background(sys.argv[1])
