"""Robust unicycle safety filter: a drift-cancelling, stopping backup and the certificate it gives,
for any command sequence, also with latency.

The unicycle's slip class (``d = -s cos(theta) [cos theta, sin theta]``, ``s in [0, s_max]``)
vanishes at headings ``theta = +-pi/2``. The *backup* drives at ``v = (s_max / 2) cos(theta)``
(cancelling the class's mid drift: the true speed along the heading is then within
``+-(s_max / 2) |cos theta|``) and turns at ``omega_b`` towards the nearest such heading, where it
stands still. Along the backup the vehicle travels at most

    D(theta) = kappa (1 - |sin theta|) + (s_max / 2) dt |cos theta|,   kappa = (s_max / 2) / omega_b

(the first term integrates the residual drift over the turn, the second covers the last, clipped
step of the turn, over which the commanded speed is held). So

    W(x) = min_i (|p - c_i| - margin r_i) - D(theta) >= 0

is kept by the backup from any state where it holds (``|p - c_i|`` is 1-Lipschitz), and the set
``{W >= 0}`` lies outside every margin disc. One filter step accepts a command iff, for every slip
of the class, the position at the next measurement is outside every margin disc and ``W >= 0``
where the *next* command starts acting (``latency`` after the next measurement). Positions under
a held command are exact closed forms, affine in the slip: the reachable positions are a segment,
and its distance to each centre is exact. A latency window ``[latency_min, latency]`` is
covered at nodes with the position's and ``D``'s rates bounding the gaps.
"""

from __future__ import annotations

import math
import time

import numpy as np

from dobcbf._validate import check_finite_array, check_nonnegative
from dobcbf.models import Unicycle

LATENCY_NODES = 11  # nodes of a latency window (its ends included): the gap between them is paid


def _drift_integrals(theta, omega, s):
    """``E1 = int_0^s (cos, sin)(theta + omega t) dt`` and ``E2 = int_0^s cos(.) (cos, sin)(.)
    dt`` in closed form (``omega -> 0`` by the series' first terms), each ``(..., 2)``."""
    theta, omega = np.asarray(theta, float), np.asarray(omega, float)
    s = np.asarray(s, float)
    small = np.abs(omega * s) < 1e-6
    w = np.where(small, 1.0, omega)
    th1 = theta + omega * s
    e1 = np.stack([(np.sin(th1) - np.sin(theta)) / w, (np.cos(theta) - np.cos(th1)) / w], -1)
    e2 = np.stack(
        [
            0.5 * s + (np.sin(2 * th1) - np.sin(2 * theta)) / (4 * w),
            (np.cos(2 * theta) - np.cos(2 * th1)) / (4 * w),
        ],
        -1,
    )
    mid = theta + 0.5 * omega * s  # |error| of the midpoint rule <= |omega| s^3 / 24 ... tiny
    c, sn = np.cos(mid), np.sin(mid)
    e1_small = np.stack([c * s, sn * s], -1)
    e2_small = np.stack([c * c * s, c * sn * s], -1)
    return np.where(small[..., None], e1_small, e1), np.where(small[..., None], e2_small, e2)


def _segment_distance(c, a, b):
    """Distance from points ``c (..., 2)`` to the segments ``[a, b]`` (``(..., 2)`` each)."""
    ab = b - a
    den = np.maximum(np.sum(ab * ab, -1), 1e-300)
    t = np.clip(np.sum((c - a) * ab, -1) / den, 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * ab - c, axis=-1)


