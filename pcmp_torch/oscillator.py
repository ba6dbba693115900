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
  amplitude of a cosine with the input's running RMS::

      r_dot = (q^2 - r) / scale_time,     s = sqrt(2 r)    (explicit Euler; s(0) = input_scale)

  and clips the normalised input ``q / s`` to ``[-clip, clip]`` (``clip = 5``), so that an input that
  appears after a long silence (``s`` small) cannot blow the coefficients up. The filter leaves a
  ripple at twice the input frequency of relative size ``~ 1 / (4 omega scale_time)`` on ``s``
  (0.4% at 1 Hz with the default 5 s), which is why the experiments of section 4 (unit-amplitude
  inputs) use ``normalize=False``: it keeps ``s = input_scale`` fixed, and with ``input_scale=1`` that
  is the paper-faithful system. Measured lock rates: :mod:`pcmp_torch.experiments.lock`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import nn

from ._checks import as_tensor, check_count, check_dt, check_finite, check_positive
from ._config import Configurable
from .kernels import TWO_PI, wrap_phase

PAPER_OSCILLATOR = {"order": 4, "kappa": 20.0, "eta": 2.0, "normalize": False}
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
    """

    phase: torch.Tensor
    omega: torch.Tensor
    a: torch.Tensor
    b: torch.Tensor
    scale: torch.Tensor | None = None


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
        Coupling strength kappa (eqs 2-3), > 0.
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
        Time constant of the scale adaptation, seconds, > 0.
    """

    def __init__(
        self,
        order: int = 4,
        kappa: float = 20.0,
        eta: float = 2.0,
        *,
        omega_min: float | None = 0.4 * math.pi,
        normalize: bool = True,
        input_scale: float = 1.0,
        scale_time: float = 5.0,
    ) -> None:
        super().__init__()
        sine_start = self.sine_start
        check_count("order", order, minimum=sine_start)
        check_positive("kappa", kappa)
        check_positive("eta", eta)
        check_positive("input_scale", input_scale)
        check_positive("scale_time", scale_time)
        if not isinstance(normalize, bool):
            raise TypeError(f"normalize: expected a bool, got {type(normalize).__name__}")
        if omega_min is not None and not math.isfinite(omega_min):
            raise ValueError(f"omega_min: must be finite or None, got {omega_min}")
        self.order = order
        self.kappa = float(kappa)
        self.eta = float(eta)
        self.omega_min = None if omega_min is None else float(omega_min)
        self.normalize = normalize
        self.input_scale = float(input_scale)
        self.scale_time = float(scale_time)
        self.register_buffer("cos_index", torch.arange(0, order + 1, dtype=torch.get_default_dtype()))
        self.register_buffer("sin_index", torch.arange(sine_start, order + 1, dtype=torch.get_default_dtype()))

    sine_start: int = 2

    def config(self) -> dict:
        """Constructor arguments; saved in the ``state_dict`` and checked on load."""
        return {"order": self.order, "kappa": self.kappa, "eta": self.eta, "omega_min": self.omega_min,
                "normalize": self.normalize, "input_scale": self.input_scale, "scale_time": self.scale_time}

    def extra_repr(self) -> str:
        return (
            f"order={self.order}, kappa={self.kappa}, eta={self.eta}, omega_min={self.omega_min}, "
            f"normalize={self.normalize}, input_scale={self.input_scale}, scale_time={self.scale_time}"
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
        scale starts at ``input_scale``.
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
        return OscillatorState(ph, om, av, bv, torch.full_like(ph, self.input_scale))

    def estimate(self, state: OscillatorState) -> torch.Tensor:
        """``q_hat`` of eq 5 (in input units), shape ``[...]``."""
        return self._q_hat(state)[0] * self._scale(state)

    def _scale(self, state: OscillatorState) -> torch.Tensor | float:
        return self.input_scale if state.scale is None else state.scale

    def _q_hat(self, state: OscillatorState) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        ph = state.phase.unsqueeze(-1)
        cos_t = torch.cos(self.cos_index * ph)
        sin_t = torch.sin(self.sin_index * ph)
        q_hat = (state.a * cos_t).sum(-1) + (state.b * sin_t).sum(-1)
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
        coupling = self.kappa * eps * torch.sin(state.phase)
        phase = wrap_phase(state.phase + dt * (state.omega - coupling))
        omega = state.omega - dt * coupling
        if self.omega_min is not None:
            omega = omega.clamp(min=self.omega_min)
        e = (self.eta * dt) * eps.unsqueeze(-1)
        a, b = state.a + e * cos_t, state.b + e * sin_t
        return OscillatorState(phase, omega, a, b, self._next_scale(scale, q, dt) if self.normalize else state.scale)

    def _next_scale(self, scale: torch.Tensor | float, q: torch.Tensor, dt: float) -> torch.Tensor:
        r = 0.5 * scale * scale
        r = r + (dt / self.scale_time) * (q * q - r)
        return torch.sqrt(2.0 * r).clamp(min=_MIN_SCALE * self.input_scale)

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
