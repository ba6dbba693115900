"""Test signals and checks shared by several test modules."""

import inspect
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


def fused_system(n: int = 7, n_dmp: int = 25, n_phase: int = 25, n_freq: int = 6, kp=None, kd=None,
                 rate: float = 10.0, gate: float | None = None, seed: int = 0):
    """A P-CMP with random weights and goal, a compliant controller (default gains rising from 20 to 60
    and 1 to 4 over the joints) and FEL on its P-TP: the system of the fused-step tests."""
    import pcmp_torch as pc
    from pcmp_torch.learn import FEL

    torch.manual_seed(seed)
    skill = pc.PCMP(pc.PAFO(), pc.PDMP(n, n_dmp), pc.PTP(n, n_phase, n_freq))
    with torch.no_grad():
        skill.dmp.weight.normal_()
        skill.dmp.goal.normal_()
        skill.ptp.weight.normal_()
    kp = torch.linspace(20.0, 60.0, n) if kp is None else torch.full((n,), float(kp))
    kd = torch.linspace(1.0, 4.0, n) if kd is None else torch.full((n,), float(kd))
    return skill, pc.CompliantController(kp, kd), FEL(skill.ptp, rate=rate, gate=gate)


def defaults(cls, names=None) -> dict:
    """``{parameter: default}`` of ``cls``'s constructor (every parameter with a default, or ``names``)."""
    params = inspect.signature(cls).parameters
    names = [p for p, v in params.items() if v.default is not inspect.Parameter.empty] if names is None else names
    return {p: params[p].default for p in names}
