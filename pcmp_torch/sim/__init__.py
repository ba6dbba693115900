"""MuJoCo plants (the robot simulations the primitives are learned on)."""

from .batch import BatchedMujocoPlant
from .diff import DifferentiableStep
from .plant import COMPENSATIONS, MujocoPlant

__all__ = ["COMPENSATIONS", "BatchedMujocoPlant", "DifferentiableStep", "MujocoPlant"]
