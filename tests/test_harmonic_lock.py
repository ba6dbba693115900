"""The harmonic-lock detector's moves (pcmp_torch/harmonic_lock.py) written out: each keeps eq 5's ``q_hat`` in time."""

import math

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch import harmonic_lock

DELTAS = torch.linspace(0.0, 4 * math.pi, 37, dtype=torch.float64)


def _series(osc, state, phase: torch.Tensor) -> torch.Tensor:
    """Eq 5's ``q_hat`` of ``state``'s coefficients at each phase of ``phase`` (scale 1)."""
    return torch.stack([osc.estimate(state._replace(phase=p, scale=torch.ones((), dtype=torch.float64))) for p in phase])


def _state(osc, a, b, phase=0.9, omega=5.0):
    s = osc.initial_state(omega=omega)
    t = lambda v: torch.tensor(v, dtype=torch.float64)  # noqa: E731
    return s._replace(phase=t(phase), a=t(a), b=t(b), fll=torch.ones(4, dtype=torch.float64))


@pytest.mark.parametrize("order", [2, 4, 5])
def test_double_keeps_the_series_in_time_with_its_second_harmonic_on_the_fundamental_cosine(order):
    """From a lock at half the input's frequency (only even harmonics): at twice the frequency, ``q_hat(t)`` unchanged."""
    osc = pc.PAFO(order=order).double()
    g = torch.Generator().manual_seed(order)
    a = torch.randn(order + 1, generator=g, dtype=torch.float64)
    b = torch.randn(order + 1, generator=g, dtype=torch.float64)
    a[1::2], b[1::2] = 0.0, 0.0  # the odd harmonics vanish
    old = _state(osc, a.tolist(), b[osc.sine_start:].tolist())
    new = harmonic_lock.double(osc, old)
    torch.testing.assert_close(new.omega, 2.0 * old.omega)
    # harmonics above m / 2 start at 0; those of the old series above m / 2 * 2 = m are none: exact
    torch.testing.assert_close(_series(osc, new, new.phase + 2.0 * DELTAS), _series(osc, old, old.phase + DELTAS),
                               rtol=0, atol=1e-12)
    b_full = harmonic_lock.full_b(osc, new.b)
    assert abs(float(b_full[1])) < 1e-12 and float(new.a[1]) == pytest.approx(math.hypot(float(a[2]), float(b[2])))
    torch.testing.assert_close(new.sub, harmonic_lock.fresh(new.phase))
    assert not new.fll.any() and 0.0 <= float(new.phase) < 2 * math.pi


@pytest.mark.parametrize("order", [2, 4, 5])
def test_halve_keeps_the_series_and_adds_the_detected_component_as_the_fundamental_cosine(order):
    """From a lock on the input's second harmonic: at half the frequency, ``q_hat(t) + amp cos(psi(t) - alpha)``."""
    osc = pc.PAFO(order=order).double()
    g = torch.Generator().manual_seed(10 + order)
    a = torch.randn(order + 1, generator=g, dtype=torch.float64)
    b = torch.randn(order + 1, generator=g, dtype=torch.float64)
    a[order // 2 + 1:], b[order // 2 + 1:] = 0.0, 0.0  # harmonics up to m / 2: none is dropped
    old = _state(osc, a.tolist(), b[osc.sine_start:].tolist())
    # the half-rate phase psi = phi / 2 (the detector keeps psi_dot = phi_dot / 2)
    psi, c, d = (torch.tensor(v, dtype=torch.float64) for v in (0.45, 0.3, -0.4))
    amp = torch.tensor(0.7, dtype=torch.float64)
    new = harmonic_lock.halve(osc, old, psi, c, d, amp)
    torch.testing.assert_close(new.omega, 0.5 * old.omega)
    alpha = math.atan2(-0.4, 0.3)
    expect = _series(osc, old, old.phase + DELTAS) + 0.7 * torch.cos(0.45 + 0.5 * DELTAS - alpha)
    torch.testing.assert_close(_series(osc, new, new.phase + 0.5 * DELTAS), expect, rtol=0, atol=1e-12)
    assert float(new.a[1]) == pytest.approx(0.7) and abs(float(harmonic_lock.full_b(osc, new.b)[1])) < 1e-15
    torch.testing.assert_close(new.sub, harmonic_lock.fresh(new.phase))
    assert not new.fll.any() and 0.0 <= float(new.phase) < 2 * math.pi


def test_the_doubling_test_weights_are_the_documented_sums():
    """``odd_weight``: ``sum_odd c^2 - detect_odd^2 sum_even c^2`` over harmonics >= 1; ``power_weight``: ``detect_ratio^2``
    times ``sum_{i >= 1} c^2``; both over ``(A_0..A_m, B_s..B_m)``; ``quarter_turn`` = (0, 1)."""
    w = harmonic_lock.buffers(order=4, sine_start=2, detect_odd=0.1, detect_ratio=0.25)
    a_part = [0.0, 1.0, -0.01, 1.0, -0.01]
    assert w["odd_weight"].tolist() == pytest.approx(a_part + a_part[2:])
    assert w["power_weight"].tolist() == pytest.approx([0.0] + [0.0625] * 4 + [0.0625] * 3)
    assert w["quarter_turn"].tolist() == [0.0, 1.0] and harmonic_lock.SIZE == 6
    v = harmonic_lock.buffers(order=3, sine_start=1, detect_odd=0.2, detect_ratio=0.5)
    assert v["odd_weight"].tolist() == pytest.approx([0.0, 1.0, -0.04, 1.0, 1.0, -0.04, 1.0])


def test_detect_moves_only_the_oscillators_whose_rule_fires():
    """A batch of three: one at rest, one whose filtered half-rate component passes every threshold (halved), one
    whose odd harmonics vanish while the series explains the input (doubled); the others keep their step."""
    osc = pc.PAFO().double()
    s = osc.initial_state((3,), omega=4.0)
    a = torch.zeros(3, 5, dtype=torch.float64)
    b = torch.zeros(3, 3, dtype=torch.float64)
    a[1, 1] = 0.5  # |A_1| > detect_min: locked onto something
    a[2, 2], a[2, 1] = 0.8, 0.0  # only an even harmonic: locked at half the frequency
    sub = torch.zeros(3, 6, dtype=torch.float64)
    sub[1, 3:5] = torch.tensor([0.2, 0.1])  # (c, d): amplitude 2 |(c, d)| = 0.45 > 0.25 * 0.5 and > detect_min
    sub[1, 5] = 0.01  # residual power p below the component's
    new = s._replace(a=a, b=b, sub=sub)
    out = harmonic_lock.detect(osc, new, new, torch.cat([a, b], -1), torch.zeros(3, 1, dtype=torch.float64),
                               torch.zeros(3, dtype=torch.float64), 1e-3)
    torch.testing.assert_close(out.omega, torch.tensor([4.0, 2.0, 8.0], dtype=torch.float64))
    assert torch.equal(out.a[0], a[0]) and float(out.a[1, 1]) > 0.4 and float(out.a[2, 1]) == pytest.approx(0.8)
