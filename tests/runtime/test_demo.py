"""The demonstrated motion at a phase: nearest sample, scaled by the frequency, from a task."""

import math

import pytest
import torch

from pcmp_torch.runtime import Demonstration
from pcmp_torch.tasks import swing_task


def test_demonstration_at_phase_and_frequency():
    task = swing_task(samples=200)
    demo = Demonstration.from_task(task)
    d1, d2 = task.derivatives()
    assert demo.index(0.0) == 0 and demo.index(2 * math.pi) == 0 and demo.index(-2 * math.pi / 200) == 199
    assert demo.index(2 * math.pi * 10.4 / 200) == 10 and demo.index(2 * math.pi * 10.6 / 200) == 11
    q, qd, qdd = demo.at(2 * math.pi * 50 / 200, 3.0)
    assert torch.equal(q, task.path[50]) and torch.equal(qd, 3.0 * d1[50]) and torch.equal(qdd, 9.0 * d2[50])


def test_spectral_derivatives_of_a_sine():
    phi = torch.arange(64, dtype=torch.float64) * (2 * math.pi / 64)
    path = torch.sin(phi)[:, None]
    demo = Demonstration(path, torch.cos(phi)[:, None], -torch.sin(phi)[:, None])
    q, qd, qdd = demo.at(1.0, 2.0)
    i = demo.index(1.0)
    assert float(qd) == pytest.approx(2.0 * math.cos(float(phi[i]))) and float(qdd) == pytest.approx(-4.0 * float(q))


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match="^path"):
        Demonstration(torch.zeros(5), torch.zeros(5), torch.zeros(5))
    with pytest.raises(ValueError, match="^d2"):
        Demonstration(torch.zeros(5, 2), torch.zeros(5, 2), torch.zeros(4, 2))
