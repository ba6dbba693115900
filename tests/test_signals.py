import math

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.signals import (
    KNEE_FLEXION,
    SyncMonitor,
    fourier_profile,
    frequency_phase,
    fundamental_phase,
    leader_signal,
)

T = torch.arange(60_000, dtype=torch.float64) * 1e-3


def test_leader_is_deterministic_by_seed():
    a, b, c = leader_signal(T, seed=3), leader_signal(T, seed=3), leader_signal(T, seed=4)
    assert torch.equal(a.q, b.q) and a.gain == b.gain and a.offset == b.offset
    assert not torch.equal(a.q, c.q) and a.gain != c.gain


def test_leader_noise_gain_offset():
    s = leader_signal(T, gain=1.2, offset=0.1, noise_deg=0.5, theta0=0.0)
    assert math.degrees(float((s.q - s.clean).std())) == pytest.approx(0.5, rel=0.03)
    ref = 1.2 * torch.deg2rad(fourier_profile(2 * math.pi * T, KNEE_FLEXION)) + 0.1
    assert torch.allclose(s.clean, ref, atol=1e-9)
    assert float(s.theta.min()) >= 0 and float(s.theta.max()) < 2 * math.pi


def test_knee_profile_shape():
    """The documented key values: 60 deg swing peak at ~72 % of the stride, 2nd harmonic 0.79 of the 1st."""
    th = torch.linspace(0, 2 * math.pi, 1001, dtype=torch.float64)[:-1]
    q = fourier_profile(th)
    assert float(q.max()) == pytest.approx(60.0, abs=0.5)
    assert float(th[q.argmax()]) / (2 * math.pi) == pytest.approx(0.72, abs=0.01)
    assert float(q[0]) == pytest.approx(5.0, abs=1.0)
    r = [math.hypot(c, s) for c, s in zip(KNEE_FLEXION["cos"], KNEE_FLEXION["sin"], strict=True)]
    assert r[1] / r[0] == pytest.approx(0.79, abs=0.01)
    # fundamental_phase: the first harmonic is r_1 cos(theta - theta_1)
    th1 = fundamental_phase()
    first = KNEE_FLEXION["cos"][0] * torch.cos(th) + KNEE_FLEXION["sin"][0] * torch.sin(th)
    assert torch.allclose(first, r[0] * torch.cos(th - th1), atol=1e-9)


def test_chirp_and_step_phase_is_the_integral_of_frequency():
    t = torch.linspace(0, 40, 400_001, dtype=torch.float64)
    f, ph = frequency_phase(t, (5.0, 25.0, 30.0, 30.0), (0.5, 1.0, 1.0, 0.7))
    assert float(f[t < 5].max()) == 0.5 and float(f[(t > 30)].min()) == pytest.approx(0.7)
    assert float(f[(t > 14.99) & (t < 15.01)].mean()) == pytest.approx(0.75, abs=1e-3)  # mid-chirp
    trapz = torch.cat([torch.zeros(1), torch.cumulative_trapezoid(2 * math.pi * f, t)])
    assert float((ph - trapz)[t < 30].abs().max()) < 1e-9  # exact on the linear pieces
    # the trapezoid rule smears the step over one grid interval (1e-4 s): at most 2 pi 0.3 1e-4 after it
    assert float((ph - trapz)[t >= 30].abs().max()) < 2 * math.pi * 0.3 * 1e-4
    assert float(ph.diff().min()) > 0  # continuous, monotone across the step


