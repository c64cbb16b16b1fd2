"""dobcbf.sim: gymnasium environments, safe-RL training, experiments and the plant stub.

Importing it registers ``dobcbf/Unicycle-v0``, ``dobcbf/UnicycleDraft-v0`` and
``dobcbf/Quadrotor2D-v0`` with gymnasium.
"""

from dobcbf.sim.envs import ENV_IDS, Quadrotor2DEnv, UnicycleEnv, env_id, register_envs
from dobcbf.sim.wrappers import FILTER_CHOICES, SafetyFilterWrapper, make_filter

register_envs()

__all__ = [
    "ENV_IDS",
    "FILTER_CHOICES",
    "Quadrotor2DEnv",
    "SafetyFilterWrapper",
    "UnicycleEnv",
    "env_id",
    "make_filter",
]
