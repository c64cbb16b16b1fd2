"""Barrier functions, the high-order sequence ``phi_i`` (paper eq. 4) and DOB-CBF rows (eqs. 10-11).

For a barrier ``h`` of relative degree ``m``:
``phi_0 = h``, ``phi_i = L_f phi_{i-1} + beta_i(phi_{i-1})`` (the input and, by Assumption 2, the
disturbance do not appear before order ``m``). Along the true dynamics
``phi_{m-1}_dot = grad(phi_{m-1}) . (f + g u + d)``, so with ``||d_hat - d|| <= delta`` the row

    L_g phi_{m-1} u + L_f phi_{m-1} + grad(phi_{m-1}) . d_hat - ||grad_c(phi_{m-1})|| delta
        + beta_m(phi_{m-1}) >= 0

implies ``phi_{m-1}_dot + beta_m(phi_{m-1}) >= 0`` (``grad_c``: the disturbance channels only;
with a per-channel bound the tightening is ``sum_j |grad_j| delta_j``). For the shipped barriers
``grad_c(phi_{m-1}) = grad_c(L_f^{m-1} h)``, which is the paper's eq. 11.

Each barrier returns ``(h, phi_{m-1}, grad phi_{m-1})``; :func:`dob_cbf_row` turns that into
``a . u + b >= 0``. Barriers never call a solver.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from dobcbf._validate import check_finite_array, check_nonnegative, check_positive
from dobcbf.models import ControlAffineModel, Quadrotor2D, Unicycle


class ClassK:
    """An extended class-K function with its derivative: the power law
    ``gain * sign(s) |s|^power`` (linear by default), or any strictly increasing callable with
    ``fn(0) = 0`` (derivative by torch autograd)."""

    def __init__(
        self, fn: float | Callable[[float], float], name: str = "class_k", power: float = 1.0
    ):
        self.power = check_positive(f"{name} power", power)
        if callable(fn):
            if power != 1.0:
                raise ValueError(f"{name}: power applies to a gain, not to a callable")
            if abs(float(fn(0.0))) > 1e-12:
                raise ValueError(f"{name} must satisfy beta(0) = 0, got beta(0) = {fn(0.0)!r}")
            self.gain = None
            self._fn = fn
        else:
            self.gain = check_positive(name, fn)
            self._fn = None

    def __call__(self, s):
        if self._fn is not None:
            return self._fn(s)
        if self.power == 1.0:
            return self.gain * s
        if isinstance(s, float):  # the filter's hot path: one row at a time
            return self.gain * math.copysign(abs(s) ** self.power, s)
        return self.gain * np.sign(s) * np.abs(s) ** self.power

    def derivative(self, s: float) -> float:
        if self._fn is None:
            if self.power == 1.0:
                return self.gain
            return self.gain * self.power * abs(float(s)) ** (self.power - 1.0)
        import torch

        t = torch.tensor(float(s), dtype=torch.float64, requires_grad=True)
        (grad,) = torch.autograd.grad(self._fn(t), t)
        return float(grad)


def _class_k_tuple(gains, m: int) -> tuple[ClassK, ...]:
    if isinstance(gains, ClassK) or callable(gains) or np.ndim(gains) == 0:
        gains = [gains] * m
    gains = list(gains)
    if len(gains) != m:
        raise ValueError(f"class_k needs {m} entries (one per order), got {len(gains)}")
    return tuple(
        g if isinstance(g, ClassK) else ClassK(g, f"class_k[{i}]") for i, g in enumerate(gains)
    )


class Barrier:
    """A barrier of relative degree ``relative_degree`` on ``model``; ``class_k`` holds
    ``beta_1 .. beta_m``. Subclasses implement ``h`` and ``top``."""

    model: ControlAffineModel
    relative_degree: int
    class_k: tuple[ClassK, ...]
    name: str = "barrier"

    def h(self, x: np.ndarray) -> float:
        raise NotImplementedError

    def top(self, x: np.ndarray, fx: np.ndarray) -> tuple[float, float, np.ndarray]:
        """``(h(x), phi_{m-1}(x), grad phi_{m-1}(x))``; ``fx = f(x)`` is passed in so it is
        computed once per step for all barriers."""
        raise NotImplementedError


class KeepInDisc(Barrier):
    """Keep the planar position inside a disc: ``h = 0.5 (r^2 - ||p - c||^2)``, relative degree 2
    for a model whose position derivative is a velocity state (the quadrotor: ``p = (p_x, p_z)``,
    ``p_dot = (v_x, v_z)``). ``phi_1 = -(p - c).v + beta_1(h)``."""

    name = "keep_in_disc"

    def __init__(
        self,
        model: ControlAffineModel,
        radius: float,
        center=(0.0, 0.0),
        class_k=20.0,
        position=(0, 1),
        velocity=(3, 4),
    ):
        self.model = model
        self.radius = check_positive("radius", radius)
        self.center = check_finite_array("center", center, (2,))
        self.relative_degree = 2
        self.class_k = _class_k_tuple(class_k, 2)
        self.pos, self.vel = list(position), list(velocity)

    def h(self, x):
        e = x[..., self.pos] - self.center
        return 0.5 * (self.radius**2 - np.sum(e * e, axis=-1))

    def top(self, x, fx):
        (i, j), (k, l) = self.pos, self.vel
        ex, ey = float(x[i]) - self.center[0], float(x[j]) - self.center[1]
        vx, vy = float(x[k]), float(x[l])
        h = 0.5 * (self.radius**2 - ex * ex - ey * ey)
        b1 = self.class_k[0]
        slope = b1.derivative(h)
        grad = np.zeros(self.model.n)
        grad[i], grad[j] = -vx - slope * ex, -vy - slope * ey
        grad[k], grad[l] = -ex, -ey
        return h, -(ex * vx + ey * vy) + b1(h), grad


class KeepOutDisc(Barrier):
    """Keep a look-ahead point ``q = p + l [cos theta, sin theta]`` out of a disc:
    ``h = 0.5 (||q - c||^2 - r^2)``, relative degree 1 with both unicycle inputs present
    (the look-ahead makes ``omega`` appear)."""

    name = "keep_out_disc"

    def __init__(
        self,
        model: ControlAffineModel,
        center,
        radius: float,
        look_ahead: float = 0.03,
        class_k=1.0,
        position=(0, 1),
        heading=2,
    ):
        self.model = model
        self.center = check_finite_array("center", center, (2,))
        self.radius = check_positive("radius", radius)
        self.look_ahead = check_nonnegative("look_ahead", look_ahead)
        self.relative_degree = 1
        self.class_k = _class_k_tuple(class_k, 1)
        self.pos, self.heading = list(position), heading

    def _offset(self, x):
        th = x[..., self.heading]
        q = x[..., self.pos] + self.look_ahead * np.stack([np.cos(th), np.sin(th)], -1)
        return q - self.center, th

    def h(self, x):
        e, _ = self._offset(x)
        return 0.5 * (np.sum(e * e, axis=-1) - self.radius**2)

    def top(self, x, fx):
        (i, j), k = self.pos, self.heading
        th = float(x[k])
        c, s = math.cos(th), math.sin(th)
        ex = float(x[i]) + self.look_ahead * c - self.center[0]
        ey = float(x[j]) + self.look_ahead * s - self.center[1]
        grad = np.zeros(self.model.n)
        grad[i], grad[j] = ex, ey
        grad[k] = self.look_ahead * (ey * c - ex * s)
        h = 0.5 * (ex * ex + ey * ey - self.radius**2)
        return h, h, grad


class AutodiffBarrier(Barrier):
    """Any user-defined ``h(x)`` (a function of a torch tensor) of any relative degree: the
    sequence ``phi_i`` and its gradient come from ``torch.func`` (nested ``jvp`` for the Lie
    derivatives along ``f``, ``grad`` for ``phi_{m-1}``). No hand-written derivatives needed;
    slower than the analytic barriers."""

    name = "autodiff"

    def __init__(
        self,
        model: ControlAffineModel,
        h: Callable,
        relative_degree: int,
        class_k=1.0,
        name: str = "autodiff",
    ):
        import torch
        import torch.func

        if not isinstance(relative_degree, int) or relative_degree < 1:
            raise ValueError(f"relative_degree must be an integer >= 1, got {relative_degree!r}")
        self.model, self.relative_degree, self.name = model, relative_degree, name
        self.class_k = _class_k_tuple(class_k, relative_degree)
        self._h = h
        self._torch = torch

        def phi(i, x):
            if i == 0:
                return h(x)
            val, lie = torch.func.jvp(lambda y: phi(i - 1, y), (x,), (model.f(x),))
            return lie + self.class_k[i - 1](val)

        m = relative_degree
        self._phi_and_grad = torch.func.grad_and_value(lambda x: phi(m - 1, x))
        self._phi = phi

    def _tensor(self, x):
        return self._torch.as_tensor(np.asarray(x, dtype=float), dtype=self._torch.float64)

    def h(self, x):
        return float(self._h(self._tensor(x)))

    def phi(self, i: int, x) -> float:
        """``phi_i(x)`` for ``0 <= i < m`` (for tests and diagnostics)."""
        return float(self._phi(i, self._tensor(x)))

    def top(self, x, fx):
        t = self._tensor(x)
        grad, val = self._phi_and_grad(t)
        return float(self._h(t)), float(val), grad.numpy()


def dob_cbf_row(
    barrier: Barrier,
    x,
    fx,
    gx,
    d_hat,
    delta: float,
    delta_vector: np.ndarray | None,
    channel_mask: np.ndarray,
):
    """The DOB-CBF row ``a . u + b >= 0`` of ``barrier`` at ``x`` (eqs. 10-12), with ``fx = f(x)``,
    ``gx = g(x)``, the estimate ``d_hat`` and its bound (scalar ``delta`` or per-channel
    ``delta_vector``). Returns ``(a, b, h(x))``."""
    h, phi, grad = barrier.top(x, fx)
    if delta_vector is not None:
        tightening = np.abs(grad) @ delta_vector
    else:
        gc = grad * channel_mask
        tightening = math.sqrt(gc @ gc) * delta
    a = grad @ gx
    b = grad @ (fx + d_hat) - tightening + barrier.class_k[-1](phi)
    return a, float(b), h


def paper_barriers(model: ControlAffineModel, **params) -> list[Barrier]:
    """The paper's barriers for a shipped model.

    Unicycle: one :class:`KeepOutDisc` per obstacle of ``model.obstacles`` with radius times
    ``margin`` (1.2), look-ahead ``look_ahead`` (0.03) and the cubic class-K
    ``gamma * h^power`` with ``gamma = 20``, ``power = 3``: all four are the authors' draft code.
    (A linear gain of 1 let the DOB bound's tightening cut commands 0.5 m outside the margin.)
    Quadrotor: :class:`KeepInDisc` of ``model.safe_radius`` with gains ``(gamma, gamma)``,
    ``gamma = 20`` (paper-parameters).
    """
    if isinstance(model, Unicycle):
        margin = check_positive("margin", params.pop("margin", 1.2))
        look = params.pop("look_ahead", 0.03)
        beta = ClassK(params.pop("gamma", 20.0), "gamma", power=params.pop("power", 3.0))
        _no_extra(params)
        return [KeepOutDisc(model, row[:2], margin * row[2], look, beta) for row in model.obstacles]
    if isinstance(model, Quadrotor2D):
        gamma = params.pop("gamma", 20.0)
        _no_extra(params)
        return [KeepInDisc(model, model.safe_radius, class_k=(gamma, gamma))]
    raise ValueError(f"no shipped barriers for {type(model).__name__}: build them yourself")


def _no_extra(params: dict) -> None:
    if params:
        raise ValueError(f"unknown barrier parameter(s): {', '.join(sorted(params))}")
