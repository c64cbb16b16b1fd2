"""ctypes view of the C QP solver (``libdobcbf_qp.so``, built by ``fmu_src/CMakeLists.txt``)."""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

QP_OK, QP_INFEASIBLE, QP_MAX_ITER, QP_BAD_INPUT = 0, 1, 2, 3
STATUS_NAMES = {
    0: "unchanged",
    1: "solved",
    2: "infeasible_relaxed",
    3: "solver_failed",
    -1: "error",
}

_dp = ctypes.POINTER(ctypes.c_double)


def _ptr(a: np.ndarray | None):
    if a is None:
        return None
    return a.ctypes.data_as(_dp)


class CQp:
    """The C solver's three entry points with numpy arguments."""

    def __init__(self, library: Path):
        self.lib = ctypes.CDLL(str(library))
        self.lib.dobcbf_qp_solve.restype = ctypes.c_int
        self.lib.dobcbf_min_relaxation.restype = ctypes.c_int
        self.lib.dobcbf_safety_qp.restype = ctypes.c_int

    @staticmethod
    def _arr(a) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=np.float64)

    def solve(self, P, q, C, d, lo=None, hi=None):
        """min 1/2 x'Px + q'x s.t. C x + d >= 0, lo <= x <= hi -> (code, x)."""
        P, q, C, d = map(self._arr, (P, q, C, d))
        n, m = q.size, d.size
        lo = None if lo is None else self._arr(lo)
        hi = None if hi is None else self._arr(hi)
        x = np.zeros(n)
        it = ctypes.c_int(0)
        rc = self.lib.dobcbf_qp_solve(
            n, _ptr(P), _ptr(q), m, _ptr(C), _ptr(d), _ptr(lo), _ptr(hi), _ptr(x), ctypes.byref(it)
        )
        return rc, x

    def min_relaxation(self, A, b, lo, hi):
        A, b, lo, hi = map(self._arr, (A, b, lo, hi))
        s = ctypes.c_double(0.0)
        u = np.zeros(lo.size)
        rc = self.lib.dobcbf_min_relaxation(
            lo.size, b.size, _ptr(A), _ptr(b), _ptr(lo), _ptr(hi), ctypes.byref(s), _ptr(u)
        )
        return rc, s.value, u

    def safety_qp(self, P, u_ref, A, b, lo, hi):
        """The filter's policy -> (status name, u, slack)."""
        P, u_ref, A, b, lo, hi = map(self._arr, (P, u_ref, A, b, lo, hi))
        u = np.zeros(u_ref.size)
        slack = ctypes.c_double(0.0)
        st = self.lib.dobcbf_safety_qp(
            u_ref.size,
            _ptr(P),
            _ptr(u_ref),
            b.size,
            _ptr(A),
            _ptr(b),
            _ptr(lo),
            _ptr(hi),
            _ptr(u),
            ctypes.byref(slack),
        )
        return STATUS_NAMES[st], u, slack.value


class RobustParams(ctypes.Structure):
    """Mirror of ``RobustParams`` in fmu_src/src/robust.h."""

    _fields_ = [
        ("facets", ctypes.c_int),
        ("alpha_rot", ctypes.c_double),
        ("tilt_max", ctypes.c_double),
        ("a_brake", ctypes.c_double),
        ("tau", ctypes.c_double),
        ("brake_thrusts", ctypes.c_double * 2),
        ("drag_speed_margin", ctypes.c_double),
        ("rot_thrust_factor", ctypes.c_double),
        ("bisection_steps", ctypes.c_int),
        ("refine_rounds", ctypes.c_int),
        ("integration_margin", ctypes.c_double),
        ("loss_intervals", ctypes.c_int),
        ("thrust_loss_max", ctypes.c_double),
        ("drag_max", ctypes.c_double),
        ("wind_max", ctypes.c_double * 2),
        ("mass", ctypes.c_double),
        ("gravity", ctypes.c_double),
        ("k_rot", ctypes.c_double),
        ("dt", ctypes.c_double),
        ("safe_radius", ctypes.c_double),
        ("center", ctypes.c_double * 2),
        ("u_min", ctypes.c_double * 2),
        ("u_max", ctypes.c_double * 2),
        ("P", ctypes.c_double * 4),
    ]


