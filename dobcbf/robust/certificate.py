"""The braking certificate of the robust quadrotor filter, vectorised: ``W(x)``, the certified
set, and the worst-case one-step successor of a state or of a box of states.

The paper's keep-in barrier ignores attitude, so under the rotor limits it is not a valid CBF.
This module replaces it, for :class:`~dobcbf.models.Quadrotor2D`, by a certificate ``W(x)`` whose
sublevel set ``S = {W <= rho}`` is robustly control invariant for every disturbance of the class
:class:`~dobcbf.robust.params.DisturbanceClass` (see ``docs/robust-quadrotor.md`` for the
argument):

* the keep-in disc is replaced by the inscribed regular polygon with ``facets`` sides (inradius
  ``rho = r cos(pi / facets)``); for each facet normal ``n_i`` (angle ``phi_i``)
  ``W_i = n_i.p + max(0, D_i)`` where ``D_i`` bounds the further travel along ``n_i`` of a
  two-phase manoeuvre: rotate (time ``t_i``, time-optimal at ``alpha_r``) into the attitude arc
  from which thrust and gravity brake along ``n_i`` at ``a_brake``, then brake:
  ``D_i = v_n t_i + A_i t_i^2 / 2 + kappa(v_n + A_i t_i)``, ``kappa(s) = tau s + s^2 / (2 a_brake)``
  for ``s > 0`` (``A_i``: worst outward acceleration while rotating).
* ``W = max_i W_i``; ``x in S`` iff ``W(x) <= rho`` (this is ``certified_set``).
* one filter step (:mod:`dobcbf.robust.search`): the command is accepted iff the *worst-case*
  one-step successor (bounded over the whole thrust-loss interval, worst wind and drag along each
  normal) stays in ``S``.

All pieces are closed-form, vectorised over leading axes (one call evaluates many candidates or
many rollouts), with fixed-size loops: portable to C without allocation. The same functions for
one state in plain floats (the per-step fast path) are :mod:`dobcbf.robust.point`.
"""

from __future__ import annotations

import math

import numpy as np

from dobcbf.models import Quadrotor2D
from dobcbf.robust.params import RobustParams

# Width of the rate band the rotation plan keeps below the envelope's braking curve, in units
# of the worst one-step spread of the deceleration, lambda_max alpha_rot dt / (1 - lambda_max).
RATE_BAND_FACTOR = 1.5
# One rotor at this multiple of m_rot decelerates the rotation at least at alpha_rot for every
# thrust loss of the class (the fallback's envelope-following candidate, the least braking thrust).
ENVELOPE_MOMENT_FACTOR = 1.02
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
                raise ValueError(
                    f"facet at {math.degrees(phi[i]):.1f} deg cannot brake inside the tilt "
                    "envelope: raise tilt_max or brake_thrusts"
                )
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
            raise ValueError(
                "a braking arc is too close to the tilt envelope's edge for the rate band: "
                "lower thrust_loss_max or raise tilt_max"
            )
        self._lg0_p = np.log(self._u0_p - self.rate_band)
        # Facets that must rotate although gravity pulls back: their travel peaks mid-rotation.
        self._pull_back = np.nonzero((side != 0) & (self.accel_rot < 0))[0]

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
        shape = np.broadcast_shapes(np.shape(theta), np.shape(e_theta))
        t = np.zeros(shape + (self.params.facets,))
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
        # Outside the band: the acceleration arc alone reaches the edge, or it meets the curve.
        hit = np.where(L - u_s * u_s / (2 * a) >= 0, hit_acc, (u_s - beta - w) / a + ride)
        hit = np.where(in_band, ride, hit)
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
        e_none = self.envelope(th1[..., 0], om1[..., 0])  # no thrust loss
        e = np.maximum(e_none, self.envelope(th1[..., -1], om1[..., -1]))  # the largest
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
        y_e = self.ax * (e_px + dt * e_vx)[..., None] + self.az * (e_pz + dt * e_vz)[..., None]
        y_e = y_e + dir_p[..., None]
        v_e = self.ax * e_vx[..., None] + self.az * e_vz[..., None] + dir_v[..., None]
        y, vn = y + y_e, vn + v_e
        t = self.rotation_time(th1, om1, e_th1, np.broadcast_to(e_om, e_th1.shape))
        y_up = np.maximum(y[..., :-1, :], y[..., 1:, :]) + dp[..., None] + 0.5 * dt * dt * d_n
        vn_up = np.maximum(vn[..., :-1, :], vn[..., 1:, :]) + dv[..., None] + dt * d_n
        t_up = np.maximum(t[..., :-1, :], t[..., 1:, :])
        w = np.max(self._facet_bound(y_up, vn_up, t_up, ix, iz), (-2, -1))
        e_none = self.box_envelope(th1[..., 0], om1[..., 0], e_th1[..., 0], e_om[..., 0])
        e_most = self.box_envelope(th1[..., -1], om1[..., -1], e_th1[..., -1], e_om[..., 0])
        e = np.maximum(e_none, e_most)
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

    @staticmethod
    def inputs_to_tm(u):
        """Rotor inputs ``u (..., 2)`` as total thrust ``T = u_1 + u_2`` and moment difference
        ``M = u_2 - u_1``."""
        u = np.asarray(u, float)
        return u[..., 0] + u[..., 1], u[..., 1] - u[..., 0]


def _wrap(a):
    """Angle(s) wrapped to ``[-pi, pi)``."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi
