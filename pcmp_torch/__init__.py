"""pcmp_torch: Periodic Compliant Movement Primitives (P-CMPs) as differentiable PyTorch modules.

Paper: "Phase-Synchronized Learning of Periodic Compliant Movement Primitives (P-CMPs)".
"""

from . import kernels, learn
from .control import CompliantController
from .dmp import PDMP, DMPState, DMPTrace
from .oscillator import AFO, PAFO, AdaptiveOscillator, OscillatorState, OscillatorTrace
from .primitive import PCMP, PCMPOutput, PCMPState
from .torque import PTP

__version__ = "0.1.0"

__all__ = [
    "AFO",
    "PAFO",
    "PCMP",
    "PDMP",
    "PTP",
    "AdaptiveOscillator",
    "CompliantController",
    "DMPState",
    "DMPTrace",
    "OscillatorState",
    "OscillatorTrace",
    "PCMPOutput",
    "PCMPState",
    "kernels",
    "learn",
]
