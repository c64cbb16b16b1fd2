"""SAC that learns from the action that was applied (the paper's Algorithm 1, line 6).

With a safety filter in the loop the plant receives ``u_safe``, not the policy's proposal. SB3's
SAC would store the proposal; :class:`SafeSAC` stores ``u_safe`` (reported by
:class:`dobcbf.sim.SafetyFilterWrapper` in ``info``), rescaled to the policy's action space the
way SB3 rescales its own actions. Everything else is stock stable-baselines3 SAC.

``u_safe`` may lie outside the policy's box (the filter can use the plant's wider input box), so
its rescaled value may lie outside ``[-1, 1]``: it is stored as is (the critic is trained on the
action really taken; clipping it would store an action that was never applied).

Storing only ``u_safe`` leaves the critic blind to the proposals the filter replaced: it is never
trained on them, so the actor follows the critic's extrapolation there and its proposals can drift
far from anything the filter lets through (measured on the quadrotor with the robust filter: the
proposals drift to the box corners while the applied thrust stays near hover). With
``intervention_penalty = beta > 0`` every step where the filter acted also stores the proposal,
with the step's real outcome and the reward lowered by ``beta * ||a_rl - a_safe||^2`` (scaled
actions): the post-posed shield of Alshiekh et al. (AAAI 2018), which teaches the critic that a
replaced proposal is worth less than the action that replaced it. ``beta = 0`` (the default) is
Algorithm 1 exactly.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3 import SAC

from dobcbf._validate import check_nonnegative

APPLIED_ACTION_KEY = "u_safe"
# Scaled actions closer than this (squared distance) count as "the filter let it through".
_SAME_ACTION_SQ = 1e-12


class SafeSAC(SAC):
    """``stable_baselines3.SAC`` whose replay buffer holds the applied action (and, with
    ``intervention_penalty > 0``, also each replaced proposal with a penalised reward)."""

    def __init__(self, *args, intervention_penalty: float = 0.0, **kwargs):
        self.intervention_penalty = check_nonnegative("intervention_penalty", intervention_penalty)
        super().__init__(*args, **kwargs)

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos):
        applied = [info.get(APPLIED_ACTION_KEY) for info in infos]
        if any(a is None for a in applied):
            raise RuntimeError(
                f"SafeSAC needs info[{APPLIED_ACTION_KEY!r}] from every env step; wrap the env "
                "in dobcbf.sim.SafetyFilterWrapper (filter='none' for no filter)"
            )
        scaled = self.policy.scale_action(np.asarray(applied, dtype=np.float32))
        obs = self._last_obs
        super()._store_transition(replay_buffer, scaled, new_obs, reward, dones, infos)
        if self.intervention_penalty == 0:
            return
        gap = np.sum((np.asarray(buffer_action) - scaled) ** 2, axis=1)
        if not np.any(gap > _SAME_ACTION_SQ):
            return
        if self._vec_normalize_env is not None:  # it would store its own, unpenalised reward
            raise ValueError("intervention_penalty does not support VecNormalize")
        # The proposal's row, through SB3's own path (terminal observations included), from the
        # same observation. One row per env: an env whose proposal passed unchanged stores its
        # transition twice.
        self._last_obs = obs
        penalised = np.asarray(reward) - self.intervention_penalty * gap
        super()._store_transition(replay_buffer, buffer_action, new_obs, penalised, dones, infos)
