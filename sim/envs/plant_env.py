"""What the two benchmark environments share: the plant step, input checks and rendering.

An environment is the plant and its task only. It knows nothing of a safety filter: its action is
the raw model input (``model.u_min <= u <= model.u_max``), integrated including the model's true
disturbance unless ``disturbance=False``. Filters wrap it (:mod:`dobcbf.sim.envs.filter_wrapper`).

``latency`` (s, ``0 <= latency <= 2 dt``): each command starts acting ``latency`` after the
measurement it was computed from (the state the step started at), the commands before it acting
until then: the loop as deployed (a Jacobi co-simulation master: ``latency = dt``). The plant is
:func:`dobcbf.deployed.delayed_step`, the loop ``dobcbf verify`` sweeps; ``latency = 0`` is the
ideal loop (the command acts at once, for ``dt``). At reset the actuators hold
``hold_command`` (quadrotor: hover; unicycle: standstill) until the first command arrives.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from dobcbf._validate import check_finite_array
from dobcbf.deployed import acting_mean, check_latency, delayed_step
from dobcbf.models import ControlAffineModel

# Inputs this far outside the box (relative to its width) are accepted as solver round-off and
# moved onto the box; anything further is rejected (no silent clipping of real commands).
INPUT_TOLERANCE = 1e-6


class PlantEnv(gym.Env):
    """Base class of the benchmark envs. Subclasses implement ``_observation``,
    ``_reward_and_termination`` and ``_draw``, and may override ``initial_state``.

    ``info`` of ``step`` and ``reset``: ``cost`` (1.0 when the state is outside the model's safe
    set, ``model.in_safe_set``), ``h`` (``model.safe_distances``: signed distances in m to the
    edge of each part of the safe set, >= 0 inside), ``state``; ``step`` adds ``u_applied`` (the
    step's command, in the box; it acts from ``latency`` on), ``u_acting`` (the time-weighted
    mean of the commands that acted over the step: ``u_applied`` at ``latency = 0``, the
    previous command at ``latency = dt``) and ``disturbance`` (the true disturbance
    ``d(x_k, u_acting)`` over the step, zeros if off). Cost, ``h`` and reward are those of the
    true state whatever the latency; the reward's input term is the step's command.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}
    # Box of the policy's commands in model units (the filter may use the wider model box).
    policy_low: np.ndarray
    policy_high: np.ndarray

    def __init__(
        self,
        model: ControlAffineModel,
        max_episode_steps: int,
        render_mode: str | None = None,
        latency: float = 0.0,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if not isinstance(max_episode_steps, int) or max_episode_steps < 1:
            raise ValueError(
                f"max_episode_steps must be an integer >= 1, got {max_episode_steps!r}"
            )
        self.model = model
        self.latency = check_latency(latency, model.dt)
        self.disturbance = bool(model.disturbance)
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self.action_space = gym.spaces.Box(
            model.u_min.astype(np.float32), model.u_max.astype(np.float32), dtype=np.float32
        )
        self.state = np.array(model.start if hasattr(model, "start") else np.zeros(model.n))
        self.steps = 0
        self.trajectory: list[np.ndarray] = []
        self._pending = [self.hold_command] * 2  # the last two commands, newest first

    @property
    def hold_command(self) -> np.ndarray:
        """The command the actuators hold at reset, acting until the first command arrives
        (with ``latency > 0``): the middle of the input box unless a subclass says otherwise."""
        return 0.5 * (self.model.u_min + self.model.u_max)

    def observation_at(self, x, step: int | None = None) -> np.ndarray:
        """The policy's observation of state ``x`` at time step ``step`` (default: the current
        one), leaving the env as it was: what a deployed policy is fed from a measured state
        (the policy stub ``dobcbf-policy --sac`` uses it)."""
        x = check_finite_array("x", x, (self.model.n,))
        if step is not None and (not isinstance(step, (int, np.integer)) or step < 0):
            raise ValueError(f"step must be an integer >= 0, got {step!r}")
        saved = self.state, self.steps
        try:
            self.state = x
            if step is not None:
                self.steps = int(step)
            return self._observation()
        finally:
            self.state, self.steps = saved

    # --- hooks -----------------------------------------------------------------------------
    def initial_state(self, rng: np.random.Generator) -> np.ndarray:
        """The reset distribution (one place, so a certified set can replace it)."""
        raise NotImplementedError

    def _observation(self) -> np.ndarray:
        raise NotImplementedError

    def _reward_and_termination(self, x_prev, u) -> tuple[float, bool, str]:
        raise NotImplementedError

    def _draw(self, ax) -> None:
        raise NotImplementedError

    # --- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and "state" in options:
            x0 = np.array(options["state"], dtype=float)
            if x0.shape != (self.model.n,) or not np.all(np.isfinite(x0)):
                raise ValueError(
                    f"options['state'] must be a finite array of shape ({self.model.n},), "
                    f"got {options['state']!r}"
                )
        else:
            x0 = np.asarray(self.initial_state(self.np_random), dtype=float)
        self.state = x0.copy()
        self.steps = 0
        self.trajectory = [self.state.copy()]
        self._pending = [self.hold_command] * 2
        self._on_reset()
        return self._observation(), self._safety_info(self.state)

    def _on_reset(self) -> None:
        """Task state to reset with the plant (e.g. the unicycle's distance to the goal)."""

    def check_input(self, u) -> np.ndarray:
        """``u`` as a float array in the model's input box; ``ValueError`` naming what is wrong."""
        arr = np.asarray(u, dtype=float)
        if arr.shape != (self.model.m,):
            raise ValueError(f"action must have shape ({self.model.m},), got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"action must be finite, got {arr.tolist()}")
        lo, hi = self.model.u_min, self.model.u_max
        tol = INPUT_TOLERANCE * np.maximum(hi - lo, 1.0)
        if np.any(arr < lo - tol) or np.any(arr > hi + tol):
            raise ValueError(
                f"action {arr.tolist()} is outside the input box "
                f"[{lo.tolist()}, {hi.tolist()}] of {type(self.model).__name__}"
            )
        return np.clip(arr, lo, hi)

    def step(self, action):
        u = self.check_input(action)
        x_prev = self.state
        commands = [u, *self._pending]
        u_acting = acting_mean(commands, self.latency, self.model.dt) if self.latency else u
        disturbance = (
            np.asarray(self.model.true_disturbance(x_prev, u_acting), dtype=float)
            if self.disturbance
            else np.zeros(self.model.n)
        )
        self.state = delayed_step(
            self.model, x_prev, commands, self.latency, disturbance=self.disturbance
        )
        self._pending = commands[:2]
        if not np.all(np.isfinite(self.state)):
            raise RuntimeError(f"plant state became non-finite after input {u.tolist()}")
        self.steps += 1
        self.trajectory.append(self.state.copy())
        reward, terminated, reason = self._reward_and_termination(x_prev, u)
        truncated = not terminated and self.steps >= self.max_episode_steps
        info = self._safety_info(self.state)
        info.update(u_applied=u, u_acting=u_acting, disturbance=disturbance, termination=reason)
        return self._observation(), float(reward), bool(terminated), bool(truncated), info

    def _safety_info(self, x) -> dict:
        cost = 0.0 if self.model.in_safe_set(x) else 1.0
        return {"cost": cost, "h": self.model.safe_distances(x), "state": x.copy()}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(4, 4), dpi=80)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        self._draw(ax)
        path = np.array(self.trajectory)
        ax.plot(path[:, 0], path[:, 1], color="tab:blue", lw=1.5)
        ax.plot(path[-1, 0], path[-1, 1], "o", color="tab:blue")
        ax.set_aspect("equal")
        fig.tight_layout()
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()
