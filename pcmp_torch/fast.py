"""Fused control step: P-CMP + compliant controller + FEL in one function, for 1 kHz loops (docs/performance.md).

:func:`make_step` builds a *pure* function of a few packed tensors (state, weights and measurements in;
new state, new P-TP weights and torques out) from the modules' own step methods (``PCMP._step``,
``CompliantController.feedback``, ``FEL.admits`` / ``FEL.increment``), so there is one source of truth
for the math: the fused step is the reference modules minus input validation, autograd and Python
dispatch between them. :class:`FusedStep` runs it, writing the results into its buffers in place,
with one of three back ends:

``"eager"``
    the pure function in PyTorch eager mode (no validation, no autograd);
``"compile"``
    ``torch.compile(fullgraph=True, dynamic=False)`` (Inductor C++ kernels; its Python guards and
    wrappers cost tens of microseconds per call, which dominates at batch 1);
``"aoti"``
    the function exported (``torch.export``) and compiled ahead of time by AOTInductor into a shared
    library, called through its C++ runner (``AOTIModelPackageLoader.run``): no guards, no Python in the
    step. The package (:attr:`FusedStep.package`) is the kind PyTorch's C++ API loads
    (``torch::inductor::AOTIModelPackageLoader``) for a real-time loop: :mod:`pcmp_torch.deploy` and
    ``deploy/`` run it in a C++ loop against MuJoCo.

``limits=`` (:mod:`pcmp_torch.safety`) makes the step the safe one of :func:`guard`, for a real robot:
an invalid measurement or input gives a defined hold torque and changes no state or weight, and
``tau_u`` is rate- and torque-limited.

Kernel centres, widths and gains are constants of the compiled step; weights, the goal and all state
are inputs, so on-line learning (FEL) and weight changes from elsewhere (RLS, gradient fitting,
``load_state_dict``) are seen by every back end. Rebuild the step after changing a module's
configuration, dtype or device. ``Ki`` (acceleration-error gain) must be 0: the fused step takes no
acceleration measurement.

Equality with the reference (``PCMP.step`` + ``CompliantController`` + ``FEL.step``): tests/test_fast.py
(every back end, float64, 1e-12).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import shutil
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import torch

from . import package_cache
from ._checks import check_dt
from .control import CompliantController
from .dmp import DMPState
from .learn.fel import FEL
from .oscillator import OscillatorState
from .primitive import PCMP, PCMPState
from .safety import Limits, hold_torque, limit_torque, measurement_ok

BACKENDS = ("eager", "compile", "aoti")
DRIVES = ("input", "omega")


def keep_freed_memory(threshold_mb: int = 32) -> bool:
    """Opt-in, process-wide: make glibc keep freed CPU blocks up to ``threshold_mb`` in the heap.

    By default glibc serves large allocations with ``mmap`` and returns them to the kernel when freed,
    so a batched step that allocates megabyte-sized intermediates page-faults them back in on every
    call (measured: ~30% of a batch-4096 step in kernel page-fault handling). This raises glibc's
    ``M_MMAP_THRESHOLD`` and ``M_TRIM_THRESHOLD`` (``mallopt``); memory then stays with the process.
    Returns ``False`` (and changes nothing) where the C library is not glibc.
    """
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    size = int(threshold_mb) * 1024 * 1024
    return bool(mallopt(-3, size)) and bool(mallopt(-1, 8 * size))  # M_MMAP_THRESHOLD, M_TRIM_THRESHOLD


class Layout(NamedTuple):
    """Sizes of the packed tensors of :func:`make_step` (last dimension)."""

    n_dof: int
    n_cos: int
    n_sin: int
    n_sub: int = 0

    @property
    def state(self) -> int:
        """``[phase, omega, A_0..A_m, B_s..B_m, scale, level, y (n_dof), z (n_dof), sub (n_sub)]``; ``n_sub``
        is 6 with the oscillator's harmonic-lock detector on, else 0; ``level`` is the first stage of its
        input-scale filter."""
        return 4 + self.n_cos + self.n_sin + 2 * self.n_dof + self.n_sub

    @property
    def meas(self) -> int:
        """``[u, q (n_dof), qd (n_dof)]``."""
        return 1 + 2 * self.n_dof

    # named positions in the packed tensors (index the last dimension: ``meas[..., lay.q]``)
    @property
    def phase(self) -> int:
        """Index of the phase phi in the state."""
        return 0

    @property
    def omega(self) -> int:
        """Index of the frequency Omega in the state."""
        return 1

    @property
    def y(self) -> slice:
        """The P-DMP position ``y`` (the desired ``p_d``) in the state."""
        return slice(self.state - 2 * self.n_dof - self.n_sub, self.state - self.n_dof - self.n_sub)

    @property
    def u(self) -> int:
        """Index of the oscillator input (or commanded frequency) in the measurement."""
        return 0

    @property
    def q(self) -> slice:
        """The measured joint positions in the measurement."""
        return slice(1, 1 + self.n_dof)

    @property
    def qd(self) -> slice:
        """The measured joint velocities in the measurement."""
        return slice(1 + self.n_dof, 1 + 2 * self.n_dof)

    @property
    def learn(self) -> int:
        """Index of the learning flag (apply FEL this step) in the flags."""
        return 0

    @property
    def active(self) -> slice:
        """The per-joint anti-windup mask in the flags (a joint learns from this step)."""
        return slice(1, 1 + self.n_dof)

    @property
    def flags(self) -> int:
        """Length of the flags, ``[learning, active (n_dof)]``."""
        return 1 + self.n_dof

    @property
    def tau_u(self) -> slice:
        """``tau_u = tau_b + tau_f`` (eq 19) in the output."""
        return slice(0, self.n_dof)

    @property
    def tau_b(self) -> slice:
        """The feedback torque ``tau_b`` (eq 20) in the output."""
        return slice(self.n_dof, 2 * self.n_dof)

    @property
    def tau_f(self) -> slice:
        """The feed-forward torque ``tau_f`` (eq 16) in the output."""
        return slice(2 * self.n_dof, 3 * self.n_dof)

    @property
    def p_d(self) -> slice:
        """The desired position ``p_d`` in the output."""
        return slice(3 * self.n_dof, 4 * self.n_dof)

    @property
    def out(self) -> int:
        """Length of the plain step's output ``[tau_u, tau_b, tau_f, p_d]`` (the safe step adds the
        columns :attr:`invalid` and :attr:`limited`)."""
        return 4 * self.n_dof

    @property
    def invalid(self) -> int:
        """Index of the safe step's "sample invalid" column in the output."""
        return 4 * self.n_dof

    @property
    def limited(self) -> int:
        """Index of the safe step's "``tau_u`` limited" column in the output."""
        return 4 * self.n_dof + 1

    def pack(self, state: PCMPState, input_scale: float) -> torch.Tensor:
        """A :class:`~pcmp_torch.PCMPState` as one ``[..., state]`` tensor."""
        o = state.osc
        scale = o.scale if o.scale is not None else torch.full_like(o.phase, input_scale)
        level = o.level if o.level is not None else 0.5 * scale * scale
        parts = [o.phase[..., None], o.omega[..., None], o.a, o.b, scale[..., None], level[..., None], state.dmp.y,
                 state.dmp.z]
        if self.n_sub:
            fresh = torch.nn.functional.pad(0.5 * o.phase[..., None], (0, self.n_sub - 1))  # psi = phi / 2, filters 0
            parts.append(o.sub if o.sub is not None else fresh)
        # written column block by column block, not torch.cat: vmap's rule for cat reads concrete batch sizes,
        # which would pin the per-run step's export to one number of runs
        x = o.phase.new_empty(*o.phase.shape, self.state)
        i = 0
        for part in parts:
            x[..., i : i + part.shape[-1]] = part
            i += part.shape[-1]
        return x

    def unpack(self, x: torch.Tensor) -> PCMPState:
        """Inverse of :meth:`pack` (views into ``x``)."""
        n, c, s = self.n_dof, self.n_cos, self.n_sin
        i = 2 + c + s
        j = i + 2 + 2 * n
        sub = x[..., j : j + self.n_sub] if self.n_sub else None
        osc = OscillatorState(x[..., 0], x[..., 1], x[..., 2 : 2 + c], x[..., 2 + c : i], x[..., i], sub, x[..., i + 1])
        return PCMPState(osc, DMPState(x[..., i + 2 : i + 2 + n], x[..., i + 2 + n : j]))


