"""PSP3: a Gymnasium benchmark for controlling a 3-PSP parallel robot under model uncertainty.

Importing this package registers ``PSP3-v0``.
"""

from gymnasium.envs.registration import register, registry

from psp3_gym.env import PSP3Env
from psp3_gym.params import RobotParams
from psp3_gym.realism import PRESETS, Realism, TipForce
from psp3_gym.references import HarmonicReference, JointTrajectory, ellipse, figure_eight, make_reference, random_smooth
from psp3_gym.robot import PSP3Robot
from psp3_gym.simulation import OBS_SIZE
from psp3_gym.tasks import TRAINING, PathDistribution, held_out_set
from psp3_gym.vector_env import PSP3VectorEnv

__version__ = "0.5.0"
"""The version of the psp3 distribution (read by the CLIs and written into results)."""

if "PSP3-v0" not in registry:
    register(id="PSP3-v0", entry_point="psp3_gym.env:PSP3Env",
             vector_entry_point="psp3_gym.vector_env:PSP3VectorEnv")

__all__ = [
    "OBS_SIZE",
    "PRESETS",
    "TRAINING",
    "HarmonicReference",
    "JointTrajectory",
    "PSP3Env",
    "PSP3Robot",
    "PSP3VectorEnv",
    "PathDistribution",
    "Realism",
    "RobotParams",
    "TipForce",
    "__version__",
    "ellipse",
    "figure_eight",
    "held_out_set",
    "make_reference",
    "random_smooth",
]
