"""The fused step (pcmp_torch.fast) on every output and on its state.

With ``drive="omega"`` the whole step is checked against a hand-written float64 reference of eqs 8-11,
16-21 (NumPy, kernel by kernel; no library code): the phase integrates ``phi_dot = Omega``, the
P-DMP takes one semi-implicit Euler step, ``tau_b = Kp (p_d - q) + Kd (pd_d - qd)``, ``tau_f`` is the
double sum of eq 16 and FEL adds eq 21 (weighted rule, averaged over the batch, gated, masked).
With ``drive="input"`` every output is compared with the reference modules."""

import math

import numpy as np
import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.fast import FusedStep
from pcmp_torch.learn import FEL

N = 3
DT = 1e-3
ALPHA, BETA = 8.0, 2.0


def _basis(phi, n, h):
    psi = np.array([math.exp(h * (math.cos(phi - 2 * math.pi * i / n) - 1.0)) for i in range(n)])
    return psi / psi.sum()


def _freq(om, lo, hi, k, h):
    g = np.array([math.exp(-h * (om - (lo + (hi - lo) * j / (k - 1))) ** 2) for j in range(k)])
    return g / g.sum()


def _system(n_dmp, seed=0, gate=None, oscillator=None):
    torch.manual_seed(seed)
    skill = pc.PCMP(pc.PAFO(**(oscillator or {})), pc.PDMP(N, n_dmp), pc.PTP(N, 25, 6, freq_basis="gaussian"))
    with torch.no_grad():
        skill.dmp.weight.normal_()
        skill.dmp.goal.normal_()
        skill.ptp.weight.normal_()
    ctrl = pc.CompliantController(torch.tensor([20.0, 35.0, 50.0]), torch.tensor([1.0, 2.0, 3.0]))
    return skill, ctrl, FEL(skill.ptp, rate=10.0, gate=gate)


def _reference_step(ref, phase, om, y, z, v, q, qd, learning, active, gate):
    """One control period of the omega-driven P-CMP, controller and FEL, per batch row; returns the new
    state, the new P-TP weights, whether FEL learned and the outputs (tau_u, tau_b, tau_f, p_d)."""
    w, g, hw = ref["w"], ref["goal"], ref["dmp_width"]
    lo, hi = ref["freq_range"]
    outs, incs = [], []
    for r in range(len(phase)):
        phase[r] = (phase[r] + DT * om[r]) % (2 * math.pi)
        x = _basis(phase[r], w.shape[1], hw)
        f = w @ x
        zd = om[r] * (ALPHA * (BETA * (g - y[r]) - z[r]) + f)
        z[r] = z[r] + DT * zd
        y[r] = y[r] + DT * om[r] * z[r]
        tau_b = ref["kp"] * (y[r] - q[r]) + ref["kd"] * (om[r] * z[r] - qd[r])
        act = np.outer(_basis(phase[r], 25, ref["ptp_width"]), _freq(om[r], lo, hi, 6, ref["freq_width"]))
        tau_f = np.array([(v[d] * act).sum() for d in range(N)])
        outs.append(np.concatenate([tau_b + tau_f, tau_b, tau_f, y[r]]))
        incs.append((tau_b, act))
    admitted = gate is None or max(np.abs(tb).max() for tb, _ in incs) <= gate
    if learning and admitted:
        for tb, act in incs:
            for d in range(N):
                v[d] += DT * 10.0 * tb[d] * active[d] * act / len(phase)
    return learning and admitted, np.array(outs)


@pytest.mark.parametrize("n_dmp", [25, 20])  # shared phase basis (N = M) or not
@pytest.mark.parametrize("batch", [(), (3,)])
def test_fused_omega_drive_equals_hand_written_reference(n_dmp, batch):
    """150 periods with changing frequency commands, measurements, learning pauses and masks: every
    output, the state and the weights to 3e-14 (measured: all within 1e-14, some above 4e-15); FEL
    counters exactly."""
    gate = 10.0 if batch == () else 14.0  # near the median of max |tau_b|: both sides of the gate
    skill, ctrl, fel = _system(n_dmp, gate=gate)
    fs = FusedStep(skill, ctrl, DT, fel, drive="omega")
    s0 = skill.initial_state(batch, phase=0.3, omega=5.0, coef=0.1)
    fs.reset(s0)
    rows = int(np.prod(batch))
    ref = {"w": skill.dmp.weight.detach().numpy().copy(), "goal": skill.dmp.goal.detach().numpy().copy(),
           "dmp_width": skill.dmp.width, "ptp_width": skill.ptp.phase_width, "freq_width": skill.ptp.freq_width,
           "freq_range": skill.ptp.freq_range, "kp": ctrl.kp.numpy(), "kd": ctrl.kd.numpy()}
    phase, om = np.full(rows, 0.3), np.full(rows, 5.0)
    y = s0.dmp.y.reshape(rows, N).numpy().copy()
    z = np.zeros((rows, N))
    v = skill.ptp.weight.detach().numpy().copy()
    g = torch.Generator().manual_seed(5)
    learned = gated = 0
    for k in range(150):
        u = 3.0 + 6.0 * torch.rand(batch, generator=g)
        q = y.reshape(*batch, N) + 0.2 * torch.randn(*batch, N, generator=g).numpy()
        qd = torch.randn(*batch, N, generator=g)
        active = torch.tensor([True, k % 3 != 0, k % 2 == 0])
        learning = k % 5 != 4
        out = fs(u, torch.from_numpy(q), qd, learning, active)
        om = u.reshape(rows).numpy().astype(float).copy()
        ok, ref_out = _reference_step(ref, phase, om, y, z, v, q.reshape(rows, N), qd.reshape(rows, N).numpy(), learning,
                                      active.numpy(), gate)
        learned += ok
        gated += learning and not ok
        got = torch.cat([out.tau_u, out.tau_b, out.tau_f, out.p_d], -1).reshape(rows, 4 * N).numpy()
        np.testing.assert_allclose(got, ref_out, rtol=0, atol=3e-14)
    st = fs.state
    np.testing.assert_allclose(st.osc.phase.reshape(rows).numpy(), phase, rtol=0, atol=3e-14)
    np.testing.assert_allclose(st.osc.omega.reshape(rows).numpy(), om, rtol=0, atol=0)
    np.testing.assert_allclose(st.dmp.y.reshape(rows, N).numpy(), y, rtol=0, atol=3e-14)
    np.testing.assert_allclose(st.dmp.z.reshape(rows, N).numpy(), z, rtol=0, atol=3e-14)
    # the commanded frequency leaves the Fourier coefficients and the input scale alone
    assert torch.equal(st.osc.a, s0.osc.a) and torch.equal(st.osc.b, s0.osc.b) and torch.equal(st.osc.scale, s0.osc.scale)
    np.testing.assert_allclose(skill.ptp.weight.detach().numpy(), v, rtol=0, atol=3e-14)
    assert int(fel.updates) == learned and int(fel.gated) == gated
    print(f"batch {batch}: learned {learned}, gated {gated}")
    assert learned > 30 and gated > 30  # of 120 learning steps