def layout(skill: PCMP) -> Layout:
    """The packed layout of ``skill``'s fused step."""
    osc = skill.oscillator
    return Layout(skill.n_dof, osc.order + 1, osc.n_sine, 6 if osc.subharmonic else 0)


class FusedOutput(NamedTuple):
    """Torques and desired position of one fused step, ``[..., n_dof]``."""

    tau_u: torch.Tensor
    tau_b: torch.Tensor
    tau_f: torch.Tensor
    p_d: torch.Tensor


def make_step(
    skill: PCMP,
    controller: CompliantController,
    dt: float,
    fel: FEL | None = None,
    drive: str = "input",
    limits: Limits | None = None,
    runs: bool = False,
) -> Callable[..., tuple[torch.Tensor, ...]]:
    """The pure fused step on packed tensors (few inputs and outputs: each costs the compiled call
    about a microsecond).

    Signature (``L = layout(skill)``, ``n = n_dof``)::

        step(state [..., L.state], ptp_weight [n, M, K], counters int64 [2],
             dmp_weight [n, N], goal [n], meas [..., L.meas], flags bool [1 + n])
          -> (state [..., L.state], ptp_weight, counters, out [..., 4 n])

    ``meas = [u, q, qd]``: ``u`` is the oscillator's input signal (``drive="input"``) or the commanded
    frequency (``drive="omega"``), ``q, qd`` the measured joint state. ``flags = [learning, active_1 ..
    active_n]``: apply FEL this step, and the per-joint anti-windup mask of :meth:`FEL.step`.
    ``counters = [updates, gated]`` of the FEL. ``out = [tau_u, tau_b, tau_f, p_d]``.

    With ``limits`` (:mod:`pcmp_torch.safety`) the step is the safe one of :func:`guard`: one more input
    and output ``tau_prev [..., n]`` (the last applied torque), ``counters`` of length
    :data:`N_COUNTERS` and ``out [..., 4 n + 2]``.

    With ``runs=True`` the step is that of ``R`` independent runs (:func:`torch.func.vmap` of the one-run
    step over a leading run dimension of *every* argument): each run has its own P-TP and P-DMP
    weights, goal, FEL counters and learning rate iota, so its FEL update is its own sample's (not an
    average over the batch)::

        step(state [R, L.state], ptp_weight [R, n, M, K], counters [R, 2], dmp_weight [R, n, N],
             goal [R, n], meas [R, L.meas], flags [R, 1 + n], rate [R])
          -> (state, ptp_weight, counters, out [R, 4 n])

    Run ``r`` computes exactly what the one-run step computes on its slices (tests/test_fast.py).
    """
    check_dt(dt)
    if drive not in DRIVES:
        raise ValueError(f"drive: expected one of {DRIVES}, got {drive!r}")
    if bool((controller.ki != 0).any()):
        raise ValueError("controller: the fused step needs ki == 0 (it takes no acceleration measurement)")
    if fel is not None and fel.ptp is not skill.ptp:
        raise ValueError("fel: must train skill.ptp")
    if runs and limits is not None:
        raise ValueError("limits: the safe step shares one update over its batch; it has no per-run form (runs=True)")
    by_input = drive == "input"
    lay = layout(skill)

    def step(state, ptp_weight, counters, dmp_weight, goal, meas, flags, rate=None):
        u, q, qd = meas[..., lay.u], meas[..., lay.q], meas[..., lay.qd]
        new, h = skill._step(lay.unpack(state), u if by_input else None, None if by_input else u, dt, dmp_weight, goal,
                             ptp_weight)
        tau_b = controller.feedback(h.p, h.pd, q, qd)
        if fel is not None:
            ok = fel.admits(tau_b)
            learning = flags[lay.learn]
            apply = learning & ok
            inc = fel.increment(tau_b * flags[lay.active].to(tau_b.dtype), h.factors, dt, rate)
            ptp_weight = ptp_weight + torch.where(apply, inc, torch.zeros_like(inc))
            counters = counters + torch.stack([apply, learning & ~ok]).to(counters.dtype)
        out = torch.stack([tau_b + h.tau_f, tau_b, h.tau_f, h.p], -2).flatten(-2)  # (not cat: see Layout.pack)
        return lay.pack(new, skill.oscillator.input_scale), ptp_weight, counters, out

    if runs:
        return torch.func.vmap(step)
    return step if limits is None else guard(step, lay, limits.to(skill.ptp.weight.detach()), dt)


