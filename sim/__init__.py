"""dobcbf.sim: gymnasium environments, safe-RL training, experiments and the plant stub.

Subpackages: ``envs`` (the benchmark environments, their ids and the safety-filter wrapper),
``rl`` (SAC training and evaluation), ``experiments`` (``dobcbf reproduce``) and ``hil`` (the
plant and policy stubs around the bridge).

Importing it registers ``dobcbf/Unicycle-v0``, ``dobcbf/UnicycleDraft-v0`` and
``dobcbf/Quadrotor2D-v0`` with gymnasium.
"""

from dobcbf.sim.envs import ENV_IDS, Quadrotor2DEnv, UnicycleEnv, env_id, register_envs
from dobcbf.sim.envs.filter_wrapper import FILTER_CHOICES, SafetyFilterWrapper, make_filter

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
