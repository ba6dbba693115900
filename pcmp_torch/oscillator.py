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
* Integration: explicit Euler on all of (2)-(7) from the same old state, ``dt`` as given.
* ``Omega(0)`` is an argument of :meth:`initial_state` (default ``2 pi`` rad/s, i.e. 1 Hz).
* The paper's "mu = 2" is ``eta`` (docs/design.md, section 'Learning rate mu').
* Negative-frequency guard ``omega_min``: eqs 2-7 are invariant under ``(phi, Omega, B) -> (-phi, -Omega,
  -B)``, so a run can lock onto ``-omega`` and a P-CMP driven by it would replay backwards. With
  ``omega_min`` set, ``Omega`` is clamped from below after each step. Default ``0.2 Hz = 0.4 pi rad/s``
  (it fixed every case tried; docs/design.md, section 'Negative frequency guard'). ``omega_min=None``
  gives the paper-faithful system. Measured (P-AFO, kappa 20, eta 2, m 4, Euler dt 1-2 ms, 1 Hz cosine
  input, random phase, Omega(0) in [pi, 3 pi], coefficients uniform in [-1, 1]): paper-faithful, 11 of 60
  runs (and 34 of 200 on a second grid, 17%) locked onto -omega; with the default guard none of them did,
  and all 200 runs locked onto +omega with phase-offset spread 1e-5 rad after 120 s (runs that sat on the
  bound for a while take up to ~90 s to converge). See tests/test_oscillator.py.
* Amplitude: only ``kappa * amplitude`` and ``A(0)/amplitude`` matter (exact scaling invariance): with
  kappa 20 an input of amplitude 0.1 does not lock within 100 s and one of amplitude 10 ripples
  (docs/design.md, section 'Input normalisation'). The input therefore enters (4) as ``q / s`` and
  ``q_hat`` is reported as ``s q_hat``.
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
  ``~ 1 / (k omega scale_time)^2``. Measured on a knee-flexion leader at 0.7 Hz, 5 s: one stage 8 %
  peak-to-peak ripple on ``s``, two stages 0.35 % (``tests/test_oscillator.py``). On the phase-offset
  protocol of ``benchmarks/phase_offset.py`` (knee leaders at 0.7-1.3 Hz, 6 per frequency, random gain,
  offset and start, 60 s), with kappa 8 in both cases, the offset spread within one frequency at
  0.8-1.3 Hz dropped from 0.008-0.024 rad (one stage) to 0.0008-0.0012 rad (two stages); with the
  default kappa 6 it is 0.0007-0.0021 rad at every frequency and 0.0051 rad over all 42 runs
  (``docs/phase_offset.json``). The cost is a slower settling of ``s`` (mean delay ``2 scale_time``
  instead of ``scale_time``). The
  experiments of section 4 (unit-amplitude inputs) use ``normalize=False``: it keeps
  ``s = input_scale`` fixed, and with ``input_scale=1`` that is the paper-faithful system. Measured
  lock rates: :mod:`pcmp_torch.experiments.lock`.

Deviation from eqs 2-7: the harmonic-lock detector (``subharmonic=True``, default)
----------------------------------------------------------------------------------
Eqs 2-3 can lock onto any component of ``q``: at ``Omega = 2 omega`` the series represents the input's
even harmonics, the coupling ``eps sin(phi)`` cannot see the odd ones (they average out against every
function of ``phi``), and that harmonic lock is as stable as the fundamental one. Where the second
harmonic dominates the fundamental (knee flexion in gait comes close) most starts end there. No
coupling that is a function of ``phi`` alone can remove that fixed point, so the oscillator watches its
residual at *half* its frequency: a half-rate phase ``psi`` (``psi_dot = phi_dot / 2``, wrapped) and
two cascaded first-order low-pass filters (time constant ``detect_time`` each, explicit Euler)::

    c_1_dot = (eps cos(psi) - c_1) / detect_time,   c_dot = (c_1 - c) / detect_time   (d: sin(psi))

