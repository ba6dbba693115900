"""RLS (eqs 12-15) and FEL (eq 21) against small hand-written float64 references (NumPy loops over
kernels and samples; none of the library's kernel, basis or update code is used)."""

import math

import numpy as np
import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.kernels import wrap_phase

from ..helpers import OMEGA, demo_3dof

DT = 1e-3


def _von_mises(phi: float, n: int, h: float) -> np.ndarray:
    """psi_i(phi) = exp(h (cos(phi - c_i) - 1)), c_i = 2 pi i / n (eq 11), one kernel at a time."""
    return np.array([math.exp(h * (math.cos(phi - 2 * math.pi * i / n) - 1.0)) for i in range(n)])


def _gauss(om: float, lo: float, hi: float, k: int, h: float) -> np.ndarray:
    """Psi_j(Omega) = exp(-h (Omega - c_j)^2), centres equally spaced on [lo, hi] (eq 18)."""
    return np.array([math.exp(-h * (om - (lo + (hi - lo) * j / (k - 1))) ** 2) for j in range(k)])


def _rls_reference(mode, phases, omegas, y, yd, ydd, goal, n, h, lam, p0, pmax, alpha=8.0, beta=2.0):
    """Eqs 12-15 (local, the printed form of eq 13 with its division by psi_i) or textbook RLS (global)."""
    d = y.shape[1]
    w = np.zeros((d, n))
    P = np.full((d, n), p0) if mode == "local" else p0 * np.eye(n)
    errs = []
    for t in range(len(phases)):
        om = omegas[t]
        fd = ydd[t] / om**2 - alpha * (beta * (goal - y[t]) - yd[t] / om)  # eq 12
        psi = _von_mises(phases[t], n, h)
        x = psi / psi.sum()
        errs.append(fd - w @ x)
        if mode == "local":
            for j in range(d):
                for i in range(n):
                    p = (P[j, i] - P[j, i] ** 2 / (lam / psi[i] + P[j, i])) / lam  # eq 13
                    P[j, i] = min(p, pmax)
                    w[j, i] += psi[i] * P[j, i] * (fd[j] - w[j, i])  # eqs 14-15
        else:
            Px = P @ x
            k = Px / (lam + x @ Px)
            w += np.outer(fd - w @ x, k)
            P = (P - np.outer(k, Px)) / lam
            if np.trace(P) / n > pmax:
                P *= pmax * n / np.trace(P)
    return w, P, np.array(errs)


def _demo(n_samples, omega=OMEGA, start=0.0):
    ph = wrap_phase(start + omega * torch.arange(n_samples) * DT)
    return (ph, *demo_3dof(ph, omega))


