"""Control-affine models ``x_dot = f(x) + g(x) u + d(x, u)`` of the paper's two benchmarks.

Every model evaluates ``f``/``g`` on numpy arrays *or* torch tensors (the barrier module
differentiates through them with ``torch.func``), and on a single state ``(n,)`` or a batch
``(..., n)``. States are not wrapped: ``theta`` is a continuous angle.

``true_disturbance`` is the plant's unknown part. Filters never call it; simulators and tests do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dobcbf._validate import check_finite_array, check_positive


def _lib(x):
    """The array library of ``x`` (numpy or torch), so one formula serves both. torch is only
    imported when a tensor is passed: importing the models stays fast."""
    if type(x).__module__.startswith("torch"):
        import torch

        return torch
    return np


class ControlAffineModel:
    """Base class: subclasses set the attributes below and implement ``f``, ``g`` and
    ``true_disturbance``.

    Attributes: ``n``, ``m`` (state/input sizes), ``dt`` (control period), ``u_min``, ``u_max``
    (input box), ``x_min``, ``x_max`` (the compact state set X of the paper's Lemma 1),
    ``state_names``, ``input_names``, ``disturbance_channels`` (indices of the states the lumped
    disturbance can enter; the observer estimates zero elsewhere), ``disturbance`` (bool: whether
    ``true_disturbance`` is on).
    """

    n: int
    m: int
    dt: float
    u_min: np.ndarray
    u_max: np.ndarray
    x_min: np.ndarray
    x_max: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_units: tuple[str, ...]
    disturbance_channels: tuple[int, ...]
    disturbance: bool

    def f(self, x):
        raise NotImplementedError

    def g(self, x):
        raise NotImplementedError

    def true_disturbance(self, x, u):
        raise NotImplementedError

    # --- the safe set: the one definition of a violation ------------------------------------
    # Physical sets, without any filter's design margin. The envs' ``cost``/``h``, the plant
    # stub's CSV and the demo read these; a filter may certify a smaller set of its own.

    def _safe_distances(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def safe_distances(self, x) -> np.ndarray:
        """Signed distances (m) from the position in ``x`` (a state ``(n,)`` or a batch
        ``(..., n)``) to the edge of each part of the safe set, ``>= 0`` inside: shape
        ``(..., k)``. A state with a non-finite entry is outside (``-inf``), never safe."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 0 or x.shape[-1] != self.n:
            raise ValueError(
                f"x must be a state of {self.n} numbers (or a batch (..., {self.n})), "
                f"got shape {x.shape}"
            )
        d = self._safe_distances(x)
        return np.where(np.all(np.isfinite(x), axis=-1)[..., None], d, -np.inf)

    def safe_value(self, x):
        """The smallest of :meth:`safe_distances`: the signed distance (m) to the nearest edge
        of the safe set; a float for one state, an array ``(...,)`` for a batch."""
        v = np.min(self.safe_distances(x), axis=-1)
        return float(v) if v.ndim == 0 else v

    def in_safe_set(self, x):
        """Whether ``x`` lies in the (closed) safe set, ``safe_value(x) >= 0``; a state outside
        it is a violation."""
        inside = np.asarray(self.safe_value(x)) >= 0.0
        return bool(inside) if inside.ndim == 0 else inside

    def nominal_rate(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``f(x) + g(x) u`` for numpy states ``(..., n)`` (models may override it with a faster
        closed form: the observer calls it every step)."""
        return self.f(x) + self.g(x) @ u

    def dynamics(self, x, u, disturbance=True):
        """``x_dot``. ``disturbance``: ``True`` adds the true disturbance (if the model has it on),
        ``False`` gives the nominal model, a callable ``d(x, u)`` is added in its place."""
        if isinstance(x, np.ndarray) and u.ndim == 1:
            xd = self.nominal_rate(x, u)
        else:
            xd = self.f(x) + (self.g(x) @ u[..., :, None])[..., 0]
        if callable(disturbance):
            xd = xd + disturbance(x, u)
        elif disturbance and self.disturbance:
            xd = xd + self.true_disturbance(x, u)
        return xd

    def _check_bounds(self) -> None:
        self.u_min = check_finite_array("u_min", self.u_min, (self.m,))
        self.u_max = check_finite_array("u_max", self.u_max, (self.m,))
        if np.any(self.u_min > self.u_max):
            raise ValueError(f"u_min must be <= u_max, got u_min={self.u_min}, u_max={self.u_max}")
        self.x_min = check_finite_array("x_min", self.x_min, (self.n,))
        self.x_max = check_finite_array("x_max", self.x_max, (self.n,))
        if np.any(self.x_min > self.x_max):
            raise ValueError(f"x_min must be <= x_max, got x_min={self.x_min}, x_max={self.x_max}")
        check_positive("dt", self.dt)

    def max_state_norm(self) -> float:
        """``max_{x in X} ||x||`` over the state box."""
        return float(np.linalg.norm(np.maximum(np.abs(self.x_min), np.abs(self.x_max))))

    def max_nominal_rate(self, samples: int = 20000, seed: int = 0) -> float:
        """``max_{x in X, u in U} ||f(x) + g(x) u||``: corners of U (the max of a convex function
        of u lies at a vertex) times random states of X plus the box corners of X."""
        rng = np.random.default_rng(seed)
        xs = rng.uniform(self.x_min, self.x_max, size=(samples, self.n))
        corners = np.array(np.meshgrid(*[[lo, hi] for lo, hi in zip(self.x_min, self.x_max)]))
        xs = np.vstack([xs, corners.reshape(self.n, -1).T])
        ucorners = np.array(np.meshgrid(*[[lo, hi] for lo, hi in zip(self.u_min, self.u_max)]))
        best = 0.0
        for u in ucorners.reshape(self.m, -1).T:
            rate = self.f(xs) + self.g(xs) @ u
            best = max(best, float(np.max(np.linalg.norm(rate, axis=-1))))
        return best


@dataclass(frozen=True)
class _Arena:
    """Default unicycle arena of the authors' draft code: five unit discs."""

    obstacles: tuple = (
        (0.0, 0.0, 1.0),
        (1.5, 1.5, 1.0),
        (-1.5, 1.5, 1.0),
        (1.5, -1.5, 1.0),
        (-1.5, -1.5, 1.0),
    )


class Unicycle(ControlAffineModel):
    """Unicycle (paper eq. 16): state ``[p_x, p_y, theta]``, input ``[v, omega]``.

    True disturbance: loss of traction ``d_m = -slip * cos(theta)`` added to the speed, i.e.
    ``d = d_m [cos theta, sin theta, 0]`` (the authors' draft code uses ``slip = 0.4``).
    """

    state_names = ("p_x", "p_y", "theta")
    input_names = ("v", "omega")
    state_units = ("m", "m", "rad")
    input_units = ("m/s", "rad/s")
    disturbance_channels = (0, 1)

    def __init__(
        self,
        dt: float = 0.2,
        u_min=(-1.5, -1.5),
        u_max=(1.5, 1.5),
        obstacles=None,
        slip: float = 0.4,
        disturbance: bool = True,
        arena_half_width: float = 3.0,
        start=(-2.5, -2.5, 0.0),
        goal=(2.5, 2.5),
        goal_radius: float = 0.3,
    ):
        self.n, self.m = 3, 2
        self.dt = dt
        self.u_min, self.u_max = u_min, u_max
        w = check_positive("arena_half_width", arena_half_width)
        self.x_min = np.array([-w, -w, -math.pi])
        self.x_max = np.array([w, w, math.pi])
        self._check_bounds()
        obstacles = _Arena().obstacles if obstacles is None else obstacles
        self.obstacles = check_finite_array("obstacles", obstacles, (None, 3))
        if np.any(self.obstacles[:, 2] <= 0):
            raise ValueError(f"obstacle radii must be > 0, got {self.obstacles[:, 2]}")
        if not math.isfinite(slip) or slip < 0:
            raise ValueError(f"slip must be a finite number >= 0, got {slip!r}")
        self.slip = float(slip)
        self.disturbance = bool(disturbance)
        self.start = check_finite_array("start", start, (3,))
        self.goal = check_finite_array("goal", goal, (2,))
        self.goal_radius = check_positive("goal_radius", goal_radius)

    def f(self, x):
        return _lib(x).zeros_like(x)

    def g(self, x):
        if isinstance(x, np.ndarray):  # fast path: the filter's hot loop
            th = x[..., 2]
            out = np.zeros(x.shape[:-1] + (3, 2))
            out[..., 0, 0] = np.cos(th)
            out[..., 1, 0] = np.sin(th)
            out[..., 2, 1] = 1.0
            return out
        lib = _lib(x)
        th = x[..., 2]
        zero, one = lib.zeros_like(th), lib.ones_like(th)
        rows = [
            lib.stack([lib.cos(th), zero], -1),
            lib.stack([lib.sin(th), zero], -1),
            lib.stack([zero, one], -1),
        ]
        return lib.stack(rows, -2)

    def _safe_distances(self, x: np.ndarray) -> np.ndarray:
        """Safe set: the position outside every obstacle disc at its real radius."""
        c = self.obstacles
        return np.hypot(x[..., 0, None] - c[:, 0], x[..., 1, None] - c[:, 1]) - c[:, 2]

    def true_disturbance(self, x, u):
        lib = _lib(x)
        th = x[..., 2]
        d_m = -self.slip * lib.cos(th)
        return lib.stack([d_m * lib.cos(th), d_m * lib.sin(th), lib.zeros_like(th)], -1)


class Quadrotor2D(ControlAffineModel):
    """Planar quadrotor (paper eq. 17): state ``[p_x, p_z, theta, v_x, v_z, omega]``, input the
    rotor thrusts ``[u_1, u_2]`` in newtons.

    ``v_x_dot = -sin(theta) (u_1 + u_2) / m``, ``v_z_dot = cos(theta) (u_1 + u_2) / m - g``,
    ``omega_dot = (u_2 - u_1) l / I_yy`` with moment arm ``l = L / sqrt(2)``.

    True disturbance (a physically sensible version of the paper's ``d_u1, d_u2, d_x, d_z``):
    rotor thrust loss ``d_ui = -thrust_loss * u_i``, quadratic drag ``-drag * v |v|`` on each
    velocity and a constant side wind acceleration ``wind``.
    """

    state_names = ("p_x", "p_z", "theta", "v_x", "v_z", "omega")
    input_names = ("u_1", "u_2")
    state_units = ("m", "m", "rad", "m/s", "m/s", "rad/s")
    input_units = ("N", "N")
    disturbance_channels = (3, 4, 5)

    def __init__(
        self,
        dt: float = 0.01,
        mass: float = 0.027,
        inertia: float = 1.4e-5,
        arm_length: float = 0.046,
        gravity: float = 9.81,
        u_max: float = 2.0,
        safe_radius: float = 0.85,
        thrust_loss: float = 0.15,
        drag: float = 0.2,
        wind=(0.5, 0.0),
        disturbance: bool = True,
        v_max: float = 10.0,
        omega_max: float = 30.0,
    ):
        self.n, self.m = 6, 2
        self.dt = dt
        self.mass = check_positive("mass", mass)
        self.inertia = check_positive("inertia", inertia)
        self.arm_length = check_positive("arm_length", arm_length)
        self.arm = self.arm_length / math.sqrt(2.0)
        self.gravity = check_positive("gravity", gravity)
        check_positive("u_max", u_max)
        self.u_min, self.u_max = np.zeros(2), np.full(2, float(u_max))
        self.safe_radius = check_positive("safe_radius", safe_radius)
        if not math.isfinite(thrust_loss) or not 0.0 <= thrust_loss < 1.0:
            raise ValueError(f"thrust_loss must be in [0, 1), got {thrust_loss!r}")
        if not math.isfinite(drag) or drag < 0:
            raise ValueError(f"drag must be a finite number >= 0, got {drag!r}")
        self.thrust_loss, self.drag = float(thrust_loss), float(drag)
        self.wind = check_finite_array("wind", wind, (2,))
        self.disturbance = bool(disturbance)
        self.v_max = check_positive("v_max", v_max)
        self.omega_max = check_positive("omega_max", omega_max)
        th = math.radians(85.0)
        self.x_min = np.array([-2.0, 0.0, -th, -v_max, -v_max, -omega_max])
        self.x_max = np.array([2.0, 2.5, th, v_max, v_max, omega_max])
        self._check_bounds()

    def _safe_distances(self, x: np.ndarray) -> np.ndarray:
        """Safe set: the position ``(p_x, p_z)`` inside the keep-in disc of ``safe_radius``."""
        return (self.safe_radius - np.hypot(x[..., 0], x[..., 1]))[..., None]

    @property
    def hover_thrust(self) -> float:
        """Thrust per rotor that balances gravity in the nominal model."""
        return self.mass * self.gravity / 2.0

    def f(self, x):
        if isinstance(x, np.ndarray):
            out = np.zeros(x.shape)
            out[..., 0:3] = x[..., 3:6]
            out[..., 4] = -self.gravity
            return out
        lib = _lib(x)
        zero = lib.zeros_like(x[..., 0])
        return lib.stack([x[..., 3], x[..., 4], x[..., 5], zero, zero - self.gravity, zero], -1)

    def g(self, x):
        k = self.arm / self.inertia
        if isinstance(x, np.ndarray):
            th = x[..., 2]
            out = np.zeros(x.shape[:-1] + (6, 2))
            out[..., 3, :] = (-np.sin(th) / self.mass)[..., None]
            out[..., 4, :] = (np.cos(th) / self.mass)[..., None]
            out[..., 5, 0], out[..., 5, 1] = -k, k
            return out
        lib = _lib(x)
        th = x[..., 2]
        zero = lib.zeros_like(th)
        s, c = -lib.sin(th) / self.mass, lib.cos(th) / self.mass
        rows = [
            lib.stack([zero, zero], -1),
            lib.stack([zero, zero], -1),
            lib.stack([zero, zero], -1),
            lib.stack([s, s], -1),
            lib.stack([c, c], -1),
            lib.stack([zero - k, zero + k], -1),
        ]
        return lib.stack(rows, -2)

    def nominal_rate(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        out = np.empty(x.shape)
        out[..., 0:3] = x[..., 3:6]
        th = x[..., 2]
        total = (u[0] + u[1]) / self.mass
        out[..., 3] = -np.sin(th) * total
        out[..., 4] = np.cos(th) * total - self.gravity
        out[..., 5] = (u[1] - u[0]) * self.arm / self.inertia
        return out

    def true_disturbance(self, x, u):
        if isinstance(x, np.ndarray) and u.ndim == 1:  # fast path for simulation
            th, vx, vz = x[..., 2], x[..., 3], x[..., 4]
            total = -self.thrust_loss * (u[0] + u[1]) / self.mass
            out = np.zeros(x.shape)
            out[..., 3] = -np.sin(th) * total - self.drag * vx * np.abs(vx) + self.wind[0]
            out[..., 4] = np.cos(th) * total - self.drag * vz * np.abs(vz) + self.wind[1]
            out[..., 5] = -self.thrust_loss * (u[1] - u[0]) * self.arm / self.inertia
            return out
        lib = _lib(x)
        th, vx, vz = x[..., 2], x[..., 3], x[..., 4]
        loss1, loss2 = -self.thrust_loss * u[..., 0], -self.thrust_loss * u[..., 1]
        total = (loss1 + loss2) / self.mass
        zero = lib.zeros_like(th)
        ax = -lib.sin(th) * total - self.drag * vx * lib.abs(vx) + self.wind[0]
        az = lib.cos(th) * total - self.drag * vz * lib.abs(vz) + self.wind[1]
        alpha = (loss2 - loss1) * self.arm / self.inertia
        return lib.stack([zero, zero, zero, ax, az, zero + alpha], -1)


def simulate_step(
    model: ControlAffineModel, x, u, dt: float | None = None, disturbance=True, substeps: int = 4
):
    """Integrate ``model`` over ``dt`` (default ``model.dt``) with ``u`` held constant: classical
    RK4 in ``substeps`` sub-steps. Works on a state ``(n,)`` or a batch ``(B, n)``;
    ``disturbance`` as in :meth:`ControlAffineModel.dynamics`."""
    dt = model.dt if dt is None else dt
    h = dt / substeps
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    for _ in range(substeps):
        k1 = model.dynamics(x, u, disturbance)
        k2 = model.dynamics(x + 0.5 * h * k1, u, disturbance)
        k3 = model.dynamics(x + 0.5 * h * k2, u, disturbance)
        k4 = model.dynamics(x + h * k3, u, disturbance)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x
