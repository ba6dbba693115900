"""DifferentiableStep's refusals: a model with more state than the robot's (q, qd), bad inputs."""

import pytest
import torch

from pcmp_torch.sim import DifferentiableStep, MujocoPlant


def test_refuses_closed_chain_and_bad_inputs():
    with pytest.raises(ValueError, match="plant"):
        DifferentiableStep(MujocoPlant("panda_elbow"))
    step = DifferentiableStep(MujocoPlant("lwr4"))
    z = torch.zeros(7)
    q, qd = step(z, z, z)
    assert q.shape == qd.shape == (7,)
    for bad in (torch.zeros(6), torch.zeros(1, 7), [0.0] * 7):
        with pytest.raises(ValueError, match="tau"):
            step(z, z, bad)
    with pytest.raises(ValueError, match="qd"):
        step(z, torch.full((7,), float("nan")), z)
