"""What a robot measures: :class:`SensedPlant` wraps any :class:`~pcmp_torch.runtime.Plant` and hands out the
joint state as its sensors would report it, not the simulation's exact ``q, qd``.

A joint's position comes from an encoder: the true angle plus noise, quantised to the encoder's levels per
turn. Its velocity is the backward difference of the measured positions, that difference low-passed by the
drive's own first-order filter, or (a tachometer, a simulation's exact velocity) the true velocity plus noise.
The measurement may arrive a number of control periods late. The wrapper is itself a ``Plant`` (and an
``ArrayPlant``, and an ``OwnModel`` when the wrapped plant is one), so ``Runner(task, skill,
plant=SensedPlant(MujocoPlant(...), ...))`` runs unchanged, and everything the runner sees (the controller's
and learner's input, the SSE of its records) is the measurement. The true state stays readable
(:attr:`SensedPlant.true_q`, :attr:`SensedPlant.true_qd`). :class:`SensedBatchedPlant` is the same for a
:class:`~pcmp_torch.runtime.BatchedPlant` (a batched run or a sweep): robot ``i`` of the batch measured as a
:class:`SensedPlant` with seed ``seed + i`` measures it. Both hold their measurement model in a
:class:`Sensors` (the options and the state, on arrays ``[..., n]``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch

from .._checks import check_count, check_positive
from .plant import ArrayPlant, BatchedPlant, OwnModel, Plant

__all__ = ["MAX_BITS", "VELOCITIES", "SensedBatchedPlant", "SensedPlant", "Sensors"]

VELOCITIES = ("differenced", "filtered", "true")
"""Where :class:`SensedPlant`'s velocity comes from (its ``velocity`` argument)."""

MAX_BITS = 48
"""Finest encoder resolution :class:`SensedPlant` takes: a level of ``2 pi / 2**48`` rad (2.2e-14 rad) is still 25
to 50 times float64's spacing of an angle of 2 to 4 rad; a much finer grid would be below what the number holds."""


def _array(t: torch.Tensor) -> np.ndarray:
    """A float64 CPU copy of ``t``."""
    return t.detach().to("cpu", torch.float64).numpy().copy()


