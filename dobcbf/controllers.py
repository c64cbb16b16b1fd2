"""Scripted controllers used by the demo, tests, sweeps and the policy stub: commands a safety
filter must cope with. Each is a callable ``controller(t, x) -> u`` (raw model inputs)."""

from __future__ import annotations

import math

import numpy as np

from dobcbf.models import Quadrotor2D, Unicycle


def quadrotor_reference(t: float, radius: float = 0.5, center=(0.0, 0.5), period: float = 4.0):
    """The paper's reference: a circle of ``radius`` around ``center``, one lap in ``period``
    seconds, starting at its bottom. Returns position, velocity and acceleration (each ``(2,)``)."""
    w = 2.0 * math.pi / period
    s, c = math.sin(w * t), math.cos(w * t)
    p = np.array([center[0] + radius * s, center[1] - radius * c])
    v = np.array([radius * w * c, radius * w * s])
    acc = np.array([-radius * w * w * s, radius * w * w * c])
    return p, v, acc


class QuadrotorPdTracker:
    """PD tracking of :func:`quadrotor_reference` (gains of the authors' draft code): a desired
    acceleration sets the thrust direction and magnitude, an attitude PD sets the moment."""

    def __init__(
        self,
        model: Quadrotor2D,
        kp=(10.0, 10.0),
        kd=(10.0, 10.0),
        kp_att: float = 1000.0,
        kd_att: float = 100.0,
        **reference,
    ):
        self.model = model
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)
        self.kp_att, self.kd_att = kp_att, kd_att
        self.reference = reference

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        mdl = self.model
        p_ref, v_ref, a_ref = quadrotor_reference(t, **self.reference)
        acc = a_ref + self.kp * (p_ref - x[:2]) + self.kd * (v_ref - x[3:5])
        acc[1] += mdl.gravity
        thrust = mdl.mass * max(float(np.hypot(*acc)), 1e-6)
        theta_des = math.atan2(-acc[0], acc[1])  # thrust along (-sin, cos)
        alpha = self.kp_att * (theta_des - x[2]) - self.kd_att * x[5]
        moment = mdl.inertia * alpha / mdl.arm  # = u_2 - u_1
        u = np.array([0.5 * (thrust - moment), 0.5 * (thrust + moment)])
        return np.clip(u, mdl.u_min, mdl.u_max)


class QuadrotorOutward:
    """Pushes the vehicle out of its keep-in circle: tilts up to ``max_tilt`` towards the outward
    direction of its position and climbs with ``thrust_factor`` times hover thrust."""

    def __init__(self, model: Quadrotor2D, max_tilt_deg: float = 20.0, thrust_factor: float = 1.3):
        self.model, self.max_tilt = model, math.radians(max_tilt_deg)
        self.thrust_factor = thrust_factor

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        mdl = self.model
        out = math.copysign(1.0, x[0]) if abs(x[0]) > 1e-9 else 1.0
        theta_des = -out * self.max_tilt  # negative theta accelerates towards +x
        alpha = 1000.0 * (theta_des - x[2]) - 100.0 * x[5]
        moment = mdl.inertia * alpha / mdl.arm
        thrust = 2.0 * self.thrust_factor * mdl.hover_thrust
        u = np.array([0.5 * (thrust - moment), 0.5 * (thrust + moment)])
        return np.clip(u, mdl.u_min, mdl.u_max)


class RandomCommand:
    """Uniformly random commands in the model's input box (what SAC sends while warming up)."""

    def __init__(self, model, seed: int | None = None):
        self.model = model
        self.rng = np.random.default_rng(seed)

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return self.rng.uniform(self.model.u_min, self.model.u_max)


class UnicycleAdversarial:
    """Drives the unicycle at full speed straight at the nearest obstacle centre."""

    def __init__(self, model: Unicycle, speed: float | None = None, turn_gain: float = 3.0):
        self.model = model
        self.speed = float(model.u_max[0]) if speed is None else float(speed)
        self.turn_gain = turn_gain

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        obs = self.model.obstacles
        dist = np.hypot(obs[:, 0] - x[0], obs[:, 1] - x[1]) - obs[:, 2]
        target = obs[int(np.argmin(dist)), :2]
        heading = math.atan2(target[1] - x[1], target[0] - x[0])
        err = math.remainder(heading - x[2], 2.0 * math.pi)
        u = np.array([self.speed, self.turn_gain * err])
        return np.clip(u, self.model.u_min, self.model.u_max)


class UnicycleGoalSeeker:
    """Heads straight for the goal, ignoring the obstacles."""

    def __init__(self, model: Unicycle, turn_gain: float = 3.0):
        self.model, self.turn_gain = model, turn_gain

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        g = self.model.goal
        heading = math.atan2(g[1] - x[1], g[0] - x[0])
        err = math.remainder(heading - x[2], 2.0 * math.pi)
        return np.clip(
            np.array([self.model.u_max[0], self.turn_gain * err]),
            self.model.u_min,
            self.model.u_max,
        )


def scripted_controller(name: str, model, seed: int | None = None):
    """A controller by name: ``adversarial`` (unicycle: at the obstacles; quadrotor: outward),
    ``pd-track`` (quadrotor reference tracker; unicycle: goal seeker), ``outward``, ``random``."""
    quad = isinstance(model, Quadrotor2D)
    table = {
        "adversarial": (lambda: QuadrotorOutward(model))
        if quad
        else (lambda: UnicycleAdversarial(model)),
        "pd-track": (lambda: QuadrotorPdTracker(model))
        if quad
        else (lambda: UnicycleGoalSeeker(model)),
        "random": lambda: RandomCommand(model, seed),
    }
    if quad:
        table["outward"] = lambda: QuadrotorOutward(model)
    if name not in table:
        raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(sorted(table))}")
    return table[name]()
