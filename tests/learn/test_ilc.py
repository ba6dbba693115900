"""ILC, the iterative-learning-control baseline: its zero-phase Q filter, its phase lead, convergence on a
repeated motion, and its argument checks."""

import math

import numpy as np
import pytest
import torch

import pcmp_torch as pc
from pcmp_torch.learn import ILC

from ..runtime.torch_plant import point_task, torch_plant


def _table(n=2, m=100):
    return pc.PTP(n, m, 1, (0.0, 4 * math.pi), freq_basis="poly").double()


def test_q_filter_is_zero_phase_and_passes_what_is_below_its_cutoff():
    """Harmonic 2 of a 1 s period (2 Hz) through the 8 Hz, order-2 Q: the same phase, gain 1 / (1 + (2/8)^4);
    harmonic 20 (20 Hz) attenuated by 1 / (1 + (20/8)^4)."""
    ilc = ILC(_table(1))
    phi = np.arange(100) * 2 * math.pi / 100
    for k, fc in ((2, 8.0), (20, 8.0)):
        x = np.sin(k * phi + 0.3)[:, None]
        y = ilc.q_filter(x, 1.0)
        np.testing.assert_allclose(y, x / (1 + (k / fc) ** 4), atol=1e-12)


def test_the_table_learns_the_feedback_torque_advanced_by_the_lead():
    """One update from ``tau_b = sin(phi)`` with a lead of a quarter period: the table at the kernel centres is
    ``gain * Q[sin(phi + pi / 2)]`` = ``cos`` (harmonic 1 of a 1 s period, Q's gain 1 / (1 + (1/8)^4))."""
    ptp = _table(1)
    ilc = ILC(ptp, gain=0.5, lead=0.25)
    phase = torch.linspace(0, 2 * math.pi, 2001)[:-1]
    ilc.update(phase, torch.sin(phase)[:, None], 1.0)
    c = ptp.phase_centres.numpy()
    np.testing.assert_allclose(ptp.weight.detach()[0, :, 0].numpy(), 0.5 * np.cos(c) / (1 + (1 / 8) ** 4), atol=1e-5)
    assert ilc.trials == 1


def test_ilc_learns_a_repeated_motion():
    """The two-joint point mass at 2 Hz, a fresh start each period, the table updated after each: SSE of
    period 12 below 1% of period 1 (no feed-forward)."""
    task = point_task()
    base = pc.presets.make_skill(task, 4 * math.pi)
    skill = pc.PCMP(base.oscillator, base.dmp, _table(task.n)).double()
    ilc = ILC(skill.ptp)
    sse = []
    for _ in range(12):
        runner = pc.runtime.Runner(task, skill, plant=torch_plant())
        sse.append(runner.execute(2.0, periods=1, learn=False, log_every=1)[0]["sse"])
        ilc.update(torch.tensor(runner.log.phase), torch.stack(runner.log.tau_b), 0.5)
    # measured: 120 -> 11.1 -> 2.02 -> ... -> 0.0405 (3.4e-4)
    assert sse[-1] < 0.01 * sse[0] and all(b < a for a, b in zip(sse[:6], sse[1:7], strict=True))


def test_ilc_checks_its_arguments():
    with pytest.raises(ValueError, match="^ptp: ILC learns a phase-indexed table"):
        ILC(pc.PTP(2, 25))
    with pytest.raises(TypeError, match="^ptp"):
        ILC(object())
    for kwargs, name in (({"gain": 0.0}, "gain"), ({"lead": -1.0}, "lead"), ({"cutoff_hz": 0.0}, "cutoff_hz"),
                         ({"order": 0}, "order")):
        with pytest.raises(ValueError, match=f"^{name}"):
            ILC(_table(), **kwargs)
    ilc = ILC(_table())
    with pytest.raises(ValueError, match="^tau_b"):
        ilc.update(torch.zeros(10), torch.zeros(10, 3), 1.0)
    with pytest.raises(ValueError, match="NaN"):
        ilc.update(torch.zeros(10), torch.full((10, 2), float("nan")), 1.0)
    with pytest.raises(ValueError, match="^period_s"):
        ilc.update(torch.zeros(10), torch.zeros(10, 2), 0.0)
