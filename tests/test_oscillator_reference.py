"""P-AFO and AFO (eqs 2-7) against a hand-written explicit-Euler reference in plain Python floats, with
and without input normalisation (the two-stage running-RMS scale and the clip of the normalised input), with
the negative-frequency guard active, and with the rates per period (eqs 2'-7', oscillator module docstring)."""

import math

import pytest
import torch

import pcmp_torch as pc


def _reference(q_seq, order, sine_start, kappa, eta, phase, omega, a, b, normalize, omega_min, s0=1.0, tau=5.0,
               dt=1e-3, per_period=False):
    """Eqs 2-7 (with ``per_period``: kappa c in eq 2, kappa c^2 in eq 3, eta c, filter time constants in
    periods, c = |Omega| / (2 pi)), explicit Euler from the old state; returns the (phase, omega, q_hat, a, b,
    s) history."""
    a, b, s, r1 = list(a), list(b), s0, 0.5 * s0 * s0
    out = []
    for q in q_seq:
        q_hat = sum(a[i] * math.cos(i * phase) for i in range(order + 1)) + sum(
            b[j - sine_start] * math.sin(j * phase) for j in range(sine_start, order + 1))
        qn = q / s
        if normalize:
            qn = max(-5.0, min(5.0, qn))
        eps = qn - q_hat  # eq 4
        f = abs(omega) / (2 * math.pi) if per_period else 1.0  # the own frequency c, Hz
        c = kappa * f * eps * math.sin(phase)
        new_phase = (phase + dt * (omega - c)) % (2 * math.pi)  # eq 2
        omega = omega - dt * f * c  # eq 3
        step = dt * f  # eta's and the filters' time step
        if omega_min is not None:
            omega = max(omega, omega_min)
        a = [a[i] + step * eta * eps * math.cos(i * phase) for i in range(order + 1)]  # eq 6
        b = [b[j - sine_start] + step * eta * eps * math.sin(j * phase) for j in range(sine_start, order + 1)]  # eq 7
        if normalize:  # two cascaded first-order filters of q^2: r_1, then r = s^2 / 2
            r = 0.5 * s * s
            r += step / tau * (r1 - r)
            r1 += step / tau * (q * q - r1)
            s = math.sqrt(2 * r)
        phase = new_phase
        q_hat_new = sum(a[i] * math.cos(i * phase) for i in range(order + 1)) + sum(
            b[j - sine_start] * math.sin(j * phase) for j in range(sine_start, order + 1))
        out.append((phase, omega, q_hat_new * s, list(a), list(b), s))
    return out