class CRobust:
    """The C robust certificate (fmu_src/src/robust.c) for a Python ``RobustQuadrotorFilter``."""

    def __init__(self, library: Path, filt):
        self.lib = ctypes.CDLL(str(library))
        self.lib.robust_value.restype = ctypes.c_double
        self.lib.robust_successor_value.restype = ctypes.c_double
        self.lib.robust_successor_value.argtypes = [
            ctypes.c_void_p,
            _dp,
            ctypes.c_double,
            ctypes.c_double,
        ]
        p, m, d = filt.params, filt.model, filt.params.disturbance
        self.params = RobustParams(
            p.facets,
            p.alpha_rot,
            p.tilt_max,
            p.a_brake,
            p.tau,
            (ctypes.c_double * 2)(*p.brake_thrusts),
            p.drag_speed_margin,
            p.rot_thrust_factor,
            p.bisection_steps,
            p.refine_rounds,
            getattr(p, "integration_margin", 0.0),
            p.loss_intervals,
            d.thrust_loss_max,
            d.drag_max,
            (ctypes.c_double * 2)(*d.wind_max),
            m.mass,
            m.gravity,
            m.arm / m.inertia,
            m.dt,
            m.safe_radius,
            (ctypes.c_double * 2)(0.0, 0.0),
            (ctypes.c_double * 2)(*m.u_min),
            (ctypes.c_double * 2)(*m.u_max),
            (ctypes.c_double * 4)(*filt.P.ravel()),
        )
        self.cert = ctypes.create_string_buffer(1 << 16)
        why = ctypes.c_char_p()
        rc = self.lib.robust_setup(self.cert, ctypes.byref(self.params), ctypes.byref(why))
        if rc != 0:
            raise ValueError(why.value.decode())

    def value(self, x) -> float:
        return self.lib.robust_value(self.cert, _ptr(CQp._arr(x)))

    def successor_value(self, x, thrust: float, moment: float) -> float:
        return self.lib.robust_successor_value(self.cert, _ptr(CQp._arr(x)), thrust, moment)

    def filter(self, x, u_rl):
        u = np.zeros(2)
        slack = ctypes.c_double(0.0)
        st = self.lib.robust_filter(
            self.cert, _ptr(CQp._arr(x)), _ptr(CQp._arr(u_rl)), _ptr(u), ctypes.byref(slack)
        )
        return STATUS_NAMES[st], u, slack.value


class RobustLoop(ctypes.Structure):
    """Mirror of ``RobustLoop`` in fmu_src/src/robust.h."""

    _fields_ = [
        ("latency", ctypes.c_double),
        ("latency_min", ctypes.c_double),
        ("state_error", ctypes.c_double * 6),
        ("attitude_box_max", ctypes.c_double * 2),
        ("monitor_steps", ctypes.c_int),
        ("recovery", ctypes.c_int),
    ]


class LoopBounds(ctypes.Structure):
    """Mirror of ``LoopBounds`` in fmu_src/src/loop_bounds.h."""

    _fields_ = [
        ("mass", ctypes.c_double),
        ("gravity", ctypes.c_double),
        ("k_rot", ctypes.c_double),
        ("dt", ctypes.c_double),
        ("lam_lo", ctypes.c_double),
        ("lam_hi", ctypes.c_double),
        ("drag_max", ctypes.c_double),
        ("wind_max", ctypes.c_double * 2),
    ]


def _pending(pending) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(pending, float).reshape(2, 2))


