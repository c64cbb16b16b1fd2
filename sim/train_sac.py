"""SAC that learns from the action that was applied (the paper's Algorithm 1, line 6).

With a safety filter in the loop the plant receives ``u_safe``, not the policy's proposal. SB3's
SAC would store the proposal; :class:`SafeSAC` stores ``u_safe`` (reported by
:class:`dobcbf.sim.SafetyFilterWrapper` in ``info``), rescaled to the policy's action space the
way SB3 rescales its own actions. Everything else is stock stable-baselines3 SAC.

``u_safe`` may lie outside the policy's box (the filter can use the plant's wider input box), so
its rescaled value may lie outside ``[-1, 1]``: it is stored as is (the critic is trained on the
action really taken; clipping it would store an action that was never applied).
"""

from __future__ import annotations

import numpy as np
from stable_baselines3 import SAC

APPLIED_ACTION_KEY = "u_safe"


class SafeSAC(SAC):
    """``stable_baselines3.SAC`` whose replay buffer holds the applied action."""

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos):
        applied = [info.get(APPLIED_ACTION_KEY) for info in infos]
        if any(a is None for a in applied):
            raise RuntimeError(
                f"SafeSAC needs info[{APPLIED_ACTION_KEY!r}] from every env step; wrap the env "
                "in dobcbf.sim.SafetyFilterWrapper (filter='none' for no filter)"
            )
        scaled = self.policy.scale_action(np.asarray(applied, dtype=np.float32))
        super()._store_transition(replay_buffer, scaled, new_obs, reward, dones, infos)
