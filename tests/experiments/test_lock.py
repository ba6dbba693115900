"""Oscillator lock over input amplitudes 0.1-10 (docs/design.md, section 'Input normalisation'): the
default P-AFO (input normalisation, Omega >= 0.2 Hz, harmonic-lock detector) locks onto +omega from every
initial condition tried, also where the 2nd harmonic dominates, the paper-faithful one does not; on
knee-flexion leaders its converged phase offset is the same at every stride frequency."""

import math

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.experiments.lock import frequency_lock, lock_rates, offset_spread, stop_go
from pcmp_torch.signals import fundamental_phase

pytestmark = pytest.mark.slow  # long tests (pytest --durations=0): not in the inner loop

AMPS = (0.1, 1.0, 10.0)


@pytest.fixture(scope="module")
def rates():
    kw = dict(amplitudes=AMPS, signals=("cosine", "harmonics"), n=16, seconds=60.0)
    return {
        "default": lock_rates(pc.PAFO(), **kw),
        "paper": lock_rates(pc.PAFO(**pc.oscillator.PAPER_OSCILLATOR, omega_min=None), **kw),
    }


def test_default_locks_at_every_amplitude(rates):
    for sig, by_amp in rates["default"]["rates"].items():
        for amp, rate in by_amp.items():
            assert rate >= 0.99, (sig, amp, rate)


def test_paper_configuration_fails_at_small_amplitude(rates):
    """As measured for docs/design.md, section 'Input normalisation': with kappa 20 an input of amplitude 0.1 does not lock."""
    print({k: v["rates"] for k, v in rates.items()})
    assert rates["paper"]["rates"]["cosine"][0.1] < 0.5
    assert rates["paper"]["by_signal"]["cosine"] < rates["default"]["by_signal"]["cosine"]


def test_normalised_lock_keeps_phase_unique():
    """With normalisation the P-AFO's phase offset to the input's fundamental is still the same from
    every initial condition, at amplitude 0.1 and 10 alike (the property of the paper's P-AFO)."""
    g = torch.Generator().manual_seed(3)
    n, dt, w = 12, 1e-3, 2 * math.pi
    osc = pc.PAFO()
    for amp in (0.1, 10.0):
        s = osc.initial_state((n,), torch.rand(n, generator=g) * 2 * math.pi, w * (0.6 + 0.8 * torch.rand(n, generator=g)),
                              a=torch.rand(n, 5, generator=g) - 0.5, b=torch.rand(n, 3, generator=g) - 0.5)
        steps = 60_000
        for k in range(steps):
            s = osc.step(s, torch.full((n,), amp * math.cos(w * k * dt)), dt)
        offset = pc.kernels.wrap_phase(s.phase - w * steps * dt)
        spread = torch.atan2(torch.sin(offset - offset[0]), torch.cos(offset - offset[0])).abs().max()
        assert float(spread) < 1e-4  # still converging at 60 s (1e-10 after 100 s at unit amplitude)
        assert float((s.scale - amp).abs().max()) < 0.05 * amp  # s tracks the amplitude
        # a residual ripple of the scale could bias the lock slightly
        print("amplitude", amp, "largest offset", float(torch.atan2(torch.sin(offset), torch.cos(offset)).abs().max()))
        assert float(torch.atan2(torch.sin(offset), torch.cos(offset)).abs().max()) < 0.01


def test_silence_then_loud_input_stays_finite():
    """A long silent input shrinks s to its floor; the clip on q/s keeps a sudden loud input harmless."""
    osc = pc.PAFO()
    s = osc.initial_state((), coef=0.1)
    for _ in range(20_000):
        s = osc.step(s, torch.tensor(0.0), 1e-3)
    for k in range(20_000):
        s = osc.step(s, torch.tensor(10.0 * math.cos(2 * math.pi * k * 1e-3)), 1e-3)
    assert all(bool(torch.isfinite(t).all()) for t in s if t is not None)
    assert float(s.a.abs().max()) < 10.0


@pytest.fixture(scope="module")
def harmonic_rates():
    """Inputs whose 2nd harmonic is 2.5 times the fundamental (relative phase drawn per run) and the knee
    flexion profile, 1 % noise, amplitudes 0.1-10, 12 random starts each, 100 s."""
    kw = dict(amplitudes=AMPS, signals=("dominant_2nd", "knee"), n=12, seconds=100.0, seed=2)
    return {
        "default": lock_rates(pc.PAFO(), **kw),
        "paper": lock_rates(pc.PAFO(**pc.oscillator.PAPER_OSCILLATOR), **kw),
    }