class CRobustDeployed(CRobust):
    """The deployed loop of the C port (robust.c, loop_bounds.c) for a Python
    ``RobustQuadrotorFilter`` built with ``latency`` / ``latency_min`` / ``state_error``."""

    def __init__(self, library: Path, filt):
        super().__init__(library, filt)
        lib = self.lib
        lib.robust_box_successor_value.restype = ctypes.c_double
        dbl = ctypes.c_double
        lib.robust_box_successor_value.argtypes = [ctypes.c_void_p, _dp, _dp, dbl, dbl]
        lib.robust_box_envelope.restype = ctypes.c_double
        lib.robust_box_envelope.argtypes = [ctypes.c_void_p] + [ctypes.c_double] * 4
        se = np.zeros(6) if filt.state_error is None else filt.state_error
        self.loop = RobustLoop(
            filt.latency,
            filt.latency_min,
            (ctypes.c_double * 6)(*se),
            (ctypes.c_double * 2)(*filt.attitude_box_max),
            filt.monitor_steps,
            int(filt.recovery),
        )
        why = ctypes.c_char_p()
        if lib.robust_loop_check(self.cert, ctypes.byref(self.loop), ctypes.byref(why)) != 0:
            raise ValueError(why.value.decode())
        d = filt.params.disturbance
        m = filt.model
        self.bounds = LoopBounds(
            m.mass,
            m.gravity,
            m.arm / m.inertia,
            m.dt,
            0.0,
            d.thrust_loss_max,
            d.drag_max,
            (ctypes.c_double * 2)(*d.wind_max),
        )

    def box_successor_value(self, x, err, thrust: float, moment: float) -> float:
        return self.lib.robust_box_successor_value(
            self.cert, _ptr(CQp._arr(x)), _ptr(CQp._arr(err)), thrust, moment
        )

    def box_contains(self, x, err) -> bool:
        return bool(self.lib.robust_box_contains(self.cert, _ptr(CQp._arr(x)), _ptr(CQp._arr(err))))

    def box_envelope(self, theta, omega, e_theta, e_omega) -> float:
        return self.lib.robust_box_envelope(self.cert, theta, omega, e_theta, e_omega)

    def command_box(self, x, pending):
        """Centre and half-widths of the box the next command starts from (``pending``: two
        commands as ``(u_1, u_2)``, newest first)."""
        c, h = np.zeros(6), np.zeros(6)
        self.lib.robust_command_box(
            self.cert,
            ctypes.byref(self.loop),
            _ptr(CQp._arr(x)),
            _ptr(_pending(pending)),
            _ptr(c),
            _ptr(h),
        )
        return c, h

    def filter_deployed(self, x, pending, u_rl):
        u = np.zeros(2)
        slack = ctypes.c_double(0.0)
        st = self.lib.robust_filter_deployed(
            self.cert,
            ctypes.byref(self.loop),
            _ptr(CQp._arr(x)),
            _ptr(_pending(pending)),
            _ptr(CQp._arr(u_rl)),
            _ptr(u),
            ctypes.byref(slack),
        )
        return STATUS_NAMES[st], u, slack.value

    def class_consistency(self, x, d_hat, u_obs, gam):
        lo, hi = ctypes.c_double(), ctypes.c_double()
        ok = self.lib.robust_class_consistency(
            self.cert,
            _ptr(CQp._arr(x)),
            _ptr(CQp._arr(d_hat)),
            _ptr(CQp._arr(u_obs)),
            _ptr(CQp._arr(gam)),
            ctypes.byref(lo),
            ctypes.byref(hi),
        )
        return bool(ok), ((lo.value, hi.value) if ok else None)

    def recovery(self, x, u_rl):
        u = np.zeros(2)
        slack = ctypes.c_double(0.0)
        self.lib.robust_recovery(
            self.cert, _ptr(CQp._arr(x)), _ptr(CQp._arr(u_rl)), _ptr(u), ctypes.byref(slack)
        )
        return u, slack.value

    def _box(self, name, lo, hi, *args):
        out_lo, out_hi = np.zeros(6), np.zeros(6)
        fn = getattr(self.lib, name)
        fn(
            ctypes.byref(self.bounds),
            _ptr(CQp._arr(lo)),
            _ptr(CQp._arr(hi)),
            *args,
            _ptr(out_lo),
            _ptr(out_hi),
        )
        return out_lo, out_hi

    def hold_box(self, lo, hi, thrust, moment, durations):
        d = ctypes.c_double
        return self._box(
            "lb_hold_box", lo, hi, d(thrust), d(moment), d(durations[0]), d(durations[1])
        )

    def two_phase_box(self, lo, hi, first, second, switch):
        d = ctypes.c_double
        return self._box(
            "lb_two_phase_box",
            lo,
            hi,
            d(first[0]),
            d(first[1]),
            d(second[0]),
            d(second[1]),
            d(switch[0]),
            d(switch[1]),
        )

    def command_start_box(self, lo, hi, pending_tm, latency):
        d = ctypes.c_double
        return self._box(
            "lb_command_start_box", lo, hi, _ptr(_pending(pending_tm)), d(latency[0]), d(latency[1])
        )

    def next_measurement_box(self, lo, hi, command_tm, pending_tm, latency):
        d = ctypes.c_double
        return self._box(
            "lb_next_measurement_box",
            lo,
            hi,
            d(command_tm[0]),
            d(command_tm[1]),
            _ptr(_pending(pending_tm)),
            d(latency[0]),
            d(latency[1]),
        )


