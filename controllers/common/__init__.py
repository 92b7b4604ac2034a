"""Pieces shared by the controllers: observation access, task-space kinematics, reference models."""

from .base import ImpedancePolicy, wrap_angles
from .kinematics import TaskSpaceKinematics
from .reference import SecondOrderReference, lyapunov_solution

__all__ = ["ImpedancePolicy", "TaskSpaceKinematics", "SecondOrderReference", "lyapunov_solution", "wrap_angles"]
