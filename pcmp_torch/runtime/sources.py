"""Where a leader's measured signal comes from: the :class:`LeaderSource` protocol and three sources.

A :class:`~pcmp_torch.runtime.leader.SourceLeader` feeds its source's ``measure(t)`` to the oscillator and
draws the oscillator's unsynchronised ``Omega(0)`` around its ``freq_hz(t)``; that is all a source must give:

* :class:`SyntheticSource`: :func:`~pcmp_torch.signals.leader_signal` (the simulated knee leader), which also
  knows its own phase (:class:`PhaseSource`);
* :class:`RecordedSource`: recorded samples (arrays or a CSV file), linearly interpolated;
* :class:`LiveSource`: a callable ``read(t) -> float``, e.g. a live sensor read.

Recorded and live signals have no ground-truth phase; what a leader does without one is in
:mod:`~pcmp_torch.runtime.leader`.

Time and the end of a recording
-------------------------------
A source is read at the run's time ``t`` (s, the :class:`~pcmp_torch.runtime.Runner`'s clock, 0 at its
construction). A recording plays its first sample at ``t = 0`` (its timestamps are shifted by the first
one) and *holds* its first value before it and its last value after its end, ``duration`` seconds later:
a run longer than the recording does not fail, the oscillator then sees a constant input (and the sync
monitor stops reporting synchronised after about a window). Size runs with ``duration``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Sequence
from os import PathLike
from typing import Protocol, runtime_checkable

import numpy as np
import torch
from numpy.typing import ArrayLike

from ..signals import KNEE_FLEXION, fundamental_phase, leader_signal

CHUNK_SECONDS = 10.0
"""A :class:`SyntheticSource` is generated on demand in chunks of this length (each with its own noise seed)."""


@runtime_checkable
class LeaderSource(Protocol):
    """What a leader needs of its signal: the measurement and a frequency (Hz) to start the oscillator near."""

    def measure(self, t: float) -> float:
        """The measured joint angle at time ``t`` (rad): the oscillator's input."""
        ...

    def freq_hz(self, t: float) -> float:
        """The leader's frequency at ``t`` where known, else a nominal value (Hz, > 0)."""
        ...


@runtime_checkable
class PhaseSource(LeaderSource, Protocol):
    """A source that also knows the leader's own phase (a simulated leader)."""

    def theta(self, t: float) -> float:
        """The leader's own phase at ``t``, rad in ``[0, 2 pi)``."""
        ...

    def phase(self, t: float) -> float:
        """The demonstrated phase at ``t`` (the phase of the leader's fundamental cosine), rad in ``[0, 2 pi)``."""
        ...


