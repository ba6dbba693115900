import math

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.kernels import wrap_phase

F, PHI0 = 0.8, 1.3  # Hz; phase of the demonstration at t = 0 (the known offset)
OMEGA = 2 * math.pi * F
CENTRE = torch.tensor([0.2, -0.5, 1.0])


def _motion(t):
    """3-DOF, 2-harmonic motion; DOF 0's fundamental is cos(OMEGA t + PHI0), so its phase is OMEGA t + PHI0."""
    x = OMEGA * t + PHI0
    return CENTRE + torch.stack([0.5 * torch.cos(x) + 0.1 * torch.sin(2 * x),
                                 0.3 * torch.cos(x + 0.7) + 0.15 * torch.cos(2 * x + 0.3),
                                 0.2 * torch.sin(x) + 0.08 * torch.sin(2 * x + 1.1)], -1)


def _demo(periods=2.5, sigma=0.01, seed=0):
    """Non-uniform sampling (steps 3-7 ms) from t = 0.37 s, Gaussian noise ``sigma`` rad."""
    g = torch.Generator().manual_seed(seed)
    n = int(periods / F / 0.005)
    t = 0.37 + torch.cumsum(0.005 * (0.6 + 0.8 * torch.rand(n, generator=g)), 0)
    return t, _motion(t) + sigma * torch.randn(n, 3, generator=g)


def _phase_error(est, t):
    return wrap_phase(est.phase - wrap_phase(OMEGA * t + PHI0) + math.pi) - math.pi


@pytest.mark.parametrize("periods", [1.3, 2.5])
def test_recovers_frequency_and_phase(periods):
    t, q = _demo(periods)
    dmp, est = pc.learn.fit_demonstration(t, q)
    # measured: frequency error 3.8e-5 (2.5 periods), 9.7e-4 (1.3); max phase error 2.0e-3 / 5.8e-3 rad
    assert abs(est.freq_hz - F) / F < 0.01
    assert est.reference == 0
    assert float(_phase_error(est, t).abs().max()) < 0.02
    assert bool((est.phase >= 0).all() and (est.phase < 2 * math.pi).all())
    assert torch.allclose(est.residual_rms, torch.full((3,), 0.01), rtol=0.2)  # the noise level
    assert torch.allclose(dmp.goal.detach(), CENTRE, atol=0.01)


def test_reproduces_the_motion():
    """The fitted P-DMP, integrated at 1 kHz from the estimated state and phase over the recording,
    reproduces the noise-free motion."""
    t, q = _demo()
    dmp, est = pc.learn.fit_demonstration(t, q)
    dt = 1e-3
    tt = t[0] + torch.arange(int(float(t[-1] - t[0]) / dt)) * dt
    phase = wrap_phase(est.phase[0] + est.omega * (tt - t[0]))
    with torch.no_grad():
        y = dmp.rollout(phase[:-1], est.omega, dt, dmp.initial_state(est.y[0], est.yd[0] / est.omega)).y
    truth = _motion(tt[1:])
    rel = float((y - truth).pow(2).mean().sqrt() / (truth - truth.mean(0)).pow(2).mean().sqrt())
    print(f"relative RMS of the rollout vs the noise-free motion: {rel:.2e}")
    assert rel < 0.015  # measured 4.3e-3 (1% noise)
    # the smoothed derivatives are those of the motion
    x = OMEGA * t + PHI0
    yd0 = OMEGA * (-0.5 * torch.sin(x) + 0.2 * torch.cos(2 * x))
    assert float((est.yd[:, 0] - yd0).abs().max() / yd0.abs().max()) < 0.05


def test_second_harmonic_dominant_is_not_mistaken_for_the_fundamental():
    t = torch.linspace(0, 3 / F, 600)
    x = OMEGA * t
    q = torch.stack([0.2 * torch.cos(x) + 0.6 * torch.cos(2 * x), 0.1 * torch.sin(x) + 0.5 * torch.sin(2 * x)], -1)
    _, est = pc.learn.fit_demonstration(t, q)
    assert abs(est.freq_hz - F) / F < 1e-6
    assert float(wrap_phase(est.phase - wrap_phase(x) + math.pi).sub(math.pi).abs().max()) < 1e-6


def test_bad_input():
    t, q = _demo()
    with pytest.raises(ValueError, match="t: must be strictly increasing"):
        pc.learn.fit_demonstration(t.flip(0), q)
    with pytest.raises(ValueError, match="q: expected shape"):
        pc.learn.fit_demonstration(t, q[:-1])
    with pytest.raises(ValueError, match="reference"):
        pc.learn.fit_demonstration(t, q, reference=3)
    with pytest.raises(ValueError, match="dmp"):
        pc.learn.fit_demonstration(t, q, dmp=pc.PDMP(2))
    bad = q.clone()
    bad[3, 1] = float("nan")
    with pytest.raises(ValueError, match="q: contains NaN"):
        pc.learn.fit_demonstration(t, bad)


@pytest.mark.slow
def test_phase_is_the_one_a_pafo_locks_to():
    """Fed the reference DOF, a P-AFO (eqs 2-7) converges to the estimated phase: the fitted primitive can
    be driven by an oscillator synchronised to that signal."""
    t, q = _demo()
    _, est = pc.learn.fit_demonstration(t, q)
    dt, steps = 2e-3, 30000  # 60 s
    osc = pc.PAFO(order=4, kappa=20.0, eta=2.0)
    state = osc.initial_state((), omega=4.0)
    for k in range(steps):
        state = osc.step(state, _motion(torch.tensor(k * dt))[est.reference], dt)
    expected = wrap_phase(est.phase[0] + est.omega * (steps * dt - t[0]))
    offset = float(wrap_phase(state.phase - expected + math.pi) - math.pi)
    print(f"P-AFO phase - estimated phase after 60 s: {offset:.2e} rad, Omega {float(state.omega):.4f} vs {est.omega:.4f}")
    assert abs(offset) < 0.05  # measured 2.2e-2 (half of it the 3.8e-5 frequency error over 60 s)
    assert abs(float(state.omega) - est.omega) / est.omega < 0.01  # measured 4e-5
