import math

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.kernels import wrap_phase
from pcmp_torch.sim import DifferentiableStep, MujocoPlant
from pcmp_torch.tasks import swing_task


def _error_bound(loss: float, jacobian: torch.Tensor) -> float:
    """Largest parameter error ``|p - p*|_2`` compatible with a mean squared residual ``loss`` of a model
    linear in ``p`` that fits the data exactly at ``p*``: ``loss = |J (p - p*)|^2 / M >= lambda_min(J^T J)
    |p - p*|^2 / M`` (``J`` its ``[M, P]`` Jacobian). The recovery tests below hold the fitted parameters to
    this bound at the loss the fit converged to, so the tolerance follows from the convergence criterion
    (``tol``), not from an iteration count that happens to suffice on one CPU's kernels."""
    lam_min = float(torch.linalg.eigvalsh(jacobian.T @ jacobian)[0])
    return math.sqrt(loss * jacobian.shape[0] / lam_min)


def test_fit_ptp_recovers_known_weights():
    """Fitted to ``tol = 1e-13`` the weights are within the bound. Measured (``|w - w*|_2`` / bound, L-BFGS
    steps): ATen's default kernels 1.10e-5 / 1.70e-5, 22; AVX2 and AVX-512 1.29e-5 / 1.63e-5, 23."""
    g = torch.Generator().manual_seed(0)
    truth = pc.PTP(2, n_phase=8, n_freq=3, freq_range=(0.0, 6.0), phase_width=8.0).double()
    with torch.no_grad():
        truth.weight.copy_(torch.randn(2, 8, 3, generator=g))
    phase = torch.rand(3000, generator=g, dtype=torch.float64) * 2 * math.pi
    omega = torch.rand(3000, generator=g, dtype=torch.float64) * 6.0
    tau = truth(phase, omega).detach()
    model = pc.PTP(2, n_phase=8, n_freq=3, freq_range=(0.0, 6.0), phase_width=8.0).double()
    losses = pc.learn.fit_ptp(model, phase, omega, tau, iters=100, tol=1e-13)
    assert losses[-1] <= 1e-13 < losses[0] and len(losses) < 100  # converged to the tolerance
    with torch.no_grad():
        final = float((model(phase, omega) - tau).pow(2).mean())
        basis = model.basis(phase, omega).reshape(len(phase), -1)
    # the loss sums both joints' residuals: the Jacobian of all N * n_dof outputs is block-diagonal
    bound = _error_bound(final, torch.block_diag(basis, basis))
    err = float((model.weight - truth.weight).detach().norm())
    assert err <= bound < 3e-5, (err, bound)


def test_fit_ptp_tol_stops_early_and_is_checked():
    g = torch.Generator().manual_seed(0)
    ptp = pc.PTP(1, n_phase=6, n_freq=2, freq_range=(0.0, 6.0)).double()
    phase = torch.rand(500, generator=g, dtype=torch.float64) * 2 * math.pi
    omega = torch.rand(500, generator=g, dtype=torch.float64) * 6.0
    tau = torch.sin(phase)[:, None]
    assert len(pc.learn.fit_ptp(ptp, phase, omega, tau, iters=50, tol=1e3)) == 1  # converged at the start
    with pytest.raises(ValueError, match="tol"):
        pc.learn.fit_ptp(ptp, phase, omega, tau, tol=-1.0)


def test_fit_dmp_rollout_recovers_known_weights():
    """The rollout (eqs 8-9) is affine in the effective weights ``w_i + alpha_z beta_z g``, so the same bound
    holds. Fitted to ``tol = 1e-14``, measured (error / bound, L-BFGS steps): ATen's default kernels
    1.84e-6 / 3.74e-6, 8; AVX2 and AVX-512 1.03e-5 / 1.77e-5, 9."""
    g = torch.Generator().manual_seed(1)
    omega, dt = 2 * math.pi, 0.01
    truth = pc.PDMP(2, n_kernels=6, width=4.0).double()
    with torch.no_grad():
        truth.weight.copy_(torch.randn(2, 6, generator=g) * 5)
        truth.goal.copy_(torch.tensor([0.3, -0.2]))
    phase = wrap_phase(omega * torch.arange(300, dtype=torch.float64) * dt)
    y0 = torch.tensor([0.1, 0.1], dtype=torch.float64)
    # y[k] at phase[k]: the state at sample 0, then the rollout over phase[:-1]
    y = torch.cat([y0[None], truth.rollout(phase[:-1], omega, dt, truth.initial_state(y0)).y.detach()])
    model = pc.PDMP(2, n_kernels=6, width=4.0).double()
    state = model.initial_state(y0)
    losses = pc.learn.fit_dmp_rollout(model, phase, omega, y, dt, state, iters=100, tol=1e-14)
    assert losses[-1] <= 1e-14 < losses[0] and len(losses) < 100
    # weights and goal are identifiable only up to w_i + alpha_z beta_z g (the normalised basis sums to 1)
    ab = truth.alpha_z * truth.beta_z

    def effective(m):
        return (m.weight + ab * m.goal[:, None]).detach()

    with torch.no_grad():
        rollout = model.rollout(phase[:-1], omega, dt, state).y.flatten()
        final = float((rollout - y[1:].flatten()).pow(2).mean())
        fitted, columns = model.weight.clone(), []
        for i in range(fitted.numel()):  # the Jacobian column by column: the rollout is affine in the weights
            model.weight.copy_(fitted)
            model.weight.view(-1)[i] += 1.0
            columns.append(model.rollout(phase[:-1], omega, dt, state).y.flatten() - rollout)
        model.weight.copy_(fitted)
    bound = _error_bound(final, torch.stack(columns, 1))
    err = float((effective(model) - effective(truth)).norm())
    assert err <= bound < 3e-5, (err, bound)
    eff = effective(model)
    with torch.no_grad():
        model.goal.copy_(truth.goal)
        model.weight.copy_(eff - ab * truth.goal[:, None])
    assert float((model.weight - truth.weight).detach().norm()) <= bound


