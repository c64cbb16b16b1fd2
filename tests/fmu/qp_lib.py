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
