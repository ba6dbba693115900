"""The documented defaults of the public constructors (module docstrings, README), so that a changed
default is a visible decision, not a silent one."""

import math

import torch

import pcmp_torch as pc
from pcmp_torch.sim import MujocoPlant


def test_primitive_defaults():
    dmp = pc.PDMP(2)
    assert (dmp.n_kernels, dmp.alpha_z, dmp.beta_z, dmp.width) == (25, 8.0, 2.0, 62.5)
    assert dmp.weight.shape == (2, 25) and not dmp.weight.any() and not dmp.goal.any()
    ptp = pc.PTP(2)  # the "poly" frequency structure (1, x, x^2), x = Omega / (2 pi)
    assert (ptp.n_phase, ptp.n_freq, ptp.freq_range, ptp.phase_width) == (25, 3, (0.0, 4 * math.pi), 62.5)
    assert (ptp.freq_basis, ptp.freq_ref, ptp.freq_width) == ("poly", 2 * math.pi, None)
    assert ptp.weight.shape == (2, 25, 3) and not ptp.weight.any()
    ptp = pc.PTP(2, freq_basis="gaussian")  # eq 18
    assert (ptp.n_freq, ptp.freq_ref) == (6, None)
    assert math.isclose(ptp.freq_width, 4 * math.log(2) / (4 * math.pi / 5) ** 2, rel_tol=1e-15)


def test_oscillator_defaults():
    for cls, n_sine in ((pc.PAFO, 3), (pc.AFO, 4)):
        osc = cls()
        assert (osc.order, osc.kappa, osc.eta, osc.omega_min, osc.normalize, osc.input_scale, osc.scale_time) == (
            4, 6.0, 2.0, 0.4 * math.pi, True, 1.0, 5.0)
        assert (osc.subharmonic, osc.detect_time, osc.detect_ratio, osc.detect_min, osc.detect_odd, osc.per_period) == (
            True, 3.0, 0.25, 0.1, 0.1, False)
        assert osc.n_sine == n_sine
        s = osc.initial_state()
        assert (float(s.phase), float(s.omega), float(s.scale)) == (0.0, 2 * math.pi, 1.0)
        assert not s.a.any() and not s.b.any()


def test_memory_fel_defaults():
    learner = pc.learn.MemoryFEL(pc.PTP(1))
    assert (learner.gain, learner.memory, learner.resolution, learner.gate) == (2.0, 20.0, 0.0, None)
    assert torch.equal(learner.C, torch.eye(3))


def test_learner_and_plant_defaults():
    rls = pc.learn.RLS(pc.PDMP(1))
    assert (rls.forgetting, rls.mode, rls.p0, rls.max_covariance) == (0.995, "local", 1.0, 1e4)
    assert torch.equal(rls.P, torch.ones(1, 25))
    fel = pc.learn.FEL(pc.PTP(1))
    assert (fel.rate, fel.rule, fel.gate) == (10.0, "weighted", None)
    assert math.isclose(pc.learn.forgetting_from_time_constant(0.2, 1e-3), math.exp(-1e-3 / 0.2), rel_tol=1e-15)
    plant = MujocoPlant("lwr4")
    assert (plant.dt, plant.compensation, plant.warn_saturation) == (1e-3, "none", False)


def test_pcmp_default_state():
    skill = pc.PCMP(pc.PAFO(), pc.PDMP(2), pc.PTP(2))
    with torch.no_grad():
        skill.dmp.goal.copy_(torch.tensor([0.5, -0.5]))
    s = skill.initial_state((3,))
    assert torch.equal(s.dmp.y, torch.tensor([0.5, -0.5]).expand(3, 2)) and not s.dmp.z.any()
    assert torch.equal(s.osc.omega, torch.full((3,), 2 * math.pi))
