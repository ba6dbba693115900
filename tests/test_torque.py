import math

import pytest
import torch

import pcmp_torch as pc


def test_shapes_and_normalisation():
    ptp = pc.PTP(3, n_phase=10, n_freq=4, freq_range=(0.0, 4 * math.pi), freq_basis="gaussian")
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
    ptp = pc.PTP(1, n_phase=8, n_freq=3, freq_range=(0.0, 2.0), freq_basis="gaussian")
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


def test_poly_structure_basis_and_arguments():
    ptp = pc.PTP(2, n_phase=10, freq_range=(0.0, 4 * math.pi))  # default structure: poly, 3 terms
    assert ptp.freq_basis == "poly" and ptp.n_freq == 3 and ptp.freq_ref == 2 * math.pi
    ph, om = torch.rand(4) * 6, torch.rand(4) * 12
    p, f = ptp.factors(ph, om)
    x = om / (2 * math.pi)
    assert torch.allclose(f, torch.stack([torch.ones(4), x, x**2], -1))
    assert torch.allclose(p.sum(-1), torch.ones(4))  # the phase factor stays eq 16's normalised basis
    assert torch.allclose(ptp.basis(ph, om), p[..., :, None] * f[..., None, :])
    # held beyond twice the range's largest |Omega| (x = 4): finite, like eq 18's edge kernels
    _, f_far = ptp.factors(0.0, 1e30)
    assert torch.equal(f_far, torch.tensor([1.0, 4.0, 16.0]))
    assert pc.PTP(1, n_freq=6, freq_basis="gaussian").freq_centres.shape == (6,)
    assert pc.PTP(1, freq_basis="gaussian").n_freq == 6
    for kwargs, name in (({"freq_basis": "cubic"}, "freq_basis"), ({"freq_width": 1.0}, "freq_width"),
                         ({"freq_basis": "gaussian", "freq_ref": 1.0}, "freq_ref"), ({"freq_ref": -1.0}, "freq_ref")):
        with pytest.raises(ValueError, match=name):
            pc.PTP(1, **kwargs)


def test_poly_gradient_finite_at_zero_frequency():
    ptp = pc.PTP(1, n_phase=5).double()
    with torch.no_grad():
        ptp.weight.normal_()
    om = torch.zeros((), dtype=torch.float64, requires_grad=True)
    ptp(0.3, om).sum().backward()
    # d tau / d Omega at 0 is the linear term's contribution: finite (x**j with j = 0 would give NaN)
    p, _ = ptp.factors(0.3, 0.0)
    assert torch.isclose(om.grad, (p @ ptp.weight[0, :, 1]) / ptp.freq_ref)


@pytest.fixture(scope="module")
def lwr4_torque_targets():
    """LWR-4 swing: (phase, Omega, ID(q_d, qd_d, qdd_d) - compensation) at 0.4-1.2 Hz, from mj_inverse."""
    from pcmp_torch.sim import MujocoPlant
    from pcmp_torch.tasks import swing_task

    task = swing_task()
    plant = MujocoPlant("lwr4", compensation="full")
    d1, d2 = task.derivatives()
    phase = task.phase_samples()
    out = {}
    for f in (0.4, 0.5, 0.65, 0.75, 1.0, 1.2):
        om = 2 * math.pi * f
        tau = plant.inverse_dynamics(task.path, om * d1, om**2 * d2)
        comp = torch.stack([torch.from_numpy(plant.compensation_torque(q.numpy(), qd.numpy()))
                            for q, qd in zip(task.path, om * d1, strict=True)])
        out[f] = (phase, torch.full_like(phase, om), tau - comp)
    return out


def _fit_and_error(ptp, targets, train, test):
    """Least-squares P-TP weights on the ``train`` frequencies; relative RMS torque error at ``test``."""
    x = torch.cat([ptp.basis(targets[f][0], targets[f][1]).flatten(-2) for f in train])
    y = torch.cat([targets[f][2] for f in train])
    w = torch.linalg.lstsq(x, y, driver="gelsd").solution  # [M K, n]; SVD-based (gelsy drops small directions)
    with torch.no_grad():
        ptp.weight.copy_(w.T.reshape(ptp.weight.shape))
    with torch.no_grad():
        return {f: float((ptp(targets[f][0], targets[f][1]) - targets[f][2]).norm() / targets[f][2].norm()) for f in test}


def test_poly_structure_represents_task_torque_at_every_frequency(lwr4_torque_targets):
    """The rigid-body torque of a time-scaled path is a(phi) + Omega b(phi) + Omega^2 c(phi): fitted at
    three frequencies, the poly P-TP holds it between and beyond them; eq 18's kernels only blend."""
    train, test = (0.5, 0.75, 1.0), (0.4, 0.5, 0.65, 0.75, 1.0, 1.2)
    poly = _fit_and_error(pc.PTP(7, 25, freq_range=(0.0, 4 * math.pi)).double(), lwr4_torque_targets, train, test)
    gauss = _fit_and_error(pc.PTP(7, 25, 6, (0.0, 4 * math.pi), freq_basis="gaussian").double(),
                           lwr4_torque_targets, train, test)
    # measured: poly 0.0067-0.0068 at every frequency (what 25 phase kernels resolve); gaussian the same at
    # the trained ones, 0.068 at 0.65 Hz (between), 0.146 at 0.4 Hz and 0.099 at 1.2 Hz (beyond)
    assert max(poly.values()) < 0.0075 and max(poly.values()) < 1.02 * min(poly.values())
    assert gauss[0.65] > 0.05 and gauss[0.4] > 0.1 and gauss[1.2] > 0.07
