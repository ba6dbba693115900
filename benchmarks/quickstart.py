"""The README Quick start, measured: its control loop written by hand (``cmp.step`` + controller +
``fel.step``) vs the same step through :class:`pcmp_torch.fast.FusedStep` (side by side in one run), and
the cost of :func:`pcmp_torch.learn.fit_dmp_rollout` on its motion over 2 s at 1 kHz (2000 samples, 2 DOF,
25 kernels) with the defaults and with the former defaults (zero weights, ``z0 = 0``, no warm start, 10
L-BFGS iterations).

The README's Quick start itself, run as a user runs it with an empty package cache and again with a warm one
(``--part first-run``).

``python benchmarks/quickstart.py [--part loop|fit|first-run|all] [--out runs/bench_quickstart.json]``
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
from pcmp_torch.kernels import wrap_phase  # noqa: E402

DT, OMEGA = 1e-3, 2 * math.pi  # the Quick start's step and frequency (1 Hz)


def demo(samples: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The Quick start's motion: phase ``[T]`` (unwrapped) and positions ``[T, 2]``."""
    phase = torch.arange(samples) * DT * OMEGA
    return phase, torch.stack([0.5 * torch.sin(phase), 0.3 * torch.cos(2 * phase)], -1)


def quick_start_skill():
    """The Quick start's 2-DOF P-CMP, FEL, controller and start position."""
    phase, y = demo(1000)
    dmp = pc.PDMP(2, n_kernels=25)
    dmp.fit(phase, OMEGA, y, y.diff(dim=0, prepend=y[-1:]) / DT,
            torch.stack([-0.5 * OMEGA**2 * torch.sin(phase), -1.2 * OMEGA**2 * torch.cos(2 * phase)], -1))
    ptp = pc.PTP(2, n_phase=25, n_freq=6, freq_range=(0.0, 4 * math.pi))
    cmp = pc.PCMP(pc.PAFO(order=4, kappa=20.0, eta=2.0), dmp, ptp)
    return cmp, pc.learn.FEL(ptp, rate=10.0), pc.CompliantController(kp=50.0, kd=2.0), y[0].clone()


def loop(steps: int) -> dict:
    """us per step of the hand-written loop and of FusedStep (eager, aoti), and the speed-ups."""
    result: dict = {"steps": steps, "us_per_step": {}}
    cmp, fel, ctrl, p = quick_start_skill()
    pd = torch.zeros(2)
    box = {"state": cmp.initial_state((), coef=0.5), "k": 0}

    def user_step():
        k = box["k"] = box["k"] + 1
        q_in = torch.tensor(math.cos(OMEGA * k * DT))
        with torch.inference_mode():  # as the Quick start runs its loop
            box["state"], h = cmp.step(box["state"], q_in, DT)
            tau_b = ctrl(h.p, h.pd, h.pdd, p, pd)
            _ = tau_b + h.tau_f
            fel.step(h.phase, h.omega, tau_b, DT, basis=h.factors)

    result["us_per_step"]["user loop (Quick start)"] = 1e6 * per_call(user_step, steps, repeats=5)
    for backend in ("eager", "aoti"):
        cmp, fel, ctrl, p = quick_start_skill()
        tic = time.perf_counter()
        step = FusedStep(cmp, ctrl, DT, fel, backend=backend)
        step.reset(cmp.initial_state((), coef=0.5))
        result[f"{backend}_build_s"] = time.perf_counter() - tic
        box["k"] = 0

        def fused_step(step=step, p=p):
            k = box["k"] = box["k"] + 1
            step(math.cos(OMEGA * k * DT), p, pd)

        result["us_per_step"][f"FusedStep({backend})"] = 1e6 * per_call(fused_step, steps, repeats=5)
    base = result["us_per_step"]["user loop (Quick start)"]
    result["speedup_vs_user_loop"] = {k: base / v for k, v in result["us_per_step"].items()}
    for k, v in result["us_per_step"].items():
        print(f"{k:>26}: {v:8.1f} us/step  ({result['speedup_vs_user_loop'][k]:.1f}x)")
    return result


