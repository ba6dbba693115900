"""Section 4.3, Figs 7-8: Panda elbow-rehabilitation stretching with a frequency sweep.

Kp = 20 Nm/rad, P-TP with M = 25 phase and K = 6 frequency kernels on [0, pi] rad/s (eq 18), FEL (eq 21) on
``tau_b`` at iota = 5 (paper: 10; see :func:`run`), the Franka's own gravity compensation; the forearm (its
weight, the passive elbow) is what is learned. The stretching motion comes from IK of the wrist along the
elbow arc (a kinesthetic-like demonstration). Three stages, each over the same frequency sweep (up and down
through the range): (1) no feed-forward, (2) learning over two sweeps, (3) validation with learning off. As in
Fig 8 (top, "the desired motion frequency") the frequency is commanded: the P-CMP's phase integrates it.
Reported: SSE per window, ``|v - v_final| / |v_final|`` over time, snapshots of one joint's weight matrix.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from ..presets import for_task
from ..runtime.controller import fill_config
from .learning import Runner, make_skill
from .tasks import elbow_task

F_LO, F_HI = 0.1, 0.45  # Hz; inside the kernels' [0, pi] rad/s = [0, 0.5] Hz


def sweep(t0: float, duration: float) -> Callable[[float], float]:
    """Frequency (Hz) going F_LO -> F_HI -> F_LO linearly over ``duration`` seconds from ``t0``."""

    def f(t: float) -> float:
        x = min(max((t - t0) / duration, 0.0), 1.0)
        return F_LO + (F_HI - F_LO) * (1 - abs(2 * x - 1))

    return f


def run(out: Path, quick: bool = False, learner: str | None = None, freq_basis: str | None = None,
        signal: str | None = None, rate: float | None = None, learner_options: dict | None = None) -> dict:
    """Run the three stages; write figures into ``out``; return the metrics.

    Default (each part not given): the elbow task's preset, :data:`~pcmp_torch.presets.SWEPT` (the paper's
    structure: Gaussian frequency kernels, FEL, ``tau_b``, at iota = 5 instead of the paper's 10; ``rate=10.0``
    runs the paper's configuration), not the swing's recommended one. Measured at full length (two 200 s
    learning sweeps), SSE per 5 s frozen / at the end of learning and frozen / no feed-forward (976): iota 5:
    8.1 / 9.1 = 0.88x, 0.8%; iota 2: 4.2 / 12.3 = 0.34x, 0.4% (slower: 493 over the first learning sweep against
    193); iota 10: 29.7 / 2.6 = 11.6x, 3%; poly + MemoryFEL (resolution 1e-2) + deficit: 910 / 1.02, 93%, with
    the shoulder (joint 2, 87 Nm) saturated for 15343 steps of the validation sweep. Why, and the quick-run
    measurements behind the choice: docs, "Skill transfer" ('The Panda elbow sweep').
    ``rate``: FEL's iota (``learner="fel"``); ``learner_options``: further learner arguments (default
    ``{"resolution": 1e-2}`` for ``"memory"``).
    """
    from . import plots

    task = elbow_task()
    preset = for_task(task)
    freq_basis = freq_basis or preset["freq_basis"]
    learner, signal, rate = fill_config(task, learner, signal, rate)
    sweep_s = 45.0 if quick else 200.0
    window = 5.0
    skill = make_skill(task, 2 * math.pi * F_LO, freq_basis=freq_basis)
    # a continuous sweep: MemoryFEL updates nearby frequencies together (its docstring, 'Resolution')
    if learner_options is None and learner == "memory":
        learner_options = {"resolution": 1e-2}
    runner = Runner(task, skill, rate=rate, commanded=True, learner=learner, signal=signal,
                    learner_options=learner_options)
    stage1 = runner.execute(sweep(0.0, sweep_s), seconds=sweep_s, learn=False, window=window)
    t1 = runner.t
    counts = [0 * runner.plant.saturation_count, runner.plant.saturation_count.copy()]  # per joint, cumulative
    stage2 = runner.execute(sweep(t1, sweep_s), seconds=sweep_s, window=window, reset=False)
    counts.append(runner.plant.saturation_count.copy())
    stage2 += runner.execute(sweep(t1 + sweep_s, sweep_s), seconds=sweep_s, window=window, reset=False)
    t2 = runner.t
    counts.append(runner.plant.saturation_count.copy())
    stage3 = runner.execute(sweep(t2, sweep_s), seconds=sweep_s, learn=False, window=window, reset=False)
    counts.append(runner.plant.saturation_count.copy())
    weights = runner.log.weights
    v_final = weights[len(stage1) + len(stage2) - 1]
    rel = [float((w - v_final).norm() / v_final.norm()) for w in weights]
    # like for like: the validation sweep against the last learning sweep (same frequency profile)
    end_learning = sum(r["sse"] for r in stage2[len(stage2) // 2:]) / (len(stage2) - len(stage2) // 2)
    validation = sum(r["sse"] for r in stage3) / len(stage3)
    first_sweep_end = len(stage1) + len(stage2) // 2 - 1
    metrics = {
        "sweep_seconds": sweep_s,
        "window_seconds": window,
        "freq_range_hz": [F_LO, F_HI],
        "sse_no_feedforward": sum(r["sse"] for r in stage1) / len(stage1),
        "sse_first_learning_window": stage2[0]["sse"],
        "sse_end_of_learning": end_learning,
        "sse_first_learning_sweep": sum(r["sse"] for r in stage2[: len(stage2) // 2]) / (len(stage2) // 2),
        "sse_validation": validation,
        "validation_over_end_of_learning": validation / end_learning,
        "validation_over_no_feedforward": validation / (sum(r["sse"] for r in stage1) / len(stage1)),
        "learner": learner,
        "signal": signal,
        "freq_basis": freq_basis,
        "rate": runner.fel.rate,
        "learner_options": learner_options,
        # saturated steps of each joint in each sweep: no-FF, learning 1 and 2, validation
        "saturations_per_joint_per_sweep": [(b - a).tolist() for a, b in zip(counts, counts[1:], strict=False)],
        "saturations_per_stage": [sum(r["saturations"] for r in st) for st in (stage1, stage2, stage3)],
        "weights_rel_to_final_after_first_sweep": rel[first_sweep_end],
        "saturations": int(runner.plant.saturation_count.sum()),
        "paper_claim": ("one sweep already improves tracking significantly; weights at ~80% of final after the "
                        "first sweep; validation error stays low"),
    }
    records = stage1 + stage2 + stage3
    metrics["figures"] = [str(p) for p in plots.elbow_plots(records, rel, weights, (t1, t2), runner.log, out)]
    return metrics
