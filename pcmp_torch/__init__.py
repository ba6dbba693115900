"""pcmp_torch: Periodic Compliant Movement Primitives (P-CMPs) as differentiable PyTorch modules.

Paper: "Phase-Synchronized Learning of Periodic Compliant Movement Primitives (P-CMPs)".

The package face is lazy (PEP 562): ``import pcmp_torch`` imports neither torch nor any submodule, and
each name of ``__all__`` (``from pcmp_torch import PCMP``, ``pcmp_torch.PCMP``, ``from pcmp_torch import *``)
imports its module on first use. Every submodule is an attribute as well, imported on first access
(``pcmp_torch.robots`` after ``import pcmp_torch``). So the command line (``python -m pcmp_torch``, which
imports this package first) prints its help and rejects bad arguments without loading torch, MuJoCo or
NumPy.
"""

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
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

_HOMES = {
    "AFO": "oscillator",
    "PAFO": "oscillator",
    "AdaptiveOscillator": "oscillator",
    "OscillatorState": "oscillator",
    "OscillatorTrace": "oscillator",
    "PDMP": "dmp",
    "DMPState": "dmp",
    "DMPTrace": "dmp",
    "PCMP": "primitive",
    "PCMPOutput": "primitive",
    "PCMPState": "primitive",
    "PTP": "torque",
    "CompliantController": "control",
}
"""The submodule that defines each exported class (the other names of ``__all__`` are submodules)."""


def __getattr__(name: str) -> object:
    """An exported class (from its submodule) or a submodule, imported on first access.

    Parameters
    ----------
    name : str
        The attribute looked up.

    Returns
    -------
    object
        The class or module; it is then a plain attribute of the package.

    Raises
    ------
    AttributeError
        When ``name`` is neither an export nor a submodule.
    """
    if name in _HOMES:
        value = getattr(importlib.import_module(f"{__name__}.{_HOMES[name]}"), name)
        globals()[name] = value
        return value
    if not name.startswith("__"):
        try:
            return importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":  # the submodule exists; something it imports is missing
                raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    """The package's attributes and every export, imported or not.

    Returns
    -------
    list of str
        Sorted names.
    """
    return sorted({*globals(), *__all__})
