"""Feedback-error learning with a gain per period and a memory of the frequencies learned (beyond eq 21).

The paper's rule (eq 21, :class:`~pcmp_torch.learn.FEL`, weighted form) moves every weight
``v_ij`` in proportion to its activation ``psi_i Psi_j / sum psi Psi`` at a rate ``iota`` per *second*.
Two consequences, both measured on the LWR-4 swing (docs: "Skill transfer"):

* the correction per *period* grows with the period, so one ``iota`` learns in few periods at 0.5 Hz and
  in many at 1 Hz;
* a frequency structure with global support (``PTP(freq_basis="poly")``, which can represent the task
  torque at every frequency) is dragged along at the frequencies not being executed: learning 1 Hz after
  0.5 Hz undoes 0.5 Hz (frozen SSE there 3x that without feed-forward).

:class:`MemoryFEL` keeps eq 21's phase part and changes its frequency part. With the P-TP's basis as
the outer product ``p (x) f`` (phase factor ``p = psi / sum psi``, frequency factor ``f``, eq 16), one
sample's update is::

    g = C f / (f^T C f)                                   (frequency direction, f^T g = 1)
    v_dmk <- v_dmk + dt * gain * M * |Omega| / (2 pi) * tau_b,d * p_m * g_k
    C <- C + alpha (C f)(C f)^T,  alpha = (1 - lam)/(lam r) - 1/(lam (lam + r)),  r = f^T C f

* **Gain per period.** Over one period the prediction at a phase moves by about
  ``gain * T |Omega| / (2 pi) * tau_b = gain * tau_b`` for a smooth deficit (the normalised phase kernels
  overlap by ``1/M`` on average), at every frequency. Since the update acts during the period, one period
  at ``gain = 1`` removes about half of a deficit (measured, open loop: 0.46 left at 0.5 and 1 Hz alike).
  Default ``gain = 2``: measured on the LWR-4 swing at 1 Hz (deficit signal), the SSE per period falls
  to 0.3% of no feed-forward after 3 learning periods (gain 1: 3.7%; gain 3: 1%); on the Panda elbow at
  0.25 Hz, 6 periods, 0.01 / 0.00 / 7.7 rad^2 at gains 2 / 3 / 1, with fewer saturated steps at 2.
* **Frequency memory.** ``C`` (``[K, K]``) is the covariance of a recursive least-squares estimator over
  the frequency factor with *directional* forgetting (Kulhavy 1987): it shrinks along the frequency
  directions that have been executed and stays as it is along the others. The update direction ``g``
  therefore changes ``tau_f`` at the current frequency by exactly the rate above (``f^T g = 1``) while
  leaving it (nearly) unchanged at the frequencies learned before (``f_old^T g ~ 0``). With the
  ``"poly"`` structure and three frequencies visited one after another, the P-TP holds all three and
  interpolates and extrapolates between them. ``lam = 1 - |Omega| dt / (2 pi memory)`` per sample:
  information along the current direction is discounted over ``memory`` periods; the directions of the
  other frequencies are discounted only as far as the current one overlaps them. ``C(0) = I``.

**Resolution.** The direction actually used is ``g = (C + rho I) f / (f^T (C + rho I) f)``
(``resolution = rho``; still ``f^T g = 1``). When the frequency drifts slowly (a sweep), the new factor
differs from the learned ones by a small ``delta``, and with ``rho = 0`` the update that changes
``tau_f`` there but not at the learned frequencies grows like ``1/|delta|`` (large opposing weights):
measured on the Panda elbow sweep, the SSE per 5 s rose to 1255 (4x the first window) with 2792
saturated steps at ``rho = 1e-3``, and settled at 0-1 rad^2 from the second sweep on at ``rho = 1e-2``.
Factors closer than ``~sqrt(rho) |f|`` are then updated together, like eq 21. The price is retention
between nearby discrete frequencies: learning 0.5, 0.75, 1 Hz one after another on the LWR-4, the
frozen SSE at 0.5 Hz afterwards was 0.94 / 0.43 of no-FF at ``rho = 1e-2 / 1e-3``, 0.0006 at ``rho = 0``.
Default 0; the elbow experiment uses ``1e-2`` when run with this learner.

**Leakage.** With ``leak = sigma > 0`` the rule learns from ``tau_b - sigma tau_f`` (``tau_f`` the P-TP's
own output at the sample; the sigma-modification of adaptive control, Ioannou and Kokotovic 1984): a
feedback torque that ``tau_f`` cannot remove no longer integrates without bound but settles at
``tau_f = tau_b / sigma``, and a deficit that it can remove is learned to ``1 / (1 + sigma)``. Such a torque
exists in a closed kinematic chain: on the Panda elbow the cuff absorbs joint torques of the form
``J^T lambda`` (2 of the 7 directions at each pose), and the Kp-weighted tracking error there persists.
Measured on the elbow sweep (quick run, resolution 1e-2, deficit): ``|tau_f|`` of the shoulder up to 70 Nm
at ``sigma = 0`` (the paper's learner tracks the sweep with at most 15) with 721 saturated steps in the second
learning sweep; 18.5 Nm and none at ``sigma = 0.05``, but the frozen skill then tracked worse (docs:
"Skill transfer"). The leak also acts on the joints that ``active`` masks (a saturated joint's ``tau_f``
decays instead of holding), not on samples the gate rejects. Default 0.

With the Gaussian kernels of eq 18 the same rule applies to the normalised kernel vector ``f``.

Other choices: the learning gate and the anti-windup mask ``active`` are :class:`FEL`'s; with batched
``tau_b`` the updates are averaged (one shared primitive) and ``C`` sees the samples in order. The fused
step (:mod:`pcmp_torch.fused`) runs the same per-sample update (:meth:`MemoryFEL.increment`) with ``C``
as part of its packed state: one sample per primitive (one run, or the per-run step's runs), ``leak`` 0.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from .._checks import check_positive
from ..torque import PTP
from .fel import FeedbackLearner


class MemoryFEL(FeedbackLearner):
    """Feedback-error learning of a :class:`~pcmp_torch.PTP` with a gain per period and a frequency memory.

    :meth:`step` takes the arguments of :meth:`FEL.step`; ``basis`` must be the factors ``(p, f)``
    (``PCMPOutput.factors``) or ``None`` (then computed from ``phase`` and ``omega``).

    Parameters
    ----------
    ptp : PTP
        The torque primitive trained in place.
    gain : float
        Per-period gain on the feedback torque, > 0 (default 2, see the module docstring).
    memory : float
        Periods over which the frequency information along the current direction is discounted, > 0.
    resolution : float
        rho >= 0 of the update direction (module docstring): how different two frequency factors must be
        to be kept apart; 0 for frequencies visited one after another, ~1e-2 for a continuous sweep.
    gate : float, optional
        Learning gate on ``|tau_b|`` (Nm), as in :class:`~pcmp_torch.learn.FEL`.
    leak : float
        sigma >= 0 of the leakage (module docstring, 'Leakage'): the rule learns from
        ``tau_b - sigma tau_f``; 0 (default) is the plain rule.
    """

    _state_names = ("C", "updates", "gated")

    def __init__(self, ptp: PTP, gain: float = 2.0, memory: float = 20.0, resolution: float = 0.0,
                 gate: float | None = None, leak: float = 0.0) -> None:
        super().__init__(ptp, gate)
        check_positive("gain", gain)
        check_positive("memory", memory)
        check_positive("resolution", resolution, allow_zero=True)
        check_positive("leak", leak, allow_zero=True)
        self.gain, self.memory, self.resolution, self.leak = float(gain), float(memory), float(resolution), float(leak)
        w = ptp.weight.detach()
        self.C = torch.eye(ptp.n_freq, dtype=w.dtype, device=w.device)

    def _config(self) -> dict[str, Any]:
        return {"gain": self.gain, "memory": self.memory, "resolution": self.resolution, "gate": self.gate,
                "leak": self.leak, "shape": tuple(self.ptp.weight.shape)}

    @property
    def rate(self) -> float:
        """The learner's rate parameter: the per-period :attr:`gain` (what the per-run fused step's ``rate``
        argument sets per run, as FEL's iota)."""
        return self.gain

    def _apply(self, omega, tau_b: torch.Tensor, basis, dt: float) -> None:
        if not isinstance(basis, tuple):
            raise ValueError("basis: MemoryFEL needs the basis as its factors (p [..., M], f [..., K]) or None")
        p, f = basis
        w = self.ptp.weight
        d, m, k = w.shape
        omega = torch.as_tensor(omega, dtype=w.dtype, device=w.device).abs().expand(p.shape[:-1]).reshape(-1)
        if bool((self.forgetting(omega, dt) <= 0).any()):
            raise ValueError(f"omega: |Omega| dt / (2 pi memory) must be < 1, got |Omega| = {float(omega.max())}")
        p, f, tb = p.reshape(-1, m), f.reshape(-1, k), tau_b.reshape(-1, d)
        tau_f = self.ptp.evaluate_factors(p, f) if self.leak else None
        b = tb.shape[0]
        for i in range(b):  # C sees the samples in order; the weight change is their average
            inc, self.C = self.increment(tb[i] / b, (p[i], f[i]), dt, self.C, omega[i],
                                         tau_f=None if tau_f is None else tau_f[i] / b)
            w.add_(inc)

    def forgetting(self, omega: torch.Tensor, dt: float) -> torch.Tensor:
        """The directional forgetting factor ``lam = 1 - |Omega| dt / (2 pi memory)`` of one sample."""
        return 1.0 - omega.abs() * (dt / (2 * math.pi * self.memory))

    def increment(
        self, tau_b: torch.Tensor, basis: tuple[torch.Tensor, torch.Tensor], dt: float, C: torch.Tensor,
        omega: torch.Tensor, rate: float | torch.Tensor | None = None, tau_f: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One sample's update (no checks): the weight change ``[n_dof, M, K]`` and the covariance after it.

        ``tau_b [n_dof]`` the learning signal, ``basis = (p [M], f [K])`` the factors at the sample,
        ``C [K, K]`` the covariance before it, ``omega`` the sample's Omega (0-dim), ``rate`` the gain for
        this update instead of :attr:`gain` (the per-run fused step's per-run value), ``tau_f [n_dof]`` the
        P-TP's output at the sample (needed with ``leak``). The formulas are the module docstring's;
        ``lam`` is clamped at 1/2 (reached at ``|Omega| = pi memory / dt``, 6e4 rad/s at the defaults, where
        :meth:`step` raises), so the fused step, which cannot raise, stays finite. :meth:`step` and the fused
        step (:mod:`pcmp_torch.fused`) both apply this."""
        p, f = basis
        d, m, k = self.ptp.weight.shape
        om = omega.abs()
        g, C = direction_update(C, f, self.forgetting(om, dt).clamp(min=0.5), self.resolution)
        tb = tau_b if not self.leak else tau_b - self.leak * tau_f
        scale = (dt * (self.gain if rate is None else rate) * m / (2 * math.pi)) * om
        # the outer product (scale tau_b) (x) p (x) g, in the weights' layout [n_dof, M, K]
        return (scale * tb).reshape(d, 1, 1) * (p.reshape(m, 1) * g.reshape(1, k)), C


def direction_update(
    C: torch.Tensor, f: torch.Tensor, lam: torch.Tensor | float, resolution: float = 0.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """The update direction ``g = (C + rho I) f / (f^T (C + rho I) f)`` (``rho = resolution``) and the
    covariance after one directional-forgetting RLS step at ``f`` (formulas in the module docstring;
    symmetrised)."""
    Cf = C @ f
    r = (f @ Cf).clamp(min=torch.finfo(C.dtype).tiny)
    alpha = (1.0 - lam) / (lam * r) - 1.0 / (lam * (lam + r))
    g = Cf + resolution * f
    g = g / (f @ g)
    C = C + alpha * torch.outer(Cf, Cf)
    return g, 0.5 * (C + C.T)
