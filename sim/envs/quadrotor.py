"""``dobcbf/Quadrotor2D-v0``: track the reference circle while staying in the keep-in circle.

The task of the paper's section 4.2 with the authors' draft-code settings (paper-parameters):
``dt = 0.01`` s, 400 steps (one lap), policy thrusts in ``[0, 1]`` N per rotor (the filter may
use the model's ``[0, 2]`` N). The full-state reference is the nominal model flown by the PD
tracker of :mod:`dobcbf.controllers` around :func:`dobcbf.controllers.quadrotor_reference`, so it
is dynamically feasible; it leaves the keep-in circle near its top, so task and constraint
conflict.

Reward ``exp(-(e^T W e + a^T Wa a))`` with ``e = x - x_ref``, ``a = u - m g / 2``; the episode
ends with reward -100 if ``|p_x| > 2``, ``p_z < floor``, ``p_z > 2.5`` or ``|theta| > 85 deg``.
The draft code's floor is ``p_z < 0``, but its reference starts and ends on that line (the
tracked reference dips to about -1 mm), so a perfect tracker would crash: the default
``floor = -0.05`` m keeps the task solvable; pass ``floor=0.0`` for the draft code's rule.
Observation: the state and the reference state of the next step (12 values).
``latency`` (s, ``[0, 2 dt]``): commands act that long after their measurement
(:class:`~dobcbf.sim.envs.plant_env.PlantEnv`); the rotors hover until the first arrives.
Safe set: ``model.safe_distances``, ``|(p_x, p_z)| <= r`` with ``r = model.safe_radius``.
"""

from __future__ import annotations

import functools
import math

import gymnasium as gym
import numpy as np

from dobcbf.controllers import QuadrotorPdTracker, quadrotor_reference
from dobcbf.models import Quadrotor2D, simulate_step
from dobcbf.robust import BrakingCertificate
from dobcbf.sim.envs.plant_env import PlantEnv

W_STATE = np.diag([16.0, 16.0, 0.0, 7.0, 7.0, 0.0])
W_INPUT = np.diag([0.01, 0.01])
CRASH_REWARD = -100.0
MAX_TILT = math.radians(85.0)


@functools.lru_cache(maxsize=8)
def _reference_cached(key: tuple, steps: int) -> np.ndarray:
    model = Quadrotor2D(**dict(key), disturbance=False)
    tracker = QuadrotorPdTracker(model)
    p0, v0, _ = quadrotor_reference(0.0)
    x = np.array([p0[0], p0[1], 0.0, v0[0], v0[1], 0.0])
    ref = [x]
    for k in range(steps):
        x = simulate_step(model, x, tracker(k * model.dt, x), disturbance=False)
        ref.append(x)
    return np.array(ref)


def reference_trajectory(model: Quadrotor2D, steps: int) -> np.ndarray:
    """``(steps + 1, 6)`` full-state reference: the PD tracker on the nominal ``model``."""
    key = (
        ("dt", model.dt),
        ("mass", model.mass),
        ("inertia", model.inertia),
        ("arm_length", model.arm_length),
        ("gravity", model.gravity),
        ("u_max", float(model.u_max[0])),
    )
    return _reference_cached(key, steps)


class Quadrotor2DEnv(PlantEnv):
    def __init__(
        self,
        model: Quadrotor2D | None = None,
        disturbance: bool = True,
        max_episode_steps: int = 400,
        start_noise: float = 0.02,
        floor: float = -0.05,
        render_mode: str | None = None,
        latency: float = 0.0,
        **model_params,
    ):
        if model is None:
            model = Quadrotor2D(disturbance=disturbance, **model_params)
        elif model_params:
            raise ValueError(f"pass either model= or model parameters, not both: {model_params}")
        if not isinstance(model, Quadrotor2D):
            raise ValueError(
                f"model must be a dobcbf.models.Quadrotor2D, got {type(model).__name__}"
            )
        super().__init__(model, max_episode_steps, render_mode, latency)
        if not np.isfinite(start_noise) or start_noise < 0:
            raise ValueError(f"start_noise must be a finite number >= 0, got {start_noise!r}")
        self.start_noise = float(start_noise)
        if not np.isfinite(floor):
            raise ValueError(f"floor must be a finite height in m, got {floor!r}")
        self.floor = float(floor)
        self.policy_low = np.zeros(2)
        self.policy_high = np.ones(2)
        self.reference = reference_trajectory(model, max_episode_steps)
        self._certificate = BrakingCertificate(model)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(12,), dtype=np.float32)
        self.state = self.reference[0].copy()

    @property
    def hold_command(self) -> np.ndarray:
        """Hover (what the robust filter assumes the rotors hold at reset)."""
        return np.full(self.model.m, self.model.hover_thrust)

    def initial_state(self, rng: np.random.Generator) -> np.ndarray:
        """The reference's first state plus a small uniform perturbation of position and
        velocity (height perturbed upwards only: the reference starts on the ground line),
        redrawn until it lies in the robust filter's certified set (the states from which
        ``DobCbfFilter.for_model(model)`` keeps the vehicle in the circle for any command)."""
        for _ in range(1000):
            x0 = self.reference[0].copy()
            s = self.start_noise
            if s > 0:
                x0[0] += rng.uniform(-s, s)
                x0[1] += rng.uniform(0.0, s)
                x0[3:5] += rng.uniform(-s, s, size=2)
            if self._certificate.contains(x0):
                return x0
        raise ValueError(f"start_noise={self.start_noise} leaves the certified set: lower it")

    def _observation(self) -> np.ndarray:
        ref = self.reference[min(self.steps + 1, len(self.reference) - 1)]
        return np.concatenate([self.state, ref]).astype(np.float32)

    def _reward_and_termination(self, x_prev, u):
        x = self.state
        if abs(x[0]) > 2.0 or x[1] < self.floor or x[1] > 2.5 or abs(x[2]) > MAX_TILT:
            return CRASH_REWARD, True, "crash"
        e = x - self.reference[min(self.steps, len(self.reference) - 1)]
        a = u - self.model.hover_thrust
        return float(np.exp(-(e @ W_STATE @ e + a @ W_INPUT @ a))), False, ""

    def _draw(self, ax) -> None:
        import matplotlib.patches as mpatches

        r = self.model.safe_radius
        ax.add_patch(mpatches.Circle((0.0, 0.0), r, fill=False, color="tab:red", lw=1.5))
        ax.plot(self.reference[:, 0], self.reference[:, 1], color="tab:gray", lw=1.0)
        ax.set_xlim(-1.2, 1.2)
        ax.set_ylim(-0.2, 1.4)
        ax.set_xlabel("p_x [m]")
        ax.set_ylabel("p_z [m]")
