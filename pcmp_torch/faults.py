"""Measurement faults to inject into a control loop: the fuzzing of the safe step (:mod:`pcmp_torch.safety`).

A real robot's measurement can be corrupted (a NaN or inf from a driver, a 1e6 spike from a bit error),
stuck (a sensor that repeats its last reading) or missing (the leader's input did not arrive; the robot's
state came after the deadline). :func:`schedule` draws a reproducible schedule of such faults and
:class:`Injector` applies it to the measurement ``[u, q, qd]`` of each step, in Python exactly as the C++
loop of ``deploy/`` does (:func:`pcmp_torch.deploy.deploy`'s ``faults=``). A missing value is handed to the
step as NaN: that is how a loop gives the step a dropped or late packet, and the safe step then holds.
"""

from __future__ import annotations

import math

import numpy as np

from ._checks import check_count

FAULTS = ("none", "nan", "inf", "spike", "stuck", "input_missing", "state_missing")
"""The fault codes, by index: 1-3 put NaN, inf or 1e6 into one entry of ``[u, q, qd]``; 4 the position and
velocity sensors repeat the reading of the segment's first step; 5 the input ``u`` is missing; 6 ``q`` and
``qd`` are missing (late)."""

SPIKE = 1e6
"""The value of a spike fault."""


def schedule(steps: int, n_dof: int, seed: int = 0, start: int = 50, gap: float = 100.0) -> np.ndarray:
    """A fault schedule ``int64 [steps, 2]``: per step a code (the index in :data:`FAULTS`) and the entry of
    ``[u, q, qd]`` (``0`` to ``2 n_dof``) that codes 1-3 corrupt.

    From step ``start`` on, faults of a kind drawn uniformly come one after another, separated by clean
    stretches of a geometric length of mean ``gap`` steps: codes 1-3 and 5 last one step, a stuck sensor
    (4) 10 to 299 steps, a late state (6) 1 to 24 steps. The same ``seed`` gives the same schedule.
    """
    check_count("steps", steps, 1)
    check_count("n_dof", n_dof, 1)
    check_count("start", start, 0)
    if not gap >= 1:
        raise ValueError(f"gap: expected a mean stretch of >= 1 step, got {gap!r}")
    rng = np.random.default_rng(seed)
    out = np.zeros((steps, 2), dtype=np.int64)
    k = start
    while k < steps:
        kind = int(rng.integers(1, len(FAULTS)))
        length = {4: int(rng.integers(10, 300)), 6: int(rng.integers(1, 25))}.get(kind, 1)
        out[k : k + length, 0] = kind
        k += length + int(rng.geometric(1 / gap))
    out[:, 1] = rng.integers(0, 1 + 2 * n_dof, steps)
    return out


class Injector:
    """Applies a :func:`schedule` to the measurements of successive steps.

    Parameters
    ----------
    faults : ndarray
        ``int64 [steps, 2]`` from :func:`schedule` (or written by hand: codes of :data:`FAULTS`, entries in
        ``0`` to ``2 n_dof``).
    """

    def __init__(self, faults: np.ndarray) -> None:
        faults = np.asarray(faults)
        if faults.ndim != 2 or faults.shape[1] != 2 or not np.issubdtype(faults.dtype, np.integer):
            raise ValueError(f"faults: expected an int array [steps, 2], got {faults.dtype} {faults.shape}")
        if faults.size and (faults[:, 0].min() < 0 or faults[:, 0].max() >= len(FAULTS) or faults[:, 1].min() < 0):
            raise ValueError(f"faults: codes must be in [0, {len(FAULTS)}) and entries >= 0")
        self.faults = faults
        self._stuck: np.ndarray | None = None

    def __call__(self, k: int, meas: np.ndarray) -> int:
        """Corrupt ``meas = [u, q (n), qd (n)]`` (float64, in place) as step ``k``'s fault says; returns the code."""
        code, entry = (int(v) for v in self.faults[k])
        n = (meas.shape[0] - 1) // 2
        if code in (1, 2, 3):
            meas[entry] = (math.nan, math.inf, SPIKE)[code - 1]
        elif code == 4:
            if self._stuck is None:
                self._stuck = meas[1:].copy()
            meas[1:] = self._stuck
        elif code == 5:
            meas[0] = math.nan
        elif code == 6:
            meas[1 : 1 + 2 * n] = math.nan
        if code != 4:
            self._stuck = None
        return code
