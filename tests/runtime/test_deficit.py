"""The deficit signal's acceleration estimate: exact for a constant acceleration, a first-order lag for a
sine, a state that round-trips."""

import math

import numpy as np
import pytest

from pcmp_torch.runtime import AccelerationFilter
from pcmp_torch.runtime.deficit import inertial_deficit


def test_constant_acceleration_is_estimated_exactly_after_the_first_step():
    f = AccelerationFilter(50.0, 1e-3)
    a = np.array([2.0, -3.0])
    est = [f.update(a * k * 1e-3).copy() for k in range(200)]
    assert np.array_equal(est[0], np.zeros(2))
    np.testing.assert_allclose(est[-1], a, rtol=1e-6)  # the filter's memory of the first step has decayed


def test_sine_lags_by_the_first_order_filter():
    dt, cutoff, w = 1e-3, 50.0, 2 * math.pi * 5.0
    f = AccelerationFilter(cutoff, dt)
    t = np.arange(4000) * dt
    est = np.array([f.update(np.array([math.sin(w * tk)]))[0] for tk in t])
    gain = 1 / math.sqrt(1 + (w / (2 * math.pi * cutoff)) ** 2)  # |H(jw)| of the low-pass
    assert np.abs(est[2000:]).max() == pytest.approx(w * gain, rel=0.01)


def test_step_response_is_the_backward_euler_low_pass():
    """A step of the raw acceleration (0 -> 1 from the third sample): ``qdd_k = 1 - (1 - alpha)^(k - 1)`` with
    ``alpha = w / (1 + w)``, ``w = 2 pi cutoff dt`` (the class docstring's discretisation)."""
    dt, cutoff = 1e-3, 20.0
    w = 2 * math.pi * cutoff * dt
    alpha = w / (1 + w)
    f = AccelerationFilter(cutoff, dt)
    qd = [0.0, 0.0] + [dt * k for k in range(1, 40)]  # raw: 0 (first step), 0, then 1 every step
    est = [float(f.update(np.array([v]))[0]) for v in qd]
    expected = [0.0, 0.0] + [1 - (1 - alpha) ** k for k in range(1, 40)]
    np.testing.assert_allclose(est, expected, rtol=1e-9, atol=1e-12)


def test_state_round_trip_and_reset():
    f = AccelerationFilter(50.0, 1e-3)
    assert f.state() == (None, None)
    for k in range(5):
        f.update(np.array([k * 0.1]))
    g = AccelerationFilter(50.0, 1e-3)
    g.load_state(f.state())
    assert np.array_equal(g.update(np.array([0.7])), f.update(np.array([0.7])))
    f.reset()
    assert f.state() == (None, None)


def test_inertial_deficit_and_bad_cutoff():
    M = np.array([[2.0, 0.5], [0.5, 1.0]])
    np.testing.assert_array_equal(inertial_deficit(M, np.array([1.0, 0.0]), np.array([0.0, 1.0])).numpy(), [1.5, -0.5])
    with pytest.raises(ValueError, match="^accel_cutoff_hz"):
        AccelerationFilter(0.0, 1e-3)
