"""Robust quadrotor safety filter: a discrete-time braking certificate checked one step ahead.

The paper's keep-in barrier ignores attitude, so under the rotor limits it is not a valid CBF.
This module replaces it, for :class:`~dobcbf.models.Quadrotor2D`, by a certificate ``W(x)`` whose
sublevel set ``S = {W <= rho}`` is robustly control invariant for every disturbance of the class
:class:`DisturbanceClass` (see ``docs/robust-quadrotor.md`` for the argument):

* the keep-in disc is replaced by the inscribed regular polygon with ``facets`` sides (inradius
  ``rho = r cos(pi / facets)``); for each facet normal ``n_i`` (angle ``phi_i``)
  ``W_i = n_i.p + max(0, D_i)`` where ``D_i`` bounds the further travel along ``n_i`` of a
  two-phase manoeuvre: rotate (time ``t_i``, time-optimal at ``alpha_r``) into the attitude arc
  from which thrust and gravity brake along ``n_i`` at ``a_brake``, then brake:
  ``D_i = v_n t_i + A_i t_i^2 / 2 + kappa(v_n + A_i t_i)``, ``kappa(s) = tau s + s^2 / (2 a_brake)``
  for ``s > 0`` (``A_i``: worst outward acceleration while rotating).
* ``W = max_i W_i``; ``x in S`` iff ``W(x) <= rho`` (this is ``certified_set``).
* one filter step: the command is accepted iff the *worst-case* one-step successor (bounded
  over the whole thrust-loss interval, worst wind and drag along each normal) stays in ``S``;
  otherwise the filter picks, from a fixed candidate set over the input box, the admissible
  input closest to the command and moves it towards the command by bisection along the segment.

All pieces are closed-form, vectorised over leading axes (one call evaluates many candidates or
many rollouts), with fixed-size loops: portable to C without allocation.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from dobcbf._validate import check_finite_array, check_nonnegative, check_positive
from dobcbf.loop_bounds import (
    box_centre,
    command_start_box,
    next_measurement_box,
)
from dobcbf.models import Quadrotor2D, Unicycle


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
            raise ValueError(f"loss_intervals must be an integer in [1, 8] (the C port's "
                             f"fixed size), got {self.loss_intervals!r}")  # fmt: skip
        if not isinstance(self.bisection_steps, int) or self.bisection_steps < 0:
            raise ValueError(f"bisection_steps must be an integer >= 0, got {self.bisection_steps}")


# Width of the rate band the rotation plan keeps below the envelope's braking curve, in units
# of the worst one-step spread of the deceleration, lambda_max alpha_rot dt / (1 - lambda_max).
RATE_BAND_FACTOR = 1.5
# One rotor at this multiple of m_rot decelerates the rotation at least at alpha_rot for every
# thrust loss of the class (the fallback's envelope-following candidate, the least braking thrust).
ENVELOPE_MOMENT_FACTOR = 1.02
# What an input whose next box fails the look-ahead counts as above rho (it is not certified).
LOOKAHEAD_FAIL = 1e-6
# Estimates the class monitor tests together when the measurements are off (state_error): the
# measurement's share of the estimate telescopes over consecutive steps (see _monitor_row).
MONITOR_WINDOW = 10
# A certified successor keeps the attitude envelope by this much (rad): the plant's own rounding
# must not carry a successor planned exactly onto the envelope's edge (E = 0) just outside it.
ENVELOPE_MARGIN = 1e-9


class BrakingCertificate:
    """The certificate ``W`` of a :class:`Quadrotor2D` and its worst-case one-step successor.

    Array conventions: a state batch ``x (..., 6)``; inputs as total thrust ``T = u_1 + u_2`` and
    moment difference ``M = u_2 - u_1`` (N), broadcast against ``x[..., 0]``.
    """

    def __init__(self, model: Quadrotor2D, params: RobustParams | None = None):
        if not isinstance(model, Quadrotor2D):
            raise ValueError(
                f"the robust certificate needs a Quadrotor2D, got {type(model).__name__}"
            )
        self.model = model
        self.params = p = RobustParams() if params is None else params
        dc = p.disturbance
        self.lam_max = float(dc.thrust_loss_max)
        self.drag_max = float(dc.drag_max)
        self.wind_max = np.asarray(dc.wind_max, float)
        self.mass, self.g, self.dt = model.mass, model.gravity, model.dt
        self.k_rot = model.arm / model.inertia  # omega_dot per newton of u_2 - u_1
        # Nodes of the thrust-loss interval the successor is bounded on (as 1 - lambda).
        self._loss_step = self.lam_max / p.loss_intervals
        self._loss_factors = 1.0 - self._loss_step * np.arange(p.loss_intervals + 1)
        self.rho = model.safe_radius * math.cos(math.pi / p.facets)
        phi = 2.0 * math.pi * np.arange(p.facets) / p.facets
        self.phi = phi
        self.nx, self.nz = np.cos(phi), np.sin(phi)
        self.sx, self.sz = np.sign(self.nx), np.sign(self.nz)
        self.ax, self.az = np.abs(self.nx), np.abs(self.nz)
        self.wind_n = self.ax * self.wind_max[0] + self.az * self.wind_max[1]
        # Rotation phase: one rotor at t_rot gives at least rot_thrust_factor * alpha_rot.
        self.m_rot = p.alpha_rot / ((1.0 - self.lam_max) * self.k_rot)
        self.t_rot = p.rot_thrust_factor * self.m_rot
        if self.t_rot > min(model.u_max):
            raise ValueError(f"alpha_rot={p.alpha_rot} needs {self.t_rot:.3f} N on one rotor")
        # Worst outward acceleration while rotating at t_rot anywhere in the tilt envelope.
        ths = np.linspace(-p.tilt_max, p.tilt_max, 121)
        sn = np.sin(phi[:, None] - ths[None, :])
        push = np.max(np.where(sn > 0, sn, (1.0 - self.lam_max) * sn), -1) * self.t_rot / self.mass
        self.accel_rot = push + self.wind_n - self.g * np.sin(phi)  # (N,), drag added per state
        # Braking arc of each facet: attitudes with sin(phi - theta) <= sigma brake at a_brake
        # with one of the thrust levels (zero thrust: gravity alone), at the worst thrust loss
        # and wind. Arc: theta - phi in [-asin(sigma), pi + asin(sigma)] (all if sigma >= 1).
        # No zero-thrust (gravity alone) arc: braking at the envelope's corner needs moment,
        # and moment needs thrust, so the least braking thrust is one rotor at m_env.
        need = self.g * np.sin(phi) - self.wind_n - p.a_brake
        self.m_env = ENVELOPE_MOMENT_FACTOR * self.m_rot
        best = np.full(p.facets, -np.inf)
        for thrust in (self.m_env, self.t_rot, *p.brake_thrusts):
            f = thrust / self.mass
            best = np.maximum(best, np.where(need >= 0, need / f, need / ((1 - self.lam_max) * f)))
        self.sigma = best
        if np.any(best <= -1.0):
            bad = np.degrees(phi[best <= -1.0]).round(1).tolist()
            raise ValueError(f"no braking attitude for facets at {bad} deg: raise brake_thrusts")
        # Within the envelope |theta| <= tilt_max only one edge of an arc can matter.
        tm = p.tilt_max
        edge = np.zeros(p.facets)
        side = np.zeros(p.facets)  # +1: aligned iff theta >= edge, -1: iff theta <= edge, 0: always
        for i in range(p.facets):
            if best[i] >= 1.0:
                continue
            a0 = math.asin(best[i])
            lo = _wrap(phi[i] - a0)  # arc is [lo, lo + pi + 2 a0] (counter-clockwise)
            width = math.pi + 2 * a0
            ths_in = _wrap(ths - lo) % (2 * math.pi) <= width
            if np.all(ths_in):
                continue
            if not np.any(ths_in):
                raise ValueError(f"facet at {math.degrees(phi[i]):.1f} deg cannot brake inside "
                                 f"the tilt envelope: raise tilt_max or brake_thrusts")  # fmt: skip
            hi = _wrap(lo + width)
            if abs(lo) <= tm and abs(hi) <= tm:
                raise ValueError("a braking arc lies inside the tilt envelope: raise brake_thrusts")
            if abs(lo) <= tm + 1e-12:
                edge[i], side[i] = lo, 1.0
            else:
                edge[i], side[i] = hi, -1.0
        self.edge, self.side = edge, side
        self.partial = np.nonzero(side != 0)[0]
        self._edge_p, self._side_p = edge[self.partial], side[self.partial]
        # Distance from each arc's edge to the envelope's edge on the arc's side (> 0).
        self._env_p = tm - self._side_p * self._edge_p
        # The rotation plan rides a curve rate_band below the envelope's braking curve: with
        # the thrust loss unknown, a moment decelerates by a factor 1 / (1 - lambda_max) more
        # than at the worst loss, so the filter can hold the rate only within such a band.
        self.rate_band = (
            RATE_BAND_FACTOR * self.lam_max * p.alpha_rot * self.dt / (1 - self.lam_max)
        )
        self._u0_p = np.sqrt(2 * p.alpha_rot * self._env_p)  # envelope curve's rate at the arc
        if np.any(self._u0_p <= 2 * self.rate_band):
            raise ValueError("a braking arc is too close to the tilt envelope's edge for the "
                             "rate band: lower thrust_loss_max or raise tilt_max")  # fmt: skip
        self._lg0_p = np.log(self._u0_p - self.rate_band)
        # Facets that must rotate although gravity pulls back: their travel peaks mid-rotation.
        self._pull_back = np.nonzero((side != 0) & (self.accel_rot < 0))[0]
        self._scalar_tables()

    # ---- the certificate -------------------------------------------------------------------
    def rotation_time(self, theta, omega, e_theta=0.0, e_omega=0.0):
        """``(..., N)``: time until the attitude is *aligned* with each facet's braking arc: in
        the arc with the stopping point of full deceleration (``alpha_rot``) in it as well.

        Not aligned: the time at which the rotation plan reaches the arc's edge. The plan
        accelerates at ``alpha_rot`` towards the arc until its rate meets the *plan curve*
        ``u(psi) - rate_band`` (``u``: the envelope's braking curve, the largest rate from which
        full deceleration stops at the envelope's edge), then rides that curve; a state above
        the plan curve (in the band) rides it from where it is. The time does not grow under any
        rotation whose rate stays above the plan's, whatever the thrust loss (see the note).

        ``e_theta``, ``e_omega``: half-widths of a box of attitudes around ``(theta, omega)``;
        the time is non-increasing in ``psi`` and ``w``, so its worst over the box is at the
        corner that lowers both."""
        a, beta = self.params.alpha_rot, self.rate_band
        t = np.zeros(np.broadcast_shapes(np.shape(theta), np.shape(e_theta)) +
                     (self.params.facets,))  # fmt: skip
        sd, L = self._side_p, self._env_p
        psi = sd * (theta[..., None] - self._edge_p) - np.asarray(e_theta)[..., None]  # >= 0: in
        w = sd * omega[..., None] - np.asarray(e_omega)[..., None]
        aligned = (psi >= 0) & (psi + w * np.abs(w) / (2 * a) >= 0)
        e0 = np.maximum(w * w - 2 * a * psi, 0.0)  # rate^2 at the edge on the acceleration arc
        u = np.sqrt(2 * a * np.maximum(L - psi, 0.0))
        in_band = (psi <= 0) & (w > u - beta)
        # The acceleration parabola meets the plan curve at envelope rate u_s (rate u_s - beta).
        u_s = 0.5 * (beta + np.sqrt(np.maximum(2 * (e0 + 2 * a * L) - beta * beta, 0.0)))
        hit_acc = (np.sqrt(e0) - w) / a
        ride = self._ride_time(np.where(in_band, u, u_s))
        hit = np.where(in_band, ride,
                       np.where(L - u_s * u_s / (2 * a) >= 0, hit_acc,
                                (u_s - beta - w) / a + ride))  # fmt: skip
        # In the arc but rotating out of it: the rotation is braked inside the arc first (the
        # braking phase can run meanwhile), only the excursion outside it counts. Keeps t
        # continuous across the alignment boundary (it jumped by |omega| / alpha_rot there).
        hit = np.where(psi >= 0, hit + (w + np.sqrt(e0)) / a, hit)
        t[..., self.partial] = np.where(aligned, 0.0, hit)
        return t

    def _ride_time(self, u):
        """Time along the plan curve from envelope rate ``u`` to the arc's edge (rate ``u0``):
        ``int du u / (a (u - beta))`` (vectorised over the partial facets on axis -1)."""
        beta = self.rate_band
        lg = np.log(np.maximum(u - beta, 1e-300))
        return ((u - self._u0_p) + beta * (lg - self._lg0_p)) / self.params.alpha_rot

    def facet_values(self, x):
        """``W_i(x)``, shape ``(..., N)``."""
        x = np.asarray(x, float)
        return self._facets(x[..., 0], x[..., 1], x[..., 2], x[..., 3], x[..., 4], x[..., 5])

    def _facets(self, px, pz, theta, vx, vz, omega):
        y = px[..., None] * self.nx + pz[..., None] * self.nz  # (..., N)
        vn = vx[..., None] * self.nx + vz[..., None] * self.nz
        ix = np.maximum(0.0, -self.sx * vx[..., None])
        iz = np.maximum(0.0, -self.sz * vz[..., None])
        return self._facet_bound(y, vn, self.rotation_time(theta, omega), ix, iz)

    def _facet_bound(self, y, vn, t, ix, iz):
        """``W_i`` from its ingredients, per facet: offset ``y = n.p``, normal speed ``vn``,
        rotation time ``t`` and the inward speeds ``ix, iz`` that set the drag bound. ``W_i``
        is non-decreasing in each of them, so upper bounds of them give an upper bound of it."""
        mg = self.params.drag_speed_margin
        ix, iz = ix + mg, iz + mg
        acc = self.accel_rot + self.drag_max * (self.ax * ix * ix + self.az * iz * iz)
        d = np.maximum(0.0, self._travel(vn, acc, t))
        j = self._pull_back  # facets whose rotation phase may pull the vehicle back inwards
        if j.size:  # (elsewhere the peak is at t: acc >= 0, or t = 0)
            vj, aj, tj = vn[..., j], acc[..., j], t[..., j]
            d[..., j] = np.maximum(d[..., j], self._travel(vj, aj, self._peak_time(vj, aj, tj)))
        return y + d

    def _travel(self, vn, acc, s):
        """Travel along the normal after rotating for ``s`` at ``acc``, plus braking from there."""
        sp = np.maximum(vn + acc * s, 0.0)
        prm = self.params
        return vn * s + 0.5 * acc * s * s + prm.tau * sp + sp * sp / (2 * prm.a_brake)

    def _peak_time(self, vn, acc, t):
        """Where ``_travel`` peaks on ``[0, t]`` when ``acc < 0`` (it is concave there for
        ``acc > -a_brake``: stationary at the speed ``q* = -acc tau / (1 + acc / a_brake)``);
        ``t`` where ``acc >= 0`` (increasing there once the speed is outward), ``0`` otherwise."""
        ab = self.params.a_brake
        pull = (acc < 0) & (acc > -ab)
        a_safe = np.where(pull, acc, -1.0)
        q = -a_safe * self.params.tau / (1 + a_safe / ab)
        s = np.clip((vn - q) / -a_safe, 0.0, t)
        return np.where(acc >= 0, t, np.where(pull, s, 0.0))

    def value(self, x):
        """``W(x) = max_i W_i(x)``; ``x`` is certified iff ``W(x) <= rho`` and ``E(x) <= 0``."""
        return np.max(self.facet_values(x), -1)

    def envelope(self, theta, omega):
        """Attitude envelope ``E <= 0``: ``|theta|`` and the attitude where full deceleration
        ``alpha_rot`` would stop the rotation both within ``tilt_max``."""
        stop = theta + omega * np.abs(omega) / (2 * self.params.alpha_rot)
        return np.maximum(np.abs(theta), np.abs(stop)) - self.params.tilt_max

    def contains(self, x):
        """Membership of the certified set ``S = {W <= rho, E <= 0}`` (vectorised)."""
        x = np.asarray(x, float)
        return (self.value(x) <= self.rho) & (self.envelope(x[..., 2], x[..., 5]) <= 0)

    def margin(self, x):
        """``min(rho - W(x), -E(x))``: >= 0 exactly on the certified set."""
        x = np.asarray(x, float)
        return np.minimum(self.rho - self.value(x), -self.envelope(x[..., 2], x[..., 5]))

    def envelope_ok(self, x, moment, err=None):
        """Whether the successor's attitude stays in the envelope for both thrust-loss
        extremes (the attitude part of :meth:`successor_value`, cheap); over the box
        ``x +- err`` if given."""
        dt = self.dt
        th, om = x[..., 2, None], x[..., 5, None]
        alpha = (self.k_rot * np.asarray(moment, float))[..., None] * np.array(
            [1.0, 1.0 - self.lam_max]
        )
        th1, om1 = th + om * dt + 0.5 * dt * dt * alpha, om + alpha * dt
        if err is None:
            e = self.envelope(th1, om1)
        else:
            err = np.asarray(err, float)
            e_om = err[..., 5, None]
            e = self.box_envelope(th1, om1, err[..., 2, None] + dt * e_om, e_om)
        return np.all(e <= -ENVELOPE_MARGIN, -1)

    # ---- worst-case successor --------------------------------------------------------------
    def successor_value(self, x, thrust, moment, err=None):
        """Worst ``W`` one step of ``dt`` after ``x`` with ``(T, M)`` held, over the class: every
        thrust loss in ``[0, lambda_max]``, wind and drag at their worst along each normal;
        ``+inf`` where a successor leaves the attitude envelope. Plus ``integration_margin``,
        which covers the error of Simpson's rule over the step.

        The loss interval is cut into ``loss_intervals`` pieces. On each piece ``W_i`` is bounded
        by its value at upper bounds of its ingredients (it is non-decreasing in each): the
        offset and normal speed, by the larger end plus the chord gap of their bounded curvature
        in ``lambda``; the rotation time, by the larger end (it is monotone in ``lambda``); the
        inward speeds, by the velocity's range over the piece (see the design note).

        ``err`` (``(..., 6)``, optional): half-widths of a box of initial states around ``x``
        (:mod:`dobcbf.loop_bounds`: latency, measurement error); the value then bounds every
        state of the box. Offset and speeds are affine in the initial position and velocity;
        the attitude successor moves by at most ``e_theta + s e_omega`` at time ``s``, and the
        thrust direction's projection ``sin(phi - theta)`` is 1-Lipschitz in it."""
        if err is not None:
            return self._box_successor_value(x, thrust, moment, err)
        dt, g = self.dt, self.g
        x = np.asarray(x, float)
        thrust, moment = np.asarray(thrust, float), np.asarray(moment, float)
        lamf = self._loss_factors  # 1 - lambda at the nodes, (K + 1,)
        th, om = x[..., 2, None], x[..., 5, None]
        vx, vz = x[..., 3, None], x[..., 4, None]
        km = self.k_rot * moment
        alpha = km[..., None] * lamf
        th1 = th + om * dt + 0.5 * dt * dt * alpha
        om1 = om + alpha * dt
        thh = th + 0.5 * om * dt + 0.125 * dt * dt * alpha
        f = (thrust / self.mass)[..., None] * lamf
        s0, c0 = np.sin(th), np.cos(th)
        sh, ch = np.sin(thh), np.cos(thh)
        s1, c1 = np.sin(th1), np.cos(th1)
        # Simpson's rule for the thrust direction (-sin, cos) over the step.
        k1, k2 = f * (dt / 6.0), f * (dt * dt / 6.0)
        vx1 = vx - k1 * (s0 + 4.0 * sh + s1)
        vz1 = vz + k1 * (c0 + 4.0 * ch + c1) - g * dt
        px1 = x[..., 0, None] + vx * dt - k2 * (s0 + 2.0 * sh)
        pz1 = x[..., 1, None] + vz * dt + k2 * (c0 + 2.0 * ch) - 0.5 * g * dt * dt
        dp, dv = self._chord_gaps(thrust, km)
        dp, dv = dp[..., None], dv[..., None]
        # Per piece: the velocity's range and the inward speeds it allows.
        vx_lo = np.minimum(vx1[..., :-1], vx1[..., 1:]) - dv
        vx_hi = np.maximum(vx1[..., :-1], vx1[..., 1:]) + dv
        vz_lo = np.minimum(vz1[..., :-1], vz1[..., 1:]) - dv
        vz_hi = np.maximum(vz1[..., :-1], vz1[..., 1:]) + dv
        ix = np.maximum(0.0, np.maximum(-self.sx * vx_lo[..., None], -self.sx * vx_hi[..., None]))
        iz = np.maximum(0.0, np.maximum(-self.sz * vz_lo[..., None], -self.sz * vz_hi[..., None]))
        # Worst disturbance along each normal: the wind box, plus drag pushing outward only on
        # components moving inward (speed over the step bounded by its two ends).
        qx = np.maximum(ix, -self.sx * vx[..., None])
        qz = np.maximum(iz, -self.sz * vz[..., None])
        d_n = self.wind_n + self.drag_max * (self.ax * qx * qx + self.az * qz * qz)
        y = px1[..., None] * self.nx + pz1[..., None] * self.nz  # (..., K + 1, N)
        vn = vx1[..., None] * self.nx + vz1[..., None] * self.nz
        t = self.rotation_time(th1, om1)
        y_up = np.maximum(y[..., :-1, :], y[..., 1:, :]) + dp[..., None] + 0.5 * dt * dt * d_n
        vn_up = np.maximum(vn[..., :-1, :], vn[..., 1:, :]) + dv[..., None] + dt * d_n
        t_up = np.maximum(t[..., :-1, :], t[..., 1:, :])
        w = np.max(self._facet_bound(y_up, vn_up, t_up, ix, iz), (-2, -1))
        # The attitude successor is monotone in lambda: the envelope holds at both ends iff
        # it holds on the whole interval.
        e = np.maximum(self.envelope(th1[..., 0], om1[..., 0]),
                       self.envelope(th1[..., -1], om1[..., -1]))  # fmt: skip
        w = np.where(e <= -ENVELOPE_MARGIN, w, np.inf)
        return w + self.params.integration_margin

    def _box_successor_value(self, x, thrust, moment, err):
        """:meth:`successor_value` over the box ``x +- err`` (see there)."""
        dt, g = self.dt, self.g
        x = np.asarray(x, float)
        err = np.asarray(err, float)
        thrust, moment = np.asarray(thrust, float), np.asarray(moment, float)
        lamf = self._loss_factors
        th, om = x[..., 2, None], x[..., 5, None]
        vx, vz = x[..., 3, None], x[..., 4, None]
        e_px, e_pz, e_th = err[..., 0, None], err[..., 1, None], err[..., 2, None]
        e_vx, e_vz, e_om = err[..., 3, None], err[..., 4, None], err[..., 5, None]
        km = self.k_rot * moment
        alpha = km[..., None] * lamf
        th1 = th + om * dt + 0.5 * dt * dt * alpha
        om1 = om + alpha * dt
        thh = th + 0.5 * om * dt + 0.125 * dt * dt * alpha
        e_th1, e_thh = e_th + dt * e_om, e_th + 0.5 * dt * e_om
        f = (np.maximum(thrust, 0.0) / self.mass)[..., None] * lamf
        s0, c0 = np.sin(th), np.cos(th)
        sh, ch = np.sin(thh), np.cos(thh)
        s1, c1 = np.sin(th1), np.cos(th1)
        k1, k2 = f * (dt / 6.0), f * (dt * dt / 6.0)
        vx1 = vx - k1 * (s0 + 4.0 * sh + s1)
        vz1 = vz + k1 * (c0 + 4.0 * ch + c1) - g * dt
        px1 = x[..., 0, None] + vx * dt - k2 * (s0 + 2.0 * sh)
        pz1 = x[..., 1, None] + vz * dt + k2 * (c0 + 2.0 * ch) - 0.5 * g * dt * dt
        # How far the thrust's contribution along any unit direction can move over the box.
        dir_v = k1 * (e_th + 4.0 * e_thh + e_th1)
        dir_p = k2 * (e_th + 2.0 * e_thh)
        evx1, evz1 = e_vx + dir_v, e_vz + dir_v  # (..., K + 1)
        dp, dv = self._chord_gaps(thrust, km)
        dp, dv = dp[..., None], dv[..., None]
        ex_p = np.maximum(evx1[..., :-1], evx1[..., 1:])
        ez_p = np.maximum(evz1[..., :-1], evz1[..., 1:])
        vx_lo = np.minimum(vx1[..., :-1], vx1[..., 1:]) - dv - ex_p
        vx_hi = np.maximum(vx1[..., :-1], vx1[..., 1:]) + dv + ex_p
        vz_lo = np.minimum(vz1[..., :-1], vz1[..., 1:]) - dv - ez_p
        vz_hi = np.maximum(vz1[..., :-1], vz1[..., 1:]) + dv + ez_p
        ix = np.maximum(0.0, np.maximum(-self.sx * vx_lo[..., None], -self.sx * vx_hi[..., None]))
        iz = np.maximum(0.0, np.maximum(-self.sz * vz_lo[..., None], -self.sz * vz_hi[..., None]))
        qx = np.maximum(ix, -self.sx * vx[..., None] + e_vx[..., None])
        qz = np.maximum(iz, -self.sz * vz[..., None] + e_vz[..., None])
        d_n = self.wind_n + self.drag_max * (self.ax * qx * qx + self.az * qz * qz)
        y = px1[..., None] * self.nx + pz1[..., None] * self.nz  # (..., K + 1, N)
        vn = vx1[..., None] * self.nx + vz1[..., None] * self.nz
        # The box's spread along each normal: position and velocity, and the thrust direction.
        y_e = (self.ax * (e_px + dt * e_vx)[..., None] + self.az * (e_pz + dt * e_vz)[..., None]
               + dir_p[..., None])  # fmt: skip
        v_e = self.ax * e_vx[..., None] + self.az * e_vz[..., None] + dir_v[..., None]
        y, vn = y + y_e, vn + v_e
        t = self.rotation_time(th1, om1, e_th1, np.broadcast_to(e_om, e_th1.shape))
        y_up = np.maximum(y[..., :-1, :], y[..., 1:, :]) + dp[..., None] + 0.5 * dt * dt * d_n
        vn_up = np.maximum(vn[..., :-1, :], vn[..., 1:, :]) + dv[..., None] + dt * d_n
        t_up = np.maximum(t[..., :-1, :], t[..., 1:, :])
        w = np.max(self._facet_bound(y_up, vn_up, t_up, ix, iz), (-2, -1))
        e = np.maximum(self.box_envelope(th1[..., 0], om1[..., 0], e_th1[..., 0], e_om[..., 0]),
                       self.box_envelope(th1[..., -1], om1[..., -1], e_th1[..., -1],
                                         e_om[..., 0]))  # fmt: skip
        w = np.where(e <= -ENVELOPE_MARGIN, w, np.inf)
        return w + self.params.integration_margin

    def box_envelope(self, theta, omega, e_theta, e_omega):
        """The worst :meth:`envelope` over the attitude box ``theta +- e_theta``,
        ``omega +- e_omega`` (the stopping attitude is increasing in both)."""
        a2 = 2 * self.params.alpha_rot
        lo_t, hi_t = theta - e_theta, theta + e_theta
        lo_w, hi_w = omega - e_omega, omega + e_omega
        s_lo, s_hi = lo_t + lo_w * np.abs(lo_w) / a2, hi_t + hi_w * np.abs(hi_w) / a2
        tilt = np.maximum(np.abs(lo_t), np.abs(hi_t))
        return np.maximum(tilt, np.maximum(np.abs(s_lo), np.abs(s_hi))) - self.params.tilt_max

    def box_contains(self, x, err):
        """Whether the whole box ``x +- err`` lies in ``S`` (``W`` is non-decreasing in the
        ingredients :meth:`_facets` bounds; the rotation time at the worst attitude corner)."""
        x, err = np.asarray(x, float), np.asarray(err, float)
        w = self.box_value(x, err)
        e = self.box_envelope(x[..., 2], x[..., 5], err[..., 2], err[..., 5])
        return (w <= self.rho) & (e <= 0)

    def box_value(self, x, err):
        """An upper bound of ``W`` over the box ``x +- err`` (see :meth:`box_contains`)."""
        x, err = np.asarray(x, float), np.asarray(err, float)
        ex, ez, eth = err[..., 0, None], err[..., 1, None], err[..., 2]
        evx, evz, eom = err[..., 3, None], err[..., 4, None], err[..., 5]
        y = x[..., 0, None] * self.nx + x[..., 1, None] * self.nz + self.ax * ex + self.az * ez
        vn = x[..., 3, None] * self.nx + x[..., 4, None] * self.nz + self.ax * evx + self.az * evz
        ix = np.maximum(0.0, -self.sx * x[..., 3, None] + evx)
        iz = np.maximum(0.0, -self.sz * x[..., 4, None] + evz)
        t = self.rotation_time(x[..., 2], x[..., 5], eth, eom)
        return np.max(self._facet_bound(y, vn, t, ix, iz), -1)

    def _chord_gaps(self, thrust, km):
        """How far the successor's offset (``dp``) and velocity (``dv``) along any unit
        direction can rise above the chord between two nodes ``d_lambda`` apart: each is
        ``f (1 - lambda) sin(phi - theta_j(lambda))`` summed with Simpson's weights, whose
        second derivative in ``lambda`` is at most ``f (2 c_j + c_j^2)``, ``c_j`` the rate at
        which ``theta_j`` moves with ``lambda`` (``k M dt^2 / 8`` mid-step, ``/ 2`` at the end);
        the gap is at most that curvature times ``d_lambda^2 / 8``."""
        dt = self.dt  # plain arithmetic: arrays (the batch) and floats (one state) alike
        f = 0.5 * (thrust + abs(thrust)) / self.mass  # thrust clipped at 0
        c_h = abs(km) * (0.125 * dt * dt)
        c_1 = abs(km) * (0.5 * dt * dt)
        curv_h, curv_1 = 2.0 * c_h + c_h * c_h, 2.0 * c_1 + c_1 * c_1
        w2 = self._loss_step**2 / 8.0
        dv = f * (dt / 6.0) * (4.0 * curv_h + curv_1) * w2
        dp = f * (dt * dt / 6.0) * (2.0 * curv_h) * w2
        return dp, dv

    # ---- the same two functions for one state in plain floats (the per-step fast path) -----
    def _scalar_tables(self):
        """Per-facet rows ``(n_x, n_z, j_x, j_z, |n_x|, |n_z|, w_n, A_i, arc)`` (``j``: index of
        the normal's sign, 0 for +, 1 for -, 2 for 0; ``arc``: the partial facets' rotation
        constants or None) and the scalar constants, built once."""
        if not hasattr(self, "_tab"):
            rows = zip(self.partial, self._edge_p, self._side_p, self._env_p, self._u0_p,
                       self._lg0_p)  # fmt: skip
            side = {int(i): tuple(map(float, r)) for i, *r in rows}
            sign_index = {1.0: 0, -1.0: 1, 0.0: 2}
            self._tab = [
                (float(nx), float(nz), sign_index[float(sx)], sign_index[float(sz)], float(ax),
                 float(az), float(wn), float(acc), side.get(i))
                for i, (nx, nz, sx, sz, ax, az, wn, acc) in enumerate(zip(
                    self.nx, self.nz, self.sx, self.sz, self.ax, self.az, self.wind_n,
                    self.accel_rot))
            ]  # fmt: skip
            # The same rows starting at each facet: a test against a limit starts at the facet
            # that exceeded it last time (an early exit sooner; the maximum is order-free).
            n = len(self._tab)
            self._tab_from = [[(k, *self._tab[k]) for k in (*range(i, n), *range(i))]
                              for i in range(n)]  # fmt: skip
            self._first = 0
            self._loss_factor_list = [float(v) for v in self._loss_factors]
            prm = self.params
            self._scalar_constants = (
                self.dt, 0.5 * self.dt * self.dt, prm.alpha_rot, 2.0 * prm.alpha_rot, prm.tau,
                prm.a_brake, 2.0 * prm.a_brake, prm.drag_speed_margin, self.drag_max,
                self.rate_band, self.rate_band * self.rate_band,
            )  # fmt: skip
        return self._tab

    def _scalar_rotation_time(self, part, th, om):
        """:meth:`rotation_time` of one facet (``part``: its arc constants, None: always
        aligned) at one attitude, in plain floats."""
        if part is None:
            return 0.0
        dt, h2, a, a2, tau, ab, ab2, mg, cd, beta, bb = self._scalar_constants
        e, sd, L, u0, lg0 = part
        psi, w = sd * (th - e), sd * om
        if psi >= 0.0 and psi + w * abs(w) / a2 >= 0.0:
            return 0.0
        e0 = w * w - a2 * psi
        e0 = e0 if e0 > 0.0 else 0.0
        u = math.sqrt(a2 * (L - psi if L > psi else 0.0))
        if psi <= 0.0 and w > u - beta:
            t = ((u - u0) + beta * (math.log(max(u - beta, 1e-300)) - lg0)) / a
        else:
            r = 2.0 * (e0 + a2 * L) - bb
            u_s = 0.5 * (beta + math.sqrt(r if r > 0.0 else 0.0))
            if L - u_s * u_s / a2 >= 0.0:
                t = (math.sqrt(e0) - w) / a
            else:
                lg = math.log(max(u_s - beta, 1e-300))
                t = (u_s - beta - w) / a + ((u_s - u0) + beta * (lg - lg0)) / a
        if psi >= 0.0:  # in the arc, rotating out: only the excursion counts
            t += (w + math.sqrt(e0)) / a
        return t

    def _scalar_travel_bound(self, vn, t, acc):
        """``D_i``, the facet's travel bound, from normal speed, rotation time and the outward
        acceleration while rotating (one facet, plain floats; see :meth:`_facet_bound`)."""
        dt, h2, a, a2, tau, ab, ab2, mg, cd, beta, bb = self._scalar_constants
        if t == 0.0:  # aligned: braking only
            return tau * vn + vn * vn / ab2 if vn > 0.0 else 0.0
        sv = vn + acc * t
        kap = tau * sv + sv * sv / ab2 if sv > 0.0 else 0.0
        d = vn * t + 0.5 * acc * t * t + kap
        d = d if d > 0.0 else 0.0
        if acc < 0.0:  # travel peaks mid-rotation (see _peak_time)
            s = 0.0
            if acc > -ab:
                s = (vn + acc * tau / (1.0 + acc / ab)) / -acc
                s = 0.0 if s < 0.0 else (t if s > t else s)
            sv = vn + acc * s
            kap = tau * sv + sv * sv / ab2 if sv > 0.0 else 0.0
            dp = vn * s + 0.5 * acc * s * s + kap
            d = dp if dp > d else d
        return d

    def _scalar_w(self, px, pz, th, vx, vz, om):
        """``max_i W_i`` of one state (floats)."""
        mg, cd = self.params.drag_speed_margin, self.drag_max
        # Inward speeds by the sign of the normal's component (+, -, 0), for the drag terms.
        ix = ((-vx if vx < 0.0 else 0.0) + mg, (vx if vx > 0.0 else 0.0) + mg, mg)
        iz = ((-vz if vz < 0.0 else 0.0) + mg, (vz if vz > 0.0 else 0.0) + mg, mg)
        rot, tail = self._scalar_rotation_time, self._scalar_travel_bound
        worst = -math.inf
        for nx, nz, jx, jz, ax, az, _wn, acc0, part in self._tab:
            i1, i2 = ix[jx], iz[jz]
            acc = acc0 + cd * (ax * i1 * i1 + az * i2 * i2)
            t = 0.0 if part is None else rot(part, th, om)
            wi = nx * px + nz * pz + tail(nx * vx + nz * vz, t, acc)
            worst = wi if wi > worst else worst
        return worst

    def scalar_value(self, x) -> float:
        """:meth:`value` of one state, in plain floats."""
        return self._scalar_w(*(float(v) for v in x))

    def scalar_successor_value(self, x, thrust: float, moment: float, limit=math.inf) -> float:
        """:meth:`successor_value` of one state and input, in plain floats. With ``limit``
        (e.g. ``rho``) it may stop early once the value exceeds it (the test ``<= limit`` is
        unchanged; the value is then only a lower bound)."""
        px, pz, th, vx, vz, om = x
        dt, g, tm, a = self.dt, self.g, self.params.tilt_max, self.params.alpha_rot
        margin = self.params.integration_margin
        km = self.k_rot * moment
        # The attitude first: it is monotone in lambda, so the envelope at the interval's two
        # ends decides, and a successor leaving it costs no trigonometry.
        att = []
        for lamf in self._loss_factor_list:
            alpha = km * lamf
            att.append((lamf, alpha, th + om * dt + 0.5 * dt * dt * alpha, om + alpha * dt))
        for _, _, th1, om1 in (att[0], att[-1]):
            if max(abs(th1), abs(th1 + om1 * abs(om1) / (2.0 * a))) - tm > -ENVELOPE_MARGIN:
                return math.inf
        s0, c0 = math.sin(th), math.cos(th)
        nodes = []
        for lamf, alpha, th1, om1 in att:
            thh = th + 0.5 * om * dt + 0.125 * dt * dt * alpha
            sh, ch, s1, c1 = math.sin(thh), math.cos(thh), math.sin(th1), math.cos(th1)
            f = thrust / self.mass * lamf
            k1, k2 = f * dt / 6.0, f * dt * dt / 6.0
            vx1 = vx - k1 * (s0 + 4.0 * sh + s1)
            vz1 = vz + k1 * (c0 + 4.0 * ch + c1) - g * dt
            px1 = px + vx * dt - k2 * (s0 + 2.0 * sh)
            pz1 = pz + vz * dt + k2 * (c0 + 2.0 * ch) - 0.5 * g * dt * dt
            nodes.append((px1, pz1, th1, vx1, vz1, om1))
            if len(nodes) == 1 and limit < math.inf:
                # Quick rejection: the facet that exceeded the limit last time, at no thrust loss
                # alone, is a lower bound of the interval bound (same verdict, far cheaper).
                w0 = self._scalar_node_facet(self._first, nodes[0], vx, vz) + margin
                if w0 > limit:
                    return w0
        return self._scalar_successor_w(nodes, vx, vz, thrust, km, limit, margin) + margin

    def _scalar_node_facet(self, k, node, vx0, vz0):
        """``W_k`` of the one-step successor ``node`` at one thrust loss (a zero-width piece of
        :meth:`_scalar_successor_w`, so never above its bound)."""
        nx, nz, jx, jz, ax, az, wn, acc0, part = self._tab[k]
        px1, pz1, th1, vx1, vz1, om1 = node
        dt, mg, cd = self.dt, self.params.drag_speed_margin, self.drag_max
        ix = (max(0.0, -vx1), max(0.0, vx1), 0.0)[jx]
        iz = (max(0.0, -vz1), max(0.0, vz1), 0.0)[jz]
        q1 = (max(ix, -vx0), max(ix, vx0), 0.0)[jx]
        q2 = (max(iz, -vz0), max(iz, vz0), 0.0)[jz]
        dn = wn + cd * (ax * q1 * q1 + az * q2 * q2)
        y = nx * px1 + nz * pz1 + 0.5 * dt * dt * dn
        vn = nx * vx1 + nz * vz1 + dt * dn
        t = 0.0 if part is None else self._scalar_rotation_time(part, th1, om1)
        i1, i2 = ix + mg, iz + mg
        return y + self._scalar_travel_bound(vn, t, acc0 + cd * (ax * i1 * i1 + az * i2 * i2))

    def _scalar_successor_w(self, nodes, vx0, vz0, thrust, km, limit, margin):
        """The bound of :meth:`successor_value` over the loss pieces between ``nodes`` (one
        state, floats); returns early once some facet's bound plus ``margin`` exceeds
        ``limit``, starting at the facet that did so last time."""
        dt, h2 = self.dt, 0.5 * self.dt * self.dt
        mg, cd = self.params.drag_speed_margin, self.drag_max
        dp, dv = self._chord_gaps(thrust, km)
        pieces = []
        for n0, n1 in zip(nodes[:-1], nodes[1:]):
            vx_lo, vx_hi = min(n0[3], n1[3]) - dv, max(n0[3], n1[3]) + dv
            vz_lo, vz_hi = min(n0[4], n1[4]) - dv, max(n0[4], n1[4]) + dv
            # Inward speeds by the sign of the normal's component (+, -, 0): over the piece
            # (drag while rotating) and over the whole step (the disturbance of this step).
            ix = (max(0.0, -vx_lo), max(0.0, vx_hi), 0.0)
            iz = (max(0.0, -vz_lo), max(0.0, vz_hi), 0.0)
            qx = (max(ix[0], -vx0), max(ix[1], vx0), 0.0)
            qz = (max(iz[0], -vz0), max(iz[1], vz0), 0.0)
            pieces.append((*n1, ix, iz, qx, qz))
        p0 = nodes[0]
        rot, tail = self._scalar_rotation_time, self._scalar_travel_bound
        worst = -math.inf
        for k, nx, nz, jx, jz, ax, az, wn, acc0, part in self._tab_from[self._first]:
            # The facet's ingredients at the first node, then piece by piece to the next.
            y_a = nx * p0[0] + nz * p0[1]
            v_a = nx * p0[3] + nz * p0[4]
            t_a = 0.0 if part is None else rot(part, p0[2], p0[5])
            for px1, pz1, th1, vx1, vz1, om1, ix, iz, qx, qz in pieces:
                y_b = nx * px1 + nz * pz1
                v_b = nx * vx1 + nz * vz1
                t_b = 0.0 if part is None else rot(part, th1, om1)
                q1, q2 = qx[jx], qz[jz]
                dn = wn + cd * (ax * q1 * q1 + az * q2 * q2)
                y = (y_a if y_a > y_b else y_b) + dp + h2 * dn
                vn = (v_a if v_a > v_b else v_b) + dv + dt * dn
                i1, i2 = ix[jx] + mg, iz[jz] + mg
                acc = acc0 + cd * (ax * i1 * i1 + az * i2 * i2)
                wi = y + tail(vn, t_a if t_a > t_b else t_b, acc)
                if wi > worst:
                    worst = wi
                    if worst + margin > limit:
                        self._first = k
                        return worst
                y_a, v_a, t_a = y_b, v_b, t_b
        return worst

    @staticmethod
    def inputs_to_tm(u):
        u = np.asarray(u, float)
        return u[..., 0] + u[..., 1], u[..., 1] - u[..., 0]


def _wrap(a):
    """Angle(s) wrapped to ``[-pi, pi)``."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def _candidate_inputs(model: Quadrotor2D, t_rot: float, m_env: float) -> np.ndarray:
    """The fixed fallback set over the input box: thrust levels times moment fractions, plus
    one rotor at ``m_env`` (just enough to follow the attitude envelope's braking curve)."""
    umax = float(model.u_max[0])
    thrusts = [0.0, 0.5 * t_rot, t_rot, 1.5 * t_rot, 0.3, 0.6, 1.0, 2.0, 2 * umax]
    fracs = [-1.0, -0.5, 0.0, 0.5, 1.0]
    cands = []
    for t in thrusts:
        lim = min(t, 2 * umax - t)
        for fr in fracs:
            mom = fr * lim
            cands.append((0.5 * (t - mom), 0.5 * (t + mom)))
    for k in (1.0, 1.15):
        cands += [(0.0, k * m_env), (k * m_env, 0.0)]
    return np.unique(np.clip(np.array(cands), model.u_min, model.u_max), axis=0)


@dataclass(frozen=True)
class DeployedBoxes:
    """Per-rollout inputs of a deployed-loop decision (rows of ``(B, ...)`` arrays): the box the
    command starts from (``centre``, ``half``), the box of true states at the measurement
    (``meas_lo``, ``meas_hi``) and the two pending commands as ``(T, M)``, newest first."""

    centre: np.ndarray
    half: np.ndarray
    meas_lo: np.ndarray
    meas_hi: np.ndarray
    prev_t: np.ndarray
    prev_m: np.ndarray
    prev2_t: np.ndarray
    prev2_m: np.ndarray

    def rows(self, idx) -> DeployedBoxes:
        return DeployedBoxes(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))


class RobustQuadrotorFilter:
    """The robust configuration (``DobCbfFilter.for_model(Quadrotor2D(), config="robust")``).

    Same interface as :class:`~dobcbf.filter.DobCbfFilter`: ``reset(x0)``,
    ``step(x, u_rl) -> (u_safe, info)`` (info: ``h`` = ``[0.5 (r^2 - |p|^2), rho - W(x)]``,
    ``d_hat``, ``bound``, ``intervened``, ``slack``, ``status``, ``solve_us``, ``step_us``,
    ``margin``), plus ``certified_set(x)`` and ``sample_certified(rng, size)``.

    Policy: ``u_rl`` (inside the input box) whose worst-case successor is certified is returned
    unchanged. Otherwise the fallback candidate closest to ``u_rl`` (weight ``P``) whose successor
    is certified is moved towards ``u_rl`` by bisection; status ``"solved"``. If no candidate is
    certified (only possible outside the certified set), the candidate with the smallest worst
    ``W`` is returned with status ``"infeasible_relaxed"`` and ``slack = W - rho``. Never raises
    on infeasibility, never returns NaN; ``ValueError`` on bad input.

    The observer runs alongside (``info["d_hat"]``) but the guarantee does not use it: under
    input-proportional thrust loss the lumped estimate made under the previous input does not
    bound the next step's disturbance, so the certificate uses the class bounds directly.
    """

    backend = "python"  # the numpy reference (dobcbf.core.CoreFilter: "c")

    config = "robust"

    def __init__(self, model: Quadrotor2D, params: RobustParams | None = None, observer=None,
                 P=None, latency: float = 0.0, state_error=None, latency_min: float = 0.0,
                 attitude_box_max=(0.03, 2.0), monitor_steps: int = 3,
                 recovery: bool = True):  # fmt: skip
        self.model = model
        self.cert = BrakingCertificate(model, params)
        self.params = self.cert.params
        self.observer = observer
        self.latency = check_nonnegative("latency", latency)
        if self.latency > 2.0 * model.dt * (1 + 1e-12):
            raise ValueError(f"latency must be at most 2 dt = {2 * model.dt} s (two commands in "
                             f"the pipeline), got {latency!r}")  # fmt: skip
        self.latency_min = check_nonnegative("latency_min", latency_min)
        if self.latency_min > self.latency:
            raise ValueError(f"latency_min ({latency_min!r}) must not exceed latency "
                             f"({latency!r})")  # fmt: skip
        self._latency = (self.latency_min, self.latency)
        if state_error is None:
            self.state_error = None
        else:
            e = check_finite_array("state_error", state_error, (model.n,))
            if np.any(e < 0):
                raise ValueError(f"state_error must be >= 0 per state, got {e.tolist()}")
            self.state_error = e if np.any(e > 0) else None
        # Latency or measurement error: commands are certified from a box of states.
        self.deployed = self.latency > 0.0 or self.state_error is not None
        self.attitude_box_max = tuple(float(v) for v in attitude_box_max)
        if len(self.attitude_box_max) != 2 or min(self.attitude_box_max) <= 0:
            raise ValueError(f"attitude_box_max must be two positive half-widths (rad, rad/s), "
                             f"got {attitude_box_max!r}")  # fmt: skip
        self._hover = np.full(model.m, model.hover_thrust)
        self._pending = [self._hover, self._hover]
        if not isinstance(monitor_steps, int) or monitor_steps < 1:
            raise ValueError(f"monitor_steps must be an integer >= 1, got {monitor_steps!r}")
        self.monitor_steps, self.recovery = monitor_steps, bool(recovery)
        self._outside_run, self._out_of_class = 0, False
        self._monitor_rows = []
        P = np.eye(model.m) if P is None else check_finite_array("P", P, (model.m, model.m))
        if not np.allclose(P, P.T) or np.min(np.linalg.eigvalsh(P)) <= 0:
            raise ValueError(f"P must be symmetric positive definite, got {P.tolist()}")
        self.P = P
        self.candidates = _candidate_inputs(model, self.cert.t_rot, self.cert.m_env)
        self._cand_t, self._cand_m = self.cert.inputs_to_tm(self.candidates)
        # The candidates as floats for the one-state search.
        self._cand_list = [
            (float(u1), float(u2), float(t), float(m))
            for (u1, u2), t, m in zip(self.candidates, self._cand_t, self._cand_m)
        ]
        self._box = (*map(float, (model.u_min[0], model.u_max[0])),
                     *map(float, (model.u_min[1], model.u_max[1])))  # fmt: skip
        self._u_prev = None
        self._x0 = None

    # ---- sets ----------------------------------------------------------------------------
    def certified_set(self, x, u_applied=None) -> bool:
        """Whether ``x`` lies in the certified set: ``S = {W(x) <= rho, E(x) <= 0}`` for the
        ideal loop. With latency or measurement error, the set of measurements from which every
        true state the next command may start from (the box of :meth:`command_box`, with
        ``u_applied`` in the actuators, default hover) lies in ``S`` *and* some input is
        certified from that box: a smaller set."""
        x = check_finite_array("x", x, (self.model.n,))
        return bool(self.certified_mask(x[None], u_applied)[0])

    def certified_mask(self, xs, u_applied=None) -> np.ndarray:
        """:meth:`certified_set` of a batch ``(B, 6)``."""
        xs = np.asarray(xs, float)
        if not self.deployed:
            return self.cert.contains(xs)
        u = self._hover if u_applied is None else np.asarray(u_applied, float)
        boxes = self.deployed_boxes(xs, [u, u])
        ok = self.cert.box_contains(boxes.centre, boxes.half)
        if np.any(ok):
            j = np.nonzero(ok)[0]
            u_j = np.repeat(u[None], len(j), 0)
            _, status, _ = filter_inputs(self, boxes.centre[j], u_j, boxes=boxes.rows(j))
            ok[j] = status != "infeasible_relaxed"
        return ok

    def command_box(self, x, pending):
        """Centre and half-widths of the box of true states at which the next command starts
        acting (:func:`dobcbf.loop_bounds.command_start_box`) for measurements ``x (..., 6)``;
        ``pending``: the last two returned commands, newest first."""
        return box_centre(*self._start_box(*self._measured_box(x), pending))

    def deployed_boxes(self, x, pending) -> DeployedBoxes:
        """What :func:`filter_inputs` needs to decide for measurements ``x (B, 6)`` in the
        deployed loop (``pending``: two commands, newest first, each ``(2,)`` or ``(B, 2)``)."""
        x = np.asarray(x, float)
        lo, hi = self._measured_box(x)
        centre, half = box_centre(*self._start_box(lo, hi, pending))
        shape = x.shape[:-1] + (2,)
        t1, m1 = self.cert.inputs_to_tm(np.broadcast_to(pending[0], shape))
        t2, m2 = self.cert.inputs_to_tm(np.broadcast_to(pending[1], shape))
        return DeployedBoxes(centre, half, lo, hi, t1, m1, t2, m2)

    def _cls(self):
        dc = self.params.disturbance
        return 0.0, self.cert.lam_max, dc.drag_max, dc.wind_max

    def _measured_box(self, x):
        e = 0.0 if self.state_error is None else self.state_error
        return x - e, x + e

    def _start_box(self, lo, hi, pending):
        tm = [self.cert.inputs_to_tm(u) for u in pending]
        return command_start_box(self.model, lo, hi, tm, self._latency, *self._cls())

    def lookahead_ok(self, boxes: DeployedBoxes, rows, thrust, moment, extra_axis: bool):
        """Whether, after ``(T, M)`` from the boxes' rows ``rows``, the box the *next* command
        will start from lies in ``S`` with its attitude half-widths within
        :attr:`attitude_box_max` (the premise under which the next step finds a certified input;
        checked numerically by the validity grid, as the ideal loop's)."""
        b = boxes.rows(rows)
        lo, hi, t1, m1, t2, m2 = b.meas_lo, b.meas_hi, b.prev_t, b.prev_m, b.prev2_t, b.prev2_m
        if extra_axis:
            lo, hi, t1, m1 = lo[:, None, :], hi[:, None, :], t1[:, None], m1[:, None]
            t2, m2 = t2[:, None], m2[:, None]
        cls = self._cls()
        n_lo, n_hi = next_measurement_box(self.model, lo, hi, (thrust, moment),
                                          [(t1, m1), (t2, m2)], self._latency, *cls)  # fmt: skip
        se = 0.0 if self.state_error is None else self.state_error
        n_lo, n_hi = n_lo - se, n_hi + se
        s_lo, s_hi = command_start_box(self.model, n_lo, n_hi, [(thrust, moment), (t1, m1)],
                                       self._latency, *cls)  # fmt: skip
        cc, ee = box_centre(s_lo, s_hi)
        # The next step's own box grows from one measurement (the centre here), not from the
        # spread of all possible next measurements, which only the containment must cover.
        nc = 0.5 * (n_lo + n_hi)
        pend = [(thrust, moment), (t1, m1)]
        one = box_centre(*command_start_box(self.model, nc - se, nc + se, pend, self._latency,
                                            *cls))[1]  # fmt: skip
        cap_th, cap_om = self.attitude_box_max
        small = (one[..., 2] <= cap_th) & (one[..., 5] <= cap_om)
        return small & self.cert.box_contains(cc, ee)

    def sample_certified(self, rng: np.random.Generator, size: int = 1, **ranges) -> np.ndarray:
        """``size`` states drawn uniformly from a box (``ranges``) and kept if certified."""
        if not self.deployed:
            return sample_certified_states(self.cert, rng, size, **ranges)
        out = np.empty((0, 6))
        for _ in range(200):
            xs = sample_certified_states(self.cert, rng, max(4 * (size - len(out)), 16), **ranges)
            out = np.vstack([out, xs[self.certified_mask(xs)]])
            if len(out) >= size:
                return out[:size]
        raise ValueError(f"could not sample {size} certified states; narrow the ranges")

    # ---- filter --------------------------------------------------------------------------
    def reset(self, x0, u_applied=None) -> None:
        """Start a run at ``x0``; ``u_applied``: the command the actuators hold at ``x0`` (with
        latency it acts until the first returned command arrives; default hover)."""
        self._x0 = check_finite_array("x0", x0, (self.model.n,))
        if self.observer is not None:
            self.observer.reset(self._x0)
        self._u_prev = None
        u0 = self._hover if u_applied is None else check_finite_array(
            "u_applied", u_applied, (self.model.m,))  # fmt: skip
        self._pending = [u0, u0]
        self._applied = [u0, u0, u0]  # returned commands, newest first, for the observer
        self._outside_run, self._out_of_class = 0, False
        self._monitor_rows = []  # the class monitor's per-step rows, newest first

    def step(self, x, u_rl):
        if self._x0 is None:
            raise RuntimeError("RobustQuadrotorFilter.step called before reset(x0)")
        x = check_finite_array("x", x, (self.model.n,))
        u_rl = check_finite_array("u_rl", u_rl, (self.model.m,))
        t0 = time.perf_counter()
        in_class, loss = True, (0.0, self.cert.lam_max)
        if self.observer is not None:
            u_obs = self._observed_input()
            d_hat = self.observer.update(x, u_obs)
            bound = self.observer.bound(self.observer.t)
            if u_obs is not None:
                gam = self.observer.bound_vector(self.observer.t)
                gam = (np.zeros(self.model.n) if gam is None else gam) + self._mix_tolerance(
                    x, u_obs
                )
                if self.state_error is None:
                    in_class, loss = self.class_consistency(x, d_hat, u_obs, gam)
                else:  # measurement error: the test over the last MONITOR_WINDOW estimates
                    row = self._monitor_row(x, d_hat, u_obs, gam)
                    self._monitor_rows = [row, *self._monitor_rows[: MONITOR_WINDOW - 1]]
                    in_class, loss = self.window_consistency(self._monitor_rows)
            self._outside_run = 0 if in_class else self._outside_run + 1
            if self._outside_run >= self.monitor_steps:
                self._out_of_class = True  # latched until reset: an operator's decision
        else:
            d_hat, bound = np.zeros(self.model.n), 0.0
        t1 = time.perf_counter()
        cert = self.cert
        xl, (u1, u2) = x.tolist(), u_rl.tolist()
        lo1, hi1, lo2, hi2 = self._box
        in_box = lo1 <= u1 <= hi1 and lo2 <= u2 <= hi2
        if self.deployed:  # certified from the box of states the command may start from
            boxes = self.deployed_boxes(x[None], self._pending)
            ub, sb, slb = filter_inputs(self, boxes.centre, u_rl[None], boxes=boxes)
            u, status, slack = ub[0], str(sb[0]), float(slb[0])
        # Fast path (same test as filter_inputs, in floats): the command passes unchanged.
        elif in_box and cert.scalar_successor_value(xl, u1 + u2, u2 - u1, cert.rho) <= cert.rho:
            u, status, slack = u_rl, "unchanged", 0.0
        else:
            u, status, slack = self._fallback_one(x, xl, u_rl, in_box)
        if self._out_of_class and self.recovery:
            u, slack = self._recovery_command(x, u_rl, boxes if self.deployed else None)
            status = "out_of_class"
        t2 = time.perf_counter()
        self._u_prev = u
        if self.deployed:
            self._pending = [u, self._pending[0]]
            self._applied = [u, *self._applied[:2]]
        w = cert.scalar_value(xl)
        r = self.model.safe_radius
        info = {
            "h": np.array([0.5 * (r * r - xl[0] ** 2 - xl[1] ** 2), cert.rho - w]),
            "d_hat": d_hat,
            "bound": bound,
            "intervened": status != "unchanged",
            "slack": slack,
            "status": status,
            "solve_us": (t2 - t1) * 1e6,
            "step_us": (time.perf_counter() - t0) * 1e6,
            "margin": cert.rho - w,
            "disturbance_in_class": in_class,
            "out_of_class": self._out_of_class,
            "thrust_loss_interval": loss,
        }
        return u.copy(), info

    def class_consistency(self, x, d_hat, u_obs, bound_vec):
        """Whether the estimate ``d_hat`` (made under the applied input ``u_obs``) is explained by
        a member of the declared class within the observer's per-channel error bound, and the
        thrust-loss interval that explains it (``None`` when none does).

        Each disturbed channel is affine in the loss ``lambda``: ``d_vx = lambda T sin(theta)/m
        + drag + wind``, ``d_vz = -lambda T cos(theta)/m + drag + wind``, ``d_omega = -lambda k M``
        with drag and wind in their ranges, so each channel admits an interval of ``lambda``; the
        estimate is in the class iff those intervals and ``[0, lambda_max]`` intersect."""
        dc, m = self.params.disturbance, self.model
        T, M = float(u_obs[0] + u_obs[1]), float(u_obs[1] - u_obs[0])
        th, vx, vz = float(x[2]), float(x[3]), float(x[4])
        gam = np.zeros(m.n) if bound_vec is None else bound_vec
        cd, (wx, wz) = dc.drag_max, dc.wind_max
        drag_x = sorted((0.0, -cd * vx * abs(vx)))
        drag_z = sorted((0.0, -cd * vz * abs(vz)))
        rows = (
            (T * math.sin(th) / m.mass, drag_x[0] - wx, drag_x[1] + wx, d_hat[3], gam[3]),
            (-T * math.cos(th) / m.mass, drag_z[0] - wz, drag_z[1] + wz, d_hat[4], gam[4]),
            (-self.cert.k_rot * M, 0.0, 0.0, d_hat[5], gam[5]),
        )
        lo, hi = 0.0, self.cert.lam_max
        for a, b_lo, b_hi, d, g in rows:
            # lambda a in [d - b_hi - g, d - b_lo + g]
            r_lo, r_hi = d - b_hi - g, d - b_lo + g
            if abs(a) < 1e-12:
                if not r_lo <= 0.0 <= r_hi:
                    return False, None
                continue
            l1, l2 = sorted((r_lo / a, r_hi / a))
            lo, hi = max(lo, l1), min(hi, l2)
        return (lo <= hi), ((lo, hi) if lo <= hi else None)

    def _recovery_command(self, x, u_rl, boxes=None):
        """Out of class: the policy is set aside and the input with the smallest worst-case
        successor ``W`` (the candidates and the box-projected command) is applied, braking
        towards the safest reachable state; in the deployed loop from the box the command starts
        from (``boxes``). Returns it and ``W - rho`` (its slack)."""
        target = np.clip(u_rl, self.model.u_min, self.model.u_max)
        cands = np.vstack([self.candidates, target[None]])
        T, M = self.cert.inputs_to_tm(cands)
        if boxes is None:
            w = self.cert.successor_value(x[None], T[None], M[None])[0]
        else:
            w = self.cert.successor_value(boxes.centre, T[None], M[None], err=boxes.half)[0]
        best = int(np.argmin(w))
        return cands[best].copy(), float(w[best] - self.cert.rho)

    def _monitor_row(self, x, d_hat, u_obs, gam):
        """One step's contribution to :meth:`window_consistency` with measurement error ``e``
        (``state_error``): per disturbed channel ``(a, d, g, s)`` (the loss coefficient ``a``,
        the estimate ``d``, a tolerance ``g``, ``s = v |v|`` for the drag), and ``c``, the
        weight of the measurement in the estimate.

        The observer's update, written out (``observer.py``: the reset ``d_hat = -gain (xhat -
        x)`` cancels the predictor's carried error), depends on the last two measurements only:
        ``d_hat_k = c (y_k - y_{k-1}) - gain sum_i w_i F(ys_i, u)`` on the disturbed channels,
        ``c = exp(-aT) / T``, ``ys_i`` interpolating the two, ``w_i > 0``, ``gain sum_i w_i =
        exp(-aT)``. Measurements ``y = x + eps``, ``|eps| <= e``, move it by
        ``c (eps_k - eps_{k-1})`` (at most ``2 c e_j``: the window's tolerance, which telescopes
        over consecutive steps) plus at most ``exp(-aT) max |F_j(ys + eps) - F_j(ys)|``:
        ``F_vx = -T_u sin(theta) / m``, ``F_vz = T_u cos(theta) / m - g`` move by at most
        ``lift = |T_u| / m min(e_theta, 2)``, ``F_omega`` not at all. The class is tested at
        the measured state: its thrust term ``lambda T_u sin(theta) / m`` (cos) moves by at most
        ``lambda_max lift``, its drag ``c_d v |v|`` by at most ``c_max (2 |v| + e_v) e_v``. ``g``
        is ``gam`` (the observer's bound and the latency window's) plus these per-step terms."""
        e, obs, m = self.state_error, self.observer, self.model
        decay = math.exp(-obs.a * obs.T)
        th, t_u, m_u = float(x[2]), float(u_obs[0] + u_obs[1]), float(u_obs[1] - u_obs[0])
        lift = abs(t_u) / m.mass * min(float(e[2]), 2.0)
        cd = self.params.disturbance.drag_max
        rows = []
        for j, a in ((3, t_u * math.sin(th) / m.mass), (4, -t_u * math.cos(th) / m.mass)):
            v, ev = float(x[j]), float(e[j])
            g = float(gam[j]) + (decay + self.cert.lam_max) * lift + cd * (2 * abs(v) + ev) * ev
            rows.append((a, float(d_hat[j]), g, v * abs(v)))
        rows.append((-self.cert.k_rot * m_u, float(d_hat[5]), float(gam[5]), 0.0))
        return tuple(rows), decay / obs.T

    def window_consistency(self, rows):
        """:meth:`class_consistency` over consecutive estimates (``rows``, newest first, from
        :meth:`_monitor_row`): the loss ``lambda``, the drag coefficient and the wind are
        constants of the class member, so summed over the last ``n`` steps each channel reads
        ``sum d_k = lambda sum a_k + n w - c_d sum s_k + r`` with ``|r| <= sum g_k`` plus the
        measurement's part ``sum c_k (eps_k - eps_{k-1})``, which telescopes: at most
        ``e_j (c_newest + c_oldest + sum |c_k - c_{k+1}|)`` (``2 c e_j`` at a fixed period),
        where one step alone allows ``2 c e_j``. Every ``n`` up to ``len(rows)`` gives an
        interval of ``lambda``; the estimates are in the class iff all of them and
        ``[0, lambda_max]`` intersect (``n = 1`` alone: :meth:`class_consistency` with the
        per-step tolerance)."""
        dc, e = self.params.disturbance, self.state_error
        wind = (float(dc.wind_max[0]), float(dc.wind_max[1]), 0.0)
        cd = dc.drag_max
        lo, hi = 0.0, self.cert.lam_max
        for ch in range(3):
            a_sum = d_sum = g_sum = s_sum = var = 0.0
            e_j = float(e[3 + ch])
            c_new = rows[0][1]
            for n, (chans, c) in enumerate(rows, start=1):
                a, d, g, sv = chans[ch]
                a_sum, d_sum, g_sum, s_sum = a_sum + a, d_sum + d, g_sum + g, s_sum + sv
                if n > 1:
                    var += abs(rows[n - 2][1] - c)
                tol = g_sum + e_j * (c_new + c + var)
                drag = -cd * s_sum
                b_lo = -n * wind[ch] + min(0.0, drag)
                b_hi = n * wind[ch] + max(0.0, drag)
                r_lo, r_hi = d_sum - b_hi - tol, d_sum - b_lo + tol
                if abs(a_sum) < 1e-12:
                    if not r_lo <= 0.0 <= r_hi:
                        return False, None
                    continue
                l1, l2 = sorted((r_lo / a_sum, r_hi / a_sum))
                lo, hi = max(lo, l1), min(hi, l2)
        return (lo <= hi), ((lo, hi) if lo <= hi else None)

    def _mix_tolerance(self, x, u_obs):
        """What the estimate may be off by because the input that acted over the last period is
        not known exactly: with a latency window the switch between two returned commands falls
        anywhere in it, and the observer, told ``u_obs``, attributes the difference
        ``(1 - lambda) g(x) (u - u_obs)`` to the disturbance. Per channel, the largest over the
        commands that may have acted (zero for a latency that is a known whole number of
        steps)."""
        tol = np.zeros(self.model.n)
        if not self.deployed or self.latency == 0.0:
            return tol
        dt = self.model.dt
        j_lo = int(math.floor(self.latency_min / dt + 1e-9))
        j_hi = min(int(math.ceil(self.latency / dt - 1e-9)), 2)
        th = float(x[2])
        # The attitude is measured: |sin| and |cos| over theta +- e_theta (1-Lipschitz).
        e_th = 0.0 if self.state_error is None else float(self.state_error[2])
        s_th = min(abs(math.sin(th)) + e_th, 1.0)
        c_th = min(abs(math.cos(th)) + e_th, 1.0)
        t_obs, m_obs = float(u_obs[0] + u_obs[1]), float(u_obs[1] - u_obs[0])
        for j in range(j_lo, j_hi + 1):
            u = self._applied[j]
            d_t, d_m = abs(float(u[0] + u[1]) - t_obs), abs(float(u[1] - u[0]) - m_obs)
            tol[3] = max(tol[3], s_th * d_t / self.model.mass)
            tol[4] = max(tol[4], c_th * d_t / self.model.mass)
            tol[5] = max(tol[5], self.cert.k_rot * d_m)
        return tol

    def _observed_input(self):
        """The command that acted over the last sampling period: with latency the one returned
        ``round(latency / dt)`` steps before the last (the observer must see what was applied)."""
        if not self.deployed or self._u_prev is None:
            return self._u_prev
        lag = min(int(round(self.latency / self.model.dt)), 2)
        return self._applied[lag]

    def _fallback_one(self, x, xl, u_rl, in_box):
        """:func:`filter_inputs` for one state whose command is not certified, in plain
        floats: the candidates in the batch's order (nearest first, stable on ties; those whose
        attitude leaves the envelope fail at once, as the batch puts them last), stopping at
        the first certified one -- the batch's choice -- then the same bisection. Nothing
        certified: the batch function."""
        cert, model, rho = self.cert, self.model, self.cert.rho
        target = np.minimum(np.maximum(u_rl, model.u_min), model.u_max)
        diff = self.candidates - target
        dist = np.einsum("ci,ij,cj->c", diff, self.P, diff)
        order = np.argsort(dist, kind="stable").tolist()
        cands = self._cand_list
        best = None
        for c in order:
            _, _, t, m = cands[c]
            if cert.scalar_successor_value(xl, t, m, rho) <= rho:
                best = c
                break
        if best is None:  # outside the certified set: the batch search (refinement, least W)
            u, status, slack = filter_inputs(self, x[None, :], u_rl[None, :], known_bad=True)
            return u[0], str(status[0]), float(slack[0])
        l1, l2 = cands[best][0], cands[best][1]
        t1, t2 = target.tolist()
        lo_f, hi_f = 0.0, 1.0
        if not in_box and cert.scalar_successor_value(xl, t1 + t2, t2 - t1, rho) <= rho:
            lo_f = 1.0  # the box-projected command itself is certified
        else:
            for _ in range(self.params.bisection_steps):
                mid = 0.5 * (lo_f + hi_f)
                v1, v2 = l1 + mid * (t1 - l1), l2 + mid * (t2 - l2)
                if cert.scalar_successor_value(xl, v1 + v2, v2 - v1, rho) <= rho:
                    lo_f = mid
                else:
                    hi_f = mid
        lo = np.array([l1, l2])
        u = lo + lo_f * (target - lo)
        return np.minimum(np.maximum(u, model.u_min), model.u_max), "solved", 0.0


def filter_inputs(filt: RobustQuadrotorFilter, x: np.ndarray, u_rl: np.ndarray,
                  known_bad: bool = False, boxes: DeployedBoxes | None = None):  # fmt: skip
    """The filter decision for a batch: ``x (B, 6)``, ``u_rl (B, 2)`` ->
    ``(u_safe (B, 2), status (B,) str array, slack (B,))``. Stateless (the observer plays no
    part in the decision), so a sweep may call it on many rollouts at once. ``boxes``
    (:meth:`RobustQuadrotorFilter.deployed_boxes`, latency or measurement error): certify from
    the box of states each command may start from (``x``: its centre), and accept only inputs
    after which the next command's box passes :meth:`~RobustQuadrotorFilter.lookahead_ok`
    (others count as just above ``rho``)."""
    err = None if boxes is None else boxes.half
    if boxes is not None:
        sv, rho = filt.cert.successor_value, filt.cert.rho

        def succ(xb, t, m, rows=slice(None), extra_axis=False):
            e = err[rows]
            w = sv(xb, t, m, err=e[:, None, :] if extra_axis else e)
            if filt.latency == 0.0:  # the next box is the next measurement's error box alone
                return w
            ok = filt.lookahead_ok(boxes, rows, t, m, extra_axis)
            return np.where(ok, w, np.maximum(w, rho) + LOOKAHEAD_FAIL)
    else:

        def succ(xb, t, m, rows=slice(None), extra_axis=False):
            return filt.cert.successor_value(xb, t, m)

    cert, model = filt.cert, filt.model
    B = x.shape[0]
    u_out = u_rl.copy()
    status = np.full(B, "unchanged", dtype=object)
    slack = np.zeros(B)
    in_box = np.all((u_rl >= model.u_min) & (u_rl <= model.u_max), -1)
    T, M = cert.inputs_to_tm(u_rl)
    ok = in_box.copy()
    if known_bad:  # the caller has already found the command not certified
        ok[:] = False
    elif np.any(in_box):
        idx = np.nonzero(in_box)[0]
        ok[idx] = succ(x[idx], T[idx], M[idx], idx) <= cert.rho
    bad = np.nonzero(~ok)[0]
    if bad.size == 0:
        return u_out, status, slack
    xb = x[bad]
    target = np.clip(u_rl[bad], model.u_min, model.u_max)
    diff = filt.candidates[None, :, :] - target[:, None, :]
    dist = np.einsum("bci,ij,bcj->bc", diff, filt.P, diff)
    # First the candidates nearest the command among those whose successor stays in the
    # attitude envelope (cheap: attitude only); the whole set only where none of them works.
    nc = len(filt.candidates)
    eb = None if err is None else err[bad][:, None, :]
    env_ok = cert.envelope_ok(xb[:, None, :], filt._cand_m[None, :], eb)
    near = np.argsort(np.where(env_ok, dist, np.inf), -1, kind="stable")
    near = near[:, : min(filt.params.first_pass, nc)]
    wc = np.full((bad.size, nc), np.inf)
    rows = np.arange(bad.size)[:, None]
    wc[rows, near] = succ(xb[:, None, :], filt._cand_t[near], filt._cand_m[near], bad, True)
    rest = np.nonzero(~np.any(wc <= cert.rho, -1))[0]
    if rest.size:
        wc[rest] = succ(xb[rest, None, :], filt._cand_t[None, :], filt._cand_m[None, :],
                        bad[rest], True)  # fmt: skip
    feasible = wc <= cert.rho
    dist = np.where(feasible, dist, np.inf)
    best = np.argmin(dist, -1)
    has = np.isfinite(dist[np.arange(bad.size), best])
    lo = filt.candidates[best]
    least = np.argmin(wc, -1)
    w_least = wc[np.arange(bad.size), least]
    lo = np.where(has[:, None], lo, filt.candidates[least])
    # Nothing in the fixed set certified: refine locally around the best candidate (a 7 x 7
    # grid, halving its spacing each round); still nothing: the smallest worst-case W.
    span = 0.25 * float(model.u_max[0])
    offs = np.linspace(-1.0, 1.0, 7)
    grid = np.stack(np.meshgrid(offs, offs), -1).reshape(-1, 2)
    for _ in range(filt.params.refine_rounds):
        j = np.nonzero(~has)[0]
        if j.size == 0:
            break
        cand = np.clip(lo[j, None, :] + span * grid[None], model.u_min, model.u_max)
        ct, cm = cert.inputs_to_tm(cand)
        wr = succ(xb[j, None, :], ct, cm, bad[j], True)
        k = np.argmin(wr, -1)
        wk = wr[np.arange(j.size), k]
        better = wk < w_least[j]
        lo[j[better]] = cand[better, k[better]]
        w_least[j[better]] = wk[better]
        has[j] = w_least[j] <= cert.rho
        span *= 0.5
    # Bisection from the certified candidate towards the (box-projected) command.
    a_lo, a_hi = np.zeros(bad.size), np.ones(bad.size)
    tgt_ok = in_box[bad] == False  # noqa: E712 - projected targets are tried once
    if np.any(has & tgt_ok):
        j = np.nonzero(has & tgt_ok)[0]
        tt, mm = cert.inputs_to_tm(target[j])
        pass_t = succ(xb[j], tt, mm, bad[j]) <= cert.rho
        a_lo[j[pass_t]] = 1.0
    if bad.size == 1 and has[0] and a_lo[0] < 1.0 and err is None:  # step(): plain floats
        xl, (l1, l2), (t1, t2) = xb[0].tolist(), lo[0].tolist(), target[0].tolist()
        lo_f, hi_f = 0.0, 1.0
        for _ in range(filt.params.bisection_steps):
            mid = 0.5 * (lo_f + hi_f)
            v1, v2 = l1 + mid * (t1 - l1), l2 + mid * (t2 - l2)
            if cert.scalar_successor_value(xl, v1 + v2, v2 - v1) <= cert.rho:
                lo_f = mid
            else:
                hi_f = mid
        a_lo[0] = lo_f
        has_todo = False
    else:
        has_todo = True
    for _ in range(filt.params.bisection_steps if has_todo else 0):
        mid = 0.5 * (a_lo + a_hi)
        todo = has & (a_lo < 1.0)
        if not np.any(todo):
            break
        j = np.nonzero(todo)[0]
        um = lo[j] + mid[j, None] * (target[j] - lo[j])
        tt, mm = cert.inputs_to_tm(um)
        passed = succ(xb[j], tt, mm, bad[j]) <= cert.rho
        a_lo[j] = np.where(passed, mid[j], a_lo[j])
        a_hi[j] = np.where(passed, a_hi[j], mid[j])
    u_new = lo + a_lo[:, None] * (target - lo)
    u_new = np.minimum(np.maximum(u_new, model.u_min), model.u_max)
    u_out[bad] = u_new
    status[bad] = np.where(has, "solved", "infeasible_relaxed")
    slack[bad] = np.where(has, 0.0, w_least - cert.rho)
    return u_out, status, slack


def sample_certified_states(cert: BrakingCertificate, rng: np.random.Generator, size: int = 1,
                            speed: float = 1.0, tilt: float = 0.4, rate: float = 3.0,
                            max_tries: int = 200) -> np.ndarray:  # fmt: skip
    """``size`` certified states: position uniform in the disc, velocity uniform in
    ``[-speed, speed]^2``, attitude in ``[-tilt, tilt]``, rate in ``[-rate, rate]``, rejected
    until ``W(x) <= rho``. ``ValueError`` if ``max_tries`` rounds do not fill the batch."""
    size = int(size)
    if size < 1:
        raise ValueError(f"size must be >= 1, got {size!r}")
    r = cert.model.safe_radius
    out = np.empty((0, 6))
    for _ in range(max_tries):
        n = max(4 * (size - len(out)), 16)
        rad = r * np.sqrt(rng.uniform(0, 1, n))
        ang = rng.uniform(0, 2 * math.pi, n)
        xs = np.column_stack([
            rad * np.cos(ang), rad * np.sin(ang), rng.uniform(-tilt, tilt, n),
            rng.uniform(-speed, speed, n), rng.uniform(-speed, speed, n),
            rng.uniform(-rate, rate, n),
        ])  # fmt: skip
        keep = cert.contains(xs)
        out = np.vstack([out, xs[keep]])
        if len(out) >= size:
            return out[:size]
    raise ValueError(f"could not sample {size} certified states; narrow speed/tilt/rate")


def robust_filter(model, **params):
    """Build the robust configuration. Quadrotor: a :class:`RobustQuadrotorFilter`; keyword
    arguments: the :class:`RobustParams` fields, ``P`` (weight of the minimal modification),
    ``observer`` (``False``: run none), and the deployed loop's ``latency``, ``latency_min``,
    ``state_error``. Unicycle: :class:`dobcbf.unicycle_robust.RobustUnicycleFilter` (a
    drift-cancelling, stopping backup certifies any command, with latency up to ``dt``)."""
    from dobcbf.filter import DEFAULT_BOUNDS, DobCbfFilter
    from dobcbf.observer import DisturbanceObserver

    if isinstance(model, Unicycle):
        from dobcbf.unicycle_robust import robust_unicycle_filter

        return robust_unicycle_filter(model, **params)
    if not isinstance(model, Quadrotor2D):
        return DobCbfFilter.for_model(model, config="paper", **params)

    P = params.pop("P", None)
    use_obs = params.pop("observer", True)
    loop = {k: params.pop(k) for k in ("latency", "latency_min", "state_error",
                                        "attitude_box_max", "monitor_steps", "recovery")
            if k in params}  # fmt: skip
    fields = set(RobustParams.__dataclass_fields__)
    unknown = set(params) - fields
    if unknown:
        raise ValueError(f"unknown robust parameter(s): {', '.join(sorted(unknown))}")
    rp = RobustParams(**params)
    obs = None
    if use_obs:
        b = DEFAULT_BOUNDS["Quadrotor2D"]
        obs = DisturbanceObserver(model, gamma=b["gamma"], theta=b["theta"])
    return RobustQuadrotorFilter(model, rp, obs, P, **loop)
