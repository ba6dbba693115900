"""Adaptive Fourier-series oscillators: the AFO (Petric et al. 2011) and the P-AFO (eqs 2-7).

Both integrate, for an input signal ``q``::

    q_hat     = sum_{i=0..m} A_i cos(i phi) + sum_{j=s..m} B_j sin(j phi)      (5)
    eps       = q - q_hat                                                     (4)
    phi_dot   = Omega - kappa eps sin(phi)                                    (2)
    Omega_dot = -kappa eps sin(phi)                                           (3)
    A_i_dot   = eta eps cos(i phi),  B_j_dot = eta eps sin(j phi)             (6, 7)

with ``s = 1`` for the AFO and ``s = 2`` for the P-AFO. Without the ``B_1 sin(phi)`` term the
fundamental of ``q`` can only be represented by ``A_1 cos(phi)``, so the P-AFO phase locks to the
input's fundamental *cosine* whatever the initial conditions. The AFO has the invariant
``B_1 + (eta/kappa) Omega = const`` (eqs 3 and 7), so its locked offset depends on the initial
parameters (docs/design.md, section 'AFO invariant').

Numerical choices the paper leaves open
---------------------------------------
The measurements behind these choices are in docs/design.md (the sections named below and
'Oscillator measurements').

* Integration: explicit Euler on all of (2)-(7) from the same old state, ``dt`` as given.
* ``Omega(0)`` is an argument of :meth:`initial_state` (default ``2 pi`` rad/s, i.e. 1 Hz).
* The paper's "mu = 2" is ``eta`` (docs/design.md, section 'Learning rate mu').
* Negative-frequency guard ``omega_min``: eqs 2-7 are invariant under ``(phi, Omega, B) -> (-phi, -Omega,
  -B)``, so a run can lock onto ``-omega`` and a P-CMP driven by it would replay backwards. With
  ``omega_min`` set, ``Omega`` is clamped from below after each step. Default ``0.2 Hz = 0.4 pi rad/s``
  (docs/design.md, section 'Negative frequency guard'); :data:`PER_PERIOD_OSCILLATOR` lowers it to 0.05 Hz.
  ``omega_min=None`` gives the paper-faithful
  system. See tests/test_oscillator.py.
* Amplitude: only ``kappa * amplitude`` and ``A(0)/amplitude`` matter (exact scaling invariance), so
  a fixed kappa suits a narrow range of input amplitudes (docs/design.md, section 'Input normalisation'). The
  input therefore enters (4) as ``q / s`` and ``q_hat`` is reported as ``s q_hat``.
  ``normalize=True`` (default) makes ``s`` (a state variable, ``OscillatorState.scale``) track the
  amplitude of a cosine with the input's running mean square, through two cascaded first-order
  filters of time constant ``scale_time`` each (the first stage ``r_1`` is ``OscillatorState.level``)::

      r_1_dot = (q^2 - r_1) / scale_time,   r_dot = (r_1 - r) / scale_time,   s = sqrt(2 r)

  (explicit Euler; ``s(0) = input_scale``, ``r_1(0) = s(0)^2 / 2``), and clips the normalised input
  ``q / s`` to ``[-clip, clip]`` (``clip = 5``), so that an input that appears after a long silence
  (``s`` small) cannot blow the coefficients up. Why two stages: ``q^2`` has components at every
  harmonic of the input (with a mean and a strong 2nd harmonic, as a knee-flexion angle has, also at
  the fundamental), and whatever of them passes the filter modulates ``q / s`` at the input's own
  harmonics, which shifts the locked phase by an amount that depends on the input's gain, offset and
  frequency. One stage passes them with relative size ``~ 1 / (k omega scale_time)``, two stages with
  ``~ 1 / (k omega scale_time)^2``. The cost is a slower settling of ``s`` (mean delay ``2 scale_time``
  instead of ``scale_time``). The experiments of section 4 (unit-amplitude inputs) use
  ``normalize=False``: it keeps ``s = input_scale`` fixed, and with ``input_scale=1`` that is the
  paper-faithful system. Measured lock rates: :mod:`pcmp_torch.experiments.lock`.
* Coupling strength: default ``kappa = 6`` (normalised units: the input's amplitude is ~1), below the
  paper's 20. When the second harmonic dominates and kappa is large, the fundamental lock of eqs 2-3 is
  not stable: the coupling's ripple (``kappa eps sin(phi)`` carries the harmonics of ``eps`` at
  ``kappa`` times their amplitude, against an averaged restoring rate of only ``kappa a_1 / 2``) drives
  the phase off, and the harmonic-lock detector below needs that lock stable. Its doubling rule covers
  the ``omega / 2`` locks that the weaker coupling lets through.

Deviation from eqs 2-7: rates per period (``per_period=True``, :data:`PER_PERIOD_OSCILLATOR`)
---------------------------------------------------------------------------------------------
With fixed ``kappa`` and ``eta`` in 1/s, eqs 2-7 behave differently at every frequency: measured in the
input's periods, the coupling is 10x stronger at 0.1 Hz than at 1 Hz, and the filters above (time constants
in seconds) span a tenth as many periods. With ``per_period`` every rate and time constant is that of a
1 Hz oscillator and scales with the oscillator's own frequency ``c = |Omega| / (2 pi)`` (in Hz)::

    phi_dot   = Omega - kappa c eps sin(phi)                                  (2')
    Omega_dot = -kappa c^2 eps sin(phi)                                       (3')
    A_i_dot   = eta c eps cos(i phi),  B_j_dot = eta c eps sin(j phi)         (6', 7')

and the filters' time constants (``scale_time``, ``detect_time``) are in periods, ``scale_time / c``
seconds. Then the system is invariant under a change of time scale: if ``(phi(t), Omega(t))`` answers an
input ``q(t)``, ``(phi(k t), k Omega(k t))`` answers ``q(k t)``, so lock rate, lock time in periods and phase
offset are the same at every frequency (up to the Euler step and ``omega_min``); at ``Omega = 2 pi`` it is
eqs 2-7 with the same ``kappa`` and ``eta``. ``c`` is the state's own ``|Omega|`` (the input's frequency is
not known). ``per_period=False`` (default) is eqs 2-7 as printed, time constants in seconds. Measured
(``benchmarks/lock_frequency.py``, docs/leader.md, section 'Lock from 0.1 to 2 Hz'): on inputs whose 2nd
harmonic dominates, :data:`PER_PERIOD_OSCILLATOR` locks at every frequency of 0.1-2 Hz, the per-second default
only at 0.7 Hz and above; at 1 Hz it locks as the default does (every run of ``benchmarks/lock_rates.py``'s grid,
``Omega(0)`` up to 50 % off; without its frequency-locked loop one knee-profile run ends at 0.44 Hz: the rates are
those of the low ``Omega``). Why it is not the default yet: docs/design.md, "Rates per period (an option)".

Deviation from eqs 2-7: the harmonic-lock detector (``subharmonic=True``, default)
----------------------------------------------------------------------------------
Eqs 2-3 can lock onto the input's second harmonic (``Omega = 2 omega``) or onto half its frequency
(``Omega = omega / 2``), fixed points as stable as the fundamental lock, which no coupling that is a
function of ``phi`` alone removes. The detector (:mod:`pcmp_torch.harmonic_lock`, which has the rule)
watches the residual ``eps`` at half the oscillator's frequency and the series' odd harmonics and, on
such a lock, replaces the state in one step by the one at half or twice the frequency with the same
``q_hat``, on the P-AFO's own lock of the fundamental cosine, so the unique phase is kept; eqs 2-7 are
unchanged between such events. ``subharmonic=False`` is paper-faithful.

Deviation from eq 3: the frequency-locked loop (``fll_gain > 0``, :data:`PER_PERIOD_OSCILLATOR`)
------------------------------------------------------------------------------------------------
A frequency discriminator on the input's fundamental adds ``-fll_gain Delta`` to eq 3 (:mod:`pcmp_torch.frequency_loop`
has the rule), so that after a change of the input's pace ``Omega`` follows the rate at which the phase runs away
instead of waiting for the phase-locked loop of eqs 2-3 to pull in through cycle slips. ``fll_gain = 0`` (default)
is eq 3 as printed.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import nn

from . import frequency_loop, harmonic_lock
from ._checks import as_tensor, check_count, check_dt, check_finite, check_positive
from ._config import Configurable
from .kernels import TWO_PI, join_last, wrap_phase

PAPER_OSCILLATOR = {"order": 4, "kappa": 20.0, "eta": 2.0, "normalize": False, "subharmonic": False}
"""Section 4's settings (m 4, kappa 20, eta 2, unit-amplitude inputs, no normalisation): ``PAFO(**PAPER_OSCILLATOR)``."""

