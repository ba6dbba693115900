"""The gradient fits' losses written out: the first recorded loss of each fit is its objective at the
starting weights (L-BFGS records the loss of its first closure call), the default iteration count, the
default start state, weight decay, bad shapes; the closed-loop loss on a linear plant by hand."""

import math

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.kernels import wrap_phase


def _dmp_problem():
    g = torch.Generator().manual_seed(2)
    dmp = pc.PDMP(2, 5, width=4.0)
    with torch.no_grad():
        dmp.weight.copy_(torch.randn(2, 5, generator=g))
    phase = wrap_phase(2 * math.pi * torch.arange(40) * 0.01)
    y = 0.3 * torch.stack([torch.sin(phase), torch.cos(phase)], -1) + 0.1
    return dmp, phase, y


def _sgd(params):
    return torch.optim.SGD(params, lr=1e-3)


def test_fit_dmp_rollout_objective_defaults_and_shapes():
    """The objective: the rollout from sample 0 over phase[:-1] against y[1:] (steps skip: on)."""
    dmp, phase, y = _dmp_problem()
    state = dmp.initial_state(y[0])
    with torch.no_grad():
        start = dmp.rollout(phase[:-1], 2 * math.pi, 0.01, state).y
    losses = pc.learn.fit_dmp_rollout(dmp, phase, 2 * math.pi, y, 0.01, state, optimizer=_sgd, warm_start=False)
    assert len(losses) == 1  # default iters
    assert losses[0] == pytest.approx(float((start - y[1:]).pow(2).mean()), rel=1e-12)
    # one iteration of the default optimizer (L-BFGS, up to 20 evaluations) from a cold start
    dmp, phase, y = _dmp_problem()
    state = dmp.initial_state(torch.zeros(2))
    with torch.no_grad():
        start = dmp.rollout(phase[:-1], 2 * math.pi, 0.01, state).y
    losses = pc.learn.fit_dmp_rollout(dmp, phase, 2 * math.pi, y, 0.01, state, iters=1, skip=7, warm_start=False)
    assert len(losses) == 1
    assert losses[0] == pytest.approx(float((start[7:] - y[1:][7:]).pow(2).mean()), rel=1e-12)
    with torch.no_grad():
        after = float((dmp.rollout(phase[:-1], 2 * math.pi, 0.01, state).y[7:] - y[1:][7:]).pow(2).mean())
    print(f"loss ratio after one L-BFGS iteration {after / losses[0]:.4f}")
    assert after < 0.005 * losses[0]
    for bad in (y[:, 0], y[:-1], y[:, :1], y[None]):
        with pytest.raises(ValueError, match="y"):
            pc.learn.fit_dmp_rollout(dmp, phase, 2 * math.pi, bad, 0.01)


def test_fit_ptp_objective_with_weight_decay():
    g = torch.Generator().manual_seed(3)
    ptp = pc.PTP(2, 6, 3, (0.0, 6.0), freq_basis="gaussian")
    with torch.no_grad():
        ptp.weight.copy_(torch.randn(2, 6, 3, generator=g))
    phase, omega = 6.0 * torch.rand(200, generator=g), 6.0 * torch.rand(200, generator=g)
    tau = torch.randn(200, 2, generator=g)
    v = ptp.weight.detach().clone()
    mse = float((ptp(phase, omega).detach() - tau).pow(2).mean())
    losses = pc.learn.fit_ptp(ptp, phase, omega, tau, weight_decay=0.5)
    assert len(losses) == 10
    assert losses[0] == pytest.approx(mse + 0.5 * float(v.pow(2).mean()), rel=1e-12)
    with pytest.raises(ValueError, match="tau"):
        pc.learn.fit_ptp(ptp, phase, omega, tau[:, :1])


def test_closed_loop_loss_on_a_linear_plant():
    """sum_k |p_d[k] - q_{k+1}|^2 for q_{k+1} = q_k + dt qd_k, qd_{k+1} = qd_k + dt tau_k (unit inertia)."""
    g = torch.Generator().manual_seed(4)
    ptp = pc.PTP(2, 5, 2, (0.0, 8.0), freq_basis="gaussian")
    with torch.no_grad():
        ptp.weight.copy_(torch.randn(2, 5, 2, generator=g))
    ctrl = pc.CompliantController(torch.tensor([30.0, 10.0]), torch.tensor([2.0, 1.0]))
    T, dt = 25, 0.01
    p_d, pd_d, pdd_d = (torch.randn(T, 2, generator=g) for _ in range(3))
    phase, omega = torch.rand(T, generator=g) * 6.0, 4.0 + torch.rand(T, generator=g)

    def step(q, qd, tau):
        return q + dt * qd, qd + dt * tau

    loss = pc.learn.closed_loop_loss(ptp, ctrl, step, torch.zeros(2), torch.ones(2), p_d, pd_d, pdd_d, phase, omega)
    q, qd, ref = [0.0, 0.0], [1.0, 1.0], 0.0
    v = ptp.weight.detach()
    for k in range(T):
        b = ptp.basis(phase[k], omega[k]).detach()
        tau = [float(ctrl.kp[j] * (p_d[k, j] - q[j]) + ctrl.kd[j] * (pd_d[k, j] - qd[j]) + (v[j] * b).sum()) for j in range(2)]
        q, qd = [q[j] + dt * qd[j] for j in range(2)], [qd[j] + dt * tau[j] for j in range(2)]
        ref += sum(float(p_d[k, j] - q[j]) ** 2 for j in range(2))
    assert float(loss.detach()) == pytest.approx(ref, rel=1e-12)
    loss.backward()
    assert ptp.weight.grad is not None and float(ptp.weight.grad.abs().max()) > 0