@pytest.mark.parametrize("mode", ["local", "global"])
@pytest.mark.parametrize("batched", [False, True])
def test_rls_equals_reference(mode, batched):
    """300 samples, one per call or as one [B] batch, against the reference loop: weights, P and the
    a-priori errors to 2e-13 (measured differences up to 1.9e-14)."""
    ph, y, yd, ydd = _demo(300)
    om = torch.full((300,), OMEGA) + 0.3 * torch.sin(torch.arange(300) * 0.01)  # a varying Omega
    dmp = pc.PDMP(3, 12)
    goal = torch.tensor([0.2, -0.1, 0.3])
    with torch.no_grad():
        dmp.goal.copy_(goal)
    rls = pc.learn.RLS(dmp, forgetting=0.98, mode=mode, p0=2.0, max_covariance=1e4)
    if batched:
        err = rls.step(ph, om, y, yd, ydd)
    else:
        err = torch.stack([rls.step(ph[t], om[t], y[t], yd[t], ydd[t]) for t in range(300)])
    w, P, e = _rls_reference(mode, ph.numpy(), om.numpy(), y.numpy(), yd.numpy(), ydd.numpy(), goal.numpy(), 12,
                             dmp.width, 0.98, 2.0, 1e4)
    np.testing.assert_allclose(dmp.weight.detach().numpy(), w, rtol=0, atol=2e-13)
    np.testing.assert_allclose(rls.P.numpy(), P, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(err.numpy(), e, rtol=0, atol=2e-13)


@pytest.mark.parametrize("mode", ["local", "global"])
def test_rls_covariance_cap_equals_reference(mode):
    """Strong forgetting with a low cap: the wind-up guard is active on most steps and matches the
    reference (local: clamp of every P_i; global: scaling by the mean diagonal)."""
    ph, y, yd, ydd = _demo(200)
    om = torch.full((200,), OMEGA)
    dmp = pc.PDMP(3, 10)
    rls = pc.learn.RLS(dmp, forgetting=0.9, mode=mode, p0=1.0, max_covariance=1.5)
    rls.step(ph, om, y, yd, ydd)
    w, P, _ = _rls_reference(mode, ph.numpy(), om.numpy(), y.numpy(), yd.numpy(), ydd.numpy(), np.zeros(3), 10,
                             dmp.width, 0.9, 1.0, 1.5)
    if mode == "local":
        assert int((rls.P == 1.5).sum()) > 10  # the clamp is active
    else:
        assert math.isclose(float(rls.P.diagonal().mean()), 1.5, rel_tol=1e-12)
    np.testing.assert_allclose(dmp.weight.detach().numpy(), w, rtol=0, atol=2e-13)
    np.testing.assert_allclose(rls.P.numpy(), P, rtol=1e-12, atol=1e-13)


def _fit_error(dmp, ph, om, y, yd, ydd):
    """RMS of f(phi) - f_d over the samples, relative to the RMS of f_d (eqs 10, 12)."""
    fd = dmp.forcing_target(torch.full_like(ph, om), y, yd, ydd).detach()
    return float((dmp.forcing(ph).detach() - fd).pow(2).mean().sqrt() / fd.pow(2).mean().sqrt())


@pytest.mark.parametrize("mode", ["local", "global"])
def test_rls_reconverges_after_the_demonstration_changes(mode):
    """Four periods of one demonstration, then four of another (shape and amplitude changed): with
    forgetting (lambda = 0.99 at 200 Hz, a 0.5 s memory) the fit of the new one is good within four
    periods; without forgetting (lambda = 1) the old demonstration is never forgotten."""
    dt, n = 5e-3, 800
    ph = wrap_phase(OMEGA * torch.arange(n) * dt)
    a = demo_3dof(ph)
    b = demo_3dof(wrap_phase(2 * ph + 1.0))
    b = tuple(torch.stack([-1.5 * v[..., 0], v[..., 1] * 0.5, v[..., 2]], -1) for v in b)
    b = (b[0], 2 * b[1], 4 * b[2])  # the doubled phase: twice the frequency content of the shape
    errs = {}
    for lam in (0.99, 1.0):
        dmp = pc.PDMP(3, 25)
        rls = pc.learn.RLS(dmp, forgetting=lam, mode=mode)
        rls.step(ph, OMEGA, *a)
        first = _fit_error(dmp, ph[-200:], OMEGA, *(v[-200:] for v in a))
        rls.step(ph, OMEGA, *b)
        errs[lam] = (first, _fit_error(dmp, ph[-200:], OMEGA, *(v[-200:] for v in b)))
    print(mode, "relative fit error (first demo, second demo) per lambda:", errs)
    first, new = BOUNDS[mode]
    assert errs[0.99][0] < first and errs[0.99][1] < new
    assert errs[1.0][1] > 0.45  # measured 0.658 (local), 0.634 (global): the old demonstration persists


# (first demo, second demo) bounds with lambda = 0.99; measured local (0.0313, 0.1005), global (0.0043, 0.0123)
BOUNDS = {"local": (0.05, 0.15), "global": (0.008, 0.02)}


def _fel_reference(v, phases, omegas, tau_b, dt, rate, rule, ptp, active=None, gate=None):
    """One update of eq 21 (weighted or literal rule), averaged over the samples of a batch."""
    lo, hi = ptp.freq_range
    m, k = ptp.n_phase, ptp.n_freq
    tau_b = tau_b.reshape(-1, tau_b.shape[-1])
    if gate is not None and np.abs(tau_b).max() > gate:
        return v.copy()
    if active is not None:
        tau_b = tau_b * active
    inc = np.zeros_like(v)
    for b, (phi, om) in enumerate(zip(phases.reshape(-1), omegas.reshape(-1), strict=True)):
        act = np.outer(_von_mises(phi, m, ptp.phase_width), _gauss(om, lo, hi, k, ptp.freq_width))
        for d in range(v.shape[0]):
            inc[d] += dt * rate * tau_b[b, d] * (act / act.sum() if rule == "weighted" else 1.0)
    return v + inc / tau_b.shape[0]


@pytest.mark.parametrize("rule", ["weighted", "literal"])
@pytest.mark.parametrize("batch", [(), (5,), (2, 3)])
@pytest.mark.parametrize("basis", ["none", "full", "factors"])
def test_fel_equals_reference(rule, batch, basis):
    """Eq 21 over 20 updates with random tau_b, phases and frequencies (batched updates averaged),
    the basis computed by FEL, passed whole or as factors, and an anti-windup mask on half the steps."""
    g = torch.Generator().manual_seed(21)
    ptp = pc.PTP(2, 7, 4, (1.0, 9.0), freq_basis="gaussian")
    fel = pc.learn.FEL(ptp, rate=7.0, rule=rule)
    v = np.zeros((2, 7, 4))
    for t in range(20):
        ph = 7.0 * torch.rand(batch, generator=g)
        om = 1.0 + 8.0 * torch.rand(batch, generator=g)
        tau_b = torch.randn(*batch, 2, generator=g)
        active = torch.tensor([True, t % 2 == 0])
        given = {"none": None, "full": ptp.basis(ph, om), "factors": ptp.factors(ph, om)}[basis]
        assert fel.step(ph, om, tau_b, 2e-3, basis=given, active=active)
        v = _fel_reference(v, ph.numpy(), om.numpy(), tau_b.numpy(), 2e-3, 7.0, rule, ptp, active.numpy())
    np.testing.assert_allclose(ptp.weight.detach().numpy(), v, rtol=1e-12, atol=1e-15)
    assert int(fel.updates) == 20 and int(fel.gated) == 0


def test_fel_gate_equals_reference():
    """A learning gate at 1 Nm: a batch with any |tau_b| above it is rejected as a whole and counted."""
    g = torch.Generator().manual_seed(3)
    ptp = pc.PTP(3, 5, 3, freq_basis="gaussian")
    fel = pc.learn.FEL(ptp, rate=10.0, gate=1.0)
    v = np.zeros((3, 5, 3))
    admitted = 0
    for _ in range(40):
        ph, om = 6.0 * torch.rand(4, generator=g), 2.0 + 8.0 * torch.rand(4, generator=g)
        tau_b = 0.6 * torch.randn(4, 3, generator=g)
        ok = bool(tau_b.abs().max() <= 1.0)
        assert fel.step(ph, om, tau_b, 1e-3) is ok
        admitted += ok
        v = _fel_reference(v, ph.numpy(), om.numpy(), tau_b.numpy(), 1e-3, 10.0, "weighted", ptp, gate=1.0)
    assert 8 <= admitted <= 24  # measured 14 of 40 admitted (both branches taken often)
    assert int(fel.updates) == admitted and int(fel.gated) == 40 - admitted
    np.testing.assert_allclose(ptp.weight.detach().numpy(), v, rtol=1e-12, atol=1e-15)


def test_fel_gate_admits_its_own_value():
    """|tau_b| equal to the gate is admitted (the gate rejects only what exceeds it)."""
    fel = pc.learn.FEL(pc.PTP(2, 5, 3, freq_basis="gaussian"), gate=2.0)
    assert fel.step(0.5, 4.0, torch.tensor([2.0, -2.0]), 1e-3)
    assert not fel.step(0.5, 4.0, torch.tensor([2.0, -2.0 - 1e-12]), 1e-3)
    assert (int(fel.updates), int(fel.gated)) == (1, 1)


def test_rls_argument_boundaries():
    """forgetting in (0, 1] and max_covariance >= p0, both ends; phase [] or [B] only; Omega non-zero."""
    dmp = pc.PDMP(2, 5)
    pc.learn.RLS(dmp, forgetting=1.0)
    pc.learn.RLS(dmp, p0=2.0, max_covariance=2.0)
    for kwargs in ({"forgetting": 0.0}, {"forgetting": 1.0 + 1e-12}, {"p0": 2.0, "max_covariance": 1.999}):
        with pytest.raises(ValueError, match=next(iter(kwargs)) if "forgetting" in kwargs else "max_covariance"):
            pc.learn.RLS(dmp, **kwargs)
    rls = pc.learn.RLS(dmp)
    z = torch.zeros(2, 3, 2)
    with pytest.raises(ValueError, match="phase"):
        rls.step(torch.zeros(2, 3), 1.0, z, z, z)
    y = torch.zeros(2, 2)
    with pytest.raises(ValueError, match="omega"):
        rls.step(torch.zeros(2), torch.tensor([1.0, 0.0]), y, y, y)
    with pytest.raises(ValueError, match="yd_d"):
        rls.step(torch.zeros(2), 1.0, y, y[:1], y)
    assert not dmp.weight.any()
