import math

import pytest
import torch

from pcmp_torch import kernels as K


def test_phase_basis_normalised_and_periodic():
    c = K.phase_centres(25)
    ph = torch.linspace(-10, 10, 101)
    b = K.phase_basis(ph, c, 62.5)
    assert b.shape == (101, 25)
    assert torch.allclose(b.sum(-1), torch.ones(101))
    assert torch.allclose(K.phase_basis(ph + 2 * math.pi, c, 62.5), b, atol=1e-12)
    # raw kernel is 1 at its centre
    assert torch.allclose(K.phase_kernels(c, c, 62.5).diagonal(), torch.ones(25))


def test_freq_basis_never_nan_far_outside_range():
    """Centres on [0, pi] (Panda experiment): the naive ratio is 0/0 above ~13.4 rad/s (docs/design.md,
    section 'Log-space bases')."""
    pc_ = K.phase_centres(25)
    fc = K.freq_centres((0.0, math.pi), 6)
    fw = K.default_freq_width((0.0, math.pi), 6)
    om = torch.tensor([0.0, 2 * math.pi, 13.5, 100.0, -50.0])
    b = K.phase_freq_basis(torch.zeros(5), om, pc_, 62.5, fc, fw)
    assert torch.isfinite(b).all()
    assert torch.allclose(b.sum((-1, -2)), torch.ones(5))
    naive = torch.exp(K.log_freq_kernels(om, fc, fw))
    assert float(naive[1].max()) < 1e-30


def test_default_freq_width_neighbours_cross_at_half():
    fc = K.freq_centres((0.0, 4 * math.pi), 6)
    w = K.default_freq_width((0.0, 4 * math.pi), 6)
    mid = 0.5 * (fc[0] + fc[1])
    assert math.isclose(float(torch.exp(K.log_freq_kernels(mid, fc[:1], w))), 0.5, rel_tol=1e-12)


def test_wrap_phase_range():
    x = torch.tensor([-1e-20, -2 * math.pi, 2 * math.pi, 7.0, -7.0, 1e6])
    r = K.wrap_phase(x)
    assert bool(((r >= 0) & (r < 2 * math.pi)).all())


@pytest.mark.parametrize("rng", [(1.0, 1.0), (2.0, 0.0), (0.0, float("nan"))])
def test_bad_freq_range(rng):
    with pytest.raises(ValueError, match="freq_range"):
        K.freq_centres(rng, 4)


def test_empty_kernel_count():
    with pytest.raises(ValueError, match="n_kernels"):
        K.phase_centres(0)