class Sensors:
    """The measurement model of :class:`SensedPlant` (its parameters, documented there) on float64 arrays
    ``[..., n]`` of true joint states: one robot ``[n]``, a batch ``[B, n]``. Each robot (each row) has its own
    noise generator, seeded ``seed + i`` for row ``i``, so row ``i`` of a batch is measured as a single robot
    with seed ``seed + i`` is.

    Use :meth:`start` at a reset, then :meth:`measure` once per control period; :attr:`q`, :attr:`qd` are the
    last measurement (what :attr:`delay` periods ago was measured). :meth:`state_dict` holds the generators'
    states and every array, so a checkpointed run resumes bit for bit."""

    def __init__(self, shape: tuple[int, ...], dt: float, noise_std: float = 0.0, bits: int | None = None,
                 velocity: str = "true", cutoff_hz: float = 100.0, velocity_noise_std: float = 0.0,
                 delay: int = 0, seed: int = 0) -> None:
        check_positive("noise_std", _number("noise_std", noise_std), allow_zero=True)
        if bits is not None:
            if isinstance(bits, bool) or not isinstance(bits, int):
                raise TypeError(f"bits: expected an int or None, got {type(bits).__name__}")
            if not 1 <= bits <= MAX_BITS:
                raise ValueError(f"bits: must be in [1, {MAX_BITS}] or None, got {bits}")
        if velocity not in VELOCITIES:
            raise ValueError(f"velocity: expected one of {VELOCITIES}, got {velocity!r}")
        check_positive("cutoff_hz", _number("cutoff_hz", cutoff_hz))
        check_positive("velocity_noise_std", _number("velocity_noise_std", velocity_noise_std), allow_zero=True)
        if velocity_noise_std > 0 and velocity != "true":
            raise ValueError(f"velocity_noise_std: must be 0 unless velocity='true' (got {velocity_noise_std} "
                             f"with velocity={velocity!r}: that velocity's noise comes from the positions)")
        check_count("delay", delay, 0)
        check_count("seed", seed, 0)
        self.shape = tuple(shape)
        self.dt = float(dt)
        self.noise_std, self.bits, self.velocity = float(noise_std), bits, velocity
        self.cutoff_hz, self.velocity_noise_std, self.delay = float(cutoff_hz), float(velocity_noise_std), delay
        self.seed = seed
        self._level = None if bits is None else 2 * math.pi / 2**bits
        self._alpha = -math.expm1(-2 * math.pi * self.cutoff_hz * self.dt)
        rows = math.prod(self.shape[:-1])
        self._gens = [torch.Generator().manual_seed(seed + i) for i in range(rows)]

    @property
    def q(self) -> np.ndarray:
        """The last measured positions (a copy)."""
        return self._q.copy()

    @property
    def qd(self) -> np.ndarray:
        """The last measured velocities (a copy)."""
        return self._qd.copy()

    def _noise(self, std: float) -> np.ndarray:
        n = self.shape[-1]
        draws = [torch.randn(n, generator=g, dtype=torch.float64).numpy() for g in self._gens]
        return std * np.stack(draws).reshape(self.shape)

    def _position(self, q: np.ndarray) -> np.ndarray:
        """The encoder's reading of the true ``q``: noise added, then rounded to the grid."""
        if self.noise_std > 0:
            q = q + self._noise(self.noise_std)
        if self._level is not None:
            q = np.round(q / self._level) * self._level
        return q

    def start(self, q: np.ndarray, qd: np.ndarray) -> None:
        """The sensors at a reset to the true ``(q, qd)``: the delay line filled with this measurement."""
        q_meas = self._position(q)
        if self.velocity == "true" and self.velocity_noise_std > 0:
            qd = qd + self._noise(self.velocity_noise_std)
        self._q_prev, self._v = q_meas, qd.copy()
        self._buf_q = np.repeat(q_meas[None], self.delay, 0)
        self._buf_qd = np.repeat(qd[None], self.delay, 0)
        self._slot = 0
        self._q, self._qd = q_meas.copy(), qd.copy()

    def measure(self, q: np.ndarray, qd: np.ndarray) -> None:
        """One step's measurement of the true ``(q, qd)``, through the delay line into :attr:`q`, :attr:`qd`."""
        q_meas = self._position(q)
        if self.velocity == "true":
            v = qd + self._noise(self.velocity_noise_std) if self.velocity_noise_std > 0 else qd
        else:
            v = (q_meas - self._q_prev) / self.dt
            if self.velocity == "filtered":
                v = self._v = np.where(np.isfinite(v), self._v + self._alpha * (v - self._v), self._v)
        self._q_prev = q_meas
        if self.delay:
            i = self._slot
            self._q, self._qd = self._buf_q[i].copy(), self._buf_qd[i].copy()
            self._buf_q[i], self._buf_qd[i] = q_meas, v
            self._slot = (i + 1) % self.delay
        else:
            self._q, self._qd = q_meas, v

    def options(self) -> dict:
        """The constructor's measurement options (what a state must have been written with)."""
        return {"noise_std": self.noise_std, "bits": self.bits, "velocity": self.velocity, "cutoff_hz": self.cutoff_hz,
                "velocity_noise_std": self.velocity_noise_std, "delay": self.delay}

    _ARRAYS = ("q_prev", "v", "buf_q", "buf_qd", "q", "qd")

    def state_dict(self) -> dict:
        """Options, the generators' states, the delay line's slot and every array, as tensors and plain values."""
        state = {"options": self.options(), "generators": [g.get_state() for g in self._gens], "slot": self._slot}
        for key in self._ARRAYS:
            state[key] = torch.from_numpy(getattr(self, f"_{key}").copy())
        return state

    def check_state(self, s: object) -> list[torch.Generator]:
        """``ValueError`` unless ``s`` is a :meth:`state_dict` of sensors like these; the generators it holds."""
        keys = {"options", "generators", "slot", *self._ARRAYS}
        if not isinstance(s, dict) or set(s) != keys:
            raise ValueError(f"state_dict: not a sensor state (expected {sorted(keys)})")
        if s["options"] != self.options():
            raise ValueError(f"state_dict: sensor options {s['options']} differ from these sensors' {self.options()}")
        lined = (self.delay, *self.shape)
        shapes = {"q_prev": self.shape, "v": self.shape, "buf_q": lined, "buf_qd": lined, "q": self.shape,
                  "qd": self.shape}
        if (any(not isinstance(s[k], torch.Tensor) or tuple(s[k].shape) != shape for k, shape in shapes.items())
                or not isinstance(s["slot"], int) or not 0 <= s["slot"] < max(self.delay, 1)
                or not isinstance(s["generators"], list) or len(s["generators"]) != len(self._gens)):
            raise ValueError(f"state_dict: sensor state is not of the shape {self.shape} with a delay of {self.delay}")
        gens = []
        for state in s["generators"]:
            gen = torch.Generator()
            try:
                gen.set_state(state)
            except (RuntimeError, TypeError) as exc:
                raise ValueError(f"state_dict: a noise generator's state is not one: {exc}") from None
            gens.append(gen)
        return gens

    def load_state_dict(self, s: dict, generators: list[torch.Generator]) -> None:
        """Restore a state checked by :meth:`check_state` (``generators``: what it returned)."""
        self._gens, self._slot = generators, s["slot"]
        for key in self._ARRAYS:
            setattr(self, f"_{key}", _array(s[key]))


