"""Learning configurations and a task's skill: the named presets, the one each task runs with
(:func:`for_task`), and :func:`make_skill`, the P-CMP a task starts learning from.

A configuration names the P-TP's frequency structure (``freq_basis``, :class:`~pcmp_torch.PTP`), the
P-TP's learner, its learning signal and the learner's rate (:class:`~pcmp_torch.runtime.Runner`'s
``learner``, ``signal`` and ``rate``). Every entry point that runs a task (:func:`make_skill`,
:class:`~pcmp_torch.runtime.Runner`, :class:`~pcmp_torch.runtime.BatchedRunner`,
:func:`~pcmp_torch.runtime.sweep.sweep`, :meth:`~pcmp_torch.runtime.StepController.for_task`, the CLI) fills
each part it is not given from :func:`for_task`: one default, chosen by the task (its frequency profile),
not by the user.
"""

from __future__ import annotations

import inspect
import math
from typing import TYPE_CHECKING

from ._checks import float64_default
from .learn import FEL, MemoryFEL
from .oscillator import PAFO, PAPER_OSCILLATOR, AdaptiveOscillator
from .primitive import PCMP
from .torque import FREQ_BASES, PTP

if TYPE_CHECKING:
    from .tasks import Task

__all__ = ["LEARNERS", "MODEL_BASED", "PAPER", "PRESETS", "RATES", "RECOMMENDED", "SIGNALS", "SWEPT", "describe", "for_task",
           "make_skill", "name_of", "preset"]

LEARNERS = ("fel", "memory")
"""The P-TP's on-line learners: ``"fel"`` (eq 21) and ``"memory"`` (:class:`~pcmp_torch.learn.MemoryFEL`)."""
SIGNALS = ("tau_b", "deficit")
"""What a learner learns from: the feedback torque (eq 21) or the torque deficit (:mod:`pcmp_torch.runtime.deficit`)."""
RATES = {"fel": inspect.signature(FEL).parameters["rate"].default,
         "memory": inspect.signature(MemoryFEL).parameters["gain"].default}
"""Each learner's own default rate (its constructor's): FEL's iota 10 1/s (the paper's), MemoryFEL's gain 2 per
period; what a learner runs at when neither a rate nor its preset gives one."""
PAPER = {"freq_basis": "gaussian", "learner": "fel", "signal": "tau_b", "rate": 10.0}
"""The paper's configuration (eqs 18, 21): Gaussian frequency kernels, FEL at iota = 10 1/s on ``tau_b``."""
RECOMMENDED = {"freq_basis": "poly", "learner": "memory", "signal": "tau_b", "rate": 2.0}
"""The default of every task whose frequencies are visited one after another (the LWR-4 and Panda swings;
:func:`for_task`), chosen from measurements on the LWR-4 swing (docs: "Skill transfer"): the ``"poly"`` P-TP,
:class:`~pcmp_torch.learn.MemoryFEL` at gain 2 per period, the feedback torque ``tau_b`` as the learning
signal. Model-free (no inertia ``M(q)``, no measured acceleration), it runs on every back end (the fused step
packs MemoryFEL's covariance) and stays bounded under noisy, differenced velocities (docs/runtime.md,
"Sensors")."""
MODEL_BASED = {"freq_basis": "poly", "learner": "memory", "signal": "deficit", "rate": 2.0}
""":data:`RECOMMENDED` with the ``"deficit"`` signal ``tau_b + M(q) (pdd_d - qdd)``: it needs the robot's
own-model inertia and a measured acceleration, runs on the reference back end only, learns a little faster on
exact sensors and diverges on a velocity differenced from noisy positions (docs: "Skill transfer", docs/runtime.md,
"Sensors"); what the swing experiment of ``reproduce`` was measured with."""
SWEPT = {"freq_basis": "gaussian", "learner": "fel", "signal": "tau_b", "rate": 5.0}
"""The default of a task whose frequency is swept continuously (the Panda elbow stretching, section 4.3;
:func:`for_task`): the paper's structure (eq 18's local Gaussian frequency kernels, FEL on ``tau_b``) at
iota = 5 1/s. The ``"poly"`` factor has global support in Omega, so in a continuous sweep every update moves
``tau_f`` at every frequency and the map does not hold frozen (docs: "Skill transfer", "The Panda elbow
sweep": :data:`RECOMMENDED` frozen at 10.4x its end of learning in the quick sweep, this preset 0.35x)."""
PRESETS = {"recommended": RECOMMENDED, "model-based": MODEL_BASED, "paper": PAPER, "swept": SWEPT}
"""The named configurations (the CLI's ``--preset``): each names the P-TP's frequency structure, its learner,
the learning signal and the learner's rate (FEL's iota in 1/s, MemoryFEL's gain per period)."""


