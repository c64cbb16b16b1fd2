"""The CBF quadratic program of eq. 12, solved with piqp's dense solver.

    minimise 1/2 (u - u_rl)^T P (u - u_rl)   s.t.   a_j . u + b_j >= 0 (rows),  u_min <= u <= u_max

Infeasibility policy (input limits can make the rows unsatisfiable): compute the smallest uniform
relaxation ``s* = min_{u in U} max_j max(0, -(a_j . u + b_j))`` and return the QP's solution
with every row relaxed by ``s*``: the input in U that best satisfies the rows, and among those the
closest to ``u_rl``. ``slack`` reports ``s*``. Every piqp status is checked. The rows go to piqp
scaled to unit size (same constraints, same ``s*``); an answer that satisfies the rows within
the relaxation tolerance is labelled ``solved`` whichever stage found it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import piqp

# Relative regularisation of the slack problem (makes its solution unique; ~1e-8 effect on s*).
_SLACK_REG = 1e-8
# Rows are relaxed by s* plus this tolerance in the second stage so it is feasible numerically.
_RELAX_TOL = 1e-9
# ``u_rl`` counts as satisfying the constraints within this absolute tolerance.
FEASIBLE_TOL = 1e-12


# Statuses of a result that could not meet every constraint row (the least-violation input).
UNMET_STATUSES = ("infeasible_relaxed", "solver_failed")


@dataclass
class QpResult:
    u: np.ndarray
    status: str  # "unchanged" | "solved" | one of UNMET_STATUSES
    slack: float
    solve_us: float


def _dense_solver(eps: float = 1e-10) -> piqp.DenseSolver:
    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    # A tight duality gap matters: piqp's defaults stop ~1e-6 from the optimum on these problems.
    solver.settings.eps_abs = eps
    solver.settings.eps_rel = 0.0
    solver.settings.eps_duality_gap_abs = 1e-12
    solver.settings.eps_duality_gap_rel = 0.0
    solver.settings.max_iter = 200
    return solver


class CbfQp:
    """A QP with ``m`` inputs and ``rows`` CBF rows: set up once, updated every solve."""

    def __init__(self, P: np.ndarray, u_min: np.ndarray, u_max: np.ndarray, rows: int):
        self.m = P.shape[0]
        self.rows = rows
        self.P = np.asfortranarray(P, dtype=float)
        self.u_min, self.u_max = u_min.astype(float), u_max.astype(float)
        self._lo, self._hi = self.u_min.tolist(), self.u_max.tolist()
        self._h_l = np.full(rows, -np.inf)
        self._main = _dense_solver()
        self._main.setup(
            self.P,
            np.zeros(self.m),
            None,
            None,
            np.asfortranarray(np.zeros((rows, self.m))),
            self._h_l,
            np.ones(rows),
            self.u_min,
            self.u_max,
        )
        # Slack problem over z = (u, s): min s + reg/2 ||u - u_rl||_P^2, rows a.u + s >= -b, s >= 0.
        m1 = self.m + 1
        P1 = np.zeros((m1, m1))
        P1[: self.m, : self.m] = _SLACK_REG * self.P
        P1[self.m, self.m] = _SLACK_REG
        self._P1 = np.asfortranarray(P1)
        self._G1 = np.zeros((rows, m1), order="F")
        self._G1[:, self.m] = -1.0
        self._slack = _dense_solver()
        self._slack.setup(
            self._P1,
            np.zeros(m1),
            None,
            None,
            self._G1,
            self._h_l,
            np.ones(rows),
            np.append(self.u_min, 0.0),
            np.append(self.u_max, np.inf),
        )

    def solve(self, u_rl: np.ndarray, A: np.ndarray, b: np.ndarray) -> QpResult:
        """Rows ``A u + b >= 0`` (``A``: ``(rows, m)``)."""
        t0 = time.perf_counter()
        if (A @ u_rl + b).min() >= -FEASIBLE_TOL and self._in_box(u_rl):
            return QpResult(u_rl.copy(), "unchanged", 0.0, (time.perf_counter() - t0) * 1e6)
        # Each row scaled to unit inf-norm: the same constraints, far better conditioned
        # (quadrotor rows carry gamma^2 ~ 400; unscaled rows of size 1e6 made piqp fail).
        scale = np.abs(A).max(axis=1)
        scale[scale == 0.0] = 1.0
        G = np.asfortranarray(-A / scale[:, None])
        h = b / scale
        c = -(self.P @ u_rl)
        self._main.update(c=c, G=G, h_u=h)
        status = self._main.solve()
        if status == piqp.PIQP_SOLVED:
            u = self._project(self._main.result.x)
            return QpResult(u, "solved", 0.0, (time.perf_counter() - t0) * 1e6)
        # Infeasible (or numerically stuck): minimal uniform relaxation s* of the rows as given
        # (row j relaxed by s* / scale_j once scaled), then the relaxed QP.
        self._G1[:, : self.m] = G
        self._G1[:, self.m] = -1.0 / scale
        self._slack.update(c=np.append(_SLACK_REG * c, 1.0), G=self._G1, h_u=h)
        status1 = self._slack.solve()
        if status1 != piqp.PIQP_SOLVED:
            u = self._best_effort_box(u_rl, A, b)
            s = float(max(0.0, -np.min(A @ u + b)))
            return QpResult(u, "solver_failed", s, (time.perf_counter() - t0) * 1e6)
        z = self._slack.result.x
        s_star = float(max(z[self.m], 0.0, -np.min(A @ self._project(z[: self.m]) + b)))
        self._main.update(h_u=h + (s_star + _RELAX_TOL * (1.0 + s_star)) / scale)
        status2 = self._main.solve()
        u = self._project(self._main.result.x if status2 == piqp.PIQP_SOLVED else z[: self.m])
        slack = float(max(0.0, -np.min(A @ u + b)))
        # A feasible QP on which piqp's first solve stalled comes back with s* ~ 0: label it by
        # what the answer satisfies, not by the path that found it.
        if slack <= _RELAX_TOL * (1.0 + float(np.max(scale))):
            return QpResult(u, "solved", 0.0, (time.perf_counter() - t0) * 1e6)
        return QpResult(u, "infeasible_relaxed", slack, (time.perf_counter() - t0) * 1e6)

    def _in_box(self, u: np.ndarray) -> bool:
        return all(lo <= v <= hi for lo, v, hi in zip(self._lo, u.tolist(), self._hi))

    def _project(self, u: np.ndarray) -> np.ndarray:
        # Interior-point iterates can sit 1e-12 outside the box: keep the output inside U exactly.
        return np.minimum(np.maximum(u, self.u_min), self.u_max)

    def _best_effort_box(self, u_rl, A, b) -> np.ndarray:
        """Last resort if piqp fails twice: the best box vertex or ``u_rl`` projected, whichever
        has the smaller worst-row violation (always finite, always in U)."""
        grids = np.meshgrid(*[[lo, hi] for lo, hi in zip(self.u_min, self.u_max)])
        cands = np.vstack([np.stack([g.ravel() for g in grids], -1), self._project(u_rl)])
        worst = np.min(cands @ A.T + b, axis=1)
        return cands[int(np.argmax(worst))].copy()