class SyntheticSource:
    """The simulated knee leader :func:`~pcmp_torch.signals.leader_signal` sampled every ``dt``, generated on
    demand in :data:`CHUNK_SECONDS` chunks so that a run of any length has a measurement.

    Parameters
    ----------
    knots, freqs_hz : sequences of float
        The leader's piecewise-linear frequency (:func:`~pcmp_torch.signals.frequency_phase`; a step is
        two equal knots, a chirp a sloped segment), Hz.
    seed : int
        Draws the leader's gain (``[0.5, 1.5]``), mean offset (``[-0.3, 0.3]`` rad) and start phase
        unless given, and its noise.
    noise_deg : float
        Sensor noise RMS, degrees.
    gain, offset, theta0 : float, optional
        Fix the amplitude factor, the mean offset (rad) and the start phase instead of drawing them.
    shape : dict
        The Fourier profile (:data:`~pcmp_torch.signals.KNEE_FLEXION`).
    dt : float
        Sampling period, seconds: a read returns the sample nearest to ``t``.

    Attributes
    ----------
    gain, offset, theta0 : float
        The amplitude factor, mean offset and start phase in use (drawn or given).
    theta_1 : float
        The phase of the profile's fundamental cosine (:func:`~pcmp_torch.signals.fundamental_phase`).
    """

    def __init__(self, knots: Sequence[float] = (0.0,), freqs_hz: Sequence[float] = (1.0,), *, seed: int = 0,
                 noise_deg: float = 0.5, gain: float | None = None, offset: float | None = None,
                 theta0: float | None = None, shape: dict = KNEE_FLEXION, dt: float = 1e-3) -> None:
        if not dt > 0:
            raise ValueError(f"dt: expected > 0, got {dt}")
        probe = leader_signal(torch.zeros(1, dtype=torch.float64), knots=knots, freqs_hz=freqs_hz, shape=shape,
                              gain=gain, offset=offset, noise_deg=noise_deg, theta0=theta0, seed=seed)
        self.gain, self.offset, self.theta0 = probe.gain, probe.offset, float(probe.theta[0])
        self.theta_1 = fundamental_phase(shape)
        self._knots, self._freqs_hz, self._shape = tuple(knots), tuple(freqs_hz), shape
        self._noise_deg, self._seed, self._dt = noise_deg, seed, float(dt)
        self._n_chunk = round(CHUNK_SECONDS / dt)
        self._chunks: dict[int, tuple[list[float], list[float], list[float]]] = {}

    def _sample(self, t: float) -> tuple[float, float, float]:
        """``(q, theta, omega)`` at the sample nearest to ``t``."""
        k = max(round(t / self._dt), 0)
        c, i = divmod(k, self._n_chunk)
        if c not in self._chunks:
            grid = (torch.arange(self._n_chunk, dtype=torch.float64) + c * self._n_chunk) * self._dt
            s = leader_signal(grid, knots=self._knots, freqs_hz=self._freqs_hz, shape=self._shape, gain=self.gain,
                              offset=self.offset, noise_deg=self._noise_deg, theta0=self.theta0,
                              seed=self._seed * 7919 + c + 1)
            self._chunks = {c: (s.q.tolist(), s.theta.tolist(), s.omega.tolist())}  # the loop only moves forward
        q, theta, omega = self._chunks[c]
        return q[i], theta[i], omega[i]

    def measure(self, t: float) -> float:
        """The measured joint angle at ``t`` (rad), with the sensor noise."""
        return self._sample(t)[0]

    def theta(self, t: float) -> float:
        """The leader's own phase at ``t``, rad in ``[0, 2 pi)``."""
        return self._sample(t)[1]

    def phase(self, t: float) -> float:
        """The demonstrated phase ``theta - theta_1`` at ``t``, rad in ``[0, 2 pi)``."""
        return (self._sample(t)[1] - self.theta_1) % (2 * math.pi)

    def freq_hz(self, t: float) -> float:
        """The leader's frequency at ``t``, Hz."""
        return self._sample(t)[2] / (2 * math.pi)


class RecordedSource:
    """A recorded leader signal: samples ``(t_k, q_k)``, linearly interpolated (module docstring: its first
    sample plays at ``t = 0``; before and after the recording its first and last values are held).

    Parameters
    ----------
    t : array_like
        Timestamps, s: ``[N]``, finite, strictly increasing (uneven spacing allowed), ``N >= 2``.
    q : array_like
        The joint angle at each timestamp, rad: ``[N]``, finite.
    freq_hz : float, optional
        The leader's nominal frequency, Hz (> 0). Default: estimated from the recording (the first peak of
        its autocorrelation; it should span at least two periods).

    Attributes
    ----------
    t, q : numpy.ndarray
        The samples, ``t`` shifted to start at 0 (float64 copies).
    duration : float
        The recording's length ``t[-1]``, s.
    """

    def __init__(self, t: ArrayLike, q: ArrayLike, *, freq_hz: float | None = None) -> None:
        t, q = _samples("t", t), _samples("q", q)
        if len(t) != len(q):
            raise ValueError(f"t/q: expected as many timestamps as values, got {len(t)} and {len(q)}")
        if len(t) < 2:
            raise ValueError(f"t: expected at least 2 samples, got {len(t)}")
        if not np.all(np.diff(t) > 0):
            k = int(np.argmin(np.diff(t) > 0))
            raise ValueError(f"t: expected strictly increasing timestamps, got t[{k}] = {t[k]} then t[{k + 1}] = {t[k + 1]}")
        if freq_hz is not None and not (math.isfinite(freq_hz) and freq_hz > 0):
            raise ValueError(f"freq_hz: expected a finite frequency > 0 (Hz), got {freq_hz}")
        self.t, self.q = t - t[0], q
        self.duration = float(self.t[-1])
        self._freq_hz = float(freq_hz) if freq_hz is not None else _dominant_frequency(self.t, self.q)

    @classmethod
    def from_csv(cls, path: str | PathLike, *, freq_hz: float | None = None) -> RecordedSource:
        """The recording in a CSV file with a header row naming columns ``t`` (s) and ``q`` (rad) (other
        columns are ignored).

        Parameters
        ----------
        path : str or path-like
            The file.
        freq_hz : float, optional
            As in :class:`RecordedSource`.

        Returns
        -------
        RecordedSource
        """
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            names = [name.strip() for name in reader.fieldnames or []]
            if "t" not in names or "q" not in names:
                raise ValueError(f"path: {path} has columns {names}; expected a header row naming 't' (s) and 'q' (rad)")
            reader.fieldnames = names
            t, q = [], []
            for row in reader:
                try:
                    t.append(float(row["t"]))
                    q.append(float(row["q"]))
                except (TypeError, ValueError):
                    raise ValueError(f"path: {path} line {reader.line_num}: t = {row['t']!r}, q = {row['q']!r} "
                                     f"is not a pair of numbers") from None
        return cls(t, q, freq_hz=freq_hz)

    def measure(self, t: float) -> float:
        """The recorded joint angle at ``t`` (rad), linearly interpolated; the end values held outside."""
        return float(np.interp(t, self.t, self.q))

    def freq_hz(self, t: float) -> float:
        """The nominal frequency (given or estimated), Hz; the same at every ``t``."""
        return self._freq_hz