PER_PERIOD_OSCILLATOR = {"per_period": True, "kappa": 4.0, "scale_time": 2.0, "omega_min": 0.1 * math.pi,
                         "fll_gain": 0.5, "fll_time": 0.35}
"""Rates and time constants per period (module docstring), kappa 4 per period, a 2-period scale filter, the
frequency floor at 0.05 Hz and the frequency-locked loop (gain 0.5 per period, filters of 0.35 periods): for leaders
anywhere in 0.1-2 Hz that change their pace (docs/leader.md, 'Lock from 0.1 to 2 Hz' and 'Changes of pace', where
these values were chosen): ``PAFO(**PER_PERIOD_OSCILLATOR)``."""

_CLIP = 5.0  # bound on the normalised input |q / s| (normalize=True)
_MIN_SCALE = 1e-9  # floor of s relative to input_scale: no 0/0 after a silent input


def rest_level(scale: torch.Tensor) -> torch.Tensor:
    """The input-scale filter's second stage ``r_1`` at rest for the scale ``s``: ``s^2 / 2`` (its mean square of a
    cosine of amplitude ``s``; docs/design.md, section 'Input normalisation')."""
    return 0.5 * scale * scale


class OscillatorState(NamedTuple):
    """Integrator state of an (P-)AFO.

    Attributes
    ----------
    phase : Tensor ``[...]``
        phi, wrapped to ``[0, 2 pi)``.
    omega : Tensor ``[...]``
        Omega, rad/s.
    a : Tensor ``[..., m+1]``
        A_0 .. A_m (cosine coefficients).
    b : Tensor ``[..., m-s+1]``
        B_s .. B_m (sine coefficients; ``s = 2`` for P-AFO, ``1`` for AFO).
    scale : Tensor ``[...]`` or None
        Input normalisation ``s`` (module docstring); ``None`` means the oscillator's ``input_scale``.
    sub : Tensor ``[..., 6]`` or None
        Harmonic-lock detector ``(psi, c_1, d_1, c, d, p)``: the half-rate phase, the two filter stages
        of the residual's components at it and the residual's filtered power
        (:mod:`pcmp_torch.harmonic_lock`); ``None`` with the detector off, or a fresh detector.
    level : Tensor ``[...]`` or None
        First stage ``r_1`` of the input's mean square behind ``scale`` (module docstring); ``None``
        means ``scale^2 / 2`` (the filter at rest).
    fll : Tensor ``[..., 4]`` or None
        Frequency-locked loop ``(z_1, z)``: the two filter stages of the demodulated fundamental
        (:mod:`pcmp_torch.frequency_loop`); ``None`` with the loop off, or a loop at rest.
    """

    phase: torch.Tensor
    omega: torch.Tensor
    a: torch.Tensor
    b: torch.Tensor
    scale: torch.Tensor | None = None
    sub: torch.Tensor | None = None
    level: torch.Tensor | None = None
    fll: torch.Tensor | None = None