N_COUNTERS = 5
"""Counters of the safe step: ``[updates, gated, invalid, rate_limited, torque_limited]``."""


def guard(
    step: Callable[..., tuple[torch.Tensor, ...]], lay: Layout, lim: Limits, dt: float
) -> Callable[..., tuple[torch.Tensor, ...]]:
    """The safe form of a :func:`make_step` step (:mod:`pcmp_torch.safety`).

    Signature: ``step(state, ptp_weight, counters [5], dmp_weight, goal, meas, flags, tau_prev)
    -> (state, ptp_weight, counters, out [..., 4 n + 2], tau_prev)``.

    A sample whose measurement is invalid (:func:`~pcmp_torch.safety.measurement_ok`), or whose step
    would give a non-finite state or output, keeps its state and outputs the hold torque; the P-TP
    weights and FEL counters are updated only when every sample of the batch is valid (the update is
    one average over the batch). ``tau_u`` is then rate- and torque-limited
    (:func:`~pcmp_torch.safety.limit_torque`), and a joint whose torque was limited (in any sample)
    keeps its P-TP weights this step: anti-windup, as for actuator saturation in :meth:`FEL.step`
    (each joint's weights learn from that joint's ``tau_b`` only, so this is exactly "the joint did not
    learn from this sample"; without it FEL integrates the error the limit causes and winds up - seen on
    the LWR-4's shoulder joint, whose learned torque asks for up to 3000 Nm/s after ~45 s at 1 Hz).
    On an invalid sample ``tau_b = tau_f = 0`` and ``p_d``
    is the held P-DMP position. ``out``'s last two columns are 1.0 where the sample was invalid and
    where ``tau_u`` was limited; ``counters[2:]`` add up the invalid, rate-limited and torque-limited
    samples. Every selection is a ``torch.where`` (no Python branching: it exports and compiles).
    """
    n, y = lay.n_dof, lay.y

    def safe(state, ptp_weight, counters, dmp_weight, goal, meas, flags, tau_prev):
        ok = measurement_ok(meas[..., lay.u], meas[..., lay.q], meas[..., lay.qd], lim)
        new, w, c, out = step(state, ptp_weight, counters[:2], dmp_weight, goal, meas, flags)
        ok = ok & torch.isfinite(new).all(-1) & torch.isfinite(out).all(-1)
        every = ok.all() & torch.isfinite(w).all()
        w, c = torch.where(every, w, ptp_weight), torch.where(every, c, counters[:2])
        okc = ok[..., None]
        new = torch.where(okc, new, state)
        tau = torch.where(okc, out[..., :n], hold_torque(tau_prev, lim, dt))
        tau, rate_hit, torque_hit = limit_torque(tau, tau_prev, lim, dt)
        hit = rate_hit | torque_hit
        held = hit.reshape(-1, n).any(0)[:, None, None]  # [n, 1, 1]: joints limited in some sample
        w = torch.where(held, ptp_weight, w)
        rate_hit, torque_hit = rate_hit.any(-1), torque_hit.any(-1)
        parts = torch.where(okc, out[..., n : 3 * n], torch.zeros_like(out[..., n : 3 * n]))
        p_d = torch.where(okc, out[..., 3 * n :], new[..., y])
        events = torch.stack([(~ok).sum(), rate_hit.sum(), torque_hit.sum()]).to(counters.dtype)
        flags_out = torch.stack([~ok, hit.any(-1)], -1).to(out.dtype)
        return new, w, torch.cat([c, counters[2:] + events]), torch.cat([tau, parts, p_d, flags_out], -1), tau

    return safe