def _quick_start_demo(T):
    """The README Quick start's motion at 1 kHz, ``T`` samples."""
    dt, omega = 1e-3, 2 * math.pi
    phase = torch.arange(T) * dt * omega
    return dt, omega, wrap_phase(phase), torch.stack([0.5 * torch.sin(phase), 0.3 * torch.cos(2 * phase)], -1)


def test_fit_dmp_rollout_defaults_start_from_the_data():
    """With the defaults (no ``state``, no ``skip``) the fit starts from the data's state and the regression
    (eq 12): the first loss is already small, and the rollout reproduces the demonstration."""
    dt, omega, phase, y = _quick_start_demo(300)
    dmp = pc.PDMP(2, n_kernels=25)
    calls = []
    losses = pc.learn.fit_dmp_rollout(dmp, phase, omega, y, dt, progress=lambda i, v: calls.append((i, v)))
    assert calls == [(0, losses[0])]
    rms = y.pow(2).mean().sqrt()
    # measured: relative RMS 2.3e-3 after the warm start (the first loss), 2.7e-4 after one L-BFGS iteration
    assert losses[0] ** 0.5 / rms < 5e-3
    state = dmp.initial_state(y[0], torch.tensor([0.5 * omega, 0.0]) / omega)
    with torch.no_grad():
        out = dmp.rollout(phase[:-1], omega, dt, state).y
    rel = float((out - y[1:]).pow(2).mean().sqrt() / rms)
    print(f"fit_dmp_rollout defaults: losses {losses}, relative RMS {rel:.2e}")
    assert rel < 1e-3
    # without the data's state and the warm start (the former defaults) the first loss is far larger
    cold = pc.PDMP(2, n_kernels=25)
    first = pc.learn.fit_dmp_rollout(cold, phase, omega, y, dt, cold.initial_state(y[0]), iters=1, warm_start=False)
    assert first[0] > 1e3 * losses[0]


def test_fit_dmp_rollout_progress_bar_and_bad_input(capsys):
    dt, omega, phase, y = _quick_start_demo(50)
    pc.learn.fit_dmp_rollout(pc.PDMP(2, n_kernels=5), phase, omega, y, dt, iters=1, progress=True)
    assert "fit_dmp_rollout" in capsys.readouterr().err
    with pytest.raises(ValueError, match="skip"):
        pc.learn.fit_dmp_rollout(pc.PDMP(2), phase, omega, y, dt, skip=49)
    with pytest.raises(ValueError, match="yd: expected shape"):
        pc.learn.fit_dmp_rollout(pc.PDMP(2), phase, omega, y, dt, yd=y[:-1])
    with pytest.raises(ValueError, match="phase"):
        pc.learn.fit_dmp_rollout(pc.PDMP(2), phase[:1], omega, y[:1], dt)


def test_closed_loop_gradient_lowers_tracking_loss_on_lwr4():
    task = swing_task()
    f = 1.0
    omega = 2 * math.pi * f
    T = 300  # 0.3 s of the swing at 1 kHz
    K = task.path.shape[0]
    phase = torch.arange(T) * 1e-3 * omega
    idx = (phase / (2 * math.pi) * K).round().long() % K
    d1, d2 = task.derivatives()
    p_d, pd_d, pdd_d = task.path[idx], omega * d1[idx], omega**2 * d2[idx]
    plant = MujocoPlant("lwr4", "full")
    step = DifferentiableStep(plant)
    ctrl = pc.CompliantController(task.kp, task.kd())
    ptp = pc.PTP(7, 25, 6, task.freq_range)
    om = torch.full((T,), omega)
    opt = torch.optim.Adam(ptp.parameters(), lr=2.0)
    losses = []
    for _ in range(4):
        opt.zero_grad()
        loss = pc.learn.closed_loop_loss(ptp, ctrl, step, p_d[0], pd_d[0], p_d, pd_d, pdd_d, wrap_phase(phase), om)
        loss.backward()
        losses.append(float(loss.detach()))
        opt.step()
    print("closed-loop tracking loss per gradient step", losses)
    assert losses[-1] < 0.7 * losses[0]


def test_closed_loop_gradient_reaches_dmp_weights():
    """With p_d from a differentiable P-DMP rollout, the closed-loop loss also back-propagates to the
    P-DMP weights and goal."""
    task = swing_task()
    omega = 2 * math.pi
    T = 50
    dmp = task.fit_dmp(omega)
    phase = wrap_phase(torch.arange(1, T + 1) * 1e-3 * omega)
    tr = dmp.rollout(phase, omega, 1e-3, dmp.initial_state(task.path[0]))
    step = DifferentiableStep(MujocoPlant("lwr4", "full"))
    ptp = pc.PTP(7, 25, 6, task.freq_range)
    ctrl = pc.CompliantController(task.kp, task.kd())
    loss = pc.learn.closed_loop_loss(ptp, ctrl, step, task.path[0], torch.zeros(7), tr.y, tr.yd, tr.ydd, phase,
                                     torch.full((T,), omega))
    loss.backward()
    for p in (dmp.weight, dmp.goal, ptp.weight):
        assert p.grad is not None and bool(torch.isfinite(p.grad).all()) and float(p.grad.abs().sum()) > 0
