"""The oscillator's frequency-locked loop (pcmp_torch/frequency_loop.py): the discriminator, its silence, the
restart on the harmonic-lock detector's moves, the configuration, and the re-lock after a step of pace."""

import math

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch import frequency_loop, harmonic_lock
from pcmp_torch.experiments.lock import pace_step

PER = pc.oscillator.PER_PERIOD_OSCILLATOR


def _discriminate(x_of_t, omega=2 * math.pi, seconds=6.0, dt=1e-3, gain=1.0):
    """Run the loop alone (per second, 0.35 s filters) against an oscillator turning at ``omega``: the increments
    of ``Omega`` per step and the discriminator's weight ``|z|^2 / (|z|^2 + FLOOR)``, ``[steps]`` each."""
    osc = pc.PAFO(fll_gain=gain, fll_time=0.35).double()
    om = torch.tensor(omega, dtype=torch.float64)
    fll, incs, weights = None, [], []
    for k in range(round(seconds / dt)):
        phi = omega * k * dt
        cos_sin = torch.tensor([math.cos(phi), math.sin(phi)], dtype=torch.float64)
        fll, inc = frequency_loop.step(osc, fll, om, torch.tensor(x_of_t(k * dt), dtype=torch.float64), cos_sin, dt, dt)
        n2 = float(fll[2:] @ fll[2:])
        incs.append(float(inc))
        weights.append(n2 / (n2 + frequency_loop.FLOOR))
    return torch.tensor(incs), torch.tensor(weights)


@pytest.mark.parametrize("ratio, measured_weight", [(0.7, 0.99677), (1.2, 0.99778), (1.5, 0.99242)])
def test_the_discriminator_reads_the_frequency_difference(ratio, measured_weight):
    """For an input at ``ratio`` times the oscillator's frequency the loop moves ``Omega`` by ``gain (omega_input -
    Omega)`` per second times the discriminator's weight once its filters have settled, whatever the number of cycles
    slipped: averaged over 5 s after 6 s (the ripple is at the beat frequency), within 5e-3 of the mean weight times
    the difference (measured 1.4e-4 / 6.5e-5 / 2.3e-4). The weight (0.997 at 0.7x, 0.998 at 1.2x, 0.992 at 1.5x, where
    the filters attenuate the faster-turning phasor more) is what the floor costs a strong input."""
    w, dt = 2 * math.pi, 1e-3
    inc, weight = _discriminate(lambda t: 0.8 * math.cos(ratio * w * t + 0.3), seconds=11.0, dt=dt)
    rate = inc[-5000:].mean() / dt
    assert rate == pytest.approx((ratio - 1.0) * w * float(weight[-5000:].mean()), rel=1e-3)
    assert float(weight[-5000:].mean()) == pytest.approx(measured_weight, abs=5e-4)  # 1 - weight ~ FLOOR / |z|^2


def test_a_silent_input_moves_nothing():
    """Sensor noise alone (0.01 in normalised units, 0.5 deg on a 50 deg motion) turns the filtered phasor at random,
    far below the floor (weight at most 3e-3, measured 1.0e-3): Omega moves by less than 2e-3 rad/s in 6 s (measured
    5.8e-4)."""
    g = torch.Generator().manual_seed(0)
    noise = (1e-2 * torch.randn(6000, generator=g, dtype=torch.float64)).tolist()
    inc, weight = _discriminate(lambda t: noise[round(t / 1e-3)])
    assert float(inc.sum().abs()) < 2e-3 and float(weight.max()) < 3e-3


def test_the_loop_state_is_batched_checked_and_restarted_by_the_harmonic_detector():
    osc = pc.PAFO(**PER).double()
    s = osc.initial_state((3, 2))
    assert s.fll.shape == (3, 2, frequency_loop.SIZE) and not s.fll.any()
    assert pc.PAFO().initial_state((3,)).fll is None
    s = osc.step(s, torch.rand(3, 2, dtype=torch.float64), 1e-3)
    assert s.fll.shape == (3, 2, 4) and s.fll.any()
    # each element of a batch at its own frequency (its own filter weight, per period) steps as it would alone
    s = s._replace(omega=torch.linspace(1.0, 12.0, 6, dtype=torch.float64).reshape(3, 2))
    q = torch.rand(3, 2, dtype=torch.float64)
    batched = osc.step(s, q, 1e-3).fll
    for i in range(3):
        for j in range(2):
            alone = osc.step(type(s)(*(None if v is None else v[i, j] for v in s)), q[i, j], 1e-3).fll
            torch.testing.assert_close(batched[i, j], alone, rtol=0, atol=1e-15)
    # the detector's moves change the phase at once: the loop's filters restart
    moved = s._replace(fll=torch.ones(3, 2, 4, dtype=torch.float64))
    assert not harmonic_lock.double(osc, moved).fll.any()
    assert not harmonic_lock.halve(osc, moved, moved.phase, moved.omega * 0 + 0.1, moved.omega * 0, moved.omega * 0 + 0.2).fll.any()
    with pytest.raises(ValueError, match="fll_gain"):
        pc.PAFO(fll_gain=-0.1)
    with pytest.raises(ValueError, match="fll_time"):
        pc.PAFO(fll_gain=0.5, fll_time=0.0)


@pytest.mark.slow
def test_a_step_of_pace_relocks_in_a_few_periods_with_the_loop():
    """An elbow leader at 0.3 Hz whose pace steps to 0.67x and 1.5x: with the loop (``PER_PERIOD_OSCILLATOR``)
    re-locked within 10 periods (measured 4.8-6.6), without it (``fll_gain=0``) 10-47 (the loop is what does it)."""
    kw = dict(ratios=(0.67, 1.5), shapes={"elbow": pc.signals.ELBOW_FLEXION}, n=2, after_periods=25.0)
    on = pace_step(pc.PAFO(**PER).double(), **kw)
    off = pace_step(pc.PAFO(**{**PER, "fll_gain": 0.0}).double(), **kw)
    print(on["by_shape"], off["by_shape"])
    assert on["locked_at_step"] == on["runs"] == 4 and on["max_periods"] <= 10.0
    assert off["median_periods"] > 10.0
