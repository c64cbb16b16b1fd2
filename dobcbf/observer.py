"""Piecewise-constant disturbance observer (paper eqs. 7-8) and its error bound (Lemma 1).

State predictor ``xhat_dot = f(x) + g(x) u + d_hat - a (xhat - x)``; at each sampling instant
``iT`` the estimate is reset to ``d_hat(iT) = -a / (exp(aT) - 1) * (xhat(iT) - x(iT))`` and held.

Between two measurements only their end points are known, so the predictor is integrated with
``x(t)`` linearly interpolated between them, in ``substeps`` sub-steps, each integrated exactly
(exponential integrator of the linear error dynamics with a forcing that is linear in time). This
is second-order accurate in the sub-step and costs one batched model evaluation per update.

The disturbance is known to enter only through ``model.disturbance_channels``; the estimate is
zero elsewhere (exact there) and the error bound covers the channel components.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dobcbf._validate import check_finite_array, check_nonnegative, check_positive
from dobcbf.models import ControlAffineModel, Quadrotor2D, Unicycle, simulate_step


def default_lipschitz(model: ControlAffineModel) -> tuple[float, float]:
    """``(l_d, b_d)`` of Assumption 1 for the shipped models' true disturbances.

    Unicycle: ``d = -slip cos(theta) [cos theta, sin theta, 0]`` has ``||d_theta|| = slip`` and
    ``||d(0)|| = slip``. Quadrotor: the authors' draft code's ``l_d = 2 drag v_max``, ``b_d = 1``
    (it covers the drag, not the input-proportional thrust loss: use an empirical bound for that).
    """
    if isinstance(model, Unicycle):
        return model.slip, model.slip
    if isinstance(model, Quadrotor2D):
        return 2.0 * model.drag * model.v_max, 1.0
    raise ValueError(f"no default l_d, b_d for {type(model).__name__}: pass l_d= and b_d=")


class DisturbanceObserver:
    """The DOB of the paper.

    ``update(x, u_prev)`` takes the new measurement and the input applied since the previous one
    and returns the estimate to use until the next measurement. ``bound(t)`` is Lemma 1's
    ``delta(t)``: ``theta`` for ``t < T`` and ``gamma(T)`` after, unless overridden by ``theta=`` /
    ``gamma=`` (e.g. the tighter empirical bound of Remark 2, see :func:`empirical_bound`).
    ``theta`` and ``gamma`` may also be per-state vectors ``(n,)`` bounding each channel's error;
    barrier rows then use the tighter ``sum_j |dphi/dx_j| delta_j`` tightening.
    """

    def __init__(
        self,
        model: ControlAffineModel,
        a: float = 1.0,
        T: float | None = None,
        l_d: float | None = None,
        b_d: float | None = None,
        gamma: float | Sequence[float] | None = None,
        theta: float | None = None,
        substeps: int = 4,
    ):
        self.model = model
        self.a = check_positive("a", a)
        self.T = check_positive("T", model.dt if T is None else T)
        if l_d is None or b_d is None:
            dl, db = default_lipschitz(model)
            l_d = dl if l_d is None else l_d
            b_d = db if b_d is None else b_d
        self.l_d = check_nonnegative("l_d", l_d)
        self.b_d = check_nonnegative("b_d", b_d)
        if not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.substeps = substeps
        self.mask = np.zeros(model.n)
        self.mask[list(model.disturbance_channels)] = 1.0

        self.lemma_theta = self.l_d * model.max_state_norm() + self.b_d
        eta = self.l_d * (model.max_nominal_rate() + self.lemma_theta)
        n = model.n
        aT = self.a * self.T
        self.lemma_gamma = (
            2.0 * math.sqrt(n) * eta * self.T
            + math.sqrt(n) * (1.0 - math.exp(-aT)) * self.lemma_theta
        )
        self.theta, self.theta_vector = self._scalar_or_channels(
            "theta", self.lemma_theta if theta is None else theta
        )
        self.gamma, self.gamma_vector = self._scalar_or_channels(
            "gamma", self.lemma_gamma if gamma is None else gamma
        )

        # Exponential-integrator weights for one sub-step h: exact for a forcing linear in time.
        h = self.T / substeps
        ah = self.a * h
        c0 = -math.expm1(-ah) / self.a
        c1 = c0 - (1.0 - math.exp(-ah) * (1.0 + ah)) / (self.a * self.a * h)
        # Unrolled over the sub-steps: xhat(T) = decay^K xhat(0) + sum_k weights[k] forcing[k].
        K = substeps
        weights = np.zeros(K + 1)
        for k in range(K):
            later = math.exp(-ah * (K - 1 - k))
            weights[k] += later * (c0 - c1)
            weights[k + 1] += later * c1
        self._weights = weights
        self._w_sum = float(weights.sum())  # = (1 - exp(-aT)) / a
        self._w_ramp = float(weights @ np.linspace(0.0, 1.0, K + 1))
        self._decay_T = math.exp(-aT)
        self._gain = self.a / math.expm1(aT)
        self._nodes = np.linspace(0.0, 1.0, substeps + 1)[:, None]
        self._started = False

    def reset(self, x0) -> None:
        """Start a new run at measured state ``x0``: ``xhat = x0``, ``d_hat = 0``, ``t = 0``."""
        x0 = check_finite_array("x0", x0, (self.model.n,))
        self.x_hat = x0.copy()
        self.x_prev = x0.copy()
        self.d_hat = np.zeros(self.model.n)
        self.steps = 0
        self._started = True

    @property
    def t(self) -> float:
        """Time since reset, in sampling periods of ``T``."""
        return self.steps * self.T

    def update(self, x, u_prev) -> np.ndarray:
        """New measurement ``x``; ``u_prev`` the input applied since the previous measurement
        (``None`` on the first call after ``reset``). Returns ``d_hat`` (a copy, shape ``(n,)``)."""
        if not self._started:
            raise RuntimeError("DisturbanceObserver.update called before reset(x0)")
        x = check_finite_array("x", x, (self.model.n,))
        if u_prev is None:
            self.x_hat = x.copy()
            self.x_prev = x.copy()
            self.d_hat = np.zeros(self.model.n)
            return self.d_hat.copy()
        u = check_finite_array("u_prev", u_prev, (self.model.m,))
        return self._propagate(x, u)

    def _propagate(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``update`` for inputs already validated (the filter's hot path)."""
        model = self.model
        step = x - self.x_prev
        xs = self.x_prev + self._nodes * step  # interpolated measurements
        # sum_k w_k (F_k + a x_k + d_hat), with sum_k w_k x_k and sum_k w_k folded into constants
        x_hat = self._decay_T * self.x_hat + self._weights @ model.nominal_rate(xs, u)
        x_hat += self._w_sum * (self.a * self.x_prev + self.d_hat) + self._w_ramp * self.a * step
        self.x_hat = x_hat
        self.d_hat = -self._gain * (x_hat - x) * self.mask
        self.x_prev = x
        self.steps += 1
        return self.d_hat.copy()

    def bound(self, t: float) -> float:
        """Lemma 1's ``delta(t)`` on ``||d_hat(t) - d(x(t))||``."""
        if not math.isfinite(t) or t < 0:
            raise ValueError(f"t must be a finite time >= 0, got {t!r}")
        return self.theta if t < self.T * (1.0 - 1e-9) else self.gamma

    def bound_vector(self, t: float) -> np.ndarray | None:
        """Per-channel bound ``|d_hat_j - d_j| <= delta_j(t)``, or ``None`` if the bound in force
        at ``t`` was given as a scalar."""
        return self.theta_vector if t < self.T * (1.0 - 1e-9) else self.gamma_vector

    def _scalar_or_channels(self, name: str, value) -> tuple[float, np.ndarray | None]:
        """A bound given as a scalar (norm bound) or a per-state vector (per-channel bounds)."""
        if np.ndim(value) == 0:
            return check_nonnegative(name, value), None
        vec = check_finite_array(name, value, (self.model.n,))
        if np.any(vec < 0):
            raise ValueError(f"{name} must be >= 0 in every channel, got {vec}")
        vec = vec * self.mask
        return float(np.linalg.norm(vec)), vec


