"""Kernels and normalised bases (eqs 10-11, 16-18) against a direct sum of von Mises and Gaussian
kernels written with ``math`` (one kernel at a time, float64), at wide and narrow widths: both
branches of the phase basis (plain ratio and softmax) are taken and agree where both are valid."""

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import pcmp_torch as pc
from pcmp_torch import kernels as K


def _normalised(logs: list[float]) -> list[float]:
    """exp(l_i) / sum exp(l), the largest log subtracted first (finite for any finite logs)."""
    top = max(logs)
    e = [math.exp(v - top) for v in logs]
    return [v / sum(e) for v in e]


def _phase_reference(phi: float, n: int, h: float) -> list[float]:
    return _normalised([h * (math.cos(phi - 2 * math.pi * i / n) - 1.0) for i in range(n)])


def _freq_reference(om: float, lo: float, hi: float, k: int, h: float) -> list[float]:
    cs = [lo + (hi - lo) * j / (k - 1) for j in range(k)] if k > 1 else [0.5 * (lo + hi)]
    return _normalised([-h * (om - c) ** 2 for c in cs])


def _direct(phi: float, n: int, h: float) -> list[float]:
    """The naive ratio psi_i / sum psi of eq 10 (valid while the kernels do not underflow)."""
    psi = [math.exp(h * (math.cos(phi - 2 * math.pi * i / n) - 1.0)) for i in range(n)]
    return [p / sum(psi) for p in psi]


def _plain_branch(h: float, n: int) -> bool:
    """Whether phase_basis takes the plain ratio (nearest-kernel log bound above -50, kernels.py)."""
    return h * (1.0 - math.cos(math.pi / n)) <= 50.0


# widths from wide (h = 0.1) to far narrower than the default 2.5 N; with N = 25 the softmax branch
# starts at h = 6341
WIDTHS = st.one_of(st.floats(0.1, 200.0), st.floats(6400.0, 1e6))


@settings(max_examples=60, deadline=None)
@given(n=st.integers(2, 40), h=WIDTHS, phi=st.floats(-20.0, 20.0), dtype=st.sampled_from([torch.float32, torch.float64]))
def test_phase_basis_equals_direct_sum(n, h, phi, dtype):
    """float64 at every width; float32 at the wide ones (narrow float32 kernels: the next test), against
    the reference at the phase as rounded to the dtype. A narrow kernel's slope grows with h and the
    phase's rounding with |phi|, hence the scale; measured worst difference over 3000 random draws
    1.0e-15 (float64) and 6.2e-7 (float32) times that scale."""
    if dtype == torch.float32 and h > 200.0:
        dtype = torch.float64
    x = torch.tensor(phi, dtype=dtype)
    ref = torch.tensor(_phase_reference(float(x), n, h), dtype=torch.float64)
    got = K.phase_basis(x, K.phase_centres(n, dtype), h)
    scale = max(1.0, h * (abs(phi) + 7.0) / 100.0)
    tol = (4e-15 if dtype == torch.float64 else 2e-6) * scale
    assert bool(torch.isfinite(got).all())
    torch.testing.assert_close(got.double(), ref, rtol=0, atol=tol)
    # the softmax form (a tensor width always takes it) gives the same basis
    soft = K.phase_basis(x, K.phase_centres(n, dtype), torch.tensor(h, dtype=dtype))
    torch.testing.assert_close(soft, got, rtol=0, atol=1e-13 if dtype == torch.float64 else 1e-6)


@pytest.mark.parametrize("h", [2.5, 62.5, 3000.0, 6000.0])
def test_plain_ratio_branch_equals_naive_ratio(h):
    """Wide widths take the plain ratio; it equals the naive ratio of eq 10 to rounding."""
    assert _plain_branch(h, 25)
    phi = torch.linspace(-7.0, 7.0, 57)
    got = K.phase_basis(phi, K.phase_centres(25), h)
    ref = torch.tensor([_direct(float(p), 25, h) for p in phi])
    torch.testing.assert_close(got, ref, rtol=0, atol=1e-13)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("h", [7000.0, 12400.0, 1e5])
def test_narrow_kernels_take_the_softmax_branch(h, dtype):
    """Between two centres a narrow kernel's activation is exp(-h (1 - cos(pi/N))): e^-55 to e^-788,
    below float32's (and at 1e5 float64's) range; the basis is still finite and 1/2, 1/2 there."""
    assert not _plain_branch(h, 25)
    c = K.phase_centres(25, dtype)
    mid = torch.tensor(math.pi / 25, dtype=dtype)  # midway between c_0 and c_1
    b = K.phase_basis(mid, c, h)
    assert bool(torch.isfinite(b).all())
    # float32: the midpoint's rounding moves the split, measured 2.8e-6, 5.0e-6, 4.1e-5 for the three h
    tol = 1e-12 if dtype == torch.float64 else 2e-4
    torch.testing.assert_close(b[:2].double(), torch.tensor([0.5, 0.5], dtype=torch.float64), rtol=0, atol=tol)
    torch.testing.assert_close(b.double(), torch.tensor(_phase_reference(float(mid), 25, h)), rtol=0, atol=tol)
    if h < 2e4:  # where float64 does not underflow, the naive ratio agrees (both branches valid)
        torch.testing.assert_close(b.double(), torch.tensor(_direct(float(mid), 25, h)), rtol=0, atol=tol)


