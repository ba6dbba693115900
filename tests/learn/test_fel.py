"""P-TP + FEL + compliant controller on a 1-DOF pendulum written in torch (no feed-forward model)."""

import math

import pytest
import torch

import pcmp_torch as pc

M, L, G, B = 1.0, 0.5, 9.81, 0.5  # point-mass pendulum with viscous friction
INERTIA = M * L * L
KP = 50.0
KD = 1.4 * math.sqrt(KP * INERTIA)
DT = 1e-3


def _pendulum_learning(f_hz: float, rule: str, periods: int = 10, learn: bool = True, ptp=None, normalise=True):
    ptp = ptp or pc.PTP(1, 25, 6, (0.0, 4 * math.pi), freq_basis="gaussian")  # the paper's P-TP
    fel = pc.learn.FEL(ptp, rate=10.0, rule=rule, normalise=normalise)
    ctrl = pc.CompliantController(KP, KD)
    W = 2 * math.pi * f_hz
    om = torch.tensor(W)
    n_per = round(1 / f_hz / DT)
    q, qd = torch.tensor([0.3]), torch.tensor([0.5 * W])
    sse = []
    for p in range(periods):
        s = 0.0
        for k in range(n_per):
            x = W * (p * n_per + k) * DT
            phi = torch.tensor(x % (2 * math.pi))
            qdes = torch.tensor([0.3 + 0.5 * math.sin(x)])
            qddes = torch.tensor([0.5 * W * math.cos(x)])
            qdddes = torch.tensor([-0.5 * W * W * math.sin(x)])
            tau_b = ctrl(qdes, qddes, qdddes, q, qd)
            with torch.no_grad():
                tau = tau_b + ptp(phi, om)
            acc = (tau - M * G * L * torch.sin(q) - B * qd) / INERTIA
            if learn:
                fel.step(phi, om, tau_b, DT)
            qd = qd + DT * acc
            q = q + DT * qd
            s += float((qdes - q).pow(2).sum())
        sse.append(s)
    return sse, ptp


@pytest.mark.parametrize("f_hz", [pytest.param(0.5, marks=pytest.mark.slow), pytest.param(1.0, marks=pytest.mark.slow), 2.0])
def test_weighted_fel_reduces_tracking_error(f_hz):
    sse, _ = _pendulum_learning(f_hz, "weighted")
    reduction = 1 - sse[-1] / sse[0]
    first90 = next(i for i, s in enumerate(sse) if 1 - s / sse[0] >= 0.9)
    print(f"{f_hz} Hz: SSE per period {[f'{s:.3g}' for s in sse]}, reduction {reduction:.3f}, 90% after {first90}")
    assert reduction >= 0.9


@pytest.mark.slow
def test_literal_rule_does_worse():
    weighted, ptp_w = _pendulum_learning(1.0, "weighted")
    literal, ptp_l = _pendulum_learning(1.0, "literal")
    print(f"1 Hz final SSE: weighted {weighted[-1]:.3g}, literal {literal[-1]:.3g}")
    assert literal[-1] > 5 * weighted[-1]
    # the literal rule moves every kernel of a joint together: tau_f is a constant
    v = ptp_l.weight.detach()
    assert torch.allclose(v, v.flatten()[0].expand_as(v))


def test_fel_state_dict_and_gate():
    ptp = pc.PTP(2, 5, 3)
    fel = pc.learn.FEL(ptp, rate=10.0, gate=5.0)
    assert fel.step(0.1, 6.0, torch.tensor([1.0, -1.0]), 1e-3)
    assert not fel.step(0.1, 6.0, torch.tensor([10.0, -1.0]), 1e-3)
    sd = fel.state_dict()
    fel2 = pc.learn.FEL(pc.PTP(2, 5, 3), rate=10.0, gate=5.0)
    fel2.load_state_dict(sd)
    assert int(fel2.updates) == 1 and int(fel2.gated) == 1
    with pytest.raises(ValueError, match="state_dict"):
        pc.learn.FEL(pc.PTP(2, 5, 3), rate=1.0).load_state_dict(sd)


@pytest.mark.parametrize("normalise", [True, False])
def test_factorised_update_equals_full_basis_update(normalise):
    """FEL.step with the basis factors (PCMPOutput.factors) makes the same update as with the full basis
    (normalised or not; at these frequencies the poly factor's |f|^2 is 1.3-8, so the normalisation acts)."""
    torch.manual_seed(1)
    a, b = pc.PTP(3, 10, 4, (0.0, 4.0)), pc.PTP(3, 10, 4, (0.0, 4.0))
    ph, om, tau_b = torch.rand(6) * 6.3, 2.0 + torch.rand(6), torch.randn(6, 3)
    pc.learn.FEL(a, normalise=normalise).step(ph, om, tau_b, 1e-3, basis=a.basis(ph, om))
    pc.learn.FEL(b, normalise=normalise).step(ph, om, tau_b, 1e-3, basis=b.factors(ph, om))
    torch.testing.assert_close(a.weight, b.weight, rtol=1e-13, atol=1e-15)
    assert float(a.weight.abs().max()) > 0


def test_normalised_rate_means_the_same_for_every_structure():
    """The pendulum at 2 Hz with a degree-5 poly P-TP (|f|^2 up to 1365 in the range): eq 21 as printed
    (``normalise=False``) diverges, the normalised rule learns as fast as the Gaussian P-TP; on the Gaussian
    kernels of eq 18 the two are the same rule, bit for bit."""
    poly = lambda: pc.PTP(1, 25, 6, (0.0, 4 * math.pi))  # noqa: E731
    with pytest.raises(ValueError, match="NaN"):  # the pendulum's state goes non-finite within 25 periods
        _pendulum_learning(2.0, "weighted", periods=25, ptp=poly(), normalise=False)
    normalised, ptp = _pendulum_learning(2.0, "weighted", periods=12, ptp=poly())
    gaussian, _ = _pendulum_learning(2.0, "weighted", periods=12)
    # measured: normalised poly 9.9 -> 0.12, Gaussian 10 -> 0.19 (raw poly at 1.5 Hz: stays at 0.01-0.06, jittering)
    assert normalised[-1] < 0.03 * normalised[0] and 0.3 < normalised[-1] / gaussian[-1] < 3
    assert bool(torch.isfinite(ptp.weight).all())
    gauss = [_pendulum_learning(1.5, "weighted", periods=2, normalise=n)[1].weight.detach() for n in (True, False)]
    assert torch.equal(*gauss)
    with pytest.raises(TypeError, match="^normalise"):
        pc.learn.FEL(poly(), normalise=1)
