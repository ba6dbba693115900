"""MemoryFEL: gain per period, frequency memory (directional forgetting), on an open-loop target.

The feedback torque is replaced by the exact torque deficit ``tau_b = tau*(phi, Omega) - tau_f`` of a
target ``tau*`` that the poly P-TP can represent (perfect feedback), so what is tested is the learner.
"""

import math

import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.learn.memory_fel import direction_update

DT = 2e-3


@pytest.fixture(scope="module")
def truth():
    torch.manual_seed(3)
    ptp = pc.PTP(2, 12).double()
    with torch.no_grad():
        ptp.weight.normal_()
    return ptp


def _learn(learner, truth, freq_hz, periods):
    """Execute ``periods`` periods at ``freq_hz`` with tau_b = the exact deficit."""
    ptp = learner.ptp
    om = torch.tensor(2 * math.pi * freq_hz, dtype=torch.float64)
    n = round(periods / freq_hz / DT)
    for k in range(n):
        ph = torch.tensor((k * DT * float(om)) % (2 * math.pi), dtype=torch.float64)
        basis = ptp.factors(ph, om)
        with torch.no_grad():
            tau_b = truth(ph, om) - ptp.evaluate_factors(*basis)
        learner.step(ph, om, tau_b, DT, basis=basis)


def _error(ptp, truth, freq_hz):
    ph = torch.linspace(0, 2 * math.pi, 101, dtype=torch.float64)[:-1]
    om = torch.full_like(ph, 2 * math.pi * freq_hz)
    with torch.no_grad():
        return float((ptp(ph, om) - truth(ph, om)).norm() / truth(ph, om).norm())


def test_direction_update_properties():
    C = torch.eye(3, dtype=torch.float64)
    fa, fb = torch.tensor([1.0, 0.5, 0.25], dtype=torch.float64), torch.tensor([1.0, 1.0, 1.0], dtype=torch.float64)
    lam = torch.tensor(1 - 1e-3, dtype=torch.float64)
    for _ in range(5000):
        g, C = direction_update(C, fa, lam)
        assert torch.isclose(fa @ g, torch.tensor(1.0, dtype=torch.float64))  # the rate at the current frequency
    assert torch.isclose(fa @ C @ fa, 1 - lam, rtol=1e-2)  # settles at 1 - lambda along the executed direction (measured 1.0025e-3)
    ev = torch.linalg.eigvalsh(C)
    assert torch.allclose(ev[1:], torch.ones(2, dtype=torch.float64))  # other directions untouched (no wind-up)
    g, _ = direction_update(C, fb, lam)
    assert abs(float(fa @ g)) < 3e-3  # measured 2.0e-3: learning at fb leaves tau_f at fa nearly unchanged
    assert torch.isclose(fb @ g, torch.tensor(1.0, dtype=torch.float64))


def test_memory_keeps_learned_frequencies_and_fel_does_not(truth):
    schedule = ((0.5, 6), (0.75, 6), (1.0, 6))
    errors = {}
    for name in ("memory", "fel"):
        ptp = pc.PTP(2, 12).double()
        learner = pc.learn.MemoryFEL(ptp) if name == "memory" else pc.learn.FEL(ptp, rate=10.0)
        for f, n in schedule:
            _learn(learner, truth, f, n)
        errors[name] = {f: _error(ptp, truth, f) for f in (0.5, 0.65, 0.75, 1.0, 1.2)}
    # measured: memory 0.0029 / 0.0032 / 0.0040 / 0.0001 / 0.0071 at 0.5 / 0.65 / 0.75 / 1.0 / 1.2 Hz;
    # FEL 0.32 / 0.22 / 0.15 / 0.0003 / 0.10 (learning 1 Hz undid 0.5 Hz)
    assert max(errors["memory"].values()) < 0.015
    assert errors["fel"][0.5] > 0.2 and errors["fel"][0.5] > 10 * errors["memory"][0.5]


@pytest.mark.parametrize("structure", ["poly", "gaussian"])
def test_gain_is_per_period(truth, structure):
    """One period from zero weights removes the same fraction of the deficit at 0.5 and 1 Hz; eq 21's
    rate per second does not (with eq 18's normalised kernels)."""
    res = {}
    for name in ("memory", "fel"):
        for f in (0.5, 1.0):
            ptp = pc.PTP(2, 12, freq_basis=structure).double()
            _learn(pc.learn.MemoryFEL(ptp) if name == "memory" else pc.learn.FEL(ptp, rate=10.0), truth, f, 1)
            res[name, f] = _error(ptp, truth, f)
    # measured, residual after one period at 0.5 / 1 Hz: memory (gain 2) 0.263 / 0.284 (both structures: the
    # change at the current frequency does not depend on the structure); FEL 0.252 / 0.264 (poly: |f|^2
    # happens to grow like the frequency here), 0.425 / 0.728 (gaussian)
    assert abs(res["memory", 0.5] - res["memory", 1.0]) < 0.1 * res["memory", 1.0]
    if structure == "gaussian":
        assert res["fel", 1.0] > 1.5 * res["fel", 0.5]


