"""Section 4.1, Figs 2-3: AFO vs P-AFO synchronisation.

Paper parameters: kappa = 20, eta ("mu") = 2, m = 4, A_i(0) = B_j(0) = 0.5, a 1 Hz sinusoid; plus a
non-sinusoidal periodic input. Beyond the paper's single runs, the phase offset of the converged
oscillator to the input's fundamental cosine is measured over a grid of initial conditions (phase,
frequency, Fourier coefficients, input start time).
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

from ..kernels import wrap_phase
from ..oscillator import AFO, PAFO, PAPER_OSCILLATOR
from ..signals import circular_deviation

W = 2 * math.pi  # 1 Hz


def sinusoid(x: torch.Tensor) -> torch.Tensor:
    """The paper's input, with ``x`` the input's fundamental phase."""
    return torch.cos(x)


def rich(x: torch.Tensor) -> torch.Tensor:
    """A non-sinusoidal periodic input with fundamental ``0.8 cos(x)`` and 2nd/3rd harmonics."""
    return 0.8 * torch.cos(x) + 0.3 * torch.sin(2 * x) + 0.2 * torch.cos(3 * x) - 0.1


INPUTS = {"sinusoid": sinusoid, "non-sinusoidal": rich}


def typical_runs(seconds: float, dt: float = 1e-3) -> dict:
    """Figs 2-3: both oscillators from the paper's initial conditions on both inputs."""
    t = torch.arange(int(seconds / dt), dtype=torch.float64) * dt
    out = {"t": t}
    for name, signal in INPUTS.items():
        q = signal(W * t)
        for cls in (AFO, PAFO):
            osc = cls(**PAPER_OSCILLATOR).double()
            tr = osc(q, dt, state=osc.initial_state((), phase=0.0, omega=W * 0.8, coef=0.5))
            out[(name, cls.__name__)] = dict(q=q, q_hat=tr.q_hat, phase=tr.phase, omega=tr.omega,
                                             offset=wrap_phase(tr.phase - W * (t + dt) + math.pi) - math.pi)
    return out


def offset_grid(cls, n: int, seconds: float, dt: float = 2e-3, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Converged phase offset (rad, in ``[-pi, pi)``) and final Omega, ``[len(INPUTS), n]``, of ``n``
    runs per input from random initial conditions: phase in [0, 2 pi), Omega(0) in [pi, 3 pi],
    coefficients in [-0.5, 0.5], input start time in [0, 2] s (input zero before)."""
    g = torch.Generator().manual_seed(seed)
    osc = cls(**PAPER_OSCILLATOR).double()
    shape = (len(INPUTS), n)
    coef = (torch.rand(n, 5, generator=g, dtype=torch.float64) - 0.5).expand(*shape, 5)
    s = osc.initial_state(
        shape,
        torch.rand(n, generator=g, dtype=torch.float64) * 2 * math.pi,
        math.pi + torch.rand(n, generator=g, dtype=torch.float64) * 2 * math.pi,
        a=coef,
        b=coef[..., : osc.n_sine],
    )
    t0 = torch.rand(n, generator=g, dtype=torch.float64) * 2
    steps = int(seconds / dt)
    for k in range(steps):
        t = k * dt
        x = torch.tensor(W * t, dtype=torch.float64)
        q = torch.stack([signal(x) for signal in INPUTS.values()])[:, None]
        s = osc.step(s, (t >= t0).double() * q, dt)
    offset = wrap_phase(s.phase - W * steps * dt + math.pi) - math.pi
    return offset, s.omega


def circular_spread(x: torch.Tensor) -> float:
    """Largest deviation (rad) from the circular mean."""
    return float(circular_deviation(x).abs().max())


def run(out: Path, quick: bool = False) -> dict:
    """Run the experiment, write ``afo_*.png`` into ``out``; return the metrics."""
    from . import plots

    typical = typical_runs(10.0 if quick else 20.0)
    n, seconds = (40, 50.0) if quick else (300, 100.0)
    metrics: dict = {"grid_runs": n, "grid_seconds": seconds, "paper_claim": "P-AFO phase unambiguous, AFO's not"}
    grids = {}
    for cls in (AFO, PAFO):
        offsets, omegas = offset_grid(cls, n, seconds)
        for name, offset, omega in zip(INPUTS, offsets, omegas, strict=True):
            locked = (omega - W).abs() / W < 0.01
            grids[(name, cls.__name__)] = offset[locked]
            metrics[f"{cls.__name__}/{name}"] = {
                "locked_fraction": float(locked.double().mean()),
                "offset_spread_rad": circular_spread(offset[locked]) if bool(locked.any()) else None,
                "mean_abs_offset_rad": float(offset[locked].abs().mean()) if bool(locked.any()) else None,
            }
    metrics["figures"] = [str(p) for p in plots.afo_plots(typical, grids, out)]
    return metrics
