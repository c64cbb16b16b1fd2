"""The braking certificate for one state in plain floats: ``W(x)`` and the worst-case successor
of one input, the robust quadrotor filter's per-step fast path (the same functions as
:class:`~dobcbf.robust.certificate.BrakingCertificate`, equal to 1e-12; numpy's per-call cost on
a single state is several times the arithmetic)."""

from __future__ import annotations

import math

from dobcbf.robust.certificate import ENVELOPE_MARGIN, BrakingCertificate


class PointCertificate:
    """:meth:`BrakingCertificate.value` and :meth:`~BrakingCertificate.successor_value` of one
    state, in floats. A test against a limit starts at the facet that exceeded it last time (a
    per-instance hint: the verdict does not depend on it)."""

    def __init__(self, cert: BrakingCertificate):
        self.cert = cert
        self.params = prm = cert.params
        self.dt, self.g, self.mass, self.k_rot = cert.dt, cert.g, cert.mass, cert.k_rot
        self.drag_max = cert.drag_max
        # Per-facet rows (n_x, n_z, j_x, j_z, |n_x|, |n_z|, w_n, A_i, arc) (j: index of the
        # normal's sign, 0 for +, 1 for -, 2 for 0; arc: the partial facets' rotation constants
        # or None).
        arcs = zip(cert.partial, cert._edge_p, cert._side_p, cert._env_p, cert._u0_p, cert._lg0_p)
        side = {int(i): tuple(map(float, r)) for i, *r in arcs}
        sign_index = {1.0: 0, -1.0: 1, 0.0: 2}
        normals = (cert.nx, cert.nz, cert.sx, cert.sz, cert.ax, cert.az)
        columns = (*normals, cert.wind_n, cert.accel_rot)
        self._tab = [
            (float(nx), float(nz), sign_index[float(sx)], sign_index[float(sz)])
            + (float(ax), float(az), float(wn), float(acc), side.get(i))
            for i, (nx, nz, sx, sz, ax, az, wn, acc) in enumerate(zip(*columns))
        ]
        # The same rows starting at each facet: a test against a limit starts at the facet
        # that exceeded it last time (an early exit sooner; the maximum is order-free).
        n = len(self._tab)
        self._tab_from = [[(k, *self._tab[k]) for k in (*range(i, n), *range(i))] for i in range(n)]
        self._first = 0
        self._loss_factor_list = [float(v) for v in cert._loss_factors]
        beta = cert.rate_band
        self._constants = (
            (self.dt, 0.5 * self.dt * self.dt, prm.alpha_rot, 2.0 * prm.alpha_rot, prm.tau)
            + (prm.a_brake, 2.0 * prm.a_brake, prm.drag_speed_margin, self.drag_max)
            + (beta, beta * beta)
        )

    def _rotation_time(self, part, th, om):
        """:meth:`rotation_time` of one facet (``part``: its arc constants, None: always
        aligned) at one attitude, in plain floats."""
        if part is None:
            return 0.0
        dt, h2, a, a2, tau, ab, ab2, mg, cd, beta, bb = self._constants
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

    def _travel_bound(self, vn, t, acc):
        """``D_i``, the facet's travel bound, from normal speed, rotation time and the outward
        acceleration while rotating (one facet, plain floats; see :meth:`_facet_bound`)."""
        dt, h2, a, a2, tau, ab, ab2, mg, cd, beta, bb = self._constants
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

    def _w(self, px, pz, th, vx, vz, om):
        """``max_i W_i`` of one state (floats)."""
        mg, cd = self.params.drag_speed_margin, self.drag_max
        # Inward speeds by the sign of the normal's component (+, -, 0), for the drag terms.
        ix = ((-vx if vx < 0.0 else 0.0) + mg, (vx if vx > 0.0 else 0.0) + mg, mg)
        iz = ((-vz if vz < 0.0 else 0.0) + mg, (vz if vz > 0.0 else 0.0) + mg, mg)
        rot, tail = self._rotation_time, self._travel_bound
        worst = -math.inf
        for nx, nz, jx, jz, ax, az, _wn, acc0, part in self._tab:
            i1, i2 = ix[jx], iz[jz]
            acc = acc0 + cd * (ax * i1 * i1 + az * i2 * i2)
            t = 0.0 if part is None else rot(part, th, om)
            wi = nx * px + nz * pz + tail(nx * vx + nz * vz, t, acc)
            worst = wi if wi > worst else worst
        return worst

    def value(self, x) -> float:
        """:meth:`value` of one state, in plain floats."""
        return self._w(*(float(v) for v in x))

    def successor_value(self, x, thrust: float, moment: float, limit=math.inf) -> float:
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
                w0 = self._node_facet(self._first, nodes[0], vx, vz) + margin
                if w0 > limit:
                    return w0
        return self._successor_w(nodes, vx, vz, thrust, km, limit, margin) + margin

    def _node_facet(self, k, node, vx0, vz0):
        """``W_k`` of the one-step successor ``node`` at one thrust loss (a zero-width piece of
        :meth:`_successor_w`, so never above its bound)."""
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
        t = 0.0 if part is None else self._rotation_time(part, th1, om1)
        i1, i2 = ix + mg, iz + mg
        return y + self._travel_bound(vn, t, acc0 + cd * (ax * i1 * i1 + az * i2 * i2))

    def _successor_w(self, nodes, vx0, vz0, thrust, km, limit, margin):
        """The bound of :meth:`successor_value` over the loss pieces between ``nodes`` (one
        state, floats); returns early once some facet's bound plus ``margin`` exceeds
        ``limit``, starting at the facet that did so last time."""
        dt, h2 = self.dt, 0.5 * self.dt * self.dt
        mg, cd = self.params.drag_speed_margin, self.drag_max
        dp, dv = self.cert._chord_gaps(thrust, km)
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
        rot, tail = self._rotation_time, self._travel_bound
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
