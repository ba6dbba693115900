"""Learning configurations and a task's skill: the paper's configuration, the recommended one, and
:func:`make_skill`, the P-CMP a task starts learning from.

A configuration names the P-TP's frequency structure (``freq_basis``, :class:`~pcmp_torch.PTP`), the
P-TP's learner and its learning signal (:class:`~pcmp_torch.runtime.Runner`'s ``learner`` and ``signal``).
"""

from __future__ import annotations

from ._checks import float64_default
from .oscillator import PAFO, PAPER_OSCILLATOR, AdaptiveOscillator
from .primitive import PCMP
from .tasks import Task
from .torque import PTP

__all__ = ["MODEL_BASED", "PAPER", "PRESETS", "RECOMMENDED", "make_skill"]

PAPER = {"freq_basis": "gaussian", "learner": "fel", "signal": "tau_b"}
"""The paper's configuration (eqs 18, 21): the defaults of :class:`~pcmp_torch.tasks.Task`, :func:`make_skill`
and :class:`~pcmp_torch.runtime.Runner`."""
RECOMMENDED = {"freq_basis": "poly", "learner": "memory", "signal": "tau_b"}
"""The ``learn`` command's default, chosen from measurements on the LWR-4 swing (docs: "Skill transfer"): the
``"poly"`` P-TP, :class:`~pcmp_torch.learn.MemoryFEL`, the feedback torque ``tau_b`` as the learning signal.
Model-free (no inertia ``M(q)``, no measured acceleration), it runs on every back end (the fused step packs
MemoryFEL's covariance) and stays bounded under noisy, differenced velocities (docs/runtime.md, "Sensors")."""
MODEL_BASED = {"freq_basis": "poly", "learner": "memory", "signal": "deficit"}
""":data:`RECOMMENDED` with the ``"deficit"`` signal ``tau_b + M(q) (pdd_d - qdd)``: it needs the robot's
own-model inertia and a measured acceleration, runs on the reference back end only, learns a little faster on
exact sensors and diverges on a velocity differenced from noisy positions (docs: "Skill transfer", docs/runtime.md,
"Sensors"); what the swing experiment of ``reproduce`` was measured with."""
PRESETS = {"recommended": RECOMMENDED, "model-based": MODEL_BASED, "paper": PAPER}
"""The named configurations (the CLI's ``--preset``)."""


def make_skill(task: Task, omega: float, oscillator: AdaptiveOscillator | None = None,
               freq_basis: str | None = None) -> PCMP:
    """P-CMP for ``task``: P-AFO (:data:`~pcmp_torch.oscillator.PAPER_OSCILLATOR`), P-DMP fitted to the path
    (eq 12), empty P-TP (frequency structure ``freq_basis``, default the task's; ``n_freq`` the task's for
    the Gaussian kernels of eq 18, the P-TP's default for ``"poly"``). Built in float64 whatever torch's
    default dtype (kernel centres, widths and the P-DMP fit computed in float64, not cast from float32), so
    the skill is the same in every process: the ``learn`` command, a sweep, a Ray worker."""
    with float64_default():
        osc = oscillator or PAFO(**PAPER_OSCILLATOR)
        basis = freq_basis or task.freq_basis
        ptp = PTP(task.n, task.n_phase, task.n_freq if basis == "gaussian" else None, task.freq_range, freq_basis=basis)
        return PCMP(osc, task.fit_dmp(omega), ptp).double()
