"""A measured leader's stop rule, and the oscillator held through the stand-still (docs/leader.md, "Stop and go").

The rule
--------
Two running means and variances of the leader's input ``u`` (explicit Euler, a rate per sample of ``dt |Omega| /
(2 pi)`` over the time constant, clamped to 1): a fast one, time constant ``stop_periods`` periods of the
oscillator's ``Omega``, and a slow one, :data:`STOP_MEMORY` periods, frozen while stopped so that it remembers
the moving leader's. The leader is *stopped* while the fast variance is below ``stop_ratio^2`` times the slow
one. Both are in periods, so the rule is the same at every frequency. It fires 0.26-0.78 periods after the
stop on the knee leaders of :func:`pcmp_torch.experiments.lock.stop_go` (1 ms steps, 0.5 deg noise).

The hold (``hold=True``)
------------------------
In those fractions of a period eqs 2-7 and the frequency-locked loop have already pulled ``Omega`` and the
series towards the still input (``Omega`` up to 25 % off its walking value when the rule fires, measured on the
same leaders), and while the leader stands they would go on. So, while the rule holds the leader stopped, the
oscillator's input is its own estimate ``q_hat`` (eq 5; then ``eps = 0`` in eq 4: nothing in eqs 2-7 moves but
the phase, which runs on at ``Omega``), and when the leader moves again the oscillator's phase and ``Omega``
are set from a history of the last :data:`HISTORY_PERIODS` periods of ``(u, phi, Omega)``:

* the *stop* is the sample after the last one that lay outside a band about the held value (the mean of the
  last tenth of a period of input when the rule fires; half-width 4 standard deviations of those samples, the
  sensor noise, plus 3 % of the slow RMS, the walking motion's);
* ``Omega`` becomes the oscillator's a quarter period before the stop (before the pull began), and the phase
  the oscillator's at the stop advanced at that ``Omega`` by the time since the input left the band again
  (the restart: the first two samples in a row outside it since the stop fired): a leader that stood still at
  a pose goes on from the phase of that pose. Where it stood at a turning point (a peak of the knee angle) the
  input lies inside the band for a while before the stop and after the restart, and the phase comes out behind
  by that time: 0.57 rad at the peak of a cosine with 0.5 % noise, 0.16 rad or less elsewhere
  (tests/runtime/test_stop_hold.py).

Measured (``benchmarks/stop_go.py``, docs/leader.md, "Stop and go"): with :data:`~pcmp_torch.oscillator.PER_PERIOD_OSCILLATOR`
the re-lock after a stop and go of a knee leader takes 3.7 periods median and 7.5 worst over 48 runs (4.7 and
15.8 without the hold).

The state is a set of NumPy arrays of one batch shape ``(n,)`` (one leader: ``n = 1``); :meth:`StopHold.state_dict`
holds all of it, so a run that checkpoints resumes bit-identically.
"""

from __future__ import annotations

import math

import numpy as np
import torch

STOP_MEMORY = 3.0
"""Time constant of the slow running variance behind the stop rule, periods of ``Omega``."""

HISTORY_PERIODS = 2.5
"""Length of the hold's history, periods of the lowest frequency it is built for (module docstring)."""

_BAND_SIGMA, _BAND_RELATIVE, _HELD_PERIODS, _BEFORE_PERIODS = 4.0, 0.03, 0.1, 0.25
"""The stop band's half-width in standard deviations of the held samples and as a fraction of the slow RMS,
the held value's window and how long before the stop ``Omega`` is read, periods (module docstring)."""

_FIELDS = ("fast", "slow", "stopped", "u", "phase", "omega", "count", "held", "band", "phase_stop", "omega_stop", "since")


