"""Long operation of the full on-line system: P-AFO + P-DMP with on-line RLS + FEL on the LWR-4 swing.

``run(seconds)`` executes the swing at 1 Hz with RLS (global, forgetting 0.998) keeping the P-DMP on the
demonstrated motion and FEL learning the P-TP, and records what must stay bounded: the phase range, Omega,
the RLS covariance, the P-TP/P-DMP weights, and the SSE per period (which must stay at its learned level).
"""

from __future__ import annotations

import math

from .learning import Runner, make_skill
from .tasks import swing_task


def run(seconds: float, freq_hz: float = 1.0, progress=None, backend: str = "reference") -> dict:
    """Run and summarise; ``backend`` selects the control-step path (:class:`Runner`)."""
    task = swing_task()
    runner = Runner(task, make_skill(task, 2 * math.pi * freq_hz), rls=True, backend=backend)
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
    }