@dataclass(frozen=True)
class EmpiricalBound:
    """Result of :func:`empirical_bound`: ``theta`` (first period, where ``d_hat = 0``) and
    ``gamma`` (``t >= T``) as norm bounds and per-channel vectors, each the worst error seen
    times ``safety_factor``."""

    theta: float
    gamma: float
    theta_vector: np.ndarray
    gamma_vector: np.ndarray
    runs: int
    steps: int


def empirical_bound(
    model: ControlAffineModel,
    disturbances: Sequence[Callable[[np.ndarray, np.ndarray], np.ndarray]],
    controller: Callable[[float, np.ndarray], np.ndarray],
    initial_states: Sequence,
    steps: int,
    a: float = 1.0,
    T: float | None = None,
    safety_factor: float = 1.5,
) -> EmpiricalBound:
    """The empirical error bound of Remark 2: simulate the plant ``f + g u + d_i`` for every
    user-supplied disturbance ``d_i(x, u)`` from every initial state under ``controller(t, x)``,
    run the observer alongside, and take the worst estimation error (times ``safety_factor``).
    """
    if not disturbances:
        raise ValueError("disturbances must hold at least one function d(x, u)")
    if int(steps) < 2:
        raise ValueError(f"steps must be >= 2, got {steps!r}")
    check_positive("safety_factor", safety_factor)
    obs = DisturbanceObserver(model, a=a, T=T)
    worst0, worst, worst0_vec, worst_vec = 0.0, 0.0, np.zeros(model.n), np.zeros(model.n)
    runs = 0

    for d_fn in disturbances:
        for x0 in initial_states:
            x = check_finite_array("initial state", x0, (model.n,))
            obs.reset(x)
            u_prev = None
            for k in range(int(steps)):
                d_hat = obs.update(x, u_prev)
                u = np.clip(controller(k * obs.T, x), model.u_min, model.u_max)
                err = (d_hat - d_fn(x, u)) * obs.mask
                if k == 0:
                    worst0 = max(worst0, float(np.linalg.norm(err)))
                    worst0_vec = np.maximum(worst0_vec, np.abs(err))
                else:
                    worst = max(worst, float(np.linalg.norm(err)))
                    worst_vec = np.maximum(worst_vec, np.abs(err))
                x = simulate_step(model, x, u, dt=obs.T, disturbance=d_fn)
                u_prev = u
            runs += 1
    return EmpiricalBound(
        theta=safety_factor * worst0,
        gamma=safety_factor * worst,
        theta_vector=safety_factor * worst0_vec,
        gamma_vector=safety_factor * worst_vec,
        runs=runs,
        steps=int(steps),
    )