class StopHold:
    """The stop rule over ``n`` leaders and, with ``hold``, the oscillator's hold (module docstring).

    Parameters
    ----------
    n : int
        Leaders (the batch size), >= 1.
    dt : float
        Sampling period of the input, seconds, > 0.
    stop_ratio : float
        RMS ratio of the fast to the slow variation under which a leader stops, in ``(0, 1)``.
    stop_periods : float
        Time constant of the fast variation, periods of ``Omega``, > 0.
    hold : bool
        Hold the oscillator while stopped and set its phase and ``Omega`` at the restart.
    omega_low : float
        The lowest ``Omega`` (rad/s) the history must cover :data:`HISTORY_PERIODS` periods of, > 0.

    Attributes
    ----------
    stopped : ndarray ``bool [n]``
        Whether each leader is stopped (after the last :meth:`update`).
    """

    def __init__(self, n: int, dt: float, *, stop_ratio: float = 0.15, stop_periods: float = 0.15, hold: bool = True,
                 omega_low: float = 0.4 * math.pi) -> None:
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n: expected an int >= 1, got {n!r}")
        for name, v in (("dt", dt), ("stop_periods", stop_periods), ("omega_low", omega_low)):
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a finite number > 0, got {v!r}")
        if not 0.0 < stop_ratio < 1.0:
            raise ValueError(f"stop_ratio: expected a ratio in (0, 1), got {stop_ratio!r}")
        self.n, self.dt, self.stop_ratio, self.stop_periods = n, float(dt), float(stop_ratio), float(stop_periods)
        self.hold, self.omega_low = bool(hold), float(omega_low)
        self.capacity = math.ceil(HISTORY_PERIODS * 2 * math.pi / (self.omega_low * self.dt)) if hold else 0
        self.reset(np.zeros(n))

    def reset(self, u: np.ndarray) -> None:
        """Start over at the input ``u [n]``: the running means at ``u``, the variances 0, not stopped, no history."""
        u = np.asarray(u, dtype=np.float64).reshape(self.n)
        zero = np.zeros(self.n)
        self.fast = np.stack([u, zero])  # (mean, variance)
        self.slow = np.stack([u, zero])
        self.stopped = np.zeros(self.n, dtype=bool)
        self.u, self.phase, self.omega = (np.zeros((self.capacity, self.n)) for _ in range(3))  # a ring, oldest at count
        self.count = 0
        self.held, self.band, self.phase_stop, self.omega_stop = zero.copy(), zero.copy(), zero.copy(), zero.copy()
        self.since = np.zeros(self.n, dtype=np.int64)  # the sample count at which each leader's stop fired

    def update(self, u: np.ndarray, phase: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """One sample: the leaders' input ``u [n]`` and the oscillator's phase and ``Omega`` after the step that
        took it (``[n]`` each). Updates :attr:`stopped` and returns ``bool [n]``: the leaders that move again at
        this sample; with ``hold``, :meth:`restart` gives their oscillators' new phase and ``Omega``."""
        u, phase, omega = (np.asarray(x, dtype=np.float64).reshape(self.n) for x in (u, phase, omega))
        periods = self.dt * np.abs(omega) / (2 * math.pi)
        self.fast = _running(self.fast, u, np.minimum(1.0, periods / self.stop_periods))
        moving = ~self.stopped
        self.slow = np.where(moving, _running(self.slow, u, np.minimum(1.0, periods / STOP_MEMORY)), self.slow)
        stopped = self.fast[1] < self.stop_ratio**2 * self.slow[1]
        went, stops = self.stopped & ~stopped, stopped & ~self.stopped
        self.stopped = stopped
        if self.hold:
            k = self.count % self.capacity
            self.u[k], self.phase[k], self.omega[k] = u, phase, omega
            self.count += 1
            for j in np.flatnonzero(stops):
                self._stop(j)
            for j in np.flatnonzero(went):
                self._go(j)
        return went

    def restart(self) -> tuple[np.ndarray, np.ndarray]:
        """``(phase, Omega) [n]`` for the oscillators of the leaders that moved again at the last :meth:`update`
        (module docstring; the others' entries are those of their last restart or 0)."""
        return self.phase_stop.copy(), self.omega_stop.copy()

    def _history(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Leader ``j``'s recorded ``(u, phase, Omega)``, oldest first."""
        n = min(self.count, self.capacity)
        idx = (np.arange(self.count - n, self.count)) % self.capacity
        return self.u[idx, j], self.phase[idx, j], self.omega[idx, j]

    def _samples(self, omega: float, periods: float) -> int:
        return max(1, round(periods * 2 * math.pi / (abs(omega) * self.dt)))

    def _stop(self, j: int) -> None:
        u, phase, omega = self._history(j)
        recent = u[-max(5, self._samples(omega[-1], _HELD_PERIODS)):]
        self.since[j] = self.count
        self.held[j] = recent.mean()
        self.band[j] = _BAND_SIGMA * recent.std() + _BAND_RELATIVE * math.sqrt(self.slow[1, j])
        out = np.flatnonzero(np.abs(u - self.held[j]) > self.band[j])
        i = min(int(out[-1]) + 1, len(u) - 1) if len(out) else 0
        self.phase_stop[j] = phase[i]
        self.omega_stop[j] = omega[max(0, i - self._samples(omega[i], _BEFORE_PERIODS))]

    def _go(self, j: int) -> None:
        u = self._history(j)[0][-min(self.count - int(self.since[j]), self.capacity):]  # since the stop fired
        out = np.abs(u - self.held[j]) > self.band[j]
        left = np.flatnonzero(out[:-1] & out[1:])  # two samples in a row out of the band: moving (not one noise spike)
        moving = len(u) - int(left[0]) if len(left) else 0
        self.phase_stop[j] = (self.phase_stop[j] + self.omega_stop[j] * moving * self.dt) % (2 * math.pi)

    def state_dict(self) -> dict:
        """Every array (as a tensor copy, what ``torch.load(..., weights_only=True)`` reads) and the counter, with the
        options; :meth:`load_state_dict` restores it."""
        return {"options": self._options(),
                **{f: (torch.from_numpy(getattr(self, f).copy()) if f != "count" else self.count) for f in _FIELDS}}

    def load_state_dict(self, sd: dict) -> None:
        """Restore a :meth:`state_dict`; ``ValueError`` if it is not one or comes from other options (nothing changed)."""
        if not isinstance(sd, dict) or set(sd) != {"options", *_FIELDS}:
            raise ValueError(f"state_dict: not a StopHold state (expected the keys {sorted(['options', *_FIELDS])})")
        if sd["options"] != self._options():
            raise ValueError(f"state_dict: options {sd['options']} differ from this rule's {self._options()}")
        arrays = {f: sd[f].numpy() if isinstance(sd[f], torch.Tensor) else np.asarray(sd[f]) for f in _FIELDS if f != "count"}
        for f, v in arrays.items():  # every shape checked before anything is set
            if v.shape != getattr(self, f).shape:
                raise ValueError(f"state_dict: {f} has shape {v.shape}, expected {getattr(self, f).shape}")
        for f, v in arrays.items():
            setattr(self, f, v.copy())
        self.count = int(sd["count"])

    def _options(self) -> dict:
        return {"n": self.n, "dt": self.dt, "stop_ratio": self.stop_ratio, "stop_periods": self.stop_periods,
                "hold": self.hold, "omega_low": self.omega_low}


def _running(mv: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """One explicit-Euler step of running means and variances ``mv = (mean, var) [2, n]`` of ``u`` at rates ``w``."""
    mean = mv[0] + w * (u - mv[0])
    return np.stack([mean, mv[1] + w * ((u - mean) ** 2 - mv[1])])