class _InPlace(torch.nn.Module):
    """The pure step writing its results into its input buffers (state, P-TP weights, counters, out):
    the compiled call then allocates and returns nothing (each output costs about a microsecond).
    ``extra`` is the safe step's ``tau_prev`` (updated in place) or the per-run step's ``rate``."""

    def __init__(self, fn: Callable[..., tuple[torch.Tensor, ...]], learns: bool, guarded: bool, runs: bool = False) -> None:
        super().__init__()
        self.fn, self.learns, self.guarded, self.runs = fn, learns, guarded, runs

    def forward(self, state, ptp_weight, counters, dmp_weight, goal, meas, flags, out, extra=None) -> tuple[()]:
        args = (extra,) if self.guarded or self.runs else ()
        new, w, c, o, *held = self.fn(state, ptp_weight, counters, dmp_weight, goal, meas, flags, *args)
        state.copy_(new)
        out.copy_(o)
        if self.learns:
            ptp_weight.copy_(w)
        if self.learns or self.guarded:
            counters.copy_(c)
        if self.guarded:
            extra.copy_(held[0])
        return ()


def _load(package: Path) -> Callable[[list[torch.Tensor]], object]:
    """The compiled call of an AOTInductor package: its C++ loader's ``run`` (what ``deploy/`` calls from
    C++; ``torch._inductor.aoti_load_package`` wraps the same loader after a CPU check that compiles
    probe programs, a second per load, which the package cache's key makes redundant)."""
    return torch._C._aoti.AOTIModelPackageLoader(str(package), "model", False, 1, -1).run


