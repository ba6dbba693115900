"""Test signals shared by several test modules."""

import math

import torch

OMEGA = 2 * math.pi  # 1 Hz


def demo_3dof(phi: torch.Tensor, omega: float = OMEGA):
    """A multi-harmonic 3-DOF periodic demonstration: (y, yd, ydd) at phase ``phi`` ``[T]``."""
    y = torch.stack(
        [
            0.5 * torch.sin(phi) + 0.1 * torch.cos(2 * phi) + 0.2,
            0.3 * torch.cos(phi) - 0.05 * torch.sin(3 * phi),
            0.8 * torch.sin(phi + 0.5) + 0.2 * torch.sin(2 * phi) - 0.3,
        ],
        -1,
    )
    yd = omega * torch.stack(
        [
            0.5 * torch.cos(phi) - 0.2 * torch.sin(2 * phi),
            -0.3 * torch.sin(phi) - 0.15 * torch.cos(3 * phi),
            0.8 * torch.cos(phi + 0.5) + 0.4 * torch.cos(2 * phi),
        ],
        -1,
    )
    ydd = omega**2 * torch.stack(
        [
            -0.5 * torch.sin(phi) - 0.4 * torch.cos(2 * phi),
            -0.3 * torch.cos(phi) + 0.45 * torch.sin(3 * phi),
            -0.8 * torch.sin(phi + 0.5) - 0.8 * torch.sin(2 * phi),
        ],
        -1,
    )
    return y, yd, ydd


def amplitude(y: torch.Tensor) -> torch.Tensor:
    """Half the peak-to-peak range per DOF of a ``[T, n_dof]`` signal."""
    return (y.max(0).values - y.min(0).values) / 2
