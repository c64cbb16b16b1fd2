"""The robust quadrotor configuration's parameters: the certificate's design (RobustParams) and
the disturbance class it is certified for (DisturbanceClass)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dobcbf._validate import check_finite_array, check_nonnegative, check_positive
from dobcbf.models import Quadrotor2D


@dataclass(frozen=True)
class DisturbanceClass:
    """The disturbances the robust filter is certified for (per rollout constants):
    rotor thrust loss ``lambda in [0, thrust_loss_max]`` (both rotors, thrust and moment),
    quadratic drag ``-c v_j |v_j|`` with ``c in [0, drag_max]``, constant wind acceleration
    ``|w_j| <= wind_max[j]`` (m/s^2). The model's default (0.15, 0.2, (0.5, 0)) lies inside."""

    thrust_loss_max: float = 0.25
    drag_max: float = 0.3
    wind_max: tuple = (1.0, 1.0)

    def __post_init__(self):
        if not (math.isfinite(self.thrust_loss_max) and 0.0 <= self.thrust_loss_max < 1.0):
            raise ValueError(f"thrust_loss_max must be in [0, 1), got {self.thrust_loss_max!r}")
        check_nonnegative("drag_max", self.drag_max)
        w = check_finite_array("wind_max", self.wind_max, (2,))
        if np.any(w < 0):
            raise ValueError(f"wind_max must be >= 0, got {self.wind_max!r}")

    def contains(self, model: Quadrotor2D) -> bool:
        """Whether ``model``'s true disturbance lies in the class."""
        return bool(
            model.thrust_loss <= self.thrust_loss_max + 1e-12
            and model.drag <= self.drag_max + 1e-12
            and np.all(np.abs(model.wind) <= np.asarray(self.wind_max) + 1e-12)
        )

    def sample(self, rng: np.random.Generator, size: int) -> dict:
        """``size`` random members: arrays ``thrust_loss (B,)``, ``drag (B,)``, ``wind (B, 2)``."""
        w = np.asarray(self.wind_max, float)
        return {
            "thrust_loss": rng.uniform(0.0, self.thrust_loss_max, size),
            "drag": rng.uniform(0.0, self.drag_max, size),
            "wind": rng.uniform(-w, w, (size, 2)),
        }


@dataclass(frozen=True)
class RobustParams:
    """Design parameters of the certificate (defaults checked by ``dobcbf verify
    --check-barrier``). ``alpha_rot``: angular acceleration the rotation phase assumes at the
    worst thrust loss (rad/s^2); ``a_brake``: braking deceleration once aligned (m/s^2);
    ``tau``: linear braking-distance term (s); ``brake_thrusts``: thrust levels (N) a facet may
    brake with (the widest braking arc is used); ``drag_speed_margin``: velocity change allowed
    for in the drag bound of the rotation phase (m/s); ``rot_thrust_factor``: the rotation
    phase's thrust over the minimum that gives ``alpha_rot`` (> 1 leaves a strict margin: the
    fallback set then rotates faster than the certificate assumes); ``loss_intervals``: pieces
    of the thrust-loss interval the worst successor is bounded on (more: a tighter bound at a
    proportional cost)."""

    facets: int = 16
    alpha_rot: float = 150.0
    tilt_max: float = 0.55
    a_brake: float = 3.0
    tau: float = 0.05
    brake_thrusts: tuple = (0.4, 0.6)
    drag_speed_margin: float = 0.5
    rot_thrust_factor: float = 1.3
    bisection_steps: int = 5
    refine_rounds: int = 3
    first_pass: int = 12
    integration_margin: float = 1e-4
    loss_intervals: int = 1
    disturbance: DisturbanceClass = field(default_factory=DisturbanceClass)

    def __post_init__(self):
        if not isinstance(self.facets, int) or self.facets < 6:
            raise ValueError(f"facets must be an integer >= 6, got {self.facets!r}")
        check_positive("alpha_rot", self.alpha_rot)
        check_positive("a_brake", self.a_brake)
        if not math.isfinite(self.tilt_max) or not 0.0 < self.tilt_max < math.pi / 2:
            raise ValueError(f"tilt_max must be in (0, pi/2), got {self.tilt_max!r}")
        check_nonnegative("tau", self.tau)
        check_nonnegative("drag_speed_margin", self.drag_speed_margin)
        if not math.isfinite(self.rot_thrust_factor) or self.rot_thrust_factor < 1.0:
            raise ValueError(f"rot_thrust_factor must be >= 1, got {self.rot_thrust_factor!r}")
        for t in self.brake_thrusts:
            check_positive("brake_thrusts", t)
        check_nonnegative("integration_margin", self.integration_margin)
        if not isinstance(self.first_pass, int) or self.first_pass < 1:
            raise ValueError(f"first_pass must be an integer >= 1, got {self.first_pass!r}")
        if not isinstance(self.refine_rounds, int) or self.refine_rounds < 0:
            raise ValueError(f"refine_rounds must be an integer >= 0, got {self.refine_rounds!r}")
        if not isinstance(self.loss_intervals, int) or not 1 <= self.loss_intervals <= 8:
            raise ValueError(
                "loss_intervals must be an integer in [1, 8] (the C port's fixed size), "
                f"got {self.loss_intervals!r}"
            )
        if not isinstance(self.bisection_steps, int) or self.bisection_steps < 0:
            raise ValueError(f"bisection_steps must be an integer >= 0, got {self.bisection_steps}")
