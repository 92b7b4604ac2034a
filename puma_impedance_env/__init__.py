"""puma-impedance: an electrically driven PUMA 560 in contact with a stiff wall, as a Gymnasium env.

``gym.make("PumaImpedance-v0")`` builds :class:`~puma_impedance_env.env.PumaImpedanceEnv`;
``gym.make_vec("PumaImpedance-v0", num_envs=N)`` the batched
:class:`~puma_impedance_env.vector_env.PumaImpedanceVectorEnv`.
"""

from __future__ import annotations

from .registration import ENV_ID, register_envs

register_envs()

from .arm import PAPER_INITIAL_JOINT_POSITIONS, PUMA560_LINKS, DHLink, PumaArm  # noqa: E402
from .contact import WallParameters  # noqa: E402
from .env import OBS_INDEX, OBSERVATION_LAYOUT, PumaImpedanceEnv, RewardWeights  # noqa: E402
from .motors import MotorParameters  # noqa: E402
from .plant import ElectromechanicalPlant, EnergyMeter, PlantParameters  # noqa: E402
from .randomization import DomainRandomization, SensorNoise  # noqa: E402
from .task import CircleTrajectory, ImpedanceIntegrator, TargetImpedance  # noqa: E402
from .vector_env import PumaImpedanceVectorEnv  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "ENV_ID",
    "register_envs",
    "PumaImpedanceEnv",
    "PumaImpedanceVectorEnv",
    "OBS_INDEX",
    "OBSERVATION_LAYOUT",
    "RewardWeights",
    "PumaArm",
    "DHLink",
    "PUMA560_LINKS",
    "PAPER_INITIAL_JOINT_POSITIONS",
    "MotorParameters",
    "WallParameters",
    "PlantParameters",
    "ElectromechanicalPlant",
    "EnergyMeter",
    "DomainRandomization",
    "SensorNoise",
    "CircleTrajectory",
    "TargetImpedance",
    "ImpedanceIntegrator",
]