class LiveSource:
    """A live leader signal: each measurement is ``read(t)``, e.g. a sensor read at the run's time ``t``
    (a stream ``it`` of samples, one per control step, is ``LiveSource(lambda t: next(it), ...)``).

    Parameters
    ----------
    read : callable
        ``read(t: float) -> float``: the joint angle (rad) at time ``t`` (s); a non-finite value is refused.
    freq_hz : float
        The leader's nominal frequency, Hz (> 0): the oscillator starts near it.
    """

    def __init__(self, read: Callable[[float], float], freq_hz: float) -> None:
        if not callable(read):
            raise TypeError(f"read: expected a callable read(t) -> float, got {type(read).__name__}")
        if not (math.isfinite(freq_hz) and freq_hz > 0):
            raise ValueError(f"freq_hz: expected a finite frequency > 0 (Hz), got {freq_hz}")
        self.read, self._freq_hz = read, float(freq_hz)

    def measure(self, t: float) -> float:
        """``read(t)`` as a float (rad); ``ValueError`` if it is not finite."""
        q = float(self.read(t))
        if not math.isfinite(q):
            raise ValueError(f"read: returned {q} at t = {t} s; expected a finite joint angle")
        return q

    def freq_hz(self, t: float) -> float:
        """The nominal frequency, Hz; the same at every ``t``."""
        return self._freq_hz


def _samples(name: str, x: ArrayLike) -> np.ndarray:
    """``x`` as a finite 1-D float64 array (a copy); ``ValueError`` naming ``name`` otherwise."""
    try:
        a = np.array(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a 1-D sequence of numbers") from None
    if a.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D sequence of numbers, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        k = int(np.argmin(np.isfinite(a)))
        raise ValueError(f"{name}: expected finite values, got {name}[{k}] = {a[k]}")
    return a


def _dominant_frequency(t: np.ndarray, q: np.ndarray) -> float:
    """The frequency (Hz) of the first peak of the autocorrelation of ``q(t)`` (resampled evenly): the largest
    value after its first zero crossing. ``ValueError`` (naming ``q``) when there is none."""
    n = len(t)
    step = t[-1] / (n - 1)
    x = np.interp(step * np.arange(n), t, q)
    x -= x.mean()
    spectrum = np.fft.rfft(x, 2 * n)
    ac = np.fft.irfft(spectrum * np.conj(spectrum), 2 * n)[:n]
    negative = np.flatnonzero(ac < 0)
    lag = negative[0] + int(np.argmax(ac[negative[0]:])) if len(negative) else 0
    if lag == 0 or ac[lag] <= 0:
        raise ValueError("q: the recording shows no period to estimate the leader's frequency from; give freq_hz")
    return 1.0 / (lag * step)