and the residual's power ``p`` (``p_dot = (eps^2 - p) / detect_time``). If ``|A_1| > detect_min`` (the
oscillator has locked onto *something*), the half-rate amplitude ``r = 2 sqrt(c^2 + d^2)`` exceeds
``detect_ratio |A_1|`` and ``detect_min``, and its power ``r^2 / 2`` is at least half of ``p`` (the
residual *is* that component, not a mixture leaking through the filters), the input has a steady
component at ``Omega / 2``: the oscillator was locked onto its second harmonic, and the
state is replaced, in one step, by the one at ``Omega / 2`` that reproduces the same ``q_hat`` plus the
detected component as its fundamental cosine (``_halve``). That lands on the
P-AFO's own lock (phase offset 0 to the fundamental cosine, ``A_1 > 0``), so the unique phase is kept;
eqs 2-7 are unchanged between such events. At the fundamental lock the residual has no component at
``omega / 2`` (no input has one) and the detector stays silent.

The opposite mistake, a lock at ``Omega = omega / 2`` (the series' harmonics 2 and 4 represent the
input's 1st and 2nd, its odd ones vanish), is also a fixed point of eqs 2-7 and with a weak coupling
it is reached from some starts (kappa 6 without this rule: 4 of 30 knee-profile runs of the lock grid
ended at ``omega / 2``). The detector therefore also *doubles*: where the odd harmonics' power
``sum_{i odd} (A_i^2 + B_i^2)`` is below ``detect_odd^2`` times the even ones' (``i >= 2``) minus
``(detect_odd detect_min)^2`` (so the even amplitude exceeds ``detect_min``), and the series explains
the input (``p < detect_ratio^2`` times the series' power ``sum_{i >= 1} (A_i^2 + B_i^2)``; without this
condition it fired during acquisition, on coefficients still decaying from their random start), the
state is replaced by the one at ``2 Omega`` with the same ``q_hat`` (``_double``): old harmonic ``2 k``
becomes harmonic ``k``, and the new phase ``2 phi - atan2(B_2, A_2)`` puts the old second harmonic on
the fundamental cosine, again the P-AFO's own lock. At the fundamental lock of any input with a
fundamental ``a_1`` the odd power is at least ``a_1^2`` (0.16 of the 2nd harmonic's for the hardest
input of the lock grid, 2nd/1st ratio 2.5, against ``detect_odd^2 = 0.01``), so the rule stays silent.

The detector needs the fundamental lock to be stable, and with eqs 2-3 it is not when the second
harmonic dominates and kappa is large: the coupling's ripple (``kappa eps sin(phi)`` carries the
harmonics of ``eps`` at ``kappa`` times their amplitude, against an averaged restoring rate of only
``kappa a_1 / 2``) drives the phase off. Measured (normalised input ``0.4 cos x + cos(2 x + 0.5)``,
1 % noise, started exactly on the fundamental lock): kappa 4 and 8 hold it for 40 s, kappa 12 drifts
to 0.96-0.97 omega, kappa 20 ends at 2.05 omega. The same instability appears at low stride
frequencies on knee-flexion leaders whose normalised amplitude is large (small mean): with kappa 8,
1 of 3 starts at 0.7 Hz kept wandering between 0.61 and 0.79 Hz after 60 s (kappa 7: 1 of 6; kappa 6:
none of 6, ``benchmarks/phase_offset.py``). The default is therefore ``kappa = 6`` (normalised units:
the input's amplitude is ~1); the doubling rule above covers the ``omega / 2`` locks that the weaker
coupling lets through. Measured with the defaults: ``benchmarks/lock_rates.py``, ``docs/lock_rates.json``
(module :mod:`pcmp_torch.experiments.lock`) and ``docs/phase_offset.json``. The coupling
``sin(phi) - d q_hat / d phi`` (eq 2 plus the gradient of the reconstruction error, so that every
harmonic of the series pulls the phase) was tried first and rejected: it holds the fundamental lock
but also makes the series' own subharmonic locks (``Omega = omega / k`` reconstructs the input too)
attracting, and random starts ended at 0.2-0.5 omega; by linearisation it would also stabilise the
P-AFO's wrong-sign lock (``A_1 < 0``, offset pi) once ``sum_{i>=2} i^2 a_i^2 > a_1``, losing the
unique phase. A coupling proportional to ``Omega`` (kappa at 1 Hz, weaker below) was tried for the
low-frequency instability and rejected: 23 % of the knee-profile lock runs ended at 1/2 or 1/3 of the
input's frequency.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import nn

from ._checks import as_tensor, check_count, check_dt, check_finite, check_positive, is_traced
from ._config import Configurable
from .kernels import TWO_PI, wrap_phase

PAPER_OSCILLATOR = {"order": 4, "kappa": 20.0, "eta": 2.0, "normalize": False, "subharmonic": False}
"""Section 4's settings (m 4, kappa 20, eta 2, unit-amplitude inputs, no normalisation): ``PAFO(**PAPER_OSCILLATOR)``."""

_CLIP = 5.0  # bound on the normalised input |q / s| (normalize=True)
_MIN_SCALE = 1e-9  # floor of s relative to input_scale: no 0/0 after a silent input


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
        of the residual's components at it and the residual's filtered power (module docstring);
        ``None`` with the detector off, or a fresh detector.
    level : Tensor ``[...]`` or None
        First stage ``r_1`` of the input's mean square behind ``scale`` (module docstring); ``None``
        means ``scale^2 / 2`` (the filter at rest).
    """

    phase: torch.Tensor
    omega: torch.Tensor
    a: torch.Tensor
    b: torch.Tensor
    scale: torch.Tensor | None = None
    sub: torch.Tensor | None = None
    level: torch.Tensor | None = None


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
        Coupling strength kappa (eqs 2-3), > 0. Default 6, the paper's experiments use 20
        (``PAPER_OSCILLATOR``); see the module docstring.
    eta : float
        Learning rate eta of the Fourier coefficients (eqs 6-7), > 0 (the paper's "mu").
    omega_min : float or None
        Lower bound on Omega in rad/s (negative-frequency guard, see module docstring); ``None``
        disables it (paper-faithful).
    normalize : bool
        Adapt the input scale ``s`` (module docstring); ``False`` keeps ``s = input_scale``.
    input_scale : float
        ``s`` (fixed, ``normalize=False``) or its initial value (``normalize=True``), > 0.
    scale_time : float
        Time constant of each of the two stages of the scale adaptation, seconds, > 0.
    subharmonic : bool
        Run the harmonic-lock detector (module docstring): when the residual holds a steady component
        at half the oscillator's frequency, the oscillator was locked onto a harmonic and is moved
        to half the frequency; when the series' odd harmonics vanish, it was locked at half the
        input's frequency and is moved to twice the frequency. ``False`` is paper-faithful.
    detect_time : float
        Time constant of the detector's low-pass filters, seconds, > 0.
    detect_ratio : float
        The detector fires when the half-rate amplitude exceeds ``detect_ratio |A_1|`` ...
    detect_min : float
        ... and ``detect_min``, and ``|A_1| > detect_min`` (units of the normalised input ``q / s``),
        > 0 (module docstring has the full rule).
    detect_odd : float
        The detector doubles the frequency when the odd harmonics' amplitude is below ``detect_odd``
        times the even ones' (and the series explains the input), > 0.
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
        for name, flag in (("normalize", normalize), ("subharmonic", subharmonic)):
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
        self.register_buffer("cos_index", torch.arange(0, order + 1, dtype=torch.get_default_dtype()))
        self.register_buffer("sin_index", torch.arange(sine_start, order + 1, dtype=torch.get_default_dtype()))
        self.register_buffer("quarter_turn", torch.tensor([0.0, 0.5 * math.pi]), persistent=False)
        # doubling test sum_odd c^2 - detect_odd^2 sum_even c^2 (harmonics >= 1) as a weighted sum of squares
        odd_w = [(1.0 if i % 2 else -detect_odd**2) if i else 0.0 for i in range(order + 1)]
        self.register_buffer("odd_weight_a", torch.tensor(odd_w), persistent=False)
        self.register_buffer("odd_weight_b", torch.tensor(odd_w[sine_start:]), persistent=False)
        self.register_buffer("power_weight_a", (torch.arange(order + 1) > 0).to(torch.get_default_dtype()), persistent=False)

    sine_start: int = 2

    def config(self) -> dict:
        """Constructor arguments; saved in the ``state_dict`` and checked on load."""
        return {"order": self.order, "kappa": self.kappa, "eta": self.eta, "omega_min": self.omega_min,
                "normalize": self.normalize, "input_scale": self.input_scale, "scale_time": self.scale_time,
                "subharmonic": self.subharmonic, "detect_time": self.detect_time, "detect_ratio": self.detect_ratio,
                "detect_min": self.detect_min, "detect_odd": self.detect_odd}

    def extra_repr(self) -> str:
        return (
            f"order={self.order}, kappa={self.kappa}, eta={self.eta}, omega_min={self.omega_min}, "
            f"normalize={self.normalize}, input_scale={self.input_scale}, scale_time={self.scale_time}, "
            f"subharmonic={self.subharmonic}, detect_time={self.detect_time}, detect_ratio={self.detect_ratio}, "
            f"detect_min={self.detect_min}, detect_odd={self.detect_odd}"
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
        detector (if on) at ``psi = phi / 2``, ``c = d = p = 0``.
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
        return OscillatorState(ph, om, av, bv, scale, self._fresh_sub(ph), 0.5 * scale * scale)

    def _fresh_sub(self, phase: torch.Tensor) -> torch.Tensor | None:
        if not self.subharmonic:
            return None
        zero = torch.zeros_like(phase)
        return torch.stack([0.5 * phase, zero, zero, zero, zero, zero], -1)

    def estimate(self, state: OscillatorState) -> torch.Tensor:
        """``q_hat`` of eq 5 (in input units), shape ``[...]``."""
        return self._q_hat(state)[0] * self._scale(state)

    def _scale(self, state: OscillatorState) -> torch.Tensor | float:
        return self.input_scale if state.scale is None else state.scale

    def _q_hat(self, state: OscillatorState) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        ph = state.phase.unsqueeze(-1)
        cos_t = torch.cos(self.cos_index * ph)
        sin_t = torch.sin(self.sin_index * ph)
        q_hat = torch.linalg.vecdot(state.a, cos_t) + torch.linalg.vecdot(state.b, sin_t)
        return q_hat, cos_t, sin_t

    def step(self, state: OscillatorState, q: torch.Tensor | float, dt: float) -> OscillatorState:
        """One explicit-Euler step of eqs 2-7.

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

    def _step(self, state: OscillatorState, q: torch.Tensor, dt: float) -> OscillatorState:
        q_hat, cos_t, sin_t = self._q_hat(state)
        scale = self._scale(state)
        q_n = q / scale
        if self.normalize:
            q_n = q_n.clamp(-_CLIP, _CLIP)
        eps = q_n - q_hat
        sin_eps = torch.sin(state.phase) * eps  # the coupling of eqs 2-3 is kappa * sin_eps
        dphase = torch.add(state.omega, sin_eps, alpha=-self.kappa) * dt
        phase = wrap_phase(state.phase + dphase)
        omega = torch.add(state.omega, sin_eps, alpha=-self.kappa * dt)
        if self.omega_min is not None:
            omega = omega.clamp(min=self.omega_min)
        e = eps.unsqueeze(-1)
        a = torch.addcmul(state.a, e, cos_t, value=self.eta * dt)
        b = torch.addcmul(state.b, e, sin_t, value=self.eta * dt)
        if self.normalize:
            level, scale = self._next_scale(scale, state.level, q, dt)
        else:
            level, scale = state.level, state.scale
        new = OscillatorState(phase, omega, a, b, scale, None, level)
        return self._detect(state, new, eps, dphase, dt) if self.subharmonic else new

    def _detect(self, old: OscillatorState, new: OscillatorState, eps: torch.Tensor, dphase: torch.Tensor,
                dt: float) -> OscillatorState:
        """Harmonic-lock detector (module docstring): filter the residual ``eps`` at the half-rate phase
        ``psi`` and, where its amplitude passes the thresholds, replace the state by :meth:`_halve`'s;
        where the odd harmonics vanish (and not halving), by :meth:`_double`'s."""
        sub = old.sub if old.sub is not None else self._fresh_sub(old.phase)
        psi, z1, z, p = sub[..., 0], sub[..., 1:3], sub[..., 3:5], sub[..., 5]
        w = dt / self.detect_time
        # (cos psi, sin psi) as cos(psi - (0, pi / 2)): one op
        z1 = torch.lerp(z1, eps.unsqueeze(-1) * torch.cos(psi.unsqueeze(-1) - self.quarter_turn), w)  # (c_1, d_1)
        z = torch.lerp(z, z1, w)  # (c, d)
        p = torch.lerp(p, eps * eps, w)
        psi = wrap_phase(psi + 0.5 * dphase)
        amp2 = 4.0 * torch.linalg.vecdot(z, z)
        a1 = new.a[..., 1].abs()
        # power amp2 / 2 at least half of p: amp2 >= p
        bound = torch.maximum((self.detect_ratio * a1).clamp(min=self.detect_min) ** 2, p)
        fire = (amp2 > bound) & (a1 > self.detect_min)
        # locked at half the frequency: odd harmonics below detect_odd times the even ones (and the even
        # amplitude above detect_min, implied by the margin), and the series explains the input (residual
        # power p below detect_ratio^2 times the series' power)
        aa, bb = new.a * new.a, new.b * new.b
        odd = torch.linalg.vecdot(aa, self.odd_weight_a) + torch.linalg.vecdot(bb, self.odd_weight_b)
        power = torch.linalg.vecdot(aa, self.power_weight_a) + bb.sum(-1)
        dbl = (odd < -(self.detect_odd * self.detect_min) ** 2) & (p < self.detect_ratio**2 * power)
        kept = new._replace(sub=torch.cat([psi.unsqueeze(-1), z1, z, p.unsqueeze(-1)], -1))
        if not is_traced(fire) and not bool((fire | dbl).any()):
            return kept  # eager fast path: the halving and doubling below would select nothing
        moves = [(fire, self._halve(new, psi, z[..., 0], z[..., 1], torch.sqrt(amp2)))]
        if self.order >= 2:  # order 1 has no even harmonic to double from
            moves.append((dbl & ~fire, self._double(new)))
        out = kept
        for sel, moved in moves:
            f = sel.unsqueeze(-1)
            out = OscillatorState(
                torch.where(sel, moved.phase, out.phase), torch.where(sel, moved.omega, out.omega),
                torch.where(f, moved.a, out.a), torch.where(f, moved.b, out.b), out.scale, torch.where(f, moved.sub, out.sub),
                out.level,
            )
        return out

    def _full_b(self, b: torch.Tensor) -> torch.Tensor:
        """``B_0 .. B_m`` (zeros below ``sine_start``)."""
        return torch.nn.functional.pad(b, (self.sine_start, 0))

    @staticmethod
    def _rotate(a: torch.Tensor, b: torch.Tensor, angle: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(A', B')`` with ``A cos(x + angle) + B sin(x + angle) = A' cos(x) + B' sin(x)``."""
        ca, sa = torch.cos(angle), torch.sin(angle)
        return a * ca + b * sa, b * ca - a * sa

    def _double(self, state: OscillatorState) -> OscillatorState:
        """The state at twice the frequency with the same ``q_hat``, for an oscillator locked at half the
        input's frequency (its odd harmonics vanish): old harmonic ``2 k`` becomes harmonic ``k`` and the
        new phase ``2 phi - beta``, ``beta = atan2(B_2, A_2)``, puts the old second harmonic on the
        fundamental *cosine* (the P-AFO's own lock); harmonics above ``m / 2`` start at 0."""
        m, n_half = self.order, self.order // 2
        b_full = self._full_b(state.b)
        beta = torch.atan2(b_full[..., 2], state.a[..., 2])
        phase = wrap_phase(2.0 * state.phase - beta)
        k = self.cos_index[1 : n_half + 1]
        a_k, b_k = self._rotate(state.a[..., 2 : 2 * n_half + 1 : 2], b_full[..., 2 : 2 * n_half + 1 : 2], k * beta.unsqueeze(-1))
        pad = (0, m - n_half)
        a_new = torch.cat([state.a[..., :1], torch.nn.functional.pad(a_k, pad)], -1)
        b_new = torch.cat([torch.zeros_like(state.a[..., :1]), torch.nn.functional.pad(b_k, pad)], -1)[..., self.sine_start :]
        return OscillatorState(phase, 2.0 * state.omega, a_new, b_new, state.scale, self._fresh_sub(phase), state.level)

    def _halve(self, state: OscillatorState, psi: torch.Tensor, c: torch.Tensor, d: torch.Tensor,
               amp: torch.Tensor) -> OscillatorState:
        """The state at half the frequency that reproduces the same ``q_hat`` plus the detected half-rate
        component ``amp cos(psi - alpha)``, ``alpha = atan2(d, c)``, as its fundamental *cosine*: new phase
        ``psi - alpha``, ``Omega / 2``, ``A_1 = amp``; old harmonic ``i`` becomes harmonic ``2 i``
        (rotated by ``2 i alpha``); harmonics above ``m`` are dropped, the other odd ones start at 0."""
        alpha = torch.atan2(d, c)
        phase = wrap_phase(psi - alpha)
        m, s = self.order, self.sine_start
        n_even = m // 2
        zeros = torch.zeros_like(state.a[..., :1])
        b_full = self._full_b(state.b)
        i = self.cos_index[1 : n_even + 1]
        a_even, b_even = self._rotate(state.a[..., 1 : n_even + 1], b_full[..., 1 : n_even + 1], 2.0 * i * alpha.unsqueeze(-1))
        z = zeros.expand_as(a_even)
        tail = m - 1  # harmonics 2 .. m, as (even, odd) pairs
        a_new = torch.cat([state.a[..., :1], amp.unsqueeze(-1), torch.stack([a_even, z], -1).flatten(-2)[..., :tail]], -1)
        b_new = torch.cat([zeros, zeros, torch.stack([b_even, z], -1).flatten(-2)[..., :tail]], -1)[..., s:]
        return OscillatorState(phase, 0.5 * state.omega, a_new, b_new, state.scale, self._fresh_sub(phase), state.level)

    def _next_scale(self, scale: torch.Tensor | float, level: torch.Tensor | None, q: torch.Tensor,
                    dt: float) -> tuple[torch.Tensor, torch.Tensor]:
        """One Euler step of the two-stage mean-square filter: the new ``(r_1, s)``."""
        if not isinstance(scale, torch.Tensor):
            scale = torch.full_like(q, scale)
        if level is None:
            level = 0.5 * scale * scale
        w = dt / self.scale_time
        # s_new^2 = 2 r_new = (1 - w) s^2 + 2 w r_1 (r = s^2 / 2 is the second stage)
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