class FusedStep:
    """Stateful convenience around :func:`make_step`: keeps the packed state and measurement buffers
    between calls and writes the learned P-TP weights and FEL counters back into the modules.

    Parameters
    ----------
    skill, controller, dt, fel, drive
        As :func:`make_step`. ``fel=None`` executes without learning.
    backend : {"eager", "compile", "aoti"}
        See the module docstring. ``"compile"`` and ``"aoti"`` compile on the first step (seconds).
    package_path : str or Path, optional
        Where the ``"aoti"`` back end writes its ``.pt2`` package (default: a temporary directory).
    limits : Limits, optional
        Run the safe step of :func:`guard` (:mod:`pcmp_torch.safety`): invalid samples give the hold
        torque and change nothing, ``tau_u`` is rate- and torque-limited; :attr:`events` counts both,
        :attr:`tau_prev` is the last applied torque (zero after :meth:`reset` unless ``tau0`` is given)
        and :attr:`out` has two more columns (invalid, limited). ``None`` (default): the plain step.
    inductor_configs : dict, optional
        Inductor options of the ``"aoti"`` build (``torch._inductor.aoti_compile_and_package``).
    runs : int, optional
        ``R`` independent runs in one step (``make_step(..., runs=True)``): :attr:`ptp_weight`
        ``[R, n, M, K]``, :attr:`dmp_weight` ``[R, n, N]``, :attr:`goal` ``[R, n]``, :attr:`rate` ``[R]``
        (FEL's iota per run) and :attr:`counters` ``[R, 2]`` (FEL ``[updates, gated]`` per run) are the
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
        fel: FEL | None = None,
        *,
        drive: str = "input",
        backend: str = "eager",
        package_path: str | Path | None = None,
        limits: Limits | None = None,
        inductor_configs: dict | None = None,
        runs: int | None = None,
        cache: bool = True,
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
        if runs is not None and (isinstance(runs, bool) or not isinstance(runs, int) or runs < 1):
            raise ValueError(f"runs: expected None or an int >= 1, got {runs!r}")
        self.skill, self.fel, self.backend, self.runs = skill, fel, backend, runs
        self.layout = layout(skill)
        self.limits = limits
        self._step = _InPlace(make_step(skill, controller, dt, fel, drive, limits, runs is not None), fel is not None,
                              limits is not None, runs is not None)
        # what the compiled step is made of (the per-run step's package takes any number of runs)
        self._config = (skill, controller, fel, float(dt), drive, limits, runs is not None)
        self._package_path, self._inductor_configs, self._cache = package_path, inductor_configs, cache
        self.package: Path | None = None  # the AOTInductor .pt2, once built
        self.cached = False  # the "aoti" package came from the on-disk cache
        self._symbolic = False  # the "aoti" package takes any number of runs
        self._run: Callable | None = None
        self._state: torch.Tensor | None = None
        like = skill.ptp.weight.detach()
        lead = () if runs is None else (runs,)
        self.flags = torch.ones(*lead, self.layout.flags, dtype=torch.bool, device=like.device)
        self._counters = torch.zeros(*lead, 2 if limits is None else N_COUNTERS, dtype=torch.int64, device=like.device)
        self._views: tuple[torch.Tensor | None, ...] = (None, None)  # the FEL counters as views of _counters
        self._arglist: list[torch.Tensor] | None = None
        if runs is not None:
            self.resize(runs)

    def reset(self, state: PCMPState, tau0: torch.Tensor | None = None) -> None:
        """Start from ``state``; allocates :attr:`meas` ``[..., 1 + 2 n_dof]`` and :attr:`out`
        ``[..., 4 n_dof]`` (``+ 2`` with limits) for its batch shape. ``tau0``: the torque applied
        before the first step (rate-limit start, default 0; with limits only)."""
        skill, n = self.skill, self.layout.n_dof
        self._state = self.layout.pack(state, skill.oscillator.input_scale)
        batch = self._state.shape[:-1]
        if self.runs is not None and tuple(batch) != (self.runs,):
            raise ValueError(f"state: expected batch shape ({self.runs},) (one state per run), got {tuple(batch)}")
        self.meas = self._state.new_zeros(*batch, self.layout.meas)
        self.out = self._state.new_zeros(*batch, self.layout.out + (0 if self.limits is None else 2))
        self.tau_prev = self._state.new_zeros(*batch, n)
        if tau0 is not None:
            self.tau_prev.copy_(tau0)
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
        self._counters = self.counters = torch.zeros(runs, 2, dtype=torch.int64, device=like.device)
        self.runs, self._state, self._arglist = runs, None, None
        if not self.flexible_runs:
            self._run = None  # an "aoti" package of a fixed number of runs: the next reset builds (or loads) another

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
        self._state, self.meas, self.out, self.flags, self.tau_prev = (
            t[idx] for t in (self._state, self.meas, self.out, self.flags, self.tau_prev))
        self.ptp_weight, self.dmp_weight, self.goal, self.rate = (t[idx] for t in (self.ptp_weight, self.dmp_weight,
                                                                                   self.goal, self.rate))
        self._counters = self.counters = self._counters[idx]
        self._ptp_w, self._dmp_w, self._goal = self.ptp_weight, self.dmp_weight, self.goal
        self.runs = int(idx.numel())
        self._arglist = None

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
        """The step's tensor arguments in call order (``state, ptp_weight, counters, dmp_weight, goal,
        meas, flags, out`` and, with limits, ``tau_prev``): the in-place buffers a C++ caller of
        :attr:`package` passes to ``AOTIModelPackageLoader::run`` (see ``deploy/``)."""
        if self._state is None:
            raise RuntimeError("FusedStep: call reset(state) first")
        return self._args()

    def _args(self) -> list[torch.Tensor]:
        fel = self.fel
        if fel is not None and self.runs is None and not (fel.updates is self._views[0] and fel.gated is self._views[1]):
            # (re)bind the FEL counters to views of the one buffer the step updates in place
            self._counters = torch.cat([torch.stack([fel.updates, fel.gated]), self._counters[2:]])
            self._views = fel.updates, fel.gated = self._counters[:2].unbind()
            self._arglist = None
        if self._arglist is None:
            extra = [self.tau_prev] if self.limits is not None else [self.rate] if self.runs is not None else []
            self._arglist = [self._state, self._ptp_w, self._counters, self._dmp_w, self._goal, self.meas, self.flags,
                             self.out] + extra
        return self._arglist

    @property
    def events(self) -> dict[str, int]:
        """Safe-step event counts since construction: ``invalid`` samples (hold torque, nothing learned
        or updated), ``rate_limited`` and ``torque_limited`` samples (empty without limits)."""
        if self.limits is None:
            return {}
        return dict(zip(("invalid", "rate_limited", "torque_limited"), self._counters[2:].tolist(), strict=True))

    def _compile(self) -> Callable:
        if self.backend == "aoti":
            return self._aoti()
        fn = self._step if self.backend == "eager" else torch.compile(self._step, fullgraph=True, dynamic=False)

        def run(args: list[torch.Tensor]) -> tuple[()]:
            with torch.no_grad():
                return fn(*args)

        return run

    def _aoti(self) -> Callable:
        """The ``"aoti"`` step: from the package cache (verified) or built (and cached). The per-run step
        is exported with a symbolic number of runs where its configuration allows (one package for every
        ``R``), else for this ``R``."""
        args = self._args()
        skill, fel = self.skill, self.fel
        inputs = [skill.ptp.weight, skill.dmp.weight, skill.dmp.goal] + ([] if fel is None else [fel.updates, fel.gated])
        forms = [True, False] if self.runs is not None else [False]  # symbolic number of runs first
        keys = {d: package_cache.key(self._config, inputs, args, self._inductor_configs, d) if self._cache else None
                for d in forms}
        path = Path(self._package_path) if self._package_path else None
        for k in keys.values():
            if k is not None and package_cache.entry(k).is_file():
                run = _load(package_cache.entry(k))
                if self._agrees(run):
                    if path is not None:
                        path.parent.mkdir(parents=True, exist_ok=True)
                        shutil.copyfile(package_cache.entry(k), path)
                    self.package, self.cached = path or package_cache.entry(k), True
                    self._symbolic = k == keys.get(True)
                    return run
                warnings.warn(f"the cached package {package_cache.entry(k)} does not compute this step; rebuilding it",
                              RuntimeWarning, stacklevel=3)
        path = path or Path(tempfile.mkdtemp(prefix="pcmp_aoti_")) / "step.pt2"
        try:
            ep, dynamic = self._export(args, forms)
            self._symbolic = dynamic
            options = dict(self._inductor_configs or {})  # (Inductor adds its own entries to the dict it is given)
            self.package = Path(torch._inductor.aoti_compile_and_package(ep, package_path=str(path), inductor_configs=options))
            run = _load(self.package)
        except Exception as exc:  # compiler missing or failing: say which back ends need none
            raise RuntimeError(f"backend 'aoti': AOTInductor could not build the step ({type(exc).__name__}: {exc}); "
                               "it needs a working C++ compiler; backend='eager' needs none") from exc
        if keys[dynamic] is not None:
            package_cache.store(keys[dynamic], self.package)
        return run

    def _export(self, args: list[torch.Tensor], forms: list[bool]) -> tuple[torch.export.ExportedProgram, bool]:
        """``torch.export`` of the step, with a symbolic number of runs if ``forms`` starts with True and the
        step allows it (a configuration whose math reads the batch size, e.g. a ``torch.cat`` under vmap,
        pins it: then for this number); returns the program and whether it is symbolic."""
        example = tuple(a.clone() for a in args)
        if forms[0]:
            runs = torch.export.Dim("runs", min=1, max=1 << 20)
            try:
                return torch.export.export(self._step, example, dynamic_shapes=tuple({0: runs} for _ in args),
                                           strict=False), True
            except torch._dynamo.exc.UserError:  # the batch size was pinned
                pass
        return torch.export.export(self._step, example, strict=False), False

    def _agrees(self, run: Callable) -> bool:
        """Whether the compiled ``run`` computes what the eager step computes from the current arguments
        (on copies; floating point to ``rtol`` 1e-7, or 1e-3 below float64)."""
        mine, ref = [a.clone() for a in self._args()], [a.clone() for a in self._args()]
        try:
            run(mine)
        except Exception:  # a package for other shapes or devices
            return False
        with torch.no_grad():
            self._step(*ref)
        for a, b in zip(mine, ref, strict=True):
            if a.is_floating_point():
                tol = 1e-7 if a.dtype == torch.float64 else 1e-3
                if not torch.allclose(a, b, rtol=tol, atol=tol, equal_nan=True):
                    return False
            elif not torch.equal(a, b):
                return False
        return True

    def run(self) -> torch.Tensor:
        """One control period from the current :attr:`meas` and :attr:`flags`; returns :attr:`out`,
        the packed ``[tau_u, tau_b, tau_f, p_d]`` ``[..., 4 n_dof]`` (:meth:`__call__` splits it)."""
        if self._run is None or self._state is None:
            raise RuntimeError("FusedStep: call reset(state) first")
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
