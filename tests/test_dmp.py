import math

import torch

import pcmp_torch as pc
from pcmp_torch.kernels import wrap_phase

from .helpers import OMEGA, amplitude, demo_3dof

DT = 1e-3


def _demo(seconds: float, omega: float = OMEGA):
    t = torch.arange(int(seconds / DT)) * DT
    ph = wrap_phase(omega * t)
    return ph, demo_3dof(ph, omega)


def _rollout_rel_rms(dmp, omega=OMEGA, seconds=6.0):
    ph, (y, _, _) = _demo(seconds, omega)
    tr = dmp.rollout(ph[1:], omega, DT, dmp.initial_state(y[0]))
    n = int(2 * 2 * math.pi / omega / DT)  # last two periods, after the transient
    err = tr.y[-n:] - y[1:][-n:]
    return (err.pow(2).mean(0).sqrt() / amplitude(y)).detach()


def test_fit_reproduces_demonstration():
    ph, (y, yd, ydd) = _demo(1.0)
    dmp = pc.PDMP(3, n_kernels=25)
    dmp.fit(ph, OMEGA, y, yd, ydd)
    rel = _rollout_rel_rms(dmp)
    print("fit: relative RMS per DOF", rel.tolist())
    assert float(rel.max()) < 0.02
    assert torch.allclose(dmp.goal.detach(), y.mean(0))


def test_forcing_is_basis_times_weight():
    dmp = pc.PDMP(2, n_kernels=5)
    with torch.no_grad():
        dmp.weight.copy_(torch.arange(10.0).reshape(2, 5))
    ph = torch.tensor([0.0, 1.0])
    assert torch.allclose(dmp.forcing(ph), dmp.basis(ph) @ dmp.weight.T)
    # at a centre, a narrow kernel dominates
    narrow = pc.PDMP(1, n_kernels=5, width=200.0)
    with torch.no_grad():
        narrow.weight.copy_(torch.arange(5.0)[None])
    assert math.isclose(float(narrow.forcing(narrow.centres[2]).detach()), 2.0, abs_tol=1e-6)


def test_frequency_modulation_changes_period_not_shape():
    ph, (y, yd, ydd) = _demo(1.0)
    dmp = pc.PDMP(3)
    dmp.fit(ph, OMEGA, y, yd, ydd)
    omega2 = 2 * OMEGA
    t = torch.arange(int(6 / DT)) * DT
    ph2 = wrap_phase(omega2 * t)
    tr = dmp.rollout(ph2[1:], omega2, DT, dmp.initial_state(y[0]))
    # period halves: y(t + 0.5 s) == y(t) in steady state
    n = int(0.5 / DT)
    late = tr.y[-4 * n :]
    assert float((late[n:] - late[:-n]).abs().max()) < 1e-3
    # shape as a function of phase is the demonstration's
    target = demo_3dof(ph2[1:], omega2)[0]
    rel = (tr.y[-2 * n :] - target[-2 * n :]).pow(2).mean(0).sqrt() / amplitude(y)
    assert float(rel.max()) < 0.02
    # velocities scale with the frequency
    assert torch.allclose(tr.yd[-2 * n :].abs().max(0).values, 2 * yd.abs().max(0).values, rtol=0.05)


def test_goal_and_amplitude_modulation():
    ph, (y, yd, ydd) = _demo(1.0)
    dmp = pc.PDMP(3)
    dmp.fit(ph, OMEGA, y, yd, ydd)
    T = int(6 / DT)
    ph6 = wrap_phase(OMEGA * torch.arange(T) * DT)
    base = dmp.rollout(ph6, OMEGA, DT, dmp.initial_state(y[0])).y[-1000:]
    shift = torch.tensor([0.1, -0.2, 0.05])
    moved = dmp.rollout(ph6, OMEGA, DT, dmp.initial_state(y[0]), goal=dmp.goal.detach() + shift).y[-1000:]
    assert torch.allclose(moved - base, shift.expand(1000, 3), atol=1e-6)
    big = dmp.rollout(ph6, OMEGA, DT, dmp.initial_state(y[0]), amplitude=2.0).y[-1000:]
    g = dmp.goal.detach()
    assert torch.allclose(big - g, 2 * (base - g), atol=1e-6)


def test_rollout_gradcheck():
    dmp = pc.PDMP(2, n_kernels=6).double()
    ph = wrap_phase(OMEGA * torch.arange(40) * 0.01)
    w0 = torch.randn(2, 6, dtype=torch.float64, requires_grad=True)
    g0 = torch.randn(2, dtype=torch.float64, requires_grad=True)

    st = dmp.initial_state(torch.zeros(2))

    def f(w, g):
        return torch.func.functional_call(dmp, {"weight": w, "goal": g}, (ph, OMEGA, 0.01, st)).y

    assert torch.autograd.gradcheck(f, (w0, g0))


def test_rollout_torch_func_functional_call():
    dmp = pc.PDMP(2, n_kernels=6)
    ph = wrap_phase(OMEGA * torch.arange(20) * 0.01)
    params = {k: v.detach() for k, v in dmp.named_parameters()}
    params["weight"] = torch.randn(2, 6)

    def loss(p):
        return torch.func.functional_call(dmp, p, (ph, OMEGA, 0.01)).y.pow(2).sum()

    grads = torch.func.grad(loss)(params)
    assert grads["weight"].shape == (2, 6) and bool(grads["weight"].abs().sum() > 0)