MONITOR_WINDOW = 10  # ROBUST_MONITOR_WINDOW of robust.h


class RobustLoopState(ctypes.Structure):
    """Mirror of ``RobustLoopState`` in fmu_src/src/robust.h."""

    _fields_ = [
        ("applied", (ctypes.c_double * 2) * 3),
        ("started", ctypes.c_int),
        ("outside_run", ctypes.c_int),
        ("out_of_class", ctypes.c_int),
        ("monitor_count", ctypes.c_int),
        ("monitor_rows", ((ctypes.c_double * 4) * 3) * MONITOR_WINDOW),
        ("monitor_c", ctypes.c_double * MONITOR_WINDOW),
    ]


class RobustStepInfo(ctypes.Structure):
    _fields_ = [
        ("in_class", ctypes.c_int),
        ("out_of_class", ctypes.c_int),
        ("loss_lo", ctypes.c_double),
        ("loss_hi", ctypes.c_double),
    ]


class CRobustStepper:
    """``robust_step`` of the C port with its loop state: one filter step after the observer's
    update (the estimate and its bound come from the caller)."""

    STATUS = {**STATUS_NAMES, 4: "out_of_class"}

    def __init__(self, deployed: CRobustDeployed, u0):
        self.c = deployed
        self.state = RobustLoopState()
        u0 = CQp._arr(u0)
        deployed.lib.robust_loop_reset(ctypes.byref(self.state), _ptr(u0))

    def observed_input(self):
        lib = self.c.lib
        lib.robust_observed_input.restype = _dp
        p = lib.robust_observed_input(
            self.c.cert, ctypes.byref(self.c.loop), ctypes.byref(self.state)
        )
        return None if not p else np.array([p[0], p[1]])

    def step(self, x, u_rl, d_hat, gam, u_obs, obs_a, obs_interval):
        u = np.zeros(2)
        slack = ctypes.c_double(0.0)
        info = RobustStepInfo()
        st = self.c.lib.robust_step(
            self.c.cert,
            ctypes.byref(self.c.loop),
            ctypes.byref(self.state),
            _ptr(CQp._arr(x)),
            _ptr(CQp._arr(u_rl)),
            _ptr(CQp._arr(d_hat)),
            _ptr(CQp._arr(gam)),
            None if u_obs is None else _ptr(CQp._arr(u_obs)),
            ctypes.c_double(obs_a),
            ctypes.c_double(obs_interval),
            _ptr(u),
            ctypes.byref(slack),
            ctypes.byref(info),
        )
        return u, {
            "status": self.STATUS[st],
            "slack": slack.value,
            "disturbance_in_class": bool(info.in_class),
            "out_of_class": bool(info.out_of_class),
        }


# ---- the robust unicycle (fmu_src/src/unicycle_robust.c) ----------------------------------


class UniRobustParams(ctypes.Structure):
    """Mirror of ``UniRobustParams`` in fmu_src/src/unicycle_robust.h."""

    _fields_ = [
        ("dt", ctypes.c_double),
        ("slip_max", ctypes.c_double),
        ("margin", ctypes.c_double),
        ("turn_rate", ctypes.c_double),
        ("latency", ctypes.c_double),
        ("latency_min", ctypes.c_double),
        ("state_error", ctypes.c_double * 3),
        ("n_obstacles", ctypes.c_int),
        ("obstacles", (ctypes.c_double * 3) * 8),
        ("u_min", ctypes.c_double * 2),
        ("u_max", ctypes.c_double * 2),
        ("grid", ctypes.c_int),
        ("bisection_steps", ctypes.c_int),
    ]