CASES = {
    # name: (class, order, normalize, omega_min, input amplitude, start omega, per_period)
    "pafo": (pc.PAFO, 4, False, None, 1.0, 5.0, False),
    "afo": (pc.AFO, 3, False, None, 1.0, 5.0, False),
    "pafo_normalised_clipped": (pc.PAFO, 4, True, None, 30.0, 7.0, False),  # |q / s| up to 30: the clip is active
    "pafo_guard": (pc.PAFO, 2, False, 3.0, 4.0, 3.05, False),  # Omega pushed below 3 rad/s: the guard is active
    "pafo_per_period": (pc.PAFO, 4, False, None, 1.0, 5.0, True),
    "afo_per_period_normalised": (pc.AFO, 3, True, None, 30.0, 12.0, True),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_oscillator_equals_reference(case):
    """400 steps of a two-harmonic input: phase, Omega, q_hat and the Fourier coefficients to 1e-10."""
    cls, order, normalize, omega_min, amp, om0, per_period = CASES[case]
    osc = cls(order, kappa=15.0, eta=3.0, omega_min=omega_min, normalize=normalize, scale_time=0.5, per_period=per_period)
    t = torch.arange(400) * 1e-3
    q = amp * (torch.cos(2 * math.pi * 1.3 * t + 0.4) + 0.3 * torch.sin(4 * math.pi * 1.3 * t))
    a0 = torch.linspace(0.1, 0.5, order + 1)
    b0 = torch.linspace(-0.2, 0.3, osc.n_sine)
    state = osc.initial_state((), phase=1.0, omega=om0, a=a0, b=b0)
    tr = osc(q, 1e-3, state)
    ref = _reference(q.tolist(), order, cls.sine_start, 15.0, 3.0, 1.0, om0, a0.tolist(), b0.tolist(), normalize,
                     omega_min, tau=0.5, per_period=per_period)
    torch.testing.assert_close(tr.phase, torch.tensor([r[0] for r in ref]), rtol=0, atol=1e-10)
    torch.testing.assert_close(tr.omega, torch.tensor([r[1] for r in ref]), rtol=0, atol=1e-10)
    torch.testing.assert_close(tr.q_hat, torch.tensor([r[2] for r in ref]), rtol=0, atol=1e-10)
    torch.testing.assert_close(tr.state.a, torch.tensor(ref[-1][3]), rtol=0, atol=1e-10)
    torch.testing.assert_close(tr.state.b, torch.tensor(ref[-1][4]), rtol=0, atol=1e-10)
    torch.testing.assert_close(tr.state.scale, torch.tensor(ref[-1][5] if normalize else 1.0), rtol=0, atol=1e-12)
    if normalize:
        scales = [1.0] + [r[5] for r in ref[:-1]]
        assert sum(abs(qk) / sk > 5.0 for qk, sk in zip(q.tolist(), scales, strict=True)) >= 5  # clip active (measured 10 steps)
    if omega_min is not None:
        assert sum(r[1] == omega_min for r in ref) > 10  # the guard held Omega on many steps
        assert float(tr.omega.min()) == omega_min
    # the same through step() one sample at a time
    s = state
    for k in range(400):
        s = osc.step(s, q[k], 1e-3)
    torch.testing.assert_close(s.phase, tr.state.phase, rtol=0, atol=1e-12)
    torch.testing.assert_close(s.omega, tr.state.omega, rtol=0, atol=1e-12)


def test_scale_floor_after_silence():
    """A silent input decays the scale to its floor (1e-9 of input_scale), never to 0."""
    osc = pc.PAFO(normalize=True, scale_time=0.01, input_scale=2.0)
    tr = osc(torch.zeros(3000), 1e-3)
    assert float(tr.state.scale) == pytest.approx(2e-9, rel=1e-12)
    assert bool(torch.isfinite(tr.q_hat).all())


def test_paper_settings():
    """Section 4's oscillator: m = 4, kappa = 20, eta (the paper's mu) = 2, no input normalisation."""
    assert pc.oscillator.PAPER_OSCILLATOR == {"order": 4, "kappa": 20.0, "eta": 2.0, "normalize": False,
                                              "subharmonic": False}
    assert not pc.PAFO(**pc.oscillator.PAPER_OSCILLATOR).per_period  # eqs 2-7 as printed
    osc = pc.PAFO(**pc.oscillator.PAPER_OSCILLATOR)
    assert (osc.order, osc.kappa, osc.eta, osc.normalize, osc.n_sine) == (4, 20.0, 2.0, False, 3)


def test_initial_state_broadcasts_batched_coefficients():
    """A [2, 3] batch of coefficients sets every A_i and B_j of its batch element."""
    osc = pc.PAFO(3)
    coef = torch.arange(6.0).reshape(2, 3)
    s = osc.initial_state((2, 3), phase=7.0, omega=torch.tensor([1.0, 2.0, 3.0]), coef=coef)
    assert s.a.shape == (2, 3, 4) and s.b.shape == (2, 3, 2)
    assert torch.equal(s.a, coef[..., None].expand(2, 3, 4)) and torch.equal(s.b, coef[..., None].expand(2, 3, 2))
    assert torch.equal(s.omega, torch.tensor([1.0, 2.0, 3.0]).expand(2, 3))
    torch.testing.assert_close(s.phase, torch.full((2, 3), 7.0 - 2 * math.pi))
    assert torch.equal(s.scale, torch.ones(2, 3))


def test_batched_forward_without_a_state():
    """A [T, B] input without a state starts every element from the default state; a [B] coefficient
    vector sets each element's A_i and B_j."""
    osc = pc.PAFO(3, normalize=False)
    q = torch.cos(torch.arange(30)[:, None] * 0.01 * torch.tensor([1.0, 2.0]))
    tr = osc(q, 1e-3)
    assert tr.phase.shape == (30, 2)
    for b in range(2):
        torch.testing.assert_close(tr.phase[:, b], osc(q[:, b], 1e-3).phase, rtol=0, atol=1e-15)
    s = osc.initial_state((2,), coef=torch.tensor([0.5, -0.5]))
    assert torch.equal(s.a, torch.tensor([[0.5] * 4, [-0.5] * 4])) and torch.equal(s.b, torch.tensor([[0.5] * 2, [-0.5] * 2]))


def test_per_period_rates_make_the_oscillator_invariant_to_the_time_scale():
    """With the rates per period (``per_period=True``), an input ``k`` times slower sampled ``k`` times slower gives the same
    phases and ``Omega / k``: bit for bit for ``k = 4`` (a power of two scales without rounding), the harmonic-lock
    detector, the input normalisation and the frequency-locked loop included. Eqs 2-7 as printed
    (``per_period=False``) do not."""
    g = torch.Generator().manual_seed(0)
    n, steps = 6, 6000
    phase0 = 2 * math.pi * torch.rand(n, generator=g, dtype=torch.float64)
    ratio = 0.7 + 0.6 * torch.rand(n, generator=g, dtype=torch.float64)
    x = 2 * math.pi * 2.0 * torch.arange(steps, dtype=torch.float64) * 1e-3  # 2 Hz at 1 ms
    q = (0.4 * torch.cos(x) + torch.cos(2 * x + 1.0)).unsqueeze(-1) * torch.linspace(0.5, 3.0, n, dtype=torch.float64)
    for per_period in (True, False):
        osc = pc.PAFO(omega_min=None, per_period=per_period, fll_gain=0.5 if per_period else 0.0).double()
        fast, slow = (osc.initial_state((n,), phase0, 2 * math.pi * 2.0 * ratio / k) for k in (1, 4))
        for k in range(steps):
            fast, slow = osc.step(fast, q[k], 1e-3), osc.step(slow, q[k], 4e-3)
        if per_period:
            assert torch.equal(fast.phase, slow.phase) and torch.equal(fast.omega, 4 * slow.omega)
            assert torch.equal(fast.a, slow.a) and torch.equal(fast.sub, slow.sub) and torch.equal(fast.fll, slow.fll)
            assert float((fast.omega / (2 * math.pi * 2.0) - 1).abs().max()) < 0.02  # and they locked (12 periods)
        else:
            assert float((fast.phase - slow.phase).abs().max()) > 1e-3