@settings(max_examples=60, deadline=None)
@given(k=st.integers(1, 10), lo=st.floats(-5.0, 5.0), span=st.floats(0.5, 20.0), om=st.floats(-100.0, 100.0),
       hf=st.one_of(st.none(), st.floats(0.01, 1e3)))
def test_freq_basis_equals_direct_sum(k, lo, span, om, hf):
    """The normalised frequency factor of eq 16 against the reference, inside and far outside the range."""
    rng = (lo, lo + span)
    h = K.default_freq_width(rng, k) if hf is None else hf
    ptp = pc.PTP(1, 3, k, rng, freq_width=h, freq_basis="gaussian")
    _, f = ptp.factors(0.0, om)
    torch.testing.assert_close(f, torch.tensor(_freq_reference(om, *rng, k, h)), rtol=0, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(m=st.integers(1, 12), k=st.integers(1, 6), h=st.one_of(st.floats(0.5, 60.0), st.floats(2e4, 1e5)),
       phi=st.floats(-10.0, 10.0), om=st.floats(-30.0, 30.0))
def test_product_basis_and_torque_equal_direct_sum(m, k, h, phi, om):
    """The P-TP basis (eq 16) as a double sum over psi_i Psi_j, and tau_f = sum v_ij basis_ij."""
    ptp = pc.PTP(2, m, k, (0.0, 4 * math.pi), phase_width=h, freq_basis="gaussian")
    torch.manual_seed(m * 7 + k)
    with torch.no_grad():
        ptp.weight.normal_()
    p = _phase_reference(phi, m, h)
    f = _freq_reference(om, 0.0, 4 * math.pi, k, ptp.freq_width)
    ref = torch.tensor([[p[i] * f[j] for j in range(k)] for i in range(m)])
    torch.testing.assert_close(ptp.basis(phi, om), ref, rtol=0, atol=1e-12)
    v = ptp.weight.detach()
    tau = [sum(float(v[d, i, j]) * p[i] * f[j] for i in range(m) for j in range(k)) for d in range(2)]
    torch.testing.assert_close(ptp(phi, om).detach(), torch.tensor(tau), rtol=0, atol=1e-12)


def test_wrap_phase_equals_modulo():
    """wrap_phase against Python's float modulo, including -tiny, whose remainder rounds to 2 pi: the largest value below."""
    xs = [-1e-20, -2 * math.pi, 2 * math.pi, 7.0, -7.0, 1e6, -1e6, 3.0, 0.0]
    got = K.wrap_phase(torch.tensor(xs))
    ref = [x % (2 * math.pi) for x in xs]
    torch.testing.assert_close(got, torch.tensor(ref), rtol=0, atol=1e-9)
    assert bool(((got >= 0) & (got < 2 * math.pi)).all())


def test_centres_and_default_widths():
    """c_i = 2 pi i / N; frequency centres on the closed range (one kernel: its middle); h = 2.5 N;
    h^Omega = 4 ln 2 / d^2 (one kernel: d = max(range, 1))."""
    torch.testing.assert_close(K.phase_centres(4), torch.tensor([0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi]))
    torch.testing.assert_close(K.freq_centres((1.0, 3.0), 5), torch.tensor([1.0, 1.5, 2.0, 2.5, 3.0]))
    torch.testing.assert_close(K.freq_centres((1.0, 3.0), 1), torch.tensor([2.0]))
    assert K.freq_centres((1.0, 3.0), 2, torch.float32).dtype == torch.float32
    assert K.default_phase_width(10) == 25.0
    assert math.isclose(K.default_freq_width((1.0, 3.0), 5), 4 * math.log(2) / 0.25, rel_tol=1e-15)
    assert math.isclose(K.default_freq_width((1.0, 3.0), 2), math.log(2), rel_tol=1e-15)
    assert math.isclose(K.default_freq_width((1.0, 3.0), 1), math.log(2), rel_tol=1e-15)
    assert math.isclose(K.default_freq_width((0.0, 0.5), 1), 4 * math.log(2), rel_tol=1e-15)


def test_join_last_equals_cat_eager_and_under_vmap():
    """Eager, ``join_last`` is ``torch.cat``; traced (here under ``vmap``) it writes the parts block by block: the same."""
    g = torch.Generator().manual_seed(3)
    parts = [torch.randn(5, 2, k, generator=g, dtype=torch.float64) for k in (1, 3, 2)]
    ref = torch.cat(parts, -1)
    assert torch.equal(pc.kernels.join_last(parts), ref)
    out = torch.func.vmap(lambda a, b, c: pc.kernels.join_last([a, b, c]))(*parts)
    assert out.shape == (5, 2, 6) and torch.equal(out, ref)


@pytest.mark.parametrize("ref, x_max", [(2.0, 1.5), (5.0, 10.0)])
def test_poly_freq_features_are_the_powers_of_the_held_ratio(ref, x_max):
    omega = torch.tensor([-20.0, -3.0, 0.0, 1.0, 4.0, 30.0], dtype=torch.float64)
    x = (omega / ref).clamp(-x_max, x_max)
    expect = torch.stack([x**j for j in range(4)], -1)
    torch.testing.assert_close(pc.kernels.poly_freq_features(omega, ref, 4, x_max), expect, rtol=1e-15, atol=0)