def test_state_dict_gate_mask_and_errors(truth):
    ptp = pc.PTP(2, 12).double()
    learner = pc.learn.MemoryFEL(ptp, gain=0.5, memory=5.0, gate=3.0)
    om = torch.tensor(2 * math.pi, dtype=torch.float64)
    assert not learner.step(0.1, om, torch.tensor([4.0, 0.0], dtype=torch.float64), DT)  # gated
    assert int(learner.gated) == 1 and bool((ptp.weight == 0).all())
    assert learner.step(0.1, om, torch.tensor([1.0, 2.0], dtype=torch.float64), DT, active=torch.tensor([True, False]))
    assert bool((ptp.weight[1] == 0).all()) and bool((ptp.weight[0] != 0).any())
    sd = learner.state_dict()
    other = pc.learn.MemoryFEL(pc.PTP(2, 12).double(), gain=0.5, memory=5.0, gate=3.0)
    other.load_state_dict(sd)
    assert torch.equal(other.C, learner.C) and int(other.updates) == 1
    with pytest.raises(ValueError, match="configuration"):
        pc.learn.MemoryFEL(pc.PTP(2, 12).double()).load_state_dict(sd)
    with pytest.raises(ValueError, match="basis"):
        learner.step(0.1, om, torch.zeros(2, dtype=torch.float64), DT, basis=ptp.basis(0.1, om))
    with pytest.raises(ValueError, match="omega"):
        learner.step(0.1, 1e5, torch.zeros(2, dtype=torch.float64), DT)
    for kwargs, name in (({"gain": 0.0}, "gain"), ({"memory": -1.0}, "memory"), ({"gate": 0.0}, "gate")):
        with pytest.raises(ValueError, match=name):
            pc.learn.MemoryFEL(ptp, **kwargs)
    with pytest.raises(TypeError, match="ptp"):
        pc.learn.MemoryFEL(pc.PDMP(2))


@pytest.mark.parametrize("leak", [0.0, 0.5])
def test_batched_update_is_the_mean_of_single_updates(truth, leak):
    """A batch of samples moves the weights by the mean of the single-sample moves (same C and weights at the
    start for each; C then sees the samples in order), the leak's ``sigma tau_f`` term too."""
    ph = torch.tensor([0.3, 2.0, 4.0], dtype=torch.float64)
    om = torch.tensor([3.0, 5.0, 6.0], dtype=torch.float64)
    tau_b = torch.randn(3, 2, dtype=torch.float64)
    start = torch.randn(2, 12, 3, dtype=torch.float64)  # non-zero weights: tau_f != 0 for the leak

    def learner():
        ml = pc.learn.MemoryFEL(pc.PTP(2, 12).double(), leak=leak)
        with torch.no_grad():
            ml.ptp.weight.copy_(start)
        return ml

    batched = learner()
    batched.step(ph, om, tau_b, DT)
    moves = []
    C_seq = torch.eye(3, dtype=torch.float64)
    for i in range(3):
        single = learner()
        single.C = C_seq.clone()
        single.step(ph[i], om[i], tau_b[i], DT)
        moves.append(single.ptp.weight.detach() - start)
        C_seq = single.C
    assert torch.allclose(batched.ptp.weight - start, torch.stack(moves).mean(0), atol=1e-15)
    assert torch.allclose(batched.C, C_seq, atol=1e-15)


def test_forgetting_factor_and_its_bound():
    """``lam = 1 - |Omega| dt / (2 pi memory)`` (module docstring), and a step where it reaches 0 raises."""
    ml = pc.learn.MemoryFEL(pc.PTP(2, 12).double(), memory=4.0)
    om = torch.tensor([-2 * math.pi, 3.0], dtype=torch.float64)
    assert torch.allclose(ml.forgetting(om, 1e-3), torch.tensor([1 - 1e-3 / 4, 1 - 3e-3 / (8 * math.pi)],
                                                                 dtype=torch.float64), rtol=0, atol=1e-16)
    edge = torch.tensor(2 * math.pi * 4.0 / 0.5, dtype=torch.float64)  # |Omega| dt = 2 pi memory
    assert float(ml.forgetting(edge, 0.5)) == 0.0
    with pytest.raises(ValueError, match="omega"):
        ml.step(torch.tensor(0.0, dtype=torch.float64), edge, torch.zeros(2, dtype=torch.float64), 0.5)


def test_leak_bounds_learning_from_a_deficit_it_cannot_remove():
    """A constant tau_b that tau_f does not reduce (a torque direction a closed kinematic chain absorbs):
    the plain rule integrates it without bound; with leak sigma, tau_f settles at tau_b / sigma."""
    om = torch.tensor(2 * math.pi, dtype=torch.float64)
    tau_b = torch.tensor([0.5, -1.0], dtype=torch.float64)
    out = {}
    for leak in (0.0, 0.5):
        ptp = pc.PTP(2, 12).double()
        learner = pc.learn.MemoryFEL(ptp, leak=leak)
        for k in range(round(10 / DT)):  # 10 periods at 1 Hz
            learner.step((k * DT * float(om)) % (2 * math.pi), om, tau_b, DT)
        with torch.no_grad():
            out[leak] = ptp(torch.linspace(0, 6.2, 50, dtype=torch.float64), om)
    assert torch.allclose(out[0.5], (tau_b / 0.5).expand(50, 2), rtol=0.05)
    assert bool((out[0.0].abs() > 10 * tau_b.abs()).all())  # 2 per period for 10 periods: ~20 tau_b
    with pytest.raises(ValueError, match="leak"):
        pc.learn.MemoryFEL(pc.PTP(2, 12).double(), leak=-0.1)