class RobustUnicycleFilter:
    """The unicycle's robust configuration (``DobCbfFilter.for_model(Unicycle(),
    config="robust")``): same interface as the other filters (``reset``, ``step``,
    ``certified_set``, ``sample_certified``).

    Policy: ``u_rl`` in the box whose worst case passes is returned unchanged; otherwise the
    passing input of a fixed grid over the box (plus the backup) closest to ``u_rl`` is moved
    towards it by bisection (``"solved"``); nothing passes (only outside the certified set): the
    backup, ``"infeasible_relaxed"`` with ``slack = -W`` of its worst case."""

    backend = "python"  # the numpy reference (dobcbf.core.CoreFilter: "c")

    config = "robust"

    def __init__(
        self,
        model: Unicycle,
        slip_max: float = 0.4,
        margin: float = 1.2,
        turn_rate: float | None = None,
        latency: float = 0.0,
        latency_min: float = 0.0,
        state_error=None,
        grid: int = 9,
        bisection_steps: int = 5,
        observer=None,
    ):
        if not isinstance(model, Unicycle):
            raise ValueError(
                f"the robust unicycle filter needs a Unicycle, got {type(model).__name__}"
            )
        self.model = model
        self.slip_max = check_nonnegative("slip_max", slip_max)
        self.margin = float(margin)
        if not math.isfinite(self.margin) or self.margin < 1.0:
            raise ValueError(f"margin must be >= 1 (a factor on the radii), got {margin!r}")
        w_max = float(model.u_max[1])
        self.turn_rate = 0.9 * w_max if turn_rate is None else float(turn_rate)
        if not 0.0 < self.turn_rate <= w_max:
            raise ValueError(f"turn_rate must be in (0, {w_max}], got {turn_rate!r}")
        half = 0.5 * self.slip_max
        if half > model.u_max[0] or -half < model.u_min[0]:
            raise ValueError("the backup's speed (slip_max / 2) must lie in the speed limits")
        self.kappa = half / self.turn_rate
        self.latency = check_nonnegative("latency", latency)
        if self.latency > model.dt * (1 + 1e-12):
            raise ValueError(
                f"latency must be at most dt = {model.dt} s for the unicycle "
                f"(one command in the pipeline), got {latency!r}"
            )
        lmin = check_nonnegative("latency_min", latency_min)
        if lmin > self.latency:
            raise ValueError(f"latency_min ({lmin!r}) must not exceed latency ({latency!r})")
        self.latency_min = lmin
        if state_error is None:
            self.state_error = np.zeros(3)
        else:
            self.state_error = check_finite_array("state_error", state_error, (model.n,))
            if np.any(self.state_error < 0):
                raise ValueError(
                    f"state_error must be >= 0 per state, got {self.state_error.tolist()}"
                )
        self.centres = model.obstacles[:, :2]
        self.radii = self.margin * model.obstacles[:, 2]
        g = np.linspace(0.0, 1.0, int(grid))
        lo, hi = np.asarray(model.u_min, float), np.asarray(model.u_max, float)
        vv, ww = np.meshgrid(lo[0] + g * (hi[0] - lo[0]), lo[1] + g * (hi[1] - lo[1]))
        self.grid = np.column_stack([vv.ravel(), ww.ravel()])
        self.bisection_steps = int(bisection_steps)
        self.observer = observer
        self._lo, self._hi = lo, hi
        self._pending = np.zeros(2)
        self._x0 = None
        nodes = LATENCY_NODES if self.latency > self.latency_min else 1
        self._lat_nodes = np.linspace(self.latency_min, self.latency, nodes)

    # ---- the certificate ---------------------------------------------------------------------
    def travel_bound(self, theta):
        """``D(theta)``: how far the backup can still travel from heading ``theta``."""
        c, s = np.abs(np.cos(theta)), np.abs(np.sin(theta))
        return self.kappa * (1.0 - s) + 0.5 * self.slip_max * self.model.dt * c

    def clearance(self, p):
        """``min_i (|p - c_i| - margin r_i)`` of positions ``p (..., 2)``."""
        d = np.linalg.norm(np.asarray(p, float)[..., None, :] - self.centres, axis=-1)
        return np.min(d - self.radii, -1)

    def value(self, x):
        """``W(x)``; ``x`` is certified (ideal loop) iff ``W(x) >= 0``."""
        x = np.asarray(x, float)
        return self.clearance(x[..., :2]) - self.travel_bound(x[..., 2])

    def backup(self, theta):
        """The backup command at heading ``theta``: ``(s_max / 2) cos(theta)`` and a turn towards
        the nearest heading with ``cos = 0`` (clipped to land on it within one step)."""
        theta = np.asarray(theta, float)
        target = np.where(np.sin(theta) >= 0, 0.5 * math.pi, -0.5 * math.pi)
        err = (target - theta + math.pi) % (2 * math.pi) - math.pi
        w = np.clip(err / self.model.dt, -self.turn_rate, self.turn_rate)
        return np.stack([0.5 * self.slip_max * np.cos(theta), w], -1)

    def _phase(self, p, theta, v, w, s):
        """Positions after holding ``(v, omega)`` for ``s`` from ``(p, theta)``: the segment
        end points at slip 0 and ``s_max``, and the new heading."""
        e1, e2 = _drift_integrals(theta, w, s)
        a = p + v[..., None] * e1
        return a, a - self.slip_max * e2, theta + w * s

    def worst_margin(self, x, u, pending):
        """The step's test value for states ``x (..., 3)``, commands ``u (..., 2)`` and the pending
        command ``pending (..., 2)``, over the class, the latency window and the measurement error
        (``>= 0``: accepted): the least of the clearance at the next measurement and ``W`` where
        the next command starts."""
        x, u, pending = (np.asarray(a, float) for a in (x, u, pending))
        dt, e = self.model.dt, self.state_error
        p, th = x[..., :2], x[..., 2]
        vp, wp, v, w = pending[..., 0], pending[..., 1], u[..., 0], u[..., 1]
        shape = np.broadcast_shapes(th.shape, v.shape)
        worst_m, worst_s = np.full(shape, np.inf), np.full(shape, np.inf)
        for ell in self._lat_nodes:
            a1, b1, th1 = self._phase(p, th, vp, wp, ell)
            # the next measurement: the new command for dt - ell after the switch
            a2, b2, _ = self._phase(np.zeros(2), th1, v, w, dt - ell)
            m_a, m_b = a1 + a2, b1 + b2
            # where the next command starts: the new command for a whole dt (switch to switch)
            a3, b3, th3 = self._phase(np.zeros(2), th1, v, w, dt)
            s_a, s_b = a1 + a3, b1 + b3
            clear_m = np.min(
                _segment_distance(self.centres, m_a[..., None, :], m_b[..., None, :]) - self.radii,
                -1,
            )
            clear_s = np.min(
                _segment_distance(self.centres, s_a[..., None, :], s_b[..., None, :]) - self.radii,
                -1,
            )
            worst_m = np.minimum(worst_m, clear_m)
            worst_s = np.minimum(worst_s, clear_s - self.travel_bound(th3))
        # Gaps between latency nodes (by the rates in the latency: the measurement time is fixed,
        # so its position moves only by the difference of the two commands; the next switch
        # moves with the latency) and the measurement error (Lipschitz bounds).
        sm = self.slip_max
        d_lip = self.kappa + 0.5 * sm * dt  # |dD / dtheta|
        if len(self._lat_nodes) > 1:
            half = 0.5 * (self._lat_nodes[1] - self._lat_nodes[0])
            rate_m = np.abs(vp - v) + (np.abs(v) + sm) * np.abs(wp - w) * dt
            rate_s = np.abs(vp) + np.abs(v) + 2 * sm + (np.abs(v) + sm) * np.abs(wp - w) * dt
            worst_m = worst_m - half * rate_m
            worst_s = worst_s - half * (rate_s + d_lip * np.abs(wp))
        speed = np.abs(vp) + np.abs(v) + 2.0 * sm
        horizon = self.latency + dt
        err = math.hypot(e[0], e[1]) + e[2] * (horizon * speed + d_lip)
        return np.minimum(worst_m, worst_s) - err

    # ---- sets -------------------------------------------------------------------------------
    def certified_set(self, x, u_applied=None) -> bool:
        """Whether ``x`` is certified: ``W >= 0`` for the ideal loop; with latency or measurement
        error, the backup passes the step's test from ``x`` with ``u_applied`` pending (default:
        standing still, ``(0, 0)``)."""
        x = check_finite_array("x", x, (self.model.n,))
        return bool(self.certified_mask(x[None], u_applied)[0])

    def certified_mask(self, xs, u_applied=None) -> np.ndarray:
        xs = np.asarray(xs, float)
        pend = np.zeros(2) if u_applied is None else np.asarray(u_applied, float)
        if self.latency == 0.0 and not np.any(self.state_error):
            return self.value(xs) >= 0.0
        th_switch = xs[:, 2] + pend[1] * self.latency
        first = self.switch_value(xs, pend) >= 0.0  # the first switch: no earlier step checked it
        return first & (self.worst_margin(xs, self.backup(th_switch), pend) >= 0)

    def switch_value(self, x, pending):
        """The least ``W`` where the first returned command starts acting, with ``pending``
        acting until then (over the class, the latency window, the measurement error)."""
        x, pending = np.asarray(x, float), np.asarray(pending, float)
        p, th = x[..., :2], x[..., 2]
        vp, wp = pending[..., 0], pending[..., 1]
        worst = np.full(np.broadcast_shapes(th.shape, vp.shape), np.inf)
        for ell in self._lat_nodes:
            a, b, th1 = self._phase(p, th, vp, wp, ell)
            clear = np.min(
                _segment_distance(self.centres, a[..., None, :], b[..., None, :]) - self.radii, -1
            )
            worst = np.minimum(worst, clear - self.travel_bound(th1))
        d_lip = self.kappa + 0.5 * self.slip_max * self.model.dt
        speed = np.abs(vp) + self.slip_max
        gap = 0.0
        if len(self._lat_nodes) > 1:
            gap = 0.5 * (self._lat_nodes[1] - self._lat_nodes[0]) * (speed + d_lip * np.abs(wp))
        e = self.state_error
        err = math.hypot(e[0], e[1]) + e[2] * (self.latency * speed + d_lip)
        return worst - gap - err

    def sample_certified(self, rng: np.random.Generator, size: int = 1) -> np.ndarray:
        """``size`` certified poses drawn uniformly in the arena."""
        m, out = self.model, np.empty((0, 3))
        for _ in range(200):
            n = 4 * (size - len(out)) + 16
            xs = np.column_stack(
                [
                    rng.uniform(m.x_min[0], m.x_max[0], n) * 0.9,
                    rng.uniform(m.x_min[1], m.x_max[1], n) * 0.9,
                    rng.uniform(-math.pi, math.pi, n),
                ]
            )
            out = np.vstack([out, xs[self.certified_mask(xs)]])
            if len(out) >= size:
                return out[:size]
        raise ValueError(f"could not sample {size} certified states")

    # ---- the filter -------------------------------------------------------------------------
    def reset(self, x0, u_applied=None) -> None:
        self._x0 = check_finite_array("x0", x0, (self.model.n,))
        if self.observer is not None:
            self.observer.reset(self._x0)
        self._pending = (
            np.zeros(2)
            if u_applied is None
            else check_finite_array("u_applied", u_applied, (self.model.m,))
        )
        self._u_prev = None

    def step(self, x, u_rl):
        if self._x0 is None:
            raise RuntimeError("RobustUnicycleFilter.step called before reset(x0)")
        x = check_finite_array("x", x, (self.model.n,))
        u_rl = check_finite_array("u_rl", u_rl, (self.model.m,))
        t0 = time.perf_counter()
        if self.observer is not None:
            d_hat = self.observer.update(x, self._u_prev)
            bound = self.observer.bound(self.observer.t)
        else:
            d_hat, bound = np.zeros(self.model.n), 0.0
        t1 = time.perf_counter()
        u, status, slack = (a[0] for a in self.decide(x[None], u_rl[None], self._pending[None]))
        t2 = time.perf_counter()
        self._pending, self._u_prev = u.copy(), u.copy()
        w = float(self.value(x))
        info = {
            "h": np.array([float(self.clearance(x[:2]))]),
            "d_hat": d_hat,
            "bound": bound,
            "intervened": status != "unchanged",
            "slack": float(slack),
            "status": str(status),
            "solve_us": (t2 - t1) * 1e6,
            "step_us": (time.perf_counter() - t0) * 1e6,
            "margin": w,
        }
        return u, info

    def decide(self, x, u_rl, pending):
        """The decision for a batch (``x (B, 3)``, ``u_rl (B, 2)``, ``pending (B, 2)``) ->
        ``(u (B, 2), status (B,), slack (B,))``; stateless, so a sweep may call it at once."""
        B = len(x)
        in_box = np.all((u_rl >= self._lo) & (u_rl <= self._hi), -1)
        ok = in_box & (self.worst_margin(x, u_rl, pending) >= 0)
        u = u_rl.copy()
        status = np.full(B, "unchanged", dtype=object)
        slack = np.zeros(B)
        bad = np.nonzero(~ok)[0]
        if bad.size == 0:
            return u, status, slack
        xb, pb = x[bad], pending[bad]
        th_switch = xb[:, 2] + pb[:, 1] * 0.5 * (self.latency + self.latency_min)
        back = self.backup(th_switch)
        cands = np.concatenate(
            [np.broadcast_to(self.grid, (bad.size, *self.grid.shape)), back[:, None, :]], 1
        )
        wm = self.worst_margin(xb[:, None, :], cands, pb[:, None, :])
        target = np.clip(u_rl[bad], self._lo, self._hi)
        dist = np.sum((cands - target[:, None, :]) ** 2, -1)
        dist = np.where(wm >= 0, dist, np.inf)
        best = np.argmin(dist, -1)
        rows = np.arange(bad.size)
        has = np.isfinite(dist[rows, best])
        lo = cands[rows, best]
        lo = np.where(has[:, None], lo, back)
        a_lo, a_hi = np.zeros(bad.size), np.ones(bad.size)
        for _ in range(self.bisection_steps):
            mid = 0.5 * (a_lo + a_hi)
            um = lo + mid[:, None] * (target - lo)
            passed = has & (self.worst_margin(xb, um, pb) >= 0)
            a_lo, a_hi = np.where(passed, mid, a_lo), np.where(passed, a_hi, mid)
        u[bad] = lo + a_lo[:, None] * (target - lo)
        status[bad] = np.where(has, "solved", "infeasible_relaxed")
        slack[bad] = np.where(has, 0.0, np.maximum(-self.worst_margin(xb, back, pb), 0.0))
        return u, status, slack


def robust_unicycle_filter(model: Unicycle, **params) -> RobustUnicycleFilter:
    """The unicycle's robust configuration; ``observer=False`` runs none (diagnostics only: the
    certificate uses the slip class, not the estimate)."""
    from dobcbf.filter import DEFAULT_BOUNDS
    from dobcbf.observer import DisturbanceObserver

    use_obs = params.pop("observer", True)
    obs = None
    if use_obs:
        b = DEFAULT_BOUNDS["Unicycle"]
        obs = DisturbanceObserver(model, gamma=b["gamma"], theta=b["theta"])
    try:
        return RobustUnicycleFilter(model, observer=obs, **params)
    except TypeError as exc:
        raise ValueError(f"unknown robust unicycle parameter: {exc}") from None