@pytest.mark.parametrize("oscillator", [None, pc.oscillator.PER_PERIOD_OSCILLATOR], ids=["default", "per_period"])
@pytest.mark.parametrize("batch", [(), (2,)])
def test_fused_input_drive_equals_modules_on_every_output(batch, oscillator):
    """The input-driven step against PCMP.step + CompliantController + FEL.step: tau_u, tau_b, tau_f,
    p_d at every step, then the oscillator and P-DMP state, the weights and both FEL counters; with the
    default oscillator and with the rates per period."""
    gate = 77.0 if batch == () else 87.0  # near the median of max |tau_b|: both sides of the gate
    ref, fast = _system(25, gate=gate, oscillator=oscillator), _system(25, gate=gate, oscillator=oscillator)
    s = ref[0].initial_state(batch, phase=0.3, omega=5.0, coef=0.1)
    fs = FusedStep(fast[0], fast[1], DT, fast[2], drive="input")
    fs.reset(fast[0].initial_state(batch, phase=0.3, omega=5.0, coef=0.1))
    g = torch.Generator().manual_seed(9)
    for k in range(150):
        u = torch.full(batch, math.cos(0.01 * k)) + 0.05 * torch.randn(batch, generator=g)
        q, qd = 0.3 * torch.randn(*batch, N, generator=g), torch.randn(*batch, N, generator=g)
        active = torch.tensor([k % 2 == 0, True, k % 3 != 0])
        learning = k % 4 != 1
        s, h = ref[0].step(s, u, DT)
        tau_b = ref[1](h.p, h.pd, h.pdd, q, qd)
        out = fs(u, q, qd, learning, active)
        torch.testing.assert_close(out.tau_b, tau_b, rtol=0, atol=1e-12)
        torch.testing.assert_close(out.tau_f, h.tau_f.detach(), rtol=0, atol=1e-12)
        torch.testing.assert_close(out.tau_u, tau_b + h.tau_f.detach(), rtol=0, atol=1e-12)
        torch.testing.assert_close(out.p_d, h.p, rtol=0, atol=1e-12)
        if learning:
            ref[2].step(h.phase, h.omega, tau_b, DT, basis=h.factors, active=active)
    st = fs.state
    for a, b in zip(list(s.osc) + list(s.dmp), list(st.osc) + list(st.dmp), strict=True):
        torch.testing.assert_close(b, a, rtol=0, atol=1e-12)
    torch.testing.assert_close(fast[0].ptp.weight, ref[0].ptp.weight, rtol=0, atol=1e-12)
    assert int(fast[2].updates) == int(ref[2].updates) > 30
    assert int(fast[2].gated) == int(ref[2].gated) > 30  # of 112 learning steps


def test_fused_default_mask_and_learning_flag():
    """Called without ``active`` every joint learns (as FEL.step without a mask); ``learning=False``
    leaves the weights and counters alone."""
    ref, fast = _system(25), _system(25)
    s = ref[0].initial_state((), phase=0.3, omega=5.0)
    fs = FusedStep(fast[0], fast[1], DT, fast[2], drive="omega")
    fs.reset(fast[0].initial_state((), phase=0.3, omega=5.0))
    q, qd = 0.1 * torch.ones(N), torch.zeros(N)
    for _ in range(5):
        s, h = ref[0].step(s, None, DT, omega=5.0)
        ref[2].step(h.phase, h.omega, ref[1](h.p, h.pd, h.pdd, q, qd), DT)
        fs(5.0, q, qd)
    torch.testing.assert_close(fast[0].ptp.weight, ref[0].ptp.weight, rtol=0, atol=3e-14)
    assert int(fast[2].updates) == 5
    w = fast[0].ptp.weight.detach().clone()
    fs(5.0, q, qd, learning=False)
    assert torch.equal(fast[0].ptp.weight.detach(), w) and int(fast[2].updates) == 5