def fit(seconds: float) -> dict:
    """Rollouts, seconds and relative RMS error of fit_dmp_rollout, per setting."""
    phase, y = demo(round(seconds / DT))
    phase = wrap_phase(phase)
    yd0 = torch.tensor([0.5 * OMEGA, 0.0])
    result: dict = {"samples": len(phase)}
    for name in ("defaults", "iters=2", "former defaults"):
        dmp = pc.PDMP(2, n_kernels=25)
        kw = {"defaults": {}, "iters=2": {"iters": 2},
              "former defaults": {"warm_start": False, "state": dmp.initial_state(y[0]), "iters": 10}}[name]
        rollouts = [0]

        def counted(*a, rollout=dmp.rollout, rollouts=rollouts, **k):
            rollouts[0] += 1
            return rollout(*a, **k)

        dmp.rollout = counted
        tic = time.perf_counter()
        losses = pc.learn.fit_dmp_rollout(dmp, phase, OMEGA, y, DT, **kw)
        wall = time.perf_counter() - tic
        del dmp.rollout
        with torch.no_grad():  # the fit, judged from the data's true state
            out = dmp.rollout(phase[:-1], OMEGA, DT, dmp.initial_state(y[0], yd0 / OMEGA)).y
        rel = float((out - y[1:]).pow(2).mean().sqrt() / y.pow(2).mean().sqrt())
        result[name] = {"rollouts": rollouts[0], "seconds": wall, "relative_rms": rel, "losses": losses}
        print(f"{name:>20}: {rollouts[0]:4d} rollouts, {wall:6.1f} s, relative RMS error {rel:.2e}")
    return result


def readme_quick_start() -> str:
    """The README's Quick start: the first ``python`` block after its heading."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text[text.index("## Quick start"):]
    start = section.index("```python\n") + len("```python\n")
    return section[start:section.index("```", start)]


def first_run(runs: int = 2) -> dict:
    """Wall time of the README's Quick start as a user runs it (``python file.py`` in a fresh process, imports
    included), with an empty package cache and then ``runs - 1`` times with the cache the first run filled
    (after its background builder finished), and what it printed on standard error."""
    import os
    import subprocess
    import tempfile

    folder = Path(tempfile.mkdtemp(prefix="pcmp_quickstart_"))
    script = folder / "quick_start.py"
    script.write_text(readme_quick_start())
    env = {**os.environ, "PCMP_TORCH_CACHE": str(folder / "cache"), "OMP_NUM_THREADS": "1"}
    env.pop("PCMP_TORCH_QUIET", None)
    result: dict = {"script": "README.md, Quick start", "runs": []}
    for i in range(runs):
        tic = time.perf_counter()
        done = subprocess.run([sys.executable, str(script)], cwd=folder, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - tic
        if done.returncode:
            raise RuntimeError(f"the Quick start failed:\n{done.stderr[-3000:]}")
        lines = [ln for ln in done.stderr.splitlines() if ln.startswith("[pcmp_torch]")]
        result["runs"].append({"cache": "empty" if i == 0 else "warm", "wall_s": wall, "progress": lines})
        print(f"Quick start run {i + 1} ({result['runs'][-1]['cache']} cache): {wall:.1f} s wall")
        for ln in lines:
            print("   ", ln)
        if i == 0:  # let the background builder finish (it fills the cache for the next run)
            tic = time.perf_counter()
            while time.perf_counter() - tic < 300 and not any((folder / "cache" / "aoti").glob("*.pt2")):
                time.sleep(1.0)
            time.sleep(2.0)
            result["background_build_done_s"] = wall + time.perf_counter() - tic
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--part", choices=("loop", "fit", "first-run", "all"), default="all")
    ap.add_argument("--steps", type=int, default=2000, help="steps per timed repeat of the loop")
    ap.add_argument("--seconds", type=float, default=2.0, help="length of the demonstration for the fit")
    ap.add_argument("--out", default="runs/bench_quickstart.json")
    args = ap.parse_args()
    setup()
    result = {}
    if args.part in ("loop", "all"):
        result["loop"] = loop(args.steps)
    if args.part in ("fit", "all"):
        result["fit_dmp_rollout"] = fit(args.seconds)
    if args.part in ("first-run", "all"):
        result["first_run"] = first_run()
    write(args.out, result)


if __name__ == "__main__":
    main()
