"""Bad input raises ValueError/TypeError naming the argument; nothing returns NaN silently."""

import math

import pytest
import torch

import pcmp_torch as pc


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: pc.PAFO(order=1), "order"),
        (lambda: pc.PAFO(kappa=0.0), "kappa"),
        (lambda: pc.AFO(eta=-1.0), "eta"),
        (lambda: pc.PDMP(0), "n_dof"),
        (lambda: pc.PDMP(3, n_kernels=0), "n_kernels"),
        (lambda: pc.PDMP(3, alpha_z=float("nan")), "alpha_z"),
        (lambda: pc.PDMP(3, width=-1.0), "width"),
        (lambda: pc.PTP(3, n_phase=0), "n_phase"),
        (lambda: pc.PTP(3, n_freq=0), "n_freq"),
        (lambda: pc.PTP(3, freq_range=(4.0, 1.0)), "freq_range"),
        (lambda: pc.CompliantController(kp=-1.0, kd=1.0), "kp"),
        (lambda: pc.learn.RLS(pc.PDMP(2), forgetting=1.5), "forgetting"),
        (lambda: pc.learn.RLS(pc.PDMP(2), mode="other"), "mode"),
        (lambda: pc.learn.FEL(pc.PTP(2), rate=0.0), "rate"),
        (lambda: pc.learn.FEL(pc.PTP(2), rule="x"), "rule"),
    ],
)
def test_bad_constructor_arguments(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_type_errors():
    with pytest.raises(TypeError, match="n_dof"):
        pc.PDMP(2.5)
    with pytest.raises(TypeError, match="dmp"):
        pc.learn.RLS(pc.PTP(2))
    with pytest.raises(TypeError, match="q"):
        pc.PAFO().step(pc.PAFO().initial_state(), "a", 1e-3)


def test_bad_step_inputs():
    osc = pc.PAFO()
    s = osc.initial_state((3,))
    with pytest.raises(ValueError, match="dt"):
        osc.step(s, torch.zeros(3), 0.0)
    with pytest.raises(ValueError, match="dt"):
        osc.step(s, torch.zeros(3), -1e-3)
    with pytest.raises(ValueError, match="q"):
        osc.step(s, torch.zeros(4), 1e-3)
    with pytest.raises(ValueError, match="q"):
        osc.step(s, torch.tensor([0.0, float("nan"), 0.0]), 1e-3)
    dmp = pc.PDMP(2)
    with pytest.raises(ValueError, match="phase"):
        dmp.forcing(torch.tensor(float("inf")))
    with pytest.raises(ValueError, match="y"):
        dmp.fit(torch.zeros(5), 1.0, torch.zeros(5, 3), torch.zeros(5, 2), torch.zeros(5, 2))
    with pytest.raises(ValueError, match="omega"):
        dmp.fit(torch.zeros(5), 0.0, torch.zeros(5, 2), torch.zeros(5, 2), torch.zeros(5, 2))
    with pytest.raises(ValueError, match="state.y"):
        dmp.step(pc.DMPState(torch.zeros(3), torch.zeros(3)), 0.0, 1.0, 1e-3)
    ptp = pc.PTP(2)
    with pytest.raises(ValueError, match="omega"):
        ptp(0.0, float("nan"))
    fel = pc.learn.FEL(ptp)
    with pytest.raises(ValueError, match="tau_b"):
        fel.step(0.0, 1.0, torch.zeros(3), 1e-3)
    with pytest.raises(ValueError, match="tau_b"):
        fel.step(0.0, 1.0, torch.tensor([float("nan"), 0.0]), 1e-3)
    rls = pc.learn.RLS(pc.PDMP(2))
    with pytest.raises(ValueError, match="y_d"):
        rls.step(0.0, 1.0, torch.zeros(3), torch.zeros(2), torch.zeros(2))


def test_extreme_frequency_is_finite():
    ptp = pc.PTP(2, freq_range=(0.0, math.pi))
    assert torch.isfinite(ptp(1.0, 1e4)).all()


def test_finite_check_accepts_finite_values_whose_sum_overflows_and_names_a_nan():
    """The finite check sums first: a sum that overflows (finite values) is settled element-wise, not refused."""
    from pcmp_torch._checks import check_finite

    big = torch.tensor([1e308, 1e308, -1e308, 1e308], dtype=torch.float64)
    check_finite("x", big)  # sum = inf, every element finite
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(ValueError, match="x: contains NaN or infinite values"):
            check_finite("x", torch.tensor([1.0, bad, 2.0]))
    with pytest.raises(ValueError, match="q: contains NaN"):
        pc.PAFO().step(pc.PAFO().initial_state(), float("nan"), 1e-3)
