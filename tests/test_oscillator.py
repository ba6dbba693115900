import math

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.kernels import wrap_phase

DT = 2e-3
W = 2 * math.pi  # 1 Hz input


def _circ_spread(x: torch.Tensor) -> float:
    """Largest deviation from the circular mean, in rad."""
    mean = torch.atan2(torch.sin(x).mean(), torch.cos(x).mean())
    return float((wrap_phase(x - mean + math.pi) - math.pi).abs().max())


def _grid(n: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return dict(
        phase=torch.rand(n, generator=g) * 2 * math.pi,
        omega=math.pi + torch.rand(n, generator=g) * 2 * math.pi,  # 0.5 .. 1.5 Hz
        coef=torch.rand(n, 5, generator=g) - 0.5,
        t0=torch.rand(n, generator=g) * 2.0,
    )


def _inputs(t: float, t0: torch.Tensor, theta: float):
    """Two inputs, stacked: a sinusoid and a non-sinusoidal periodic signal, both with fundamental
    ``cos(W t + theta)`` (the second one with extra harmonics); zero before the start time ``t0``."""
    on = (t >= t0).to(torch.float64)
    x = W * t + theta
    sine = math.cos(x)
    rich = 0.8 * math.cos(x) + 0.3 * math.sin(2 * x) + 0.2 * math.cos(3 * x) - 0.1
    return torch.stack([on * sine, on * rich])


def _run(cls, seconds: float, n: int = 60, theta: float = 0.4):
    grid = _grid(n)
    osc = cls(order=4, kappa=20.0, eta=2.0)
    ns = osc.n_sine
    s = osc.initial_state(
        (2, n), grid["phase"], grid["omega"], a=grid["coef"].expand(2, n, 5), b=grid["coef"][:, :ns].expand(2, n, ns)
    )
    steps = int(seconds / DT)
    for k in range(steps):
        s = osc.step(s, _inputs(k * DT, grid["t0"], theta), DT)
    offset = wrap_phase(s.phase - (W * steps * DT + theta))
    return s, offset


@pytest.fixture(scope="module")
def pafo_run():
    return _run(pc.PAFO, 100.0)


@pytest.fixture(scope="module")
def afo_run():
    return _run(pc.AFO, 100.0)


@pytest.mark.slow
def test_pafo_phase_is_unambiguous(pafo_run):
    s, offset = pafo_run
    for k in range(2):  # both inputs
        spread = _circ_spread(offset[k])
        print(f"P-AFO input {k}: offset spread {spread:.2e} rad")
        assert spread < 0.05
        # locked to the fundamental cosine itself: offset ~ 0
        assert float((wrap_phase(offset[k] + math.pi) - math.pi).abs().max()) < 0.05


@pytest.mark.slow
def test_pafo_frequency_converges(pafo_run):
    s, _ = pafo_run
    rel = (s.omega - W).abs() / W
    assert float(rel.max()) < 0.01


@pytest.mark.slow
def test_afo_phase_depends_on_initial_conditions(afo_run):
    """The AFO locks only where |B_1(0) + (eta/kappa)(Omega(0) - omega)| < a_1 (docs/design.md, section 'AFO invariant'), and
    where it locks, the offset depends on the initial conditions."""
    s, offset = afo_run
    locked = (s.omega - W).abs() / W < 0.01
    assert float(locked[0].double().mean()) == 1.0  # unit fundamental: the bracket is always < 1
    assert float(locked[1].double().mean()) > 0.8
    for k in range(2):
        spread = _circ_spread(offset[k][locked[k]])
        print(f"AFO input {k}: locked {int(locked[k].sum())}/{locked.shape[1]}, offset spread {spread:.2f} rad")
        assert spread > 0.3


def test_afo_invariant_predicts_locked_offset():
    """B_1 + (eta/kappa) Omega is conserved (eqs 3, 7), so the locked offset is
    asin((B_1(0) + (eta/kappa)(Omega(0) - omega)) / a_1)  (docs/design.md, section 'AFO invariant')."""
    n = 7
    b1 = torch.linspace(-0.6, 0.6, n)
    om0 = torch.full((n,), 1.2 * W)
    osc = pc.AFO(4, 20.0, 2.0, normalize=False)  # the paper's system
    s = osc.initial_state((n,), 0.0, om0, 0.0, b=torch.stack([b1] + [torch.zeros(n)] * 3, -1))
    inv0 = s.b[:, 0] + osc.eta / osc.kappa * s.omega
    steps = int(60 / DT)
    for k in range(steps):
        s = osc.step(s, torch.full((n,), math.cos(W * k * DT)), DT)
    inv1 = s.b[:, 0] + osc.eta / osc.kappa * s.omega
    assert torch.allclose(inv0, inv1, atol=1e-9)
    offset = wrap_phase(s.phase - W * steps * DT + math.pi) - math.pi
    predicted = torch.asin((b1 + osc.eta / osc.kappa * (om0 - W)) / 1.0)
    # q = cos(x) = A1 cos(phi) + B1 sin(phi) with phi = x + offset -> offset = asin(B1 / a1)
    assert torch.allclose(offset, predicted, atol=2e-3)


@pytest.mark.slow
def test_negative_frequency_guard():
    """From coefficients of the wrong sign the paper-faithful P-AFO can lock onto -omega; the default
    guard (omega_min = 0.2 Hz) never does on the same grid."""
    grid = _grid(60, seed=1)
    results = {}
    for omega_min in (None, 0.4 * math.pi):
        osc = pc.PAFO(omega_min=omega_min)
        s = osc.initial_state((60,), grid["phase"], grid["omega"], a=grid["coef"] * 2, b=grid["coef"][:, :3] * 2)
        for k in range(int(40 / DT)):
            s = osc.step(s, torch.full((60,), math.cos(W * k * DT)), DT)
        results[omega_min] = int((s.omega < 0).sum())
    print("runs locked on negative frequency (faithful, guarded):", results)
    assert results[0.4 * math.pi] == 0
    assert results[None] > 0


def test_sequence_forward_matches_steps():
    osc = pc.PAFO()
    q = torch.cos(W * torch.arange(500) * 1e-3)
    tr = osc(q, 1e-3, state=osc.initial_state((), coef=0.5))
    s = osc.initial_state((), coef=0.5)
    for qk in q:
        s = osc.step(s, qk, 1e-3)
    assert torch.equal(tr.state.phase, s.phase) and torch.equal(tr.state.a, s.a)
    assert tr.phase.shape == tr.omega.shape == tr.q_hat.shape == (500,)
    assert float(tr.phase.min()) >= 0 and float(tr.phase.max()) < 2 * math.pi
    assert torch.allclose(tr.q_hat[-1], osc.estimate(s))