class OscillatorTrace(NamedTuple):
    """Result of :meth:`AdaptiveOscillator.forward`: time-first ``[T, ...]`` tensors and the final state."""

    phase: torch.Tensor
    omega: torch.Tensor
    q_hat: torch.Tensor
    state: OscillatorState


class AdaptiveOscillator(Configurable, nn.Module):
    """Common implementation of :class:`AFO` and :class:`PAFO`; the class attribute ``sine_start``
    (index of the first sine term: 1 for AFO, 2 for P-AFO) is all that differs.

    Parameters
    ----------
    order : int
        m, the number of harmonics of the adaptive Fourier series (eq 5). P-AFO needs ``m >= 2``.
    kappa : float
        Coupling strength kappa (eqs 2-3), > 0; per period with ``per_period``. Default 6, the paper's
        experiments use 20 (``PAPER_OSCILLATOR``); see the module docstring.
    eta : float
        Learning rate eta of the Fourier coefficients (eqs 6-7), > 0 (the paper's "mu"); per period with
        ``per_period``.
    omega_min : float or None
        Lower bound on Omega in rad/s (negative-frequency guard, see module docstring); ``None``
        disables it (paper-faithful).
    normalize : bool
        Adapt the input scale ``s`` (module docstring); ``False`` keeps ``s = input_scale``.
    input_scale : float
        ``s`` (fixed, ``normalize=False``) or its initial value (``normalize=True``), > 0.
    scale_time : float
        Time constant of each of the two stages of the scale adaptation, > 0: periods with ``per_period``,
        else seconds.
    subharmonic : bool
        Run the harmonic-lock detector (:mod:`pcmp_torch.harmonic_lock`): when the residual holds a
        steady component at half the oscillator's frequency, the oscillator was locked onto a harmonic
        and is moved to half the frequency; when the series' odd harmonics vanish, it was locked at half the
        input's frequency and is moved to twice the frequency. ``False`` is paper-faithful.
    detect_time : float
        Time constant of the detector's low-pass filters, > 0: periods with ``per_period``, else seconds.
    detect_ratio : float
        The detector fires when the half-rate amplitude exceeds ``detect_ratio |A_1|`` ...
    detect_min : float
        ... and ``detect_min``, and ``|A_1| > detect_min`` (units of the normalised input ``q / s``),
        > 0 (:mod:`pcmp_torch.harmonic_lock` has the full rule).
    detect_odd : float
        The detector doubles the frequency when the odd harmonics' amplitude is below ``detect_odd``
        times the even ones' (and the series explains the input), > 0.
    per_period : bool
        Rates and time constants per period of the oscillator's own frequency (module docstring, 'Rates per
        period'); ``False`` (default) is eqs 2-7 as printed.
    fll_gain : float
        Gain of the frequency-locked loop (:mod:`pcmp_torch.frequency_loop`), >= 0, per unit of own time (per
        period with ``per_period``, else per second); 0 (default) turns it off (eq 3 as printed).
    fll_time : float
        Time constant of each of the loop's two filter stages, > 0: periods with ``per_period``, else seconds.
    """

    def __init__(
        self,
        order: int = 4,
        kappa: float = 6.0,
        eta: float = 2.0,
        *,
        omega_min: float | None = 0.4 * math.pi,
        normalize: bool = True,
        input_scale: float = 1.0,
        scale_time: float = 5.0,
        subharmonic: bool = True,
        detect_time: float = 3.0,
        detect_ratio: float = 0.25,
        detect_min: float = 0.1,
        detect_odd: float = 0.1,
        per_period: bool = False,
        fll_gain: float = 0.0,
        fll_time: float = 0.35,
    ) -> None:
        super().__init__()
        sine_start = self.sine_start
        check_count("order", order, minimum=sine_start)
        check_positive("kappa", kappa)
        check_positive("eta", eta)
        check_positive("input_scale", input_scale)
        check_positive("scale_time", scale_time)
        check_positive("detect_time", detect_time)
        check_positive("detect_ratio", detect_ratio)
        check_positive("detect_min", detect_min)
        check_positive("detect_odd", detect_odd)
        check_positive("fll_gain", fll_gain, allow_zero=True)
        check_positive("fll_time", fll_time)
        for name, flag in (("normalize", normalize), ("subharmonic", subharmonic), ("per_period", per_period)):
            if not isinstance(flag, bool):
                raise TypeError(f"{name}: expected a bool, got {type(flag).__name__}")
        if omega_min is not None and not math.isfinite(omega_min):
            raise ValueError(f"omega_min: must be finite or None, got {omega_min}")
        self.order = order
        self.kappa = float(kappa)
        self.eta = float(eta)
        self.omega_min = None if omega_min is None else float(omega_min)
        self.normalize = normalize
        self.input_scale = float(input_scale)
        self.scale_time = float(scale_time)
        self.subharmonic = subharmonic
        self.detect_time = float(detect_time)
        self.detect_ratio = float(detect_ratio)
        self.detect_min = float(detect_min)
        self.detect_odd = float(detect_odd)
        self.per_period = per_period
        self.fll_gain = float(fll_gain)
        self.fll_time = float(fll_time)
        self.register_buffer("cos_index", torch.arange(0, order + 1, dtype=torch.get_default_dtype()))
        self.register_buffer("sin_index", torch.arange(sine_start, order + 1, dtype=torch.get_default_dtype()))
        # one cosine evaluates every term of eq 5 and the coupling's sin(phi): cos(i phi), cos(j phi - pi/2), cos(phi - pi/2)
        # (the quarter turns as a 0/1 mask times a Python float: exact in every dtype, also after a cast)
        self.register_buffer("trig_index", torch.cat([self.cos_index, self.sin_index, torch.ones(1)]), persistent=False)
        self.register_buffer("trig_quarter", (torch.arange(order + 2 + self.n_sine) > order).to(self.cos_index),
                             persistent=False)
        for name, value in harmonic_lock.buffers(order, sine_start, detect_odd, detect_ratio).items():
            self.register_buffer(name, value, persistent=False)

    sine_start: int = 2

    def config(self) -> dict:
        """Constructor arguments; saved in the ``state_dict`` and checked on load (``per_period`` and the loop's
        settings only when set)."""
        return {"order": self.order, "kappa": self.kappa, "eta": self.eta, "omega_min": self.omega_min,
                "normalize": self.normalize, "input_scale": self.input_scale, "scale_time": self.scale_time,
                "subharmonic": self.subharmonic, "detect_time": self.detect_time, "detect_ratio": self.detect_ratio,
                "detect_min": self.detect_min, "detect_odd": self.detect_odd,
                **({"per_period": True} if self.per_period else {}),  # absent when off: older skill files load
                **({"fll_gain": self.fll_gain, "fll_time": self.fll_time} if self.fll_gain else {})}

    def extra_repr(self) -> str:
        return (
            f"order={self.order}, kappa={self.kappa}, eta={self.eta}, omega_min={self.omega_min}, "
            f"normalize={self.normalize}, input_scale={self.input_scale}, scale_time={self.scale_time}, "
            f"subharmonic={self.subharmonic}, detect_time={self.detect_time}, detect_ratio={self.detect_ratio}, "
            f"detect_min={self.detect_min}, detect_odd={self.detect_odd}, per_period={self.per_period}, "
            f"fll_gain={self.fll_gain}, fll_time={self.fll_time}"
        )

    @property
    def n_sine(self) -> int:
        """Number of sine coefficients ``m - s + 1``."""
        return self.order - self.sine_start + 1

    def initial_state(
        self,
        batch_shape: tuple[int, ...] | torch.Size = (),
        phase: float | torch.Tensor = 0.0,
        omega: float | torch.Tensor = TWO_PI,
        coef: float | torch.Tensor = 0.0,
        *,
        a: torch.Tensor | None = None,
        b: torch.Tensor | None = None,
    ) -> OscillatorState:
        """Make a state of shape ``batch_shape``.

        ``phase``, ``omega`` and ``coef`` broadcast to ``batch_shape``; ``coef`` sets every A_i and
        B_j (the paper's experiments use 0.5; they are coefficients of the *normalised* input
        ``q / s``). ``a`` ``[..., m+1]`` and ``b`` ``[..., n_sine]`` override ``coef`` when given. The
        scale starts at ``input_scale``, its first stage at ``input_scale^2 / 2``, the harmonic-lock
        detector (if on) at ``psi = phi / 2``, ``c = d = p = 0``, the frequency-locked loop (if on) at rest.
        """
        like = self.cos_index
        shape = torch.Size(batch_shape)
        ph = wrap_phase(as_tensor("phase", phase, like).expand(shape).clone())
        om = as_tensor("omega", omega, like).expand(shape).clone()
        c = as_tensor("coef", coef, like)
        if c.dim() > 0:
            c = c.unsqueeze(-1)
        av = c.expand(*shape, self.order + 1).clone() if a is None else as_tensor("a", a, like)
        bv = c.expand(*shape, self.n_sine).clone() if b is None else as_tensor("b", b, like)
        if av.shape != (*shape, self.order + 1):
            raise ValueError(f"a: expected shape {(*shape, self.order + 1)}, got {tuple(av.shape)}")
        if bv.shape != (*shape, self.n_sine):
            raise ValueError(f"b: expected shape {(*shape, self.n_sine)}, got {tuple(bv.shape)}")
        scale = torch.full_like(ph, self.input_scale)
        fll = frequency_loop.fresh(ph) if self.fll_gain else None
        return OscillatorState(ph, om, av, bv, scale, self._fresh_sub(ph), rest_level(scale), fll)

    def _fresh_sub(self, phase: torch.Tensor) -> torch.Tensor | None:
        return harmonic_lock.fresh(phase) if self.subharmonic else None

    def estimate(self, state: OscillatorState) -> torch.Tensor:
        """``q_hat`` of eq 5 (in input units), shape ``[...]``."""
        coef = torch.cat([state.a, state.b], -1)
        return torch.linalg.vecdot(coef, self._trig(state.phase)[..., :-1]) * self._scale(state)

    def _scale(self, state: OscillatorState) -> torch.Tensor | float:
        return self.input_scale if state.scale is None else state.scale

    def _trig(self, phase: torch.Tensor) -> torch.Tensor:
        """``(cos(i phi)_{i=0..m}, sin(j phi)_{j=s..m}, sin(phi))``, ``[..., m + 2 + n_sine]``: eq 5's terms, in
        the order of ``(A, B)``, and the coupling's ``sin(phi)``, as one cosine (``sin x = cos(x - pi / 2)``)."""
        return torch.cos(torch.sub(self.trig_index * phase.unsqueeze(-1), self.trig_quarter, alpha=0.5 * math.pi))

    def step(self, state: OscillatorState, q: torch.Tensor | float, dt: float) -> OscillatorState:
        """One explicit-Euler step of eqs 2-7 (eqs 2'-7' with ``per_period``; the frequency-locked loop with ``fll_gain``).

        Parameters
        ----------
        state : OscillatorState
            Current state, batch shape ``[...]``.
        q : Tensor ``[...]``
            Input sample (same batch shape as ``state.phase``).
        dt : float
            Step in seconds, > 0.
        """
        check_dt(dt)
        q = as_tensor("q", q, state.phase)
        if q.shape != state.phase.shape:
            raise ValueError(f"q: expected shape {tuple(state.phase.shape)} (the state's batch shape), got {tuple(q.shape)}")
        return self._step(state, q, dt)

    def own_time(self, omega: torch.Tensor, dt: float) -> torch.Tensor | float:
        """``dt`` in the oscillator's own time (module docstring, 'Rates per period'): ``dt |Omega| / (2 pi)``
        with ``per_period``, ``dt`` itself without; the time that ``kappa``, ``eta``, ``scale_time`` and
        ``detect_time`` are measured in."""
        return omega.abs() * (dt / TWO_PI) if self.per_period else dt

    def _step(self, state: OscillatorState, q: torch.Tensor, dt: float) -> OscillatorState:
        # A and B as one vector (A_0..A_m, B_s..B_m) against the terms of eq 5: one product, one update
        coef = join_last([state.a, state.b])
        trig = self._trig(state.phase)
        terms = trig[..., :-1]
        scale = self._scale(state)
        q_n = q / scale
        if self.normalize:
            q_n = q_n.clamp(-_CLIP, _CLIP)
        eps = q_n - torch.linalg.vecdot(coef, terms)
        sin_eps = trig[..., -1] * eps  # the coupling of eqs 2-3 is kappa * sin_eps
        own = self.own_time(state.omega, dt)
        fll = state.fll
        if self.fll_gain:  # the fundamental channel eps + A_1 cos(phi), demodulated by (cos phi, sin phi)
            fll, fll_step = frequency_loop.step(self, fll, state.omega, torch.addcmul(eps, coef[..., 1], trig[..., 1]),
                                                trig[..., 1 :: self.order + self.n_sine], own, dt)  # (cos, sin): first, last
        e = eps.unsqueeze(-1)
        if self.per_period:  # eqs 2-3 and 6-7 with kappa, eta per period: kappa c in (2), kappa c^2 in (3), eta c
            c = own / dt
            coupling = (self.kappa * c) * sin_eps
            dphase = (state.omega - coupling) * dt
            omega = state.omega - (c * dt) * coupling
            coef = coef + (self.eta * own).unsqueeze(-1) * e * terms
        else:  # eqs 2-7 as printed
            dphase = torch.add(state.omega, sin_eps, alpha=-self.kappa) * dt
            omega = torch.add(state.omega, sin_eps, alpha=-self.kappa * dt)
            coef = torch.addcmul(coef, e, terms, value=self.eta * dt)
        a, b = coef[..., : self.order + 1], coef[..., self.order + 1 :]
        phase = wrap_phase(state.phase + dphase)
        if self.fll_gain:
            omega = omega + fll_step
        if self.omega_min is not None:
            omega = omega.clamp(min=self.omega_min)
        if self.normalize:
            level, scale = self._next_scale(scale, state.level, q, own)
        else:
            level, scale = state.level, state.scale
        new = OscillatorState(phase, omega, a, b, scale, None, level, fll)
        return harmonic_lock.detect(self, state, new, coef, e, dphase, own) if self.subharmonic else new

    def _next_scale(self, scale: torch.Tensor | float, level: torch.Tensor | None, q: torch.Tensor,
                    own: torch.Tensor | float) -> tuple[torch.Tensor, torch.Tensor]:
        """One Euler step of the two-stage mean-square filter over the own time ``own``: the new ``(r_1, s)``."""
        if not isinstance(scale, torch.Tensor):
            scale = torch.full_like(q, scale)
        if level is None:
            level = rest_level(scale)
        w = own / self.scale_time
        # s_new^2 = 2 r_new = (1 - w) s^2 + 2 w r_1 (r = s^2 / 2 is the second stage)
        if isinstance(w, torch.Tensor):  # per period: a rate per sample
            s2 = torch.lerp(scale * scale, 2.0 * level, w)
            level = torch.lerp(level, q * q, w)
        else:
            s2 = torch.addcmul((2.0 * w) * level, scale, scale, value=1.0 - w)
            level = torch.addcmul((1.0 - w) * level, q, q, value=w)
        return level, torch.sqrt(s2).clamp(min=_MIN_SCALE * self.input_scale)

    def forward(self, q_seq: torch.Tensor, dt: float, state: OscillatorState | None = None) -> OscillatorTrace:
        """Run over a time-first input ``q_seq [T, ...]``.

        Returns phase, omega and q_hat after each step (``[T, ...]``) and the final state. Without
        ``state`` it starts from :meth:`initial_state` with the batch shape of ``q_seq[0]``.
        """
        check_dt(dt)
        if not isinstance(q_seq, torch.Tensor) or q_seq.dim() < 1:
            raise ValueError("q_seq: expected a tensor of shape [T, ...]")
        check_finite("q_seq", q_seq)
        if state is None:
            state = self.initial_state(q_seq.shape[1:])
        q_seq = q_seq.to(state.phase)
        if q_seq.shape[1:] != state.phase.shape:
            raise ValueError(f"q_seq: expected shape [T, {', '.join(map(str, state.phase.shape))}], got {tuple(q_seq.shape)}")
        phases, omegas, q_hats = [], [], []
        for q in q_seq:
            state = self._step(state, q, dt)
            phases.append(state.phase)
            omegas.append(state.omega)
            q_hats.append(self.estimate(state))
        return OscillatorTrace(torch.stack(phases), torch.stack(omegas), torch.stack(q_hats), state)


class PAFO(AdaptiveOscillator):
    """Phase-synchronised adaptive Fourier-series oscillator (eqs 2-7, sine terms ``j = 2..m``).

    See :class:`AdaptiveOscillator` for the parameters and the module docstring for the choices the
    paper leaves open.
    """

    sine_start = 2


class AFO(AdaptiveOscillator):
    """The original adaptive Fourier-series oscillator of Petric et al. (2011): sine terms ``j = 1..m``.

    Its locked phase offset to the input is not unique (it depends on the initial conditions); kept
    for comparison with :class:`PAFO`.
    """

    sine_start = 1
