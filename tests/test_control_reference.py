"""The compliant controller (eqs 19-20) against the formula written out per joint."""

import pytest
import torch

import pcmp_torch as pc


def test_feedback_equals_eq_20_per_joint():
    """tau_b = Kp e + Kd e_dot + Ki e_ddot with per-joint gains, the acceleration term included."""
    g = torch.Generator().manual_seed(20)
    kp, kd, ki = torch.tensor([50.0, 20.0, 5.0]), torch.tensor([2.0, 1.0, 0.5]), torch.tensor([0.1, 0.0, 0.3])
    ctrl = pc.CompliantController(kp, kd, ki)
    p_d, pd_d, pdd_d, p, pd, pdd = (torch.randn(4, 3, generator=g) for _ in range(6))
    tau = ctrl(p_d, pd_d, pdd_d, p, pd, pdd)
    for b in range(4):
        for j in range(3):
            ref = kp[j] * (p_d[b, j] - p[b, j]) + kd[j] * (pd_d[b, j] - pd[b, j]) + ki[j] * (pdd_d[b, j] - pdd[b, j])
            assert float(tau[b, j]) == pytest.approx(float(ref), rel=1e-14, abs=1e-14)
    # without the measured acceleration: refused when ki != 0, the pure PD law when ki == 0
    with pytest.raises(ValueError, match="pdd"):
        ctrl(p_d, pd_d, pdd_d, p, pd)
    pd_only = pc.CompliantController(kp, kd)
    torch.testing.assert_close(pd_only(p_d, pd_d, pdd_d, p, pd), kp * (p_d - p) + kd * (pd_d - pd), rtol=0, atol=1e-14)
    torch.testing.assert_close(pd_only(p_d, pd_d, pdd_d, p, pd, pdd), kp * (p_d - p) + kd * (pd_d - pd), rtol=0, atol=1e-14)


def test_a_changed_ki_is_seen_without_the_acceleration():
    """The refusal without ``pdd`` follows ki however it changes: in place, by load_state_dict, replaced, and for a
    controller built in inference mode."""
    args = [torch.ones(2)] * 5
    ctrl = pc.CompliantController(10.0, 1.0)
    ctrl(*args)
    ctrl.ki.fill_(0.5)
    with pytest.raises(ValueError, match="pdd"):
        ctrl(*args)
    ctrl.load_state_dict({**ctrl.state_dict(), "ki": torch.tensor(0.0)})
    ctrl(*args)
    ctrl.ki = torch.tensor(2.0)
    with pytest.raises(ValueError, match="pdd"):
        ctrl(*args)
    with torch.inference_mode():
        built = pc.CompliantController(10.0, 1.0, 3.0)
        with pytest.raises(ValueError, match="pdd"):
            built(*args)


def test_scalar_gains_and_refusals():
    ctrl = pc.CompliantController(10.0, 1.0)
    assert float(ctrl(torch.ones(2), torch.zeros(2), torch.zeros(2), torch.zeros(2), torch.ones(2))[0]) == 9.0
    assert float(pc.CompliantController(0.0, 0.0)(torch.ones(1), torch.ones(1), torch.ones(1), torch.zeros(1),
                                                   torch.zeros(1))[0]) == 0.0
    for bad in ({"kp": -1.0, "kd": 1.0}, {"kp": 1.0, "kd": -0.1}, {"kp": 1.0, "kd": 1.0, "ki": -1.0},
                {"kp": torch.ones(2, 2), "kd": 1.0}):
        with pytest.raises(ValueError, match=next(iter(k for k, v in bad.items() if not isinstance(v, float) or v < 0))):
            pc.CompliantController(**bad)
