"""Phase offset to a knee-flexion leader's own phase over stride frequencies 0.7-1.3 Hz and random starts:
the default P-AFO, the same with kappa 8, the paper-faithful one, the rates per period (``PER_PERIOD_OSCILLATOR``,
with its frequency-locked loop), and the gait-phase adaptive oscillator of PyPI
``adaptive-oscillator`` 0.2.1 (multi-harmonic, one phase per harmonic; installed by benchmarks/setup),
with the microseconds each spends per input sample.

    bash benchmarks/setup && OMP_NUM_THREADS=1 .venv-bench/bin/python benchmarks/phase_offset.py \\
        [--n 8] [--peer-n 4] [--seconds 60] [--out runs/phase_offset.json]

The offset is ``phase - theta`` (the peer: its fundamental phase ``phi_1``), circular-averaged over each
run's last 10 whole periods; the spread is max - min over all runs (after removing the common mean).
Every run has its own leader (:func:`pcmp_torch.signals.leader_signal`: random gain, offset and start
phase, 0.5 deg noise) and its own start (phase uniform, Omega(0) off by up to 30 %, zero coefficients).
The peer runs at its own sample rate (100 Hz, its ``DEFAULT_DELTA_TIME``) on the same signals.
"""

from __future__ import annotations

import argparse
import math
import time

import torch
from _common import per_call, setup, write

import pcmp_torch as pc
from pcmp_torch.experiments.lock import offset_spread
from pcmp_torch.oscillator import PAPER_OSCILLATOR, PER_PERIOD_OSCILLATOR
from pcmp_torch.signals import circular_deviation, leader_signal

FREQS = (0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3)


def peer_offsets(n: int, seconds: float, dt: float = 0.01, seed: int = 0) -> dict:
    """The peer's converged offset ``phi_1 - theta`` on the same kind of runs as :func:`offset_spread`."""
    from adaptive_oscillator.definitions import AOParameters
    from adaptive_oscillator.oscillator import AdaptiveOscillator

    g = torch.Generator().manual_seed(seed)
    steps = round(seconds / dt)
    t = torch.arange(steps, dtype=torch.float64) * dt
    offsets, finals, wall, samples = [], [], 0.0, 0
    for i, f in enumerate(FREQS):
        row = []
        for j in range(n):
            sig = leader_signal(t, freqs_hz=(f,), seed=1000 + i * n + j)
            ao = AdaptiveOscillator(AOParameters())
            ao.omega = 2 * math.pi * f * (1.0 + 0.3 * (2.0 * float(torch.rand((), generator=g)) - 1.0))
            ao.phi = float(torch.rand((), generator=g)) * 2 * math.pi * (1.0 + torch.arange(ao.n).numpy())
            first = steps - round(10 / f / dt)
            s = c = 0.0
            tic = time.perf_counter()
            for k in range(1, steps):
                ao.update(float(t[k]), float(sig.q[k]))
                if k >= first:
                    d = float(ao.phi[0]) - float(sig.theta[k])
                    s, c = s + math.sin(d), c + math.cos(d)
            wall += time.perf_counter() - tic
            samples += steps - 1
            row.append(math.atan2(s, c))
            finals.append(ao.omega / (2 * math.pi * f))
        offsets.append(row)
    off = torch.tensor(offsets)
    centred = circular_deviation(off)
    return {"spread": float(centred.max() - centred.min()), "spread_per_freq": [float(r.max() - r.min()) for r in centred],
            "offsets": centred.tolist(), "omega_ratio_final": finals, "us_per_sample": 1e6 * wall / samples,
            "dt": dt, "runs": len(FREQS) * n}


def us_per_sample(osc: pc.PAFO, dt: float = 1e-3) -> float:
    """Microseconds of one eager :meth:`step` of a single oscillator (batch shape ``()``)."""
    state = [osc.initial_state((), coef=0.1)]
    k = [0]

    def one() -> None:
        k[0] += 1
        state[0] = osc.step(state[0], math.cos(2 * math.pi * k[0] * dt), dt)

    return 1e6 * per_call(one, 2000, repeats=5)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=8, help="random starts per frequency (ours)")
    parser.add_argument("--peer-n", type=int, default=4, help="random starts per frequency (peer; ~4 s of CPU per run)")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--out", default="runs/phase_offset.json")
    args = parser.parse_args(argv)
    setup()
    out = {"freqs_hz": list(FREQS), "seconds": args.seconds}
    configs = {"default": pc.PAFO(), "kappa8": pc.PAFO(kappa=8.0), "paper": pc.PAFO(**PAPER_OSCILLATOR),
               "per_period": pc.PAFO(**PER_PERIOD_OSCILLATOR)}
    for name, osc in configs.items():
        tic = time.perf_counter()
        r = offset_spread(osc, FREQS, n=args.n, seconds=args.seconds)
        r["us_per_sample"] = us_per_sample(osc)
        r["config"] = osc.extra_repr()
        r["wall_s"] = time.perf_counter() - tic
        out[name] = r
        print(name, f"spread {r['spread']:.4f} rad, locked {r['locked']:.2f}, {r['us_per_sample']:.1f} us/sample", flush=True)
    try:
        out["peer"] = peer_offsets(args.peer_n, args.seconds)
        print("peer", f"spread {out['peer']['spread']:.4f} rad, {out['peer']['us_per_sample']:.1f} us/sample", flush=True)
    except ImportError as exc:
        out["peer"] = {"skipped": f"adaptive-oscillator not installed ({exc}); run benchmarks/setup"}
        print(out["peer"]["skipped"])
    write(args.out, out)
    return out


if __name__ == "__main__":
    main()
