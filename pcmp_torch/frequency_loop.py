"""The oscillator's frequency-locked loop (``fll_gain > 0``): a deviation from eqs 2-3.

Eqs 2-3 are a phase-locked loop: ``Omega`` learns only through the phase error that the coupling
``kappa eps sin(phi)`` sees. After a change of the input's pace the phase slips by whole cycles before
``Omega`` has moved far, and each slip averages the coupling out: with the per-period rates
(``kappa = 4``) a step of the pace by 0.67x or 1.5x takes 10-40 periods to re-lock (docs/leader.md, "Changes of
pace"). Receivers that must acquire a carrier of unknown frequency add a frequency-locked loop (FLL): a
frequency discriminator that measures the *rate* at which the input's phase runs away from the oscillator's,
which has no cycle slips, and feeds it to ``Omega`` directly. Here:

* the fundamental channel ``x = eps + A_1 cos(phi)`` (the input less every harmonic but the first that the
  series of eq 5 represents; ``eps`` of eq 4, normalised units) is demodulated at the oscillator's phase and
  low-passed by two cascaded first-order filters of time constant ``fll_time`` each (explicit Euler)::

      z_1_dot = (x (cos phi, sin phi) - z_1) / fll_time,   z_dot = (z_1 - z) / fll_time

  For an input ``a cos(phi + theta)`` the filtered phasor is ``z ~ (a / 2) (cos theta, -sin theta)``: its angle
  is ``-theta`` and turns at ``-(omega_input - phi_dot)``, whatever the number of cycles slipped. Taking the
  fundamental channel rather than the raw input keeps the 2nd harmonic out (demodulated, it turns once per
  period: with a dominant 2nd harmonic the raw input's ripple passes the filters and the loop does not lock);
* the discriminator is the angle increment of ``z`` per second weighted by its strength,
  ``Delta = (z_old x z_new) / (|z_new|^2 + floor) / dt`` (the angle's rate ``(z_old x z_new) / |z_new|^2 / dt``
  times ``|z|^2 / (|z|^2 + floor)``), clamped to ``|Delta| <= |Omega|``. ``floor = 2.5e-4``: a phasor of 0.016 (a
  fundamental of 3 % of the normalised input's amplitude of about 1) counts half. The rate of
  the angle alone does not depend on the amplitude, so without the weight any faint residue drives ``Omega`` at
  full gain: when a leader stops, what is left of the input once the series has learned the constant turns at
  ``-Omega`` (the input's frequency *is* 0 then). Measured on 8 knee leaders locked at 1 Hz that stand still 6 s:
  from 1 s to 6 s into the stand ``Omega`` fell by 0.002-0.48 Hz with ``floor = 1e-6``, by 0.001-0.084 Hz with
  ``floor = 2.5e-3``, by 0.009-0.031 Hz without the loop; the floor was chosen between the re-lock after a stop
  and after a doubling of the pace (docs/leader.md, "Changes of pace");
* ``Omega`` moves by ``-fll_gain Delta`` per unit of the oscillator's own time (after eq 3, before the
  ``omega_min`` clamp)::

      Omega_dot = -kappa eps sin(phi) - fll_gain Delta                                 (3 + FLL)

  (per period: ``kappa c^2`` in eq 3', ``fll_gain c``, ``fll_time`` in periods, ``c = |Omega| / (2 pi)``).

At the lock ``z`` stands still (``Delta ~ 0``) and eqs 2-7 are unchanged but for the filters' ripple; the
phase is still the P-AFO's (eq 2 is untouched). The loop's gain and lag set its speed and its damping: it
closes the frequency error with time constant ``1 / fll_gain`` (own time) behind a lag ``2 fll_time``. The
harmonic-lock detector's moves (:mod:`pcmp_torch.harmonic_lock`) restart the filters (the phase jumps).
Measured (docs/leader.md, "Changes of pace", "Stop and go"): with ``fll_gain = 0.5``, ``fll_time = 0.35`` per period,
steps of pace by 0.5x-2x on three leader shapes re-lock in 6.0 periods median, 14.2 worst (9.4 and
over 30 without the loop); after a stop and go of a knee leader 4.7 median, 15.8 worst (5.6 and 21.5 without).

The loop's state is ``OscillatorState.fll = (z_1, z)`` (:data:`SIZE` values); its settings live on the
:class:`~pcmp_torch.AdaptiveOscillator`, which calls :func:`step` inside its step (:class:`Host`).
"""

from __future__ import annotations

from typing import Protocol

import torch

SIZE = 4
"""Length of the loop's state ``(z_1, z)`` (``OscillatorState.fll``): two phasors of two values."""

FLOOR = 2.5e-4
"""``|z|^2`` at which the discriminator's weight is one half (normalised units; module docstring)."""


class Host(Protocol):
    """What the loop reads of its oscillator (public attributes of :class:`~pcmp_torch.AdaptiveOscillator`)."""

    fll_gain: float
    fll_time: float


def fresh(phase: torch.Tensor) -> torch.Tensor:
    """A loop at rest for an oscillator at ``phase``: both phasors 0, ``[..., SIZE]``."""
    return phase.new_zeros((*phase.shape, SIZE))


def step(osc: Host, fll: torch.Tensor | None, omega: torch.Tensor, x: torch.Tensor, cos_sin: torch.Tensor,
         own: torch.Tensor | float, dt: float) -> tuple[torch.Tensor, torch.Tensor]:
    """One step of the loop: the new ``(fll, Omega_increment)``.

    Parameters
    ----------
    fll : Tensor ``[..., SIZE]`` or None
        The loop's state ``(z_1, z)`` (``None``: at rest).
    omega : Tensor ``[...]``
        The step's old ``Omega`` (bounds the discriminator).
    x : Tensor ``[...]``
        The fundamental channel ``eps + A_1 cos(phi)`` of the step (old state).
    cos_sin : Tensor ``[..., 2]``
        ``(cos phi, sin phi)`` of the old phase.
    own : Tensor ``[...]`` or float
        The step in the oscillator's own time (:meth:`~pcmp_torch.AdaptiveOscillator.own_time`).
    dt : float
        The step in seconds.
    """
    if fll is None:
        fll = fresh(omega)
    z1, z = fll[..., :2], fll[..., 2:]
    w = own / osc.fll_time
    w = w.unsqueeze(-1) if isinstance(w, torch.Tensor) else w
    z1 = torch.lerp(z1, x.unsqueeze(-1) * cos_sin, w)
    new = torch.lerp(z, z1, w)
    turn = (z[..., 0] * new[..., 1] - z[..., 1] * new[..., 0]) / (torch.linalg.vecdot(new, new) + FLOOR)
    bound = omega.abs()
    rate = torch.clamp(turn * (1.0 / dt), min=-bound, max=bound)  # Delta: rad/s that z turns
    return torch.cat([z1, new], -1), rate * (-osc.fll_gain * own)
