"""MuJoCo plants (the robot simulations the primitives are learned on)."""

from .diff import DifferentiableStep
from .plant import COMPENSATIONS, BatchedMujocoPlant, MujocoPlant

__all__ = ["COMPENSATIONS", "BatchedMujocoPlant", "DifferentiableStep", "MujocoPlant"]
