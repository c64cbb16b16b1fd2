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