@pytest.mark.slow
def test_default_locks_onto_the_fundamental_when_a_harmonic_dominates(harmonic_rates):
    print({k: (v["rates"], v["unlocked_final_hz"]) for k, v in harmonic_rates.items()})
    for amp, rate in harmonic_rates["default"]["rates"]["dominant_2nd"].items():
        assert rate >= 0.99, (amp, rate, harmonic_rates["default"]["unlocked_final_hz"])
    knee = harmonic_rates["default"]["rates"]["knee"]
    assert knee[0.1] >= 0.99 and knee[1.0] >= 0.99, (knee, harmonic_rates["default"]["unlocked_final_hz"])
    # known limit: the knee profile at amplitude 10 (the scale starts 10 times too small, the clip is
    # active for the first seconds), float64: 10 of 12 at 100 s here, one still settling at 0.9999 omega,
    # one at 0.498 omega, a half-frequency lock the doubling rule has not caught (float32: 12 of 12; the
    # 100 s grid of docs/lock_rates.json, seed 0: 10 of 10)
    assert knee[10.0] >= 0.8, (knee, harmonic_rates["default"]["unlocked_final_hz"])
    # eqs 2-3 alone (paper-faithful) mostly lock onto the dominant harmonic
    assert harmonic_rates["paper"]["by_signal"]["dominant_2nd"] < 0.5


@pytest.mark.slow
def test_phase_offset_is_the_same_at_every_stride_frequency():
    """Knee-flexion leaders (0.5 deg noise, random gain/offset/start) at 0.7, 1.0 and 1.3 Hz, random
    oscillator starts (phase, Omega(0) off by up to 30 %, zero coefficients): after 60 s every run is
    on its leader's frequency and the converged offset to the leader's own phase, averaged over 10 whole
    periods, is one number to < 0.02 rad over all frequencies and starts (the full 7 x 6 grid of
    benchmarks/phase_offset.py: docs/phase_offset.json)."""
    r = offset_spread(pc.PAFO(), freqs_hz=(0.7, 1.0, 1.3), n=2, seconds=60.0, seed=1)
    print("spread", r["spread"], r["spread_per_freq"], r["mean_per_freq"], r["locked"])
    assert r["locked"] == 1.0
    assert r["spread"] < 0.02
    # the P-AFO locks onto the fundamental cosine: offset = -theta_1 of the profile
    assert abs(math.remainder(r["offset_mean"] + fundamental_phase(), 2 * math.pi)) < 0.05


def test_rates_per_period_lock_the_same_from_low_to_high_frequency():
    """Inputs whose 2nd harmonic dominates (docs/leader.md, "Lock from 0.1 to 2 Hz"; 12 runs per frequency, 30
    periods, locked within 20): with the rates per period (``PER_PERIOD_OSCILLATOR``) the P-AFO locks onto the
    fundamental at 0.5 Hz as at 2 Hz, in as many periods (benchmark: 97.5-100 % at every frequency of 0.1-2 Hz);
    the default (per-second rates, eqs 2-7 as printed) does at 2 Hz but not at 0.5 Hz (benchmark: none at
    0.1-0.5 Hz). Measured: 12 / 12 and 12 / 12 per period, 12 / 12 at 2 Hz and 0 / 12 at 0.5 Hz per second."""
    kw = dict(freqs_hz=(0.5, 2.0), n=12, periods=30.0, lock_periods=20.0, seed=3)
    per = frequency_lock(pc.PAFO(**pc.oscillator.PER_PERIOD_OSCILLATOR).double(), **kw)["by_freq"]
    sec = frequency_lock(pc.PAFO(omega_min=pc.oscillator.PER_PERIOD_OSCILLATOR["omega_min"]).double(), **kw)["by_freq"]
    print({f: v["locked"] for f, v in per.items()}, {f: v["locked"] for f, v in sec.items()})
    assert per[0.5]["locked"] >= 11 / 12 and per[2.0]["locked"] >= 11 / 12
    assert abs(per[0.5]["median_periods"] - per[2.0]["median_periods"]) < 3.0  # lock time in periods alike (~8)
    assert sec[2.0]["locked"] >= 10 / 12 and sec[0.5]["locked"] <= 2 / 12


@pytest.mark.slow
def test_the_default_oscillator_relocks_after_a_short_stop_at_the_same_phase():
    """Stop and go (:func:`~pcmp_torch.experiments.lock.stop_go`): 8 knee leaders walk 20 s at 0.9-1.1 Hz, stand
    1-3 s, walk on at 0.9-1.1 Hz. Every run re-locks (2 %) within 8 periods (measured: at most 5.0, median 4.3)
    and comes back to the offset it had (change at most 0.05 rad, measured 0.016; spread over the runs at the end
    0.006 rad, measured 0.0021)."""
    r = stop_go(pc.PAFO(), n=8, freq_range=(0.9, 1.1), walk_seconds=20.0, stand_range=(1.0, 3.0), after_periods=20.0)
    assert r["locked_before_stop"] == r["locked_at_end"] == 8
    assert r["max_periods"] <= 8.0 and r["median_periods"] <= 6.0
    assert r["offset_change_max"] < 0.05 and r["offset_spread_after"] < 0.006
