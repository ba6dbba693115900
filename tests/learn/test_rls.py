import copy
import math

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.kernels import wrap_phase

from ..helpers import OMEGA, amplitude, demo_3dof

DT = 1e-3


def _learn(mode: str, periods: int = 10, width: float | None = None):
    n = int(periods * 2 * math.pi / OMEGA / DT)
    ph = wrap_phase(OMEGA * torch.arange(n) * DT)
    y, yd, ydd = demo_3dof(ph)
    dmp = pc.PDMP(3, width=width)
    with torch.no_grad():
        dmp.goal.copy_(y.mean(0))
    rls = pc.learn.RLS(dmp, forgetting=0.995, mode=mode)
    for k in range(n):
        rls.step(ph[k], OMEGA, y[k], yd[k], ydd[k])
    tr = dmp.rollout(ph[1:], OMEGA, DT, dmp.initial_state(y[0]))
    m = int(2 / DT)
    rel = (tr.y[-m:] - y[1:][-m:]).pow(2).mean(0).sqrt() / amplitude(y)
    return dmp, rls, rel.detach()


def test_global_rls_reaches_fit_accuracy_within_10_periods():
    _, _, rel = _learn("global")
    print("global RLS relative RMS", rel.tolist())
    assert float(rel.max()) < 0.02


def test_local_rls_paper_rule_converges():
    """The paper's per-kernel rule (eqs 13-15) is biased for wide kernels (docs/design.md, section 'Local vs global RLS'): measured
    ~3% relative RMS here, vs ~0.6% for the global variant."""
    _, rls, rel = _learn("local")
    print("local RLS relative RMS", rel.tolist())
    assert float(rel.max()) < 0.05
    assert bool((rls.P <= rls.max_covariance).all())


def test_local_rls_narrow_kernels_less_accurate():
    """Why the default phase width is h = 2.5 N (docs/design.md, section 'P-DMP kernel widths'): with the
    per-kernel rule, h = N is measurably less accurate (measured: 7.5% vs 3.6% relative RMS, worst DOF)."""
    _, _, narrow = _learn("local", width=25.0)
    _, _, default = _learn("local")
    print("local RLS relative RMS, h = N:", narrow.tolist(), "h = 2.5 N:", default.tolist())
    assert float(narrow.max()) > 1.5 * float(default.max())


def test_printed_zero_start_never_moves():
    """Eq 13 with P_i(0) = 0 keeps P at 0 (why p0 must be > 0)."""
    with pytest.raises(ValueError, match="p0"):
        pc.learn.RLS(pc.PDMP(1), p0=0.0)


def test_batch_of_samples_equals_sequential():
    ph = wrap_phase(OMEGA * torch.arange(50) * DT)
    y, yd, ydd = demo_3dof(ph)
    a, b = pc.PDMP(3), pc.PDMP(3)
    ra, rb = pc.learn.RLS(a, mode="global"), pc.learn.RLS(b, mode="global")
    ra.step(ph, OMEGA, y, yd, ydd)
    for k in range(50):
        rb.step(ph[k], OMEGA, y[k], yd[k], ydd[k])
    assert torch.allclose(a.weight, b.weight, atol=1e-12)


@pytest.mark.parametrize("mode", ["local", "global"])
def test_state_dict_round_trip(mode):
    ph = wrap_phase(OMEGA * torch.arange(300) * DT)
    y, yd, ydd = demo_3dof(ph)
    dmp = pc.PDMP(3)
    rls = pc.learn.RLS(dmp, mode=mode)
    rls.step(ph[:150], OMEGA, y[:150], yd[:150], ydd[:150])
    saved_rls, saved_dmp = rls.state_dict(), copy.deepcopy(dmp.state_dict())
    rls.step(ph[150:], OMEGA, y[150:], yd[150:], ydd[150:])
    w_direct = dmp.weight.detach().clone()
    dmp2 = pc.PDMP(3)
    dmp2.load_state_dict(saved_dmp)
    rls2 = pc.learn.RLS(dmp2, mode=mode)
    rls2.load_state_dict(saved_rls)
    rls2.step(ph[150:], OMEGA, y[150:], yd[150:], ydd[150:])
    assert torch.equal(dmp2.weight.detach(), w_direct)
    with pytest.raises(ValueError, match="state_dict"):
        pc.learn.RLS(pc.PDMP(3), mode=mode, forgetting=0.9).load_state_dict(saved_rls)
