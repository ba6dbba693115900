"""Property tests over the public constructors and steps: valid random shapes, dtypes and parameters give
finite outputs of the documented shape; invalid values raise ValueError/TypeError naming the argument."""

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import pcmp_torch as pc

shapes = st.lists(st.integers(1, 4), min_size=0, max_size=2).map(tuple)
dtypes = st.sampled_from([torch.float32, torch.float64])
finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
SETTINGS = settings(max_examples=40, deadline=None)


@SETTINGS
@given(cls=st.sampled_from([pc.PAFO, pc.AFO]), order=st.integers(2, 6), kappa=st.floats(0.1, 100), eta=st.floats(0.01, 20),
       shape=shapes, dtype=dtypes, q=finite, dt=st.floats(1e-4, 1e-2), omega=st.floats(-20, 20),
       per_period=st.booleans(), fll_gain=st.sampled_from([0.0, 0.5, 5.0]))
def test_oscillator_step_finite_and_shaped(cls, order, kappa, eta, shape, dtype, q, dt, omega, per_period, fll_gain):
    """Any settings (the rates per period and the frequency-locked loop included), any finite input: finite, wrapped,
    shaped states."""
    osc = cls(order, kappa, eta, per_period=per_period, fll_gain=fll_gain).to(dtype)
    s = osc.initial_state(shape, phase=1.0, omega=omega, coef=0.3)
    for _ in range(3):
        s = osc.step(s, torch.full(shape, q, dtype=dtype), dt)
    assert s.phase.shape == shape and s.a.shape == (*shape, order + 1) and s.b.shape == (*shape, osc.n_sine)
    assert s.phase.dtype == dtype
    assert bool(((s.phase >= 0) & (s.phase < 2 * math.pi)).all())
    assert all(bool(torch.isfinite(t).all()) for t in s if t is not None)
    assert (s.fll is None) == (fll_gain == 0.0)


@SETTINGS
@given(n_dof=st.integers(1, 5), n_kernels=st.integers(1, 30), shape=shapes, dtype=dtypes,
       phase=finite, omega=st.floats(0.1, 30), dt=st.floats(1e-4, 1e-2))
def test_dmp_step_finite_and_shaped(n_dof, n_kernels, shape, dtype, phase, omega, dt):
    dmp = pc.PDMP(n_dof, n_kernels).to(dtype)
    st_ = dmp.initial_state(torch.zeros(*shape, n_dof, dtype=dtype))
    ph = torch.full(shape, phase, dtype=dtype)
    om = torch.full(shape, omega, dtype=dtype)
    new = dmp.step(st_, ph, om, dt)
    assert new.y.shape == (*shape, n_dof) and new.y.dtype == dtype
    assert dmp.forcing(ph).shape == (*shape, n_dof)
    assert bool(torch.isfinite(new.y).all() and torch.isfinite(new.z).all())


@SETTINGS
@given(n_dof=st.integers(1, 4), m=st.integers(1, 30), k=st.integers(1, 8), lo=st.floats(-10, 10), width=st.floats(0.1, 20),
       shape=shapes, dtype=dtypes, phase=finite, omega=st.floats(-1e4, 1e4),
       phase_width=st.one_of(st.none(), st.floats(0.1, 200.0), st.floats(5e3, 1e6)))  # wide and narrow kernels
@pytest.mark.parametrize("structure", ["poly", "gaussian"])
def test_ptp_finite_at_any_frequency(structure, n_dof, m, k, lo, width, shape, dtype, phase, omega, phase_width):
    ptp = pc.PTP(n_dof, m, k, (lo, lo + width), phase_width=phase_width, freq_basis=structure).to(dtype)
    with torch.no_grad():
        ptp.weight.normal_()
    ph = torch.full(shape, phase, dtype=dtype)
    om = torch.full(shape, omega, dtype=dtype)
    b = ptp.basis(ph, om)
    assert b.shape == (*shape, m, k) and bool(torch.isfinite(b).all())
    tau = ptp(ph, om)
    assert tau.shape == (*shape, n_dof) and bool(torch.isfinite(tau).all())


@SETTINGS
@given(shape=shapes, q=finite, dt=st.floats(1e-4, 1e-2))
def test_pcmp_and_learners_finite(shape, q, dt):
    cmp = pc.PCMP(pc.PAFO(), pc.PDMP(2, 8), pc.PTP(2, 8, 3))
    s = cmp.initial_state(shape, coef=0.5)
    fel = pc.learn.FEL(cmp.ptp)
    rls = pc.learn.RLS(cmp.dmp, mode="global")
    for _ in range(3):
        s, h = cmp.step(s, torch.full(shape, q), dt)
        fel.step(h.phase, h.omega, torch.ones(*shape, 2), dt, basis=h.factors)
    rls.step(h.phase.reshape(-1)[0], h.omega.reshape(-1)[0], torch.zeros(2), torch.zeros(2), torch.zeros(2))
    for t in (h.p, h.pd, h.pdd, h.tau_f, cmp.ptp.weight, cmp.dmp.weight, rls.P):
        assert bool(torch.isfinite(t).all())
    assert h.p.shape == (*shape, 2)


bad_floats = st.one_of(st.just(float("nan")), st.just(float("inf")), st.floats(-1e3, 0.0))


@SETTINGS
@given(value=bad_floats, which=st.sampled_from(["kappa", "eta"]))
def test_bad_oscillator_parameters(value, which):
    with pytest.raises(ValueError, match=which):
        pc.PAFO(**{which: value})


@SETTINGS
@given(value=bad_floats, which=st.sampled_from(["alpha_z", "beta_z", "width"]))
def test_bad_dmp_parameters(value, which):
    with pytest.raises(ValueError, match=which):
        pc.PDMP(2, **{which: value})


@SETTINGS
@given(dt=bad_floats)
def test_bad_dt_everywhere(dt):
    osc = pc.PAFO()
    with pytest.raises(ValueError, match="dt"):
        osc.step(osc.initial_state(), 0.0, dt)
    dmp = pc.PDMP(1)
    with pytest.raises(ValueError, match="dt"):
        dmp.step(dmp.initial_state(), 0.0, 1.0, dt)
    with pytest.raises(ValueError, match="dt"):
        pc.learn.FEL(pc.PTP(1)).step(0.0, 1.0, torch.zeros(1), dt)


@SETTINGS
@given(n=st.integers(-5, 0), which=st.sampled_from(["n_dof", "n_phase", "n_freq"]))
def test_bad_counts(n, which):
    kwargs = {"n_dof": 2, "n_phase": 4, "n_freq": 2}
    kwargs[which] = n
    with pytest.raises(ValueError, match=which):
        pc.PTP(**kwargs)
