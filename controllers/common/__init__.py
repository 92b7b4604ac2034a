"""Pieces shared by the controllers: the policy base class, task-space kinematics, the Lyapunov solution (34)."""

from .base import MAX_GAIN, ImpedancePolicy
from .kinematics import TaskSpaceKinematics
from .reference import SecondOrderReference, lyapunov_solution

__all__ = ["MAX_GAIN", "ImpedancePolicy", "TaskSpaceKinematics", "SecondOrderReference", "lyapunov_solution"]
