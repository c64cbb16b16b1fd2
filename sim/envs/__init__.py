"""The benchmark environments and their gymnasium ids (registered by ``import dobcbf.sim``)."""

from __future__ import annotations

import gymnasium as gym

from dobcbf.sim.envs.quadrotor import Quadrotor2DEnv
from dobcbf.sim.envs.unicycle import UnicycleEnv

# Short names used by the CLIs, mapped to gymnasium ids.
ENV_IDS = {
    "unicycle": "dobcbf/Unicycle-v0",
    "unicycle-draft": "dobcbf/UnicycleDraft-v0",
    "quadrotor2d": "dobcbf/Quadrotor2D-v0",
}


def register_envs() -> None:
    """Register the envs once (re-importing must not warn about re-registration)."""
    if ENV_IDS["unicycle"] not in gym.registry:
        gym.register(ENV_IDS["unicycle"], entry_point="dobcbf.sim.envs.unicycle:UnicycleEnv")
    if ENV_IDS["unicycle-draft"] not in gym.registry:
        # the authors' draft arena (five discs), as dobcbf/Unicycle-v0 was before the three discs
        gym.register(
            ENV_IDS["unicycle-draft"],
            entry_point="dobcbf.sim.envs.unicycle:UnicycleEnv",
            kwargs={"arena": "draft"},
        )
    if ENV_IDS["quadrotor2d"] not in gym.registry:
        gym.register(ENV_IDS["quadrotor2d"], entry_point="dobcbf.sim.envs.quadrotor:Quadrotor2DEnv")


def env_id(name: str) -> str:
    """The gymnasium id of a short name (``unicycle``, ``unicycle-draft``, ``quadrotor2d``) or of
    an id itself."""
    if name in ENV_IDS:
        return ENV_IDS[name]
    if name in ENV_IDS.values():
        return name
    raise ValueError(f"unknown env {name!r}; choose one of {', '.join(ENV_IDS)}")


__all__ = ["ENV_IDS", "Quadrotor2DEnv", "UnicycleEnv", "env_id", "register_envs"]