class _Sensed:
    """What :class:`SensedPlant` and :class:`SensedBatchedPlant` share: the wrapped plant's pass-throughs, and
    :meth:`reset`, :meth:`step` and :meth:`state` through the :class:`Sensors`."""

    plant: Plant | BatchedPlant
    sensors: Sensors
    _started: bool

    @property
    def n(self) -> int:
        """The wrapped plant's number of joints (per robot)."""
        return self.plant.n

    @property
    def dt(self) -> float:
        """The wrapped plant's control period (s)."""
        return self.plant.dt

    @property
    def saturated(self) -> torch.Tensor:
        """The wrapped plant's ``saturated`` (:class:`~pcmp_torch.runtime.Plant`, ``BatchedPlant``)."""
        return self.plant.saturated

    @property
    def saturations(self) -> torch.Tensor:
        """The wrapped plant's ``saturations`` (:class:`~pcmp_torch.runtime.Plant`, ``BatchedPlant``)."""
        return self.plant.saturations

    def reset(self, q: torch.Tensor | None = None, qd: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Reset the wrapped plant to ``q``, ``qd`` (``[n]``, a batch ``[B, n]``; each optional: its default) and
        the sensors to that state (the delay line filled with its measurement); return the measured ``(q, qd)``."""
        q, qd = self.plant.reset(q, qd)
        self.sensors.start(_array(q), _array(qd))
        self._started = True
        return self.state()

    def step(self, tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Step the wrapped plant with ``tau`` (its own input checks); return the measured ``(q, qd)``."""
        if not self._started:
            raise RuntimeError(f"{type(self).__name__}: call reset() first (the sensors start at a reset)")
        q, qd = self.plant.step(tau)
        self.sensors.measure(_array(q), _array(qd))
        return self.state()

    def state(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The last measured ``(q, qd)`` (float64 CPU tensors, copies)."""
        return torch.from_numpy(self.sensors.q), torch.from_numpy(self.sensors.qd)


class SensedPlant(_Sensed):
    """A :class:`~pcmp_torch.runtime.Plant` whose state is what the robot's sensors report.

    Every state it returns (:meth:`reset`, :meth:`step`, :meth:`step_array`, :meth:`state`) is the
    measurement, as float64 CPU tensors (arrays from :meth:`step_array`) whatever the wrapped plant's device
    and dtype; a runner's controller, learner and SSE all see it. Everything else (``n``, ``dt``, the
    saturation record, ``own_mass_matrix``) is the wrapped plant's. With every option at its default the
    measurement is the wrapped plant's state, bit for bit.

    Parameters
    ----------
    plant : Plant
        The robot (e.g. a :class:`~pcmp_torch.sim.MujocoPlant`); kept as :attr:`plant` (its own extras, such
        as ``set_external_wrench``, are reached there).
    noise_std : float
        Standard deviation (rad) of the Gaussian noise on each measured joint position, drawn afresh every
        step: the encoder's and its electronics' jitter. Default 0 (none).
    bits : int, optional
        Encoder resolution: the (noisy) position is rounded to the nearest of ``2**bits`` levels per turn
        (a level is ``2 pi / 2**bits`` rad; 20 bits: 6.0e-6 rad), the error at most half a level. 1 to
        :data:`MAX_BITS`. Default None (not quantised).
    velocity : {"true", "differenced", "filtered"}
        Where the measured velocity comes from. ``"differenced"``: the backward difference of the measured
        (noisy, quantised) positions, ``(q_k - q_{k-1}) / dt``. ``"filtered"``: that difference low-passed
        by a first-order filter at ``cutoff_hz`` (a drive's own velocity filter). ``"true"``: the wrapped
        plant's velocity plus noise of ``velocity_noise_std``. On the first step after :meth:`reset` the
        difference is taken to the position measured at the reset, and the filter starts at the reset
        velocity; the velocity that :meth:`reset` itself returns is the one the robot was put at (there is
        no earlier position to difference), exact unless ``"true"`` adds its noise. Default ``"true"``.
    cutoff_hz : float
        Cut-off (Hz) of the ``"filtered"`` velocity's first-order low-pass, discretised so that its step
        response at the samples is the continuous filter's, ``1 - exp(-2 pi cutoff_hz t)``: ``v_k = v_{k-1}
        + a (d_k - v_{k-1})``, ``a = 1 - exp(-2 pi cutoff_hz dt)``, ``d_k`` the difference. A difference that
        is not finite (a non-finite position) leaves the filter where it was. Used with ``"filtered"`` only.
        Default 100.
    velocity_noise_std : float
        Standard deviation (rad/s) of the Gaussian noise on the ``"true"`` velocity; with another
        ``velocity`` it must be 0 (the noise then comes from the positions). Default 0.
    delay : int
        The measurement returned is the one taken ``delay`` control periods earlier (transport and bus
        latency); the first ``delay`` steps after :meth:`reset` return the reset's measurement. Default 0.
    seed : int
        Seed of the noise generator (a ``torch.Generator``), seeded once here: the same seed gives the same
        measurements; successive resets continue its stream (each episode new noise). Default 0.

    Attributes
    ----------
    plant : Plant
        The wrapped plant.
    sensors : Sensors
        The measurement model (its options and state).
    own_mass_matrix : Callable[[torch.Tensor], torch.Tensor]
        The wrapped plant's :meth:`~pcmp_torch.runtime.OwnModel.own_mass_matrix`, present only when it has
        one (so ``Runner(signal="deficit")`` works through the wrapper, at the measured positions).

    Notes
    -----
    The measurement at a step is drawn in this order: position noise, then quantisation, then the velocity
    (difference, filter or true-plus-noise), then the delay line. Built on the wrapped plant's current
    state, as after a reset to it. :meth:`state_dict` holds the wrapped plant's state and the sensors' own
    (noise generator, last measured position, filter, delay line), so a checkpointed run resumes bit for bit.
    """

    own_mass_matrix: Callable[[torch.Tensor], torch.Tensor]

    def __init__(self, plant: Plant, noise_std: float = 0.0, bits: int | None = None, velocity: str = "true",
                 cutoff_hz: float = 100.0, velocity_noise_std: float = 0.0, delay: int = 0, seed: int = 0) -> None:
        if not isinstance(plant, Plant):
            raise TypeError(f"plant: expected a runtime.Plant, got {type(plant).__name__}")
        self.sensors = Sensors((plant.n,), plant.dt, noise_std, bits, velocity, cutoff_hz, velocity_noise_std,
                               delay, seed)
        self.plant = plant
        self._fast = isinstance(plant, ArrayPlant)
        if isinstance(plant, OwnModel):
            self.own_mass_matrix = plant.own_mass_matrix
        q, qd = plant.state()
        self.sensors.start(_array(q), _array(qd))
        self._started = True

    @property
    def last_saturated(self) -> np.ndarray:
        """``bool [n]``: :attr:`saturated` as an array (the :class:`~pcmp_torch.runtime.ArrayPlant` member)."""
        return self.plant.last_saturated if self._fast else self.plant.saturated.detach().cpu().numpy()

    # ------------------------------------------------------------------ the true state
    @property
    def true_q(self) -> torch.Tensor:
        """The wrapped plant's joint positions now (rad, ``[n]``), undelayed and exact."""
        return self.plant.state()[0]

    @property
    def true_qd(self) -> torch.Tensor:
        """The wrapped plant's joint velocities now (rad/s, ``[n]``), undelayed and exact."""
        return self.plant.state()[1]

    # ------------------------------------------------------------------ stepping
    def step_array(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` on float64 arrays ``[n]`` (the :class:`~pcmp_torch.runtime.ArrayPlant` fast path: the
        wrapped plant's ``step_array`` when it has one); returns new arrays."""
        if self._fast:
            q, qd = self.plant.step_array(tau)
        else:
            q, qd = (_array(x) for x in self.plant.step(torch.from_numpy(tau.copy())))
        self.sensors.measure(q, qd)
        return self.sensors.q, self.sensors.qd

    def true_state(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The wrapped plant's ``(q, qd)`` now: what the sensors measure, before noise, quantisation and delay."""
        return self.plant.state()

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict:
        """The wrapped plant's :meth:`~pcmp_torch.runtime.Plant.state_dict` (``"plant"``) and the sensors'
        options and state (``"sensors"``: :meth:`Sensors.state_dict`), tensors and plain values only."""
        return {"plant": self.plant.state_dict(), "sensors": self.sensors.state_dict()}

    def load_state_dict(self, sd: dict) -> None:
        """Restore a :meth:`state_dict`; ``ValueError`` if it comes from sensors with other options or of
        another number of joints, or if the wrapped plant refuses its part (nothing changed then)."""
        if not isinstance(sd, dict) or set(sd) != {"plant", "sensors"}:
            raise ValueError("state_dict: not a SensedPlant state (expected 'plant' and 'sensors')")
        gens = self.sensors.check_state(sd["sensors"])
        self.plant.load_state_dict(sd["plant"])  # may refuse, before anything here changes
        self.sensors.load_state_dict(sd["sensors"], gens)


class SensedBatchedPlant(_Sensed):
    """A :class:`~pcmp_torch.runtime.BatchedPlant` whose state is what the ``B`` robots' sensors report:
    :class:`SensedPlant` for a batch (its parameters), robot ``i`` measured with the seed ``seed + i``.

    Every state it returns is the measurement, float64 CPU tensors ``[B, n]``; everything else (``n``,
    ``batch``, ``dt``, the saturation record) is the wrapped plant's. Every robot is stepped and measured every
    step (it has no ``step_array``: :class:`~pcmp_torch.runtime.BatchPort` then steps the whole batch).
    """

    def __init__(self, plant: BatchedPlant, noise_std: float = 0.0, bits: int | None = None, velocity: str = "true",
                 cutoff_hz: float = 100.0, velocity_noise_std: float = 0.0, delay: int = 0, seed: int = 0) -> None:
        if not isinstance(plant, BatchedPlant):
            raise TypeError(f"plant: expected a runtime.BatchedPlant, got {type(plant).__name__}")
        self.sensors = Sensors((plant.batch, plant.n), plant.dt, noise_std, bits, velocity, cutoff_hz,
                               velocity_noise_std, delay, seed)
        self.plant = plant
        # a batched plant has no state() to start from: the draws SensedPlant's start makes, so that robot i's
        # noise is a SensedPlant's with seed + i; the first reset starts the sensors at the robots' state
        zeros = np.zeros((plant.batch, plant.n))
        self.sensors.start(zeros, zeros)
        self._started = False

    @property
    def batch(self) -> int:
        """The wrapped plant's number of robots."""
        return self.plant.batch


def _number(name: str, value: object) -> float:
    """``value`` as a float; ``TypeError`` naming ``name`` unless it is a real number (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{name}: expected a number, got {type(value).__name__}")
    return float(value)
