"""P-DMP (eqs 8-12) against a hand-written float64 reference: semi-implicit Euler of eqs 8-9 with the
forcing term of eqs 10-11 summed kernel by kernel, the learning target of eq 12, the batch fit."""

import math

import numpy as np
import torch

import pcmp_torch as pc

from .helpers import OMEGA, demo_3dof


def _forcing(w, phi, h):
    n = w.shape[1]
    psi = np.array([math.exp(h * (math.cos(phi - 2 * math.pi * i / n) - 1.0)) for i in range(n)])
    return w @ psi / psi.sum()


def _rollout(w, goal, phases, omegas, y, z, dt, h, amplitude=1.0, alpha=8.0, beta=2.0):
    out = []
    for phi, om in zip(phases, omegas, strict=True):
        zd = om * (alpha * (beta * (goal - y) - z) + amplitude * _forcing(w, phi, h))  # eq 8
        z = z + dt * zd
        y = y + dt * om * z  # eq 9 with the new z
        out.append((y, om * z, om * zd))
    return out


def _random_dmp(seed, n_dof, n, **kwargs):
    """A P-DMP with normal random weights and goal."""
    torch.manual_seed(seed)
    dmp = pc.PDMP(n_dof, n, **kwargs)
    with torch.no_grad():
        dmp.weight.normal_()
        dmp.goal.normal_()
    return dmp, dmp.weight.detach().numpy(), dmp.goal.detach().numpy()


def test_step_and_rollout_equal_reference():
    """Default goal and amplitude, then a goal and an amplitude given: y, yd, ydd to 1e-12."""
    dmp, w, g = _random_dmp(8, 3, 15, alpha_z=6.0, beta_z=1.5)
    phases = np.linspace(0.2, 9.0, 120) % (2 * math.pi)
    omegas = 4.0 + np.sin(np.arange(120) * 0.05)
    y0 = np.array([0.3, -0.2, 0.1])
    # step() with the defaults (goal = self.goal, amplitude 1)
    s = dmp.initial_state(torch.tensor(y0))
    ref = _rollout(w, g, phases, omegas, y0, np.zeros(3), 2e-3, dmp.width, alpha=6.0, beta=1.5)
    for k in range(120):
        s = dmp.step(s, float(phases[k]), float(omegas[k]), 2e-3)
        np.testing.assert_allclose(s.y.detach().numpy(), ref[k][0], rtol=0, atol=1e-12)
        np.testing.assert_allclose((omegas[k] * s.z).detach().numpy(), ref[k][1], rtol=0, atol=1e-12)
    # rollout() with goal and amplitude modulation, and its velocity and acceleration outputs
    goal, amp = np.array([1.0, 0.0, -1.0]), 0.6
    tr = dmp.rollout(torch.tensor(phases), torch.tensor(omegas), 2e-3, dmp.initial_state(torch.tensor(y0)),
                     goal=torch.tensor(goal), amplitude=amp)
    ref = _rollout(w, goal, phases, omegas, y0, np.zeros(3), 2e-3, dmp.width, amplitude=amp, alpha=6.0, beta=1.5)
    for i, name in enumerate(("y", "yd", "ydd")):
        np.testing.assert_allclose(getattr(tr, name).detach().numpy(), np.array([r[i] for r in ref]), rtol=0, atol=1e-11)
    # forward() is rollout() with the same defaults
    torch.testing.assert_close(dmp(torch.tensor(phases), 4.0, 2e-3).y, dmp.rollout(torch.tensor(phases), 4.0, 2e-3).y)
    fwd = dmp(torch.tensor(phases), torch.tensor(omegas), 2e-3)
    ref = _rollout(w, g, phases, omegas, g, np.zeros(3), 2e-3, dmp.width, alpha=6.0, beta=1.5)
    np.testing.assert_allclose(fwd.y.detach().numpy(), np.array([r[0] for r in ref]), rtol=0, atol=1e-11)


def test_forcing_target_and_fit_equal_reference():
    """Eq 12 written out, and the batch fit against NumPy's least squares on the hand-built basis."""
    ph = torch.linspace(0.0, 2 * math.pi, 400)[:-1]
    om = OMEGA * (1.0 + 0.1 * torch.cos(ph))
    y, yd, ydd = demo_3dof(ph)
    dmp = pc.PDMP(3, 20)
    res = dmp.fit(ph, om, y, yd, ydd)
    g = y.mean(0).numpy()
    o = om.numpy()[:, None]
    fd = ydd.numpy() / o**2 - 8.0 * (2.0 * (g - y.numpy()) - yd.numpy() / o)  # eq 12
    np.testing.assert_allclose(dmp.forcing_target(om, y, yd, ydd).detach().numpy(), fd, rtol=0, atol=1e-11)
    X = np.array([[math.exp(dmp.width * (math.cos(p - 2 * math.pi * i / 20) - 1.0)) for i in range(20)] for p in ph.tolist()])
    X /= X.sum(1, keepdims=True)
    w = np.linalg.lstsq(X, fd, rcond=None)[0].T
    np.testing.assert_allclose(dmp.goal.detach().numpy(), g, rtol=0, atol=1e-14)
    np.testing.assert_allclose(dmp.weight.detach().numpy(), w, rtol=0, atol=3e-7)  # the ridge 1e-8: measured 1.1e-7
    np.testing.assert_allclose(res.numpy(), np.sqrt(((X @ w.T - fd) ** 2).mean(0)), rtol=1e-5, atol=1e-9)