def preset(name: str | dict) -> dict:
    """A copy of the configuration ``name`` (a key of :data:`PRESETS`), or of ``name`` itself when it is a
    configuration dict (checked: the keys of :data:`PAPER`, a known learner, signal and structure, a rate > 0)."""
    if isinstance(name, str):
        if name not in PRESETS:
            raise ValueError(f"preset: expected one of {tuple(PRESETS)}, got {name!r}")
        return dict(PRESETS[name])
    if not isinstance(name, dict) or set(name) != set(PAPER):
        raise ValueError(f"preset: expected a name of {tuple(PRESETS)} or a dict with the keys {sorted(PAPER)}, got {name!r}")
    for key, allowed in (("learner", LEARNERS), ("signal", SIGNALS), ("freq_basis", FREQ_BASES)):
        if name[key] not in allowed:
            raise ValueError(f"preset: {key} must be one of {tuple(allowed)}, got {name[key]!r}")
    if not (isinstance(name["rate"], (int, float)) and math.isfinite(name["rate"]) and name["rate"] > 0):
        raise ValueError(f"preset: rate must be a finite number > 0, got {name['rate']!r}")
    return dict(name)


def for_task(task: Task) -> dict:
    """The configuration the library runs ``task`` with when none is given: :data:`PRESETS` ``[task.preset]``
    (:data:`RECOMMENDED` for the swings, :data:`SWEPT` for the elbow sweep; a copy). ``ValueError`` naming
    ``task.preset`` when it is not a preset's name."""
    if task.preset not in PRESETS:
        raise ValueError(f"task.preset: expected one of {tuple(PRESETS)}, got {task.preset!r}")
    return preset(task.preset)


def name_of(config: dict) -> str:
    """The name of the preset ``config`` is, or ``"custom"``."""
    return next((k for k, v in PRESETS.items() if v == config), "custom")


def describe(config: dict, skill: PCMP | None = None, **extra) -> dict:
    """The full configuration a run records (``metrics.json``, ``results.json``, ``latency.json``, a skill
    file's ``config``): ``preset`` (:func:`name_of`), the configuration's parts, with ``skill`` its
    oscillator (class and constructor arguments), P-DMP and P-TP structures, and ``extra`` (back end, control
    period, sensors, ...). Plain JSON values."""
    record = {"preset": name_of(config), **config}
    if skill is not None:
        record.update(oscillator={"class": type(skill.oscillator).__name__, **skill.oscillator.config()},
                      dmp=skill.dmp.config(), ptp=skill.ptp.config())
    return {**record, **extra}


def make_skill(task: Task, omega: float, oscillator: AdaptiveOscillator | None = None,
               freq_basis: str | None = None) -> PCMP:
    """P-CMP for ``task``: P-AFO (:data:`~pcmp_torch.oscillator.PAPER_OSCILLATOR`), P-DMP fitted to the path
    (eq 12), empty P-TP (frequency structure ``freq_basis``, default the task's preset's, :func:`for_task`;
    ``n_freq`` the task's for the Gaussian kernels of eq 18, the P-TP's default for ``"poly"``). Built in float64 whatever torch's
    default dtype (kernel centres, widths and the P-DMP fit computed in float64, not cast from float32), so
    the skill is the same in every process: the ``learn`` command, a sweep, a Ray worker."""
    with float64_default():
        osc = oscillator or PAFO(**PAPER_OSCILLATOR)
        basis = freq_basis or for_task(task)["freq_basis"]
        ptp = PTP(task.n, task.n_phase, task.n_freq if basis == "gaussian" else None, task.freq_range, freq_basis=basis)
        return PCMP(osc, task.fit_dmp(omega), ptp).double()