def test_bad_arguments():
    with pytest.raises(ValueError, match="knots"):
        frequency_phase(T, (3.0, 1.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="freqs_hz"):
        frequency_phase(T, (0.0,), (-1.0,))
    with pytest.raises(ValueError, match="t:"):
        leader_signal(T.view(2, -1))
    with pytest.raises(ValueError, match="error_tol"):
        SyncMonitor(error_tol=0.0)


@pytest.mark.slow
def test_sync_monitor_on_a_knee_leader():
    """The default P-AFO, started unsynchronised, passes the criterion within 40 s; from then on its
    offset to the leader's phase is within 0.1 rad of the offset at 60 s, and it does not pass before
    ``window`` seconds."""
    n, dt, steps = 4, 1e-3, 60_000
    g = torch.Generator().manual_seed(0)
    sigs = [leader_signal(T, freqs_hz=(0.8 + 0.15 * i,), seed=10 + i) for i in range(n)]
    q = torch.stack([s.q for s in sigs], -1)
    theta = torch.stack([s.theta for s in sigs], -1)
    w = torch.stack([s.omega[0] for s in sigs])
    osc = pc.PAFO()
    st = osc.initial_state((n,), torch.rand(n, generator=g) * 2 * math.pi, w * (0.7 + 0.6 * torch.rand(n, generator=g)))
    mon = SyncMonitor()
    ms = mon.initial_state(st.omega, q[0])
    first = torch.full((n,), -1)
    offsets = torch.zeros(steps, n)
    for k in range(steps):
        st = osc.step(st, q[k], dt)
        ms, ok = mon.step(ms, q[k], osc.estimate(st), st.omega, dt)
        first = torch.where(ok & (first < 0), torch.full_like(first, k), first)
        offsets[k] = st.phase - theta[k]
    print("synced after [s]:", (first * dt).tolist())
    assert bool((first * dt >= mon.window).all()) and bool((first * dt < 40.0).all())
    for j in range(n):
        d = offsets[int(first[j]) :, j] - offsets[-1, j]
        assert float(torch.atan2(torch.sin(d), torch.cos(d)).abs().max()) < 0.1


@pytest.mark.slow
def test_a_per_period_monitor_is_invariant_to_the_time_scale():
    """``SyncMonitor(per_period=True)`` with the per-period oscillator: a knee leader 4 times slower, sampled 4 times
        slower, passes the criterion at the same sample with the same running averages (``Omega``'s divided by 4,
    ``time`` in periods), after ``window`` periods and within 30; the 5 s window in seconds passes at other samples."""
    n, steps = 4, 30_000
    g = torch.Generator().manual_seed(3)
    grid = torch.arange(steps, dtype=torch.float64) * 1e-3
    sigs = [leader_signal(grid, freqs_hz=(0.8 + 0.15 * i,), seed=20 + i) for i in range(n)]
    q = torch.stack([s.q for s in sigs], -1)
    w = torch.stack([s.omega[0] for s in sigs]) * (0.8 + 0.4 * torch.rand(n, generator=g, dtype=torch.float64))
    phase0 = 2 * math.pi * torch.rand(n, generator=g, dtype=torch.float64)
    osc = pc.PAFO(**pc.oscillator.PER_PERIOD_OSCILLATOR).double()
    first = {}
    for per_period, window in ((True, 3.0), (False, 5.0)):
        mon = SyncMonitor(window=window, per_period=per_period)
        runs = []
        for k in (1, 4):
            st = osc.initial_state((n,), phase0, w / k)
            ms, hit = mon.initial_state(st.omega, q[0]), torch.full((n,), -1)
            for i in range(steps):
                st = osc.step(st, q[i], 1e-3 * k)
                ms, ok = mon.step(ms, q[i], osc.estimate(st), st.omega, 1e-3 * k)
                hit = torch.where(ok & (hit < 0), torch.full_like(hit, i), hit)
            runs.append((hit, ms))
        first[per_period] = runs
    (fast, fast_ms), (slow, slow_ms) = first[True]
    assert torch.equal(fast, slow) and bool((fast >= 0).all())
    assert torch.allclose(fast_ms.omega_mean, 4 * slow_ms.omega_mean, rtol=1e-12, atol=0)  # Omega / 4
    for a, b in zip(fast_ms[1:], slow_ms[1:], strict=True):
        assert torch.allclose(a, b, rtol=1e-12, atol=1e-12)
    periods = fast.double() * 1e-3 * torch.tensor([0.8 + 0.15 * i for i in range(n)], dtype=torch.float64)
    print("per period: synced after [periods]:", periods.tolist())
    assert bool((periods >= 3.0 * 0.9).all()) and bool((periods < 30).all())
    (sec_fast, _), (sec_slow, _) = first[False]
    assert not torch.equal(sec_fast, sec_slow)