def test_derivatives_equal_eqs_8_9():
    """(y_dot, z_dot) of eqs 8-9 at a state, with the defaults and with goal, amplitude and weight given."""
    dmp, w, g = _random_dmp(3, 2, 9)
    y, z = torch.tensor([0.4, -0.3]), torch.tensor([0.2, 0.1])
    yd, zd = dmp.derivatives(pc.DMPState(y, z), torch.tensor(1.1), torch.tensor(3.0))
    f = _forcing(w, 1.1, dmp.width)
    np.testing.assert_allclose(yd.detach().numpy(), 3.0 * z.numpy(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(zd.detach().numpy(), 3.0 * (8.0 * (2.0 * (g - y.numpy()) - z.numpy()) + f), rtol=0, atol=1e-13)
    w2, g2 = 2 * w, np.array([1.0, 2.0])
    _, zd = dmp.derivatives(pc.DMPState(y, z), torch.tensor(1.1), torch.tensor(3.0), goal=torch.tensor(g2), amplitude=0.5,
                            weight=torch.tensor(w2))
    ref = 3.0 * (8.0 * (2.0 * (g2 - y.numpy()) - z.numpy()) + 0.5 * _forcing(w2, 1.1, dmp.width))
    np.testing.assert_allclose(zd.detach().numpy(), ref, rtol=0, atol=1e-13)


def test_batched_rollout_from_the_default_state():
    """A [T, B] phase sequence without a state starts every batch element at the goal."""
    dmp, w, g = _random_dmp(4, 2, 9)
    phases = torch.linspace(0.0, 6.0, 50)[:, None] + torch.tensor([0.0, 1.0, 2.0])
    tr = dmp.rollout(phases, 3.0, 1e-3)
    assert tr.y.shape == (50, 3, 2)
    for b in range(3):
        ref = _rollout(w, g, phases[:, b].numpy(), np.full(50, 3.0), g, np.zeros(2), 1e-3, dmp.width)
        np.testing.assert_allclose(tr.y[:, b].detach().numpy(), np.array([r[0] for r in ref]), rtol=0, atol=1e-12)


def _fit_at_goal_zero(ridge: float) -> tuple[pc.PDMP, np.ndarray, np.ndarray]:
    """A 12-kernel P-DMP fitted with ``ridge`` to the 3-DOF demonstration about goal 0, with the hand-built
    normalised basis ``X [T, 12]`` and eq 12's target ``f_d [T, 3]`` that the fit regressed on."""
    ph = torch.linspace(0.0, 2 * math.pi, 300)[:-1]
    y, yd, ydd = demo_3dof(ph)
    dmp = pc.PDMP(3, 12)
    dmp.fit(ph, OMEGA, y, yd, ydd, goal=torch.zeros(3), ridge=ridge)
    X = np.array([[math.exp(dmp.width * (math.cos(p - 2 * math.pi * i / 12) - 1.0)) for i in range(12)] for p in ph.tolist()])
    X /= X.sum(1, keepdims=True)
    fd = dmp.forcing_target(torch.full_like(ph, OMEGA), y, yd, ydd, torch.zeros(3)).detach().numpy()
    return dmp, X, fd


def test_fit_without_ridge_is_least_squares():
    """ridge = 0 (allowed) gives NumPy's least-squares weights to rounding (measured 3.7e-14)."""
    dmp, X, fd = _fit_at_goal_zero(0.0)
    np.testing.assert_allclose(dmp.weight.detach().numpy(), np.linalg.lstsq(X, fd, rcond=None)[0].T, rtol=0, atol=2e-13)
    assert not dmp.goal.detach().any()


def test_fit_with_a_large_ridge_is_the_documented_tikhonov_solution():
    """ridge r: w = (X^T X + r mean(diag X^T X) I)^-1 X^T f_d, written out with NumPy (a ridge large enough to matter)."""
    dmp, X, fd = _fit_at_goal_zero(0.3)
    A = X.T @ X
    w = np.linalg.solve(A + 0.3 * np.diag(A).mean() * np.eye(12), X.T @ fd).T
    np.testing.assert_allclose(dmp.weight.detach().numpy(), w, rtol=1e-12, atol=1e-12)
    assert np.abs(w - np.linalg.lstsq(X, fd, rcond=None)[0].T).max() > 1e-3  # the ridge changed the weights


def test_initial_state_from_a_number_or_a_vector():
    dmp = pc.PDMP(3, 8)
    s = dmp.initial_state(0.25)  # one number: every DOF
    assert torch.equal(s.y, torch.full((3,), 0.25)) and torch.equal(s.z, torch.zeros(3))
    s = dmp.initial_state(torch.tensor([0.1, 0.2, 0.3]), 0.5)
    assert torch.equal(s.y, torch.tensor([0.1, 0.2, 0.3])) and torch.equal(s.z, torch.full((3,), 0.5))
