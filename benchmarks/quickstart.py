"""The README Quick start's control loop written by hand (``cmp.step`` + controller + ``fel.step``) vs the
same step through :class:`pcmp_torch.fast.FusedStep`, measured side by side in one run.

``python benchmarks/quickstart.py [--steps N] [--out runs/bench_quickstart.json]``
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import per_call, setup, write  # noqa: E402

import pcmp_torch as pc  # noqa: E402
from pcmp_torch.fast import FusedStep  # noqa: E402


def quick_start_skill(dt: float, omega: float):
    """The Quick start's 2-DOF P-CMP, FEL and controller."""
    phase = torch.arange(1000) * dt * omega
    demo = torch.stack([0.5 * torch.sin(phase), 0.3 * torch.cos(2 * phase)], -1)
    dmp = pc.PDMP(2, n_kernels=25)
    dmp.fit(phase, omega, demo, demo.diff(dim=0, prepend=demo[-1:]) / dt,
            torch.stack([-0.5 * omega**2 * torch.sin(phase), -1.2 * omega**2 * torch.cos(2 * phase)], -1))
    ptp = pc.PTP(2, n_phase=25, n_freq=6, freq_range=(0.0, 4 * math.pi))
    cmp = pc.PCMP(pc.PAFO(order=4, kappa=20.0, eta=2.0), dmp, ptp)
    return cmp, pc.learn.FEL(ptp, rate=10.0), pc.CompliantController(kp=50.0, kd=2.0), demo[0].clone()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=2000, help="steps per timed repeat")
    ap.add_argument("--out", default="runs/bench_quickstart.json")
    args = ap.parse_args()
    setup()
    dt, omega = 1e-3, 2 * math.pi
    result: dict = {"steps": args.steps, "us_per_step": {}}

    cmp, fel, ctrl, p = quick_start_skill(dt, omega)
    pd = torch.zeros(2)
    box = {"state": cmp.initial_state((), coef=0.5), "k": 0}

    def user_step():
        k = box["k"] = box["k"] + 1
        q_in = torch.tensor(math.cos(omega * k * dt))
        box["state"], h = cmp.step(box["state"], q_in, dt)
        tau_b = ctrl(h.p, h.pd, h.pdd, p, pd)
        _ = tau_b + h.tau_f
        fel.step(h.phase, h.omega, tau_b, dt, basis=h.factors)

    result["us_per_step"]["user loop (Quick start)"] = 1e6 * per_call(user_step, args.steps, repeats=5)
    for backend in ("eager", "aoti"):
        cmp, fel, ctrl, p = quick_start_skill(dt, omega)
        tic = time.perf_counter()
        step = FusedStep(cmp, ctrl, dt, fel, backend=backend)
        step.reset(cmp.initial_state((), coef=0.5))
        result[f"{backend}_build_s"] = time.perf_counter() - tic
        box["k"] = 0

        def fused_step(step=step, p=p):
            k = box["k"] = box["k"] + 1
            step(math.cos(omega * k * dt), p, pd)

        result["us_per_step"][f"FusedStep({backend})"] = 1e6 * per_call(fused_step, args.steps, repeats=5)
    base = result["us_per_step"]["user loop (Quick start)"]
    result["speedup_vs_user_loop"] = {k: base / v for k, v in result["us_per_step"].items()}
    for k, v in result["us_per_step"].items():
        print(f"{k:>26}: {v:8.1f} us/step  ({result['speedup_vs_user_loop'][k]:.1f}x)")
    write(args.out, result)


if __name__ == "__main__":
    main()
