import math

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.kernels import wrap_phase

DT = 2e-3
W = 2 * math.pi  # 1 Hz input


def _circ_spread(x: torch.Tensor) -> float:
    """Largest deviation from the circular mean, in rad."""
    mean = torch.atan2(torch.sin(x).mean(), torch.cos(x).mean())
    return float((wrap_phase(x - mean + math.pi) - math.pi).abs().max())


def _grid(n: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return dict(
        phase=torch.rand(n, generator=g) * 2 * math.pi,
        omega=math.pi + torch.rand(n, generator=g) * 2 * math.pi,  # 0.5 .. 1.5 Hz
        coef=torch.rand(n, 5, generator=g) - 0.5,
        t0=torch.rand(n, generator=g) * 2.0,
    )


def _inputs(t: float, t0: torch.Tensor, theta: float):
    """Two inputs, stacked: a sinusoid and a non-sinusoidal periodic signal, both with fundamental
    ``cos(W t + theta)`` (the second one with extra harmonics); zero before the start time ``t0``."""
    on = (t >= t0).to(torch.float64)
    x = W * t + theta
    sine = math.cos(x)
    rich = 0.8 * math.cos(x) + 0.3 * math.sin(2 * x) + 0.2 * math.cos(3 * x) - 0.1
    return torch.stack([on * sine, on * rich])


def _run(cls, seconds: float, n: int = 60, theta: float = 0.4, kappa: float = 20.0):
    grid = _grid(n)
    osc = cls(order=4, kappa=kappa, eta=2.0)
    ns = osc.n_sine
    s = osc.initial_state(
        (2, n), grid["phase"], grid["omega"], a=grid["coef"].expand(2, n, 5), b=grid["coef"][:, :ns].expand(2, n, ns)
    )
    steps = int(seconds / DT)
    for k in range(steps):
        s = osc.step(s, _inputs(k * DT, grid["t0"], theta), DT)
    offset = wrap_phase(s.phase - (W * steps * DT + theta))
    return s, offset


@pytest.fixture(scope="module")
def pafo_run():
    return _run(pc.PAFO, 100.0)


@pytest.fixture(scope="module")
def afo_run():
    return _run(pc.AFO, 100.0)


@pytest.mark.slow
def test_pafo_phase_is_unambiguous(pafo_run):
    s, offset = pafo_run
    for k in range(2):  # both inputs
        spread = _circ_spread(offset[k])
        print(f"P-AFO input {k}: offset spread {spread:.2e} rad")
        # measured 1.32e-9 / 8.94e-10 rad (inputs 0 / 1), the same under ATEN_CPU_CAPABILITY default, avx2, avx512
        assert spread < 4e-9
        # locked to the fundamental cosine itself: offset ~ 0
        largest = float((wrap_phase(offset[k] + math.pi) - math.pi).abs().max())
        print(f"P-AFO input {k}: max |offset| {largest:.2e} rad")
        assert largest < 2e-4  # measured 4.2e-7 / 7.1e-5 rad


@pytest.mark.slow
def test_default_pafo_phase_is_unambiguous():
    """The same grid with the library default (kappa 6, harmonic-lock detector): one offset from every
    initial condition, and every run on +omega."""
    s, offset = _run(pc.PAFO, 100.0, kappa=pc.PAFO().kappa)
    rel = float(((s.omega - W).abs() / W).max())
    print(f"default P-AFO: max frequency error {rel:.2e}")
    assert rel < 2e-7  # measured 6.9e-8
    for k in range(2):
        spread = _circ_spread(offset[k])
        print(f"default P-AFO input {k}: offset spread {spread:.2e} rad")
        # measured 5.43e-10 / 4.20e-10 rad (inputs 0 / 1), the same under ATEN_CPU_CAPABILITY default, avx2, avx512
        assert spread < 1.6e-9


def test_pafo_frequency_converges(pafo_run):
    s, _ = pafo_run
    rel = (s.omega - W).abs() / W
    print(f"P-AFO: max frequency error {float(rel.max()):.2e}")
    assert float(rel.max()) < 3e-7  # measured 1.1e-7


@pytest.mark.slow
def test_afo_phase_depends_on_initial_conditions(afo_run):
    """The AFO locks only where |B_1(0) + (eta/kappa)(Omega(0) - omega)| < a_1 (docs/design.md, section 'AFO invariant'), and
    where it locks, the offset depends on the initial conditions."""
    s, offset = afo_run
    locked = (s.omega - W).abs() / W < 0.01
    assert float(locked[0].double().mean()) == 1.0  # unit fundamental: the bracket is always < 1
    assert float(locked[1].double().mean()) > 0.8
    for k in range(2):
        spread = _circ_spread(offset[k][locked[k]])
        print(f"AFO input {k}: locked {int(locked[k].sum())}/{locked.shape[1]}, offset spread {spread:.2f} rad")
        assert spread > 0.3


def test_afo_invariant_predicts_locked_offset():
    """B_1 + (eta/kappa) Omega is conserved (eqs 3, 7), so the locked offset is
    asin((B_1(0) + (eta/kappa)(Omega(0) - omega)) / a_1)  (docs/design.md, section 'AFO invariant')."""
    n = 7
    b1 = torch.linspace(-0.6, 0.6, n)
    om0 = torch.full((n,), 1.2 * W)
    osc = pc.AFO(4, 20.0, 2.0, normalize=False)  # the paper's system
    s = osc.initial_state((n,), 0.0, om0, 0.0, b=torch.stack([b1] + [torch.zeros(n)] * 3, -1))
    inv0 = s.b[:, 0] + osc.eta / osc.kappa * s.omega
    steps = int(60 / DT)
    for k in range(steps):
        s = osc.step(s, torch.full((n,), math.cos(W * k * DT)), DT)
    inv1 = s.b[:, 0] + osc.eta / osc.kappa * s.omega
    assert torch.allclose(inv0, inv1, atol=1e-9)
    offset = wrap_phase(s.phase - W * steps * DT + math.pi) - math.pi
    predicted = torch.asin((b1 + osc.eta / osc.kappa * (om0 - W)) / 1.0)
    # q = cos(x) = A1 cos(phi) + B1 sin(phi) with phi = x + offset -> offset = asin(B1 / a1)
    assert torch.allclose(offset, predicted, atol=2e-3)


@pytest.mark.slow
def test_negative_frequency_guard():
    """From coefficients of the wrong sign the paper-faithful P-AFO can lock onto -omega; the default
    guard (omega_min = 0.2 Hz) never does on the same grid."""
    grid = _grid(60, seed=1)
    results = {}
    for omega_min in (None, 0.4 * math.pi):
        osc = pc.PAFO(omega_min=omega_min)
        s = osc.initial_state((60,), grid["phase"], grid["omega"], a=grid["coef"] * 2, b=grid["coef"][:, :3] * 2)
        for k in range(int(40 / DT)):
            s = osc.step(s, torch.full((60,), math.cos(W * k * DT)), DT)
        results[omega_min] = int((s.omega < 0).sum())
    print("runs locked on negative frequency (faithful, guarded):", results)
    assert results[0.4 * math.pi] == 0
    assert results[None] > 0


def test_sequence_forward_matches_steps():
    osc = pc.PAFO()
    q = torch.cos(W * torch.arange(500) * 1e-3)
    tr = osc(q, 1e-3, state=osc.initial_state((), coef=0.5))
    s = osc.initial_state((), coef=0.5)
    for qk in q:
        s = osc.step(s, qk, 1e-3)
    assert torch.equal(tr.state.phase, s.phase) and torch.equal(tr.state.a, s.a)
    assert tr.phase.shape == tr.omega.shape == tr.q_hat.shape == (500,)
    assert float(tr.phase.min()) >= 0 and float(tr.phase.max()) < 2 * math.pi
    assert torch.allclose(tr.q_hat[-1], osc.estimate(s))


def _dominant(x: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
    """Second harmonic 2.5 times the fundamental, at relative phase ``theta``."""
    return 0.4 * torch.cos(x) + torch.cos(2 * x + theta)


def _exact_lock(osc, theta: torch.Tensor, harmonic: int):
    """State locked onto ``_dominant``'s fundamental (harmonic 1), its second harmonic (2) or half its
    fundamental (0: the series' harmonics 2 and 4 represent the input), scale settled."""
    n = theta.numel()
    s = math.sqrt(2 * 0.58)  # sqrt(2 mean(q^2))
    a, b = torch.zeros(n, 5), torch.zeros(n, 3)
    if harmonic == 1:  # phi = x: 0.4 cos(phi) + cos(2 phi + theta)
        a[:, 1], a[:, 2], b[:, 0] = 0.4 / s, torch.cos(theta) / s, -torch.sin(theta) / s
        phase, omega = torch.zeros(n), torch.full((n,), W)
    elif harmonic == 0:  # phi = x / 2: 0.4 cos(2 phi) + cos(4 phi + theta)
        a[:, 2], a[:, 4], b[:, 2] = 0.4 / s, torch.cos(theta) / s, -torch.sin(theta) / s
        phase, omega = torch.zeros(n), torch.full((n,), 0.5 * W)
    else:  # phi = 2 x + theta: cos(phi) represents the 2nd harmonic, the fundamental is left out
        a[:, 1] = 1.0 / s
        phase, omega = theta.clone(), torch.full((n,), 2 * W)
    st = osc.initial_state((n,), phase, omega, a=a, b=b)
    return st._replace(scale=torch.full((n,), s), level=torch.full((n,), 0.5 * s * s))


@pytest.mark.slow
def test_subharmonic_detector_moves_a_harmonic_lock_to_the_fundamental():
    """Started exactly on the second-harmonic lock (a fixed point of eqs 2-7), the default P-AFO detects
    the half-rate residual, halves once, and ends on the P-AFO's own lock of the fundamental (offset 0).
    The paper-faithful oscillator stays near 2 omega (within a few %: that lock wanders)."""
    theta = torch.linspace(0, 2 * math.pi, 7)[:-1]
    dt = 1e-3
    for osc, target in ((pc.PAFO(), W), (pc.PAFO(**pc.oscillator.PAPER_OSCILLATOR), 2 * W)):
        st = _exact_lock(osc, theta, 2)
        jumps = 0
        for k in range(40_000):
            q = _dominant(torch.tensor(W * k * dt), theta)
            new = osc.step(st, q, dt)
            jumped = new.omega < 0.75 * st.omega
            jumps += int(jumped.sum())
            st = new
        assert float(((st.omega - target).abs() / target).max()) < (0.01 if target == W else 0.1)
        if target == W:
            assert jumps == theta.numel()  # once each
            offset = wrap_phase(st.phase - W * 40_000 * dt + math.pi) - math.pi
            assert float(offset.abs().max()) < 0.1  # converging onto 0 (1e-9 where the jump came early)


@pytest.mark.slow
def test_subharmonic_detector_is_silent_on_the_fundamental_lock():
    """On the fundamental lock of a dominant-2nd input the detector never fires and the lock holds
    (eqs 2-3 with kappa 20 leave it within 60 s; the default kappa 6 keeps it)."""
    theta = torch.linspace(0, 2 * math.pi, 7)[:-1]
    osc, dt = pc.PAFO(), 1e-3
    st = _exact_lock(osc, theta, 1)
    g = torch.Generator().manual_seed(0)
    for k in range(30_000):
        q = _dominant(torch.tensor(W * k * dt), theta) + 0.01 * torch.randn(6, generator=g)
        new = osc.step(st, q, dt)
        assert not bool((new.omega < 0.75 * st.omega).any())
        st = new
    rel = ((st.omega - W).abs() / W).max()
    offset = wrap_phase(st.phase - W * 30_000 * dt + math.pi) - math.pi
    print("frequency error", float(rel), "offsets", offset.tolist())
    assert float(rel) < 2e-3  # measured 6.6e-4
    assert float(offset.abs().max()) < 0.015  # measured 4.7e-3 rad


@pytest.mark.slow
def test_detector_moves_a_half_frequency_lock_to_the_fundamental():
    """Started exactly on the half-frequency lock (``Omega = omega / 2``, the series' harmonics 2 and 4
    reproduce the input: a fixed point of eqs 2-7 with no residual), the default P-AFO sees its odd
    harmonics vanish, doubles once, and ends on the P-AFO's own lock of the fundamental (offset 0).
    The paper-faithful oscillator (kappa 20) does not hold that lock either, but drifts on to about
    2 omega (the dominant harmonic)."""
    theta = torch.linspace(0, 2 * math.pi, 7)[:-1]
    dt = 1e-3
    for osc in (pc.PAFO(), pc.PAFO(**pc.oscillator.PAPER_OSCILLATOR)):
        st = _exact_lock(osc, theta, 0)
        jumps = 0
        for k in range(20_000):
            q = _dominant(torch.tensor(W * k * dt), theta)
            new = osc.step(st, q, dt)
            jumps += int((new.omega > 1.5 * st.omega).sum())
            st = new
        rel = (st.omega - W).abs() / W
        print("final frequency / omega", (st.omega / W).tolist())
        if osc.subharmonic:
            assert float(rel.max()) < 4e-5  # measured 1.2e-5
            assert jumps == theta.numel()  # once each
            offset = wrap_phase(st.phase - W * 20_000 * dt + math.pi) - math.pi
            print("frequency error", float(rel.max()), "max |offset|", float(offset.abs().max()))
            assert float(offset.abs().max()) < 1.2e-3  # measured 3.7e-4 rad
        else:
            assert jumps == 0 and float(rel.min()) > 0.1


@pytest.mark.slow
def test_detector_follows_a_leader_step_from_half_to_full_frequency():
    """A knee-flexion leader (2nd harmonic 0.79 of the fundamental) steps from 0.5 to 1 Hz after the
    P-AFO (kappa 4, the measured-leader setting) has locked at 0.5 Hz for 30 s: the series' even
    harmonics take over the input (a half-frequency lock), the doubling rule fires, and 30 s after the
    step every one of 8 leaders is followed within 1 %. With the doubling rule off (``detect_odd`` so
    small that it never fires) 5 of 8 stay within 2 % of 0.5 Hz, the other 3 drift on to 1 Hz."""
    from pcmp_torch.signals import leader_signal

    dt, t_step, seeds = 2e-3, 30.0, range(8)
    t = torch.arange(0, 2 * t_step, dt, dtype=torch.float64)
    q = torch.stack([leader_signal(t, knots=(t_step, t_step), freqs_hz=(0.5, 1.0), seed=s).q for s in seeds], -1)
    final = {}
    for name, osc in (("default", pc.PAFO(kappa=4.0)), ("no doubling", pc.PAFO(kappa=4.0, detect_odd=1e-6))):
        osc = osc.double()
        trace = osc.forward(q, dt, osc.initial_state((len(seeds),), omega=math.pi))
        locked = trace.omega[round(t_step / dt) - 1] / (2 * math.pi)
        final[name] = trace.omega[-1] / (2 * math.pi)
        print(name, "before the step", locked.tolist(), "30 s after", final[name].tolist())
    assert float((final["default"] - 1.0).abs().max()) < 0.01
    assert int(((final["no doubling"] - 0.5).abs() < 0.02).sum()) >= len(seeds) // 2


@pytest.mark.slow
def test_input_scale_does_not_ripple_at_the_leader_harmonics():
    """The two-stage mean-square filter behind ``s``: on a knee-flexion leader at 0.7 Hz (mean, strong
    fundamental and 2nd harmonic: ``q^2`` has components at every harmonic) ``s`` varies by 0.35 % peak
    to peak over the last 10 s of 60 s, a tenth or less of what one first-order stage of the same 5 s
    leaves (8 %, computed here beside it), and it tracks the amplitude of a cosine with the input's RMS."""
    from pcmp_torch.signals import leader_signal

    dt, steps, tail = 2e-3, 30_000, 5000
    t = torch.arange(steps) * dt
    q = leader_signal(t, freqs_hz=(0.7,), noise_deg=0.0, gain=1.0, offset=0.0, seed=0).q
    osc = pc.PAFO()
    st = osc.initial_state(())
    scales, one_stage, r = torch.empty(steps), torch.empty(steps), 0.5
    for k in range(steps):
        st = osc.step(st, q[k], dt)
        scales[k] = st.scale
        r += dt / osc.scale_time * (float(q[k]) ** 2 - r)
        one_stage[k] = math.sqrt(2 * r)

    def ripple(x: torch.Tensor) -> float:
        return float((x[-tail:].max() - x[-tail:].min()) / x[-tail:].mean())

    rms = float(q[-tail:].square().mean().sqrt())
    tracking = float(scales[-tail:].mean()) / (math.sqrt(2) * rms)
    print("ripple", ripple(scales), "one stage", ripple(one_stage), "s / (sqrt 2 rms)", tracking)
    assert ripple(scales) < 0.1 * ripple(one_stage)
    assert ripple(scales) < 5e-3
    assert abs(tracking - 1.0) < 0.02


def test_paper_configuration_has_no_detector():
    osc = pc.PAFO(**pc.oscillator.PAPER_OSCILLATOR)
    assert not osc.subharmonic and osc.initial_state((3,)).sub is None
    assert pc.PAFO().initial_state((3,)).sub.shape == (3, 6)


def test_per_period_travels_in_the_configuration_only_when_set():
    """``per_period`` is part of a per-period oscillator's saved configuration (a per-second one refuses its state,
    naming the field), and absent from a per-second one's, so states saved before the option existed still load."""
    per = pc.PAFO(**pc.oscillator.PER_PERIOD_OSCILLATOR)
    assert per.config()["per_period"] is True and "per_period" not in pc.PAFO().config()
    assert type(per)(**per.config()).config() == per.config()
    skill = pc.PCMP(per, pc.PDMP(2, 8), pc.PTP(2, 8, 3))
    pc.PCMP(pc.PAFO(**pc.oscillator.PER_PERIOD_OSCILLATOR), pc.PDMP(2, 8), pc.PTP(2, 8, 3)).load_state_dict(skill.state_dict())
    with pytest.raises(ValueError, match="per_period"):
        pc.PCMP(pc.PAFO(**{**pc.oscillator.PER_PERIOD_OSCILLATOR, "per_period": False}), pc.PDMP(2, 8),
                pc.PTP(2, 8, 3)).load_state_dict(skill.state_dict())
    # the frequency-locked loop's settings the same way
    assert per.config()["fll_gain"] == 0.5 and "fll_gain" not in pc.PAFO().config()
    with pytest.raises(ValueError, match="fll_gain"):
        pc.PCMP(pc.PAFO(**{**pc.oscillator.PER_PERIOD_OSCILLATOR, "fll_gain": 0.0}), pc.PDMP(2, 8),
                pc.PTP(2, 8, 3)).load_state_dict(skill.state_dict())
