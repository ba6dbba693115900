"""Cost of :func:`pcmp_torch.learn.fit_dmp_rollout` on the README Quick start's motion over 2 s at 1 kHz
(2000 samples, 2 DOF, 25 kernels): rollouts, seconds and the fit, with the defaults and with the former
defaults (zero weights, ``z0 = 0``, no warm start, 10 L-BFGS iterations).

``python benchmarks/fit_dmp.py [--out runs/bench_fit_dmp.json]``
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import setup, write  # noqa: E402

import pcmp_torch as pc  # noqa: E402
from pcmp_torch.kernels import wrap_phase  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=2.0, help="length of the demonstration")
    ap.add_argument("--out", default="runs/bench_fit_dmp.json")
    args = ap.parse_args()
    setup()
    dt, omega = 1e-3, 2 * math.pi
    t = torch.arange(round(args.seconds / dt)) * dt
    y = torch.stack([0.5 * torch.sin(omega * t), 0.3 * torch.cos(2 * omega * t)], -1)
    yd0 = torch.tensor([0.5 * omega, 0.0])
    phase = wrap_phase(omega * t)
    cases = {
        "defaults": {},
        "defaults, iters=1": {"iters": 1},
        "former defaults": {"warm_start": False, "state": "zero-velocity"},
    }
    result: dict = {"samples": len(t), "cases": {}}
    for name, kw in cases.items():
        dmp = pc.PDMP(2, n_kernels=25)
        if kw.get("state") == "zero-velocity":
            kw = {**kw, "state": dmp.initial_state(y[0])}
        rollouts = [0]
        rollout = dmp.rollout

        def counted(*a, rollout=rollout, rollouts=rollouts, **k):
            rollouts[0] += 1
            return rollout(*a, **k)

        dmp.rollout = counted
        tic = time.perf_counter()
        losses = pc.learn.fit_dmp_rollout(dmp, phase, omega, y, dt, **kw)
        wall = time.perf_counter() - tic
        del dmp.rollout
        with torch.no_grad():  # the fit, judged from the data's true state
            out = dmp.rollout(phase[:-1], omega, dt, dmp.initial_state(y[0], yd0 / omega)).y
        rel = float((out - y[1:]).pow(2).mean().sqrt() / y.pow(2).mean().sqrt())
        result["cases"][name] = {"rollouts": rollouts[0], "seconds": wall, "relative_rms": rel, "losses": losses}
        print(f"{name:>20}: {rollouts[0]:4d} rollouts, {wall:6.1f} s, relative RMS error {rel:.2e}")
    write(args.out, result)


if __name__ == "__main__":
    main()
