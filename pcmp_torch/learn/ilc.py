"""Iterative learning control (ILC) of a phase-indexed feed-forward torque: the baseline a control engineer
would pick for a repeated motion (beyond the paper; the comparison of docs/learning.md).

A period is one trial. After trial ``j`` the feed-forward table is updated from the feedback torque the
trial needed, advanced in phase, and low-passed without phase shift (P-type ILC on the feedback torque with a
phase lead and a zero-phase Q filter; Bristow, Tharayil and Alleyne 2006, "A survey of iterative learning
control", IEEE Control Systems 26(3); Longman 2000, "Iterative learning control and repetitive control for
engineering practice", Int. J. Control 73(10))::

    v_{j+1}(phi_m) = Q[ v_j(phi_m) + gain * tau_b,j(phi_m + 2 pi lead / T) ]

* The table ``v`` is a :class:`~pcmp_torch.PTP` with one frequency term (``freq_basis="poly"``, ``n_freq=1``):
  ``tau_f(phi) = sum_m p_m(phi) v_m``, the normalised phase kernels of eq 16 at the centres ``phi_m``. It is
  indexed by phase only, as a classical ILC is indexed by the time within its fixed period: executed at
  another frequency it replays the same torque profile (it knows no ``Omega``).
* ``tau_b,j(phi)`` is the trial's feedback torque (eq 20) at phase ``phi``, linearly interpolated (circularly)
  in the trial's logged samples; ``lead`` (s) compensates the closed loop's lag.
* ``Q`` is applied over the table's phase samples as a circular filter in the frequency domain with the
  magnitude of a forward-backward Butterworth filter, ``|H(f)| = 1 / (1 + (f / cutoff_hz)^(2 order))``, ``f =
  k / T`` for the table's ``k``-th harmonic: zero phase, and periodic (no edge effects at the period's ends).
  It bounds what is learned to the harmonics below the cut-off, which keeps the learning stable where the
  loop's phase lag beyond the lead exceeds 90 degrees.

The update runs between trials (:meth:`ILC.update`), not in the control step.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .._checks import check_count, check_positive
from ..torque import PTP


class ILC:
    """Iterative learning control of a one-frequency-term :class:`~pcmp_torch.PTP` (module docstring).

    Parameters
    ----------
    ptp : PTP
        The feed-forward table, ``freq_basis="poly"`` with ``n_freq == 1``; trained in place.
    gain : float
        The learning gain on the feedback torque, > 0 (1: the whole of a trial's feedback torque moves into
        the table, before Q). Default 1.
    lead : float
        The phase lead, s (the table at ``phi`` learns from the feedback torque ``lead`` later), >= 0.
        Default 0.05.
    cutoff_hz : float
        Q's cut-off, Hz, > 0. Default 8.
    order : int
        Q's Butterworth order, >= 1. Default 2.

    Notes
    -----
    The defaults were tuned on the LWR-4 swing at 1 Hz (Kp = 50, 100 phase kernels; 12 trials from an empty
    table, SSE of trial 12 / trial 1): gain 1, lead 0.05 s, cut-off 8 Hz: 1.3e-4; lead 0.02 s: 9.6e-4 at
    cut-off 4 Hz; no lead: 6.5e-3; lead 0.08 s: 3.4e-4 (faster for 5 trials, then a floor); gain 0.5: 6.3e-3.
    """

    def __init__(self, ptp: PTP, gain: float = 1.0, lead: float = 0.05, cutoff_hz: float = 8.0, order: int = 2) -> None:
        if not isinstance(ptp, PTP):
            raise TypeError(f"ptp: expected a PTP, got {type(ptp).__name__}")
        if ptp.freq_basis != "poly" or ptp.n_freq != 1:
            raise ValueError(f"ptp: ILC learns a phase-indexed table, a PTP with freq_basis='poly' and n_freq=1; got "
                             f"{ptp.freq_basis!r} with n_freq={ptp.n_freq}")
        check_positive("gain", gain)
        check_positive("lead", lead, allow_zero=True)
        check_positive("cutoff_hz", cutoff_hz)
        self.ptp, self.gain, self.lead, self.cutoff_hz = ptp, float(gain), float(lead), float(cutoff_hz)
        self.order = check_count("order", order, 1)
        self.trials = 0

    def q_filter(self, table: np.ndarray, period_s: float) -> np.ndarray:
        """``Q`` of the module docstring over a ``[M, ...]`` table sampled at ``M`` equidistant phases of one
        period of ``period_s`` seconds."""
        m = table.shape[0]
        k = np.fft.rfftfreq(m, d=1.0 / m)  # harmonic numbers 0 .. M/2
        gain = 1.0 / (1.0 + (k / (period_s * self.cutoff_hz)) ** (2 * self.order))
        spectrum = np.fft.rfft(table, axis=0)
        return np.fft.irfft(spectrum * gain.reshape(-1, *([1] * (table.ndim - 1))), n=m, axis=0)

    @torch.no_grad()
    def update(self, phase: torch.Tensor, tau_b: torch.Tensor, period_s: float) -> None:
        """One trial's update from its logged phases ``phase [T]`` (rad, wrapped) and feedback torques
        ``tau_b [T, n_dof]``; ``period_s``: the trial's period, s."""
        check_positive("period_s", period_s)
        ph = torch.as_tensor(phase, dtype=torch.float64).reshape(-1).numpy() % (2 * math.pi)
        tb = torch.as_tensor(tau_b, dtype=torch.float64).numpy()
        if tb.ndim != 2 or tb.shape != (ph.shape[0], self.ptp.n_dof) or ph.shape[0] < 2:
            raise ValueError(f"tau_b: expected shape [T, {self.ptp.n_dof}] with T >= 2 matching phase [T], got "
                             f"{tuple(tb.shape)} and {tuple(ph.shape)}")
        if not (np.isfinite(ph).all() and np.isfinite(tb).all()):
            raise ValueError("phase/tau_b: contain NaN or infinite values")
        order = np.argsort(ph)
        ph, tb = ph[order], tb[order]
        centres = self.ptp.phase_centres.detach().to("cpu", torch.float64).numpy()
        at = (centres + 2 * math.pi * self.lead / period_s) % (2 * math.pi)
        signal = np.stack([np.interp(at, ph, tb[:, d], period=2 * math.pi) for d in range(tb.shape[1])], 1)  # [M, n]
        w = self.ptp.weight  # [n, M, 1]
        table = w[:, :, 0].detach().to("cpu", torch.float64).numpy().T  # [M, n]
        new = self.q_filter(table + self.gain * signal, period_s)
        w.copy_(torch.from_numpy(new.T.copy()).to(w)[:, :, None])
        self.trials += 1