class CUnicycleRobust:
    """The C port of a Python ``RobustUnicycleFilter`` (its parameters copied), one state at a
    time."""

    def __init__(self, library: Path, filt):
        lib = self.lib = ctypes.CDLL(str(library))
        for name in ("travel_bound", "clearance", "value", "worst_margin", "switch_value"):
            getattr(lib, f"uni_robust_{name}").restype = ctypes.c_double
        lib.uni_robust_travel_bound.argtypes = [ctypes.c_void_p, ctypes.c_double]
        lib.uni_robust_backup.argtypes = [ctypes.c_void_p, ctypes.c_double, _dp]
        lib.uni_robust_size.restype = ctypes.c_size_t
        m = filt.model
        obst = (ctypes.c_double * 3 * 8)()
        for k, row in enumerate(m.obstacles):
            obst[k] = (ctypes.c_double * 3)(*row)
        self.params = UniRobustParams(
            m.dt,
            filt.slip_max,
            filt.margin,
            filt.turn_rate,
            filt.latency,
            filt.latency_min,
            (ctypes.c_double * 3)(*filt.state_error),
            len(m.obstacles),
            obst,
            (ctypes.c_double * 2)(*m.u_min),
            (ctypes.c_double * 2)(*m.u_max),
            int(round(np.sqrt(len(filt.grid)))),
            filt.bisection_steps,
        )
        self.buf = ctypes.create_string_buffer(int(lib.uni_robust_size()))
        why = ctypes.c_char_p()
        rc = lib.uni_robust_setup(self.buf, ctypes.byref(self.params), ctypes.byref(why))
        if rc != 0:
            raise ValueError(why.value.decode())

    @staticmethod
    def setup_error(library: Path, params: UniRobustParams) -> str | None:
        """The message uni_robust_setup refuses ``params`` with (None: accepted)."""
        lib = ctypes.CDLL(str(library))
        lib.uni_robust_size.restype = ctypes.c_size_t
        buf = ctypes.create_string_buffer(int(lib.uni_robust_size()))
        why = ctypes.c_char_p()
        rc = lib.uni_robust_setup(buf, ctypes.byref(params), ctypes.byref(why))
        return None if rc == 0 else why.value.decode()

    def travel_bound(self, theta: float) -> float:
        return self.lib.uni_robust_travel_bound(self.buf, float(theta))

    def clearance(self, p) -> float:
        return self.lib.uni_robust_clearance(self.buf, _ptr(CQp._arr(p)))

    def value(self, x) -> float:
        return self.lib.uni_robust_value(self.buf, _ptr(CQp._arr(x)))

    def backup(self, theta: float) -> np.ndarray:
        u = np.zeros(2)
        self.lib.uni_robust_backup(self.buf, float(theta), _ptr(u))
        return u

    def worst_margin(self, x, u, pending) -> float:
        x, u, pending = (CQp._arr(a) for a in (x, u, pending))
        return self.lib.uni_robust_worst_margin(self.buf, _ptr(x), _ptr(u), _ptr(pending))

    def switch_value(self, x, pending) -> float:
        x, pending = CQp._arr(x), CQp._arr(pending)
        return self.lib.uni_robust_switch_value(self.buf, _ptr(x), _ptr(pending))

    def certified(self, x, u_applied=None) -> bool:
        ua = None if u_applied is None else CQp._arr(u_applied)
        return bool(self.lib.uni_robust_certified(self.buf, _ptr(CQp._arr(x)), _ptr(ua)))

    def decide(self, x, u_rl, pending):
        """-> (u_safe, status name, slack)."""
        u = np.zeros(2)
        slack = ctypes.c_double(0.0)
        x, u_rl, pending = (CQp._arr(a) for a in (x, u_rl, pending))
        st = self.lib.uni_robust_decide(
            self.buf, _ptr(x), _ptr(u_rl), _ptr(pending), _ptr(u), ctypes.byref(slack)
        )
        return u, STATUS_NAMES[st], slack.value
