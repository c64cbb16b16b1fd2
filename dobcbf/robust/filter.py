"""The robust quadrotor filter: RobustQuadrotorFilter (observer, class monitor and recovery around
the certificate's decision) and robust_filter, the robust configuration's factory."""

from __future__ import annotations

import math
import time

import numpy as np

from dobcbf._validate import check_finite_array
from dobcbf.models import Quadrotor2D, Unicycle
from dobcbf.robust.certificate import BrakingCertificate
from dobcbf.robust.loop import DeployedBoxes, DeployedLoop
from dobcbf.robust.params import RobustParams
from dobcbf.robust.point import PointCertificate
from dobcbf.robust.sampling import sample_certified_states, sample_kept
from dobcbf.robust.search import PointCertifier, candidate_inputs, filter_inputs, search_one

# Estimates the class monitor tests together when the measurements are off (state_error): the
# measurement's share of the estimate telescopes over consecutive steps (see _monitor_row).
MONITOR_WINDOW = 10
# The filter's arguments for the loop as deployed and the class monitor (robust_filter passes
# them on; the other keywords are RobustParams fields).
LOOP_ARGUMENTS = (
    "latency",
    "latency_min",
    "state_error",
    "attitude_box_max",
    "monitor_steps",
    "recovery",
)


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

    def __init__(
        self,
        model: Quadrotor2D,
        params: RobustParams | None = None,
        observer=None,
        P=None,
        latency: float = 0.0,
        state_error=None,
        latency_min: float = 0.0,
        attitude_box_max=(0.03, 2.0),
        monitor_steps: int = 3,
        recovery: bool = True,
    ):
        self.model = model
        self.cert = BrakingCertificate(model, params)
        self.point = PointCertificate(self.cert)  # the same certificate for one state, in floats
        self.params = self.cert.params
        self.observer = observer
        self.loop = DeployedLoop(
            model, self.cert, latency, state_error, latency_min, attitude_box_max
        )
        self.latency, self.latency_min = self.loop.latency, self.loop.latency_min
        self.state_error, self.attitude_box_max = self.loop.state_error, self.loop.attitude_box_max
        self.deployed = self.loop.deployed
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
        self.candidates = candidate_inputs(model, self.cert.t_rot, self.cert.m_env)
        self._cand_t, self._cand_m = self.cert.inputs_to_tm(self.candidates)
        # The candidates as floats for the one-state search.
        self._cand_list = [
            (float(u1), float(u2), float(t), float(m))
            for (u1, u2), t, m in zip(self.candidates, self._cand_t, self._cand_m)
        ]
        self.point_certifier = PointCertifier(self)  # step's search, evaluated in floats
        lo, hi = model.u_min.tolist(), model.u_max.tolist()
        self._box = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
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
        """:meth:`DeployedLoop.command_box <dobcbf.robust.loop.DeployedLoop.command_box>`."""
        return self.loop.command_box(x, pending)

    def deployed_boxes(self, x, pending) -> DeployedBoxes:
        """What :func:`~dobcbf.robust.search.filter_inputs` needs to decide for measurements
        ``x (B, 6)`` in the deployed loop (``pending``: two commands, newest first, each
        ``(2,)`` or ``(B, 2)``): :meth:`dobcbf.robust.loop.DeployedLoop.boxes`."""
        return self.loop.boxes(x, pending)

    def sample_certified(self, rng: np.random.Generator, size: int = 1, **ranges) -> np.ndarray:
        """``size`` states drawn uniformly from a box (``ranges``) and kept if certified."""
        if not self.deployed:
            return sample_certified_states(self.cert, rng, size, **ranges)
        return sample_kept(
            lambda missing: sample_certified_states(self.cert, rng, max(4 * missing, 16), **ranges),
            self.certified_mask,
            size,
            "; narrow the ranges",
        )

    # ---- filter --------------------------------------------------------------------------
    def reset(self, x0, u_applied=None) -> None:
        """Start a run at ``x0``; ``u_applied``: the command the actuators hold at ``x0`` (with
        latency it acts until the first returned command arrives; default hover)."""
        self._x0 = check_finite_array("x0", x0, (self.model.n,))
        if self.observer is not None:
            self.observer.reset(self._x0)
        self._u_prev = None
        u0 = self._hover
        if u_applied is not None:
            u0 = check_finite_array("u_applied", u_applied, (self.model.m,))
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
        elif in_box and self.point.successor_value(xl, u1 + u2, u2 - u1, cert.rho) <= cert.rho:
            u, status, slack = u_rl, "unchanged", 0.0
        else:
            u, status, slack = search_one(self, x, xl, u_rl, in_box)
        if self._out_of_class and self.recovery:
            u, slack = self._recovery_command(x, u_rl, boxes if self.deployed else None)
            status = "out_of_class"
        t2 = time.perf_counter()
        self._u_prev = u
        if self.deployed:
            self._pending = [u, self._pending[0]]
            self._applied = [u, *self._applied[:2]]
        w = self.point.value(xl)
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
    loop = {k: params.pop(k) for k in LOOP_ARGUMENTS if k in params}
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
