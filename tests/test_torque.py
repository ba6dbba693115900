import math

import torch

import pcmp_torch as pc


def test_shapes_and_normalisation():
    ptp = pc.PTP(3, n_phase=10, n_freq=4, freq_range=(0.0, 4 * math.pi))
    ph = torch.rand(2, 5) * 6
    om = torch.rand(2, 5) * 12
    b = ptp.basis(ph, om)
    assert b.shape == (2, 5, 10, 4)
    assert torch.allclose(b.sum((-1, -2)), torch.ones(2, 5))
    assert ptp(ph, om).shape == (2, 5, 3)
    # constant weights give a constant torque (partition of unity)
    with torch.no_grad():
        ptp.weight.fill_(1.5)
    assert torch.allclose(ptp(ph, om), torch.full((2, 5, 3), 1.5))


def test_frequency_dependence():
    ptp = pc.PTP(1, n_phase=8, n_freq=3, freq_range=(0.0, 2.0))
    with torch.no_grad():
        ptp.weight[0, :, 0] = 1.0
        ptp.weight[0, :, 2] = -1.0
    assert float(ptp(0.3, 0.0).detach()) > 0.5 and float(ptp(0.3, 2.0).detach()) < -0.5


def test_ptp_gradcheck():
    ptp = pc.PTP(2, n_phase=5, n_freq=3, freq_range=(0.0, 6.0))
    ph = torch.rand(7) * 6
    om = torch.rand(7) * 6

    def f(v, phase, omega):
        return torch.func.functional_call(ptp, {"weight": v}, (phase, omega))

    v = torch.randn(2, 5, 3, requires_grad=True)
    assert torch.autograd.gradcheck(f, (v, ph.requires_grad_(), om.requires_grad_()))


def test_controller_eq20():
    ctrl = pc.CompliantController(kp=[50.0, 20.0], kd=2.0, ki=0.1)
    z = torch.zeros(2)
    tau = ctrl(torch.tensor([0.1, 0.2]), torch.tensor([1.0, 0.0]), torch.tensor([2.0, 0.0]), z, z, z)
    assert torch.allclose(tau, torch.tensor([50 * 0.1 + 2 * 1.0 + 0.1 * 2.0, 20 * 0.2]))


def test_factorised_evaluation_equals_full_basis():
    """tau_f from the basis factors (no M x K basis formed) equals the einsum over the full basis."""
    torch.manual_seed(0)
    ptp = pc.PTP(3, 10, 4, freq_range=(0.0, 8.0))
    with torch.no_grad():
        ptp.weight.normal_()
    ph, om = torch.rand(5, 2) * 6.3, torch.rand(5, 2) * 10.0
    p, f = ptp.factors(ph, om)
    basis = ptp.basis(ph, om)
    torch.testing.assert_close(p.unsqueeze(-1) * f.unsqueeze(-2), basis, rtol=0, atol=1e-15)
    torch.testing.assert_close(ptp.evaluate_factors(p, f), ptp.evaluate(basis), rtol=1e-13, atol=1e-13)
    torch.testing.assert_close(ptp(ph, om), ptp.evaluate(basis), rtol=1e-13, atol=1e-13)
