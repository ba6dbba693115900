"""Long operation of the full on-line system: P-AFO + P-DMP with on-line RLS + the P-TP's learner on the LWR-4
swing.

``run(seconds)`` executes the swing at 1 Hz with RLS (global, forgetting 0.998) keeping the P-DMP on the
demonstrated motion and the learner of ``preset`` (default the task's, :func:`~pcmp_torch.presets.for_task`:
MemoryFEL on the poly P-TP; ``"paper"``: FEL on the Gaussian one) learning the P-TP, and records what must stay
bounded: the phase range, Omega, the RLS covariance, the P-TP/P-DMP weights, and the SSE per period (which
must stay at its learned level), and the saturated joint-steps (in all and over the second half).
"""

from __future__ import annotations

import math

from ..presets import for_task
from ..presets import preset as resolve_preset
from .learning import Runner, make_skill
from .tasks import swing_task


def run(seconds: float, freq_hz: float = 1.0, progress=None, backend: str = "reference",
        preset: str | dict | None = None) -> dict:
    """Run and summarise; ``backend`` selects the control-step path (:class:`Runner`), ``preset`` the learning
    configuration (a name or dict of :data:`~pcmp_torch.presets.PRESETS`; default the task's)."""
    task = swing_task()
    config = for_task(task) if preset is None else resolve_preset(preset)
    skill = make_skill(task, 2 * math.pi * freq_hz, freq_basis=config["freq_basis"])
    runner = Runner(task, skill, config["rate"], rls=True, backend=backend, learner=config["learner"],
                    signal=config["signal"])
    recs = runner.execute(freq_hz, seconds=seconds, log_every=50, progress=progress)
    lg = runner.log
    sse = [r["sse"] for r in recs]
    n = len(sse)
    return {
        "steps": round(runner.t / runner.dt),
        "phase_min": min(lg.phase),
        "phase_max": max(lg.phase),
        "omega_min": min(lg.omega),
        "omega_max": max(lg.omega),
        "rls_max_abs_P": float(runner.rls.P.abs().max()),
        "rls_max_covariance": runner.rls.max_covariance,
        "ptp_max_abs_weight": float(runner.skill.ptp.weight.detach().abs().max()),
        "dmp_max_abs_weight": float(runner.skill.dmp.weight.detach().abs().max()),
        "sse_first": sse[0],
        "sse_mid": sum(sse[n // 2 - 2 : n // 2 + 1]) / 3 if n >= 6 else sse[-1],
        "sse_last": sum(sse[-3:]) / min(3, n),
        "saturations": int(runner.plant.saturation_count.sum()),
        "saturations_second_half": sum(r["saturations"] for r in recs[n // 2:]),
        "config": config,
    }
