"""``dobcbf/Unicycle-v0``: drive the unicycle from its start to the goal among disc obstacles.

The task of the paper's section 4.1 with the authors' draft-code settings (paper-parameters):
``dt = 0.2`` s, 400 steps, start ``(-2.5, -2.5, 0)``, goal ``(2.5, 2.5)`` of radius 0.3, policy
commands in ``[-1, 1]^2`` (the filter may use the model's wider ``[-1.5, 1.5]^2``).
Arena (``arena=``, :mod:`dobcbf.sim.envs.unicycle_arena`): ``three`` (default, the paper's three
obstacles at our positions) or ``draft`` (the draft code's five discs,
``dobcbf/UnicycleDraft-v0``). ``reward_scale`` multiplies the reward (default: the arena's,
10 for ``three``, 1 for ``draft``; docs/rl.md says why).

Reward: progress toward the goal each step (``last_dist - dist``), plus 1.0 and the end of the
episode when the goal is reached, all times ``reward_scale``. ``distance`` says which distance:
``"euclidean"`` (default, the paper's: straight to the goal) or ``"geodesic"`` (the shortest path
outside every obstacle's 1.2x CBF margin, :mod:`dobcbf.sim.envs.geodesic`: no stall in front of
a disc pays more than going round it). ``step_cost`` (default 0, the paper's reward) is taken
off every step's reward (before the scale): standing anywhere short of the goal then costs,
so a policy cannot settle where its command and the drift cancel. With
``terminate_outside_arena=True`` the episode also ends (without a bonus) when the vehicle leaves
the arena square; off by default, as in the draft code, so that early random episodes are not cut
to a few steps.
Safe set: ``model.safe_distances``, outside every obstacle disc (true radius, no CBF margin).
Observation: ``[p_x, p_y, cos theta, sin theta, goal_x - p_x, goal_y - p_y]``; with
``body_frame_goal=True`` also the goal offset in the vehicle's frame (ahead, to the left), so that
which way to turn is the sign of one input rather than a product of four.
``latency`` (s, ``[0, 2 dt]``): commands act that long after their measurement
(:class:`~dobcbf.sim.envs.plant_env.PlantEnv`); the vehicle stands until the first arrives.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from dobcbf.models import Unicycle
from dobcbf.sim.envs.geodesic import DiscGeodesic
from dobcbf.sim.envs.plant_env import PlantEnv
from dobcbf.sim.envs.unicycle_arena import REWARD_SCALES, arena_obstacles

DISTANCE_CHOICES = ("euclidean", "geodesic")
# The discs the geodesic progress goes round: the obstacles at the DOB-CBF filter's margin.
GEODESIC_MARGIN = 1.2


class UnicycleEnv(PlantEnv):
    def __init__(
        self,
        model: Unicycle | None = None,
        disturbance: bool = True,
        max_episode_steps: int = 400,
        start_noise: float = 0.0,
        terminate_outside_arena: bool = False,
        render_mode: str | None = None,
        arena: str | None = None,
        reward_scale: float | None = None,
        latency: float = 0.0,
        distance: str = "euclidean",
        step_cost: float = 0.0,
        body_frame_goal: bool = False,
        **model_params,
    ):
        if model is None:
            if "obstacles" in model_params and arena is not None:
                raise ValueError("pass either arena= or obstacles=, not both")
            obstacles = arena_obstacles("three" if arena is None else arena)
            if obstacles is not None and "obstacles" not in model_params:
                model_params["obstacles"] = obstacles
            model = Unicycle(disturbance=disturbance, **model_params)
        elif model_params or arena is not None:
            extra = {**model_params, **({"arena": arena} if arena is not None else {})}
            raise ValueError(f"pass either model= or model parameters, not both: {extra}")
        if not isinstance(model, Unicycle):
            raise ValueError(f"model must be a dobcbf.models.Unicycle, got {type(model).__name__}")
        super().__init__(model, max_episode_steps, render_mode, latency)
        if not np.isfinite(start_noise) or start_noise < 0:
            raise ValueError(f"start_noise must be a finite number >= 0, got {start_noise!r}")
        self.start_noise = float(start_noise)
        self.terminate_outside_arena = bool(terminate_outside_arena)
        if reward_scale is None:
            reward_scale = REWARD_SCALES["three" if arena is None else arena]
        if not np.isfinite(reward_scale) or reward_scale <= 0:
            raise ValueError(f"reward_scale must be a finite number > 0, got {reward_scale!r}")
        self.reward_scale = float(reward_scale)
        if not np.isfinite(step_cost) or step_cost < 0:
            raise ValueError(f"step_cost must be a finite number >= 0, got {step_cost!r}")
        self.step_cost = float(step_cost)
        self.policy_low = np.array([-1.0, -1.0])
        self.policy_high = np.array([1.0, 1.0])
        if not isinstance(body_frame_goal, (bool, np.bool_)):
            raise ValueError(f"body_frame_goal must be True or False, got {body_frame_goal!r}")
        self.body_frame_goal = bool(body_frame_goal)
        n_obs = 8 if self.body_frame_goal else 6
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(n_obs,), dtype=np.float32)
        if distance not in DISTANCE_CHOICES:
            raise ValueError(
                f"unknown distance {distance!r}; choose one of {', '.join(DISTANCE_CHOICES)}"
            )
        self.distance = distance
        self._geodesic = None
        if distance == "geodesic":
            discs = self.model.obstacles * (1.0, 1.0, GEODESIC_MARGIN)
            self._geodesic = DiscGeodesic(discs, self.model.goal)
        self._last_dist = 0.0
        self._certifier = None  # the filter whose certified set noisy starts are drawn from

    @property
    def hold_command(self) -> np.ndarray:
        """Standstill (what the robust unicycle filter assumes at reset)."""
        return np.zeros(self.model.m)

    def initial_state(self, rng: np.random.Generator) -> np.ndarray:
        """The model's start, with ``start_noise`` on the position redrawn until it lies in the
        DOB-CBF filter's certified set (every margin barrier ``h >= 0`` and a feasible first QP:
        the states the filter's guarantee starts from)."""
        x0 = np.array(self.model.start, dtype=float)
        if self.start_noise == 0:
            return x0
        if self._certifier is None:
            from dobcbf.filter import DobCbfFilter

            self._certifier = DobCbfFilter.for_model(self.model)
        for _ in range(1000):
            x = x0.copy()
            x[:2] += rng.uniform(-self.start_noise, self.start_noise, size=2)
            if self._certifier.certified_set(x):
                return x
        raise ValueError(f"start_noise={self.start_noise} leaves the certified set: lower it")

    def _goal_distance(self) -> float:
        if self._geodesic is not None:
            return self._geodesic.distance(self.state[:2])
        return float(np.hypot(*(self.model.goal - self.state[:2])))

    def _on_reset(self) -> None:
        self._last_dist = self._goal_distance()

    def _observation(self) -> np.ndarray:
        px, py, th = self.state
        gx, gy = self.model.goal
        c, s = np.cos(th), np.sin(th)
        obs = [px, py, c, s, gx - px, gy - py]
        if self.body_frame_goal:  # the goal ahead of (+) / behind the vehicle, and to its left
            obs += [c * (gx - px) + s * (gy - py), -s * (gx - px) + c * (gy - py)]
        return np.array(obs, dtype=np.float32)

    def _reward_and_termination(self, x_prev, u):
        dist = self._goal_distance()
        reward = self._last_dist - dist - self.step_cost
        self._last_dist = dist
        k = self.reward_scale
        if np.hypot(*(self.model.goal - self.state[:2])) <= self.model.goal_radius:
            return k * (reward + 1.0), True, "goal"
        outside = np.any(np.abs(self.state[:2]) > self.model.x_max[:2])
        if self.terminate_outside_arena and outside:
            return k * reward, True, "left_arena"
        return k * reward, False, ""

    def _draw(self, ax) -> None:
        import matplotlib.patches as mpatches

        w = self.model.x_max[0]
        for cx, cy, r in self.model.obstacles:
            ax.add_patch(mpatches.Circle((cx, cy), r, color="tab:gray", alpha=0.6))
        ax.add_patch(
            mpatches.Circle(tuple(self.model.goal), self.model.goal_radius, color="gold", alpha=0.8)
        )
        ax.plot(*self.model.start[:2], "o", color="tab:red")
        ax.set_xlim(-w, w)
        ax.set_ylim(-w, w)
        ax.set_xlabel("p_x [m]")
        ax.set_ylabel("p_y [m]")
