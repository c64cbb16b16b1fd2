"""The C QP solver (fmu_src/src/qp.c) against piqp and against the Python filter's policy."""

from __future__ import annotations

import numpy as np
import piqp
import pytest
from qp_lib import QP_INFEASIBLE, QP_OK
from scipy.optimize import linprog

from dobcbf.qp import CbfQp

N_PROBLEMS = 10_000
MARGIN = 0.05  # problems closer than this to the feasibility boundary are not drawn


def feasibility_margin(A, b, lo, hi) -> float:
    """max over the box of min_j (a_j u + b_j) / |a_j|: > 0 feasible with room, < 0 infeasible."""
    m, n = A.shape
    norms = np.linalg.norm(A, axis=1)
    c = np.zeros(n + 1)
    c[-1] = -1.0
    res = linprog(
        c,
        A_ub=np.hstack([-A / norms[:, None], np.ones((m, 1))]),
        b_ub=b / norms,
        bounds=[(lo_i, hi_i) for lo_i, hi_i in zip(lo, hi)] + [(None, None)],
    )
    assert res.status == 0, res.message
    return -res.fun


def piqp_solve(P, q, A, b, lo, hi):
    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    solver.settings.eps_abs = 1e-12
    solver.settings.eps_rel = 1e-12
    solver.settings.max_iter = 500
    G = np.asfortranarray(A)
    solver.setup(np.asfortranarray(P), q, None, None, G, -b, np.full(b.size, np.inf), lo, hi)
    return solver.solve(), solver.result.x.copy()


def all_rows(A, b, lo, hi):
    n = lo.size
    return np.vstack([A, np.eye(n), -np.eye(n)]), np.concatenate([b, -lo, hi])


def is_kkt_point(P, q, A, b, lo, hi, x) -> bool:
    """Primal feasible, and the gradient is a nonnegative combination of active rows' normals."""
    G, h = all_rows(A, b, lo, hi)
    s = G @ x + h
    if s.min() < -1e-10:
        return False
    grad = P @ x + q
    active = s < 1e-9
    if not active.any():
        return bool(np.linalg.norm(grad) < 1e-9)
    lam = np.linalg.lstsq(G[active].T, grad, rcond=None)[0]
    return bool(lam.min() > -1e-9 and np.linalg.norm(G[active].T @ lam - grad) < 1e-9)


def polish(P, q, A, b, lo, hi, x, tol):
    """piqp's interior-point answer is ~1e-6 accurate near weakly active rows: solve the
    equality-constrained QP on the rows piqp found active (slack < tol) exactly."""
    G, h = all_rows(A, b, lo, hi)
    act = G @ x + h < tol
    if not act.any():
        return np.linalg.solve(P, -q)
    N, d = G[act], h[act]
    x_p = np.linalg.lstsq(N, -d, rcond=None)[0]
    _, sv, vt = np.linalg.svd(N)
    rank = int(np.sum(sv > 1e-10 * sv[0]))
    Z = vt[rank:].T
    if Z.shape[1] == 0:
        return x_p
    return x_p + Z @ np.linalg.solve(Z.T @ P @ Z, -Z.T @ (P @ x_p + q))


def reference_optimum(P, q, A, b, lo, hi, x_piqp):
    """piqp's optimum, polished on its own active set and certified by the KKT conditions."""
    for tol in (1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-5, 1e-4):
        x = polish(P, q, A, b, lo, hi, x_piqp, tol)
        if is_kkt_point(P, q, A, b, lo, hi, x):
            return x
    raise AssertionError("piqp's answer could not be certified")


def random_problem(rng):
    n = 2 if rng.random() < 0.9 else int(rng.integers(3, 5))
    m = int(rng.integers(1, 13))
    M = rng.normal(size=(n, n))
    P = M @ M.T + rng.uniform(0.05, 5.0) * np.eye(n)
    q = 3.0 * rng.normal(size=n)
    A = rng.normal(size=(m, n))
    b = 1.5 * rng.normal(size=m) + 1.0
    lo, hi = -rng.uniform(0.2, 3.0, n), rng.uniform(0.2, 3.0, n)
    return P, q, A, b, lo, hi


def test_c_qp_matches_piqp_on_random_problems(c_qp):
    rng = np.random.default_rng(20231)
    feasible = infeasible = skipped = 0
    worst = 0.0
    while feasible + infeasible < N_PROBLEMS:
        P, q, A, b, lo, hi = random_problem(rng)
        margin = feasibility_margin(A, b, lo, hi)
        if abs(margin) < MARGIN:
            skipped += 1
            continue
        status, x_piqp = piqp_solve(P, q, A, b, lo, hi)
        rc, x_c = c_qp.solve(P, q, A, b, lo, hi)
        if margin > 0:
            feasible += 1
            assert status == piqp.PIQP_SOLVED, status
            assert rc == QP_OK, (rc, P, q, A, b, lo, hi)
            x_ref = reference_optimum(P, q, A, b, lo, hi, x_piqp)
            assert np.max(np.abs(x_ref - x_piqp)) < 1e-4  # polishing stayed at piqp's optimum
            err = float(np.max(np.abs(x_c - x_ref)))
            assert err <= 1e-8, (err, P, q, A, b, lo, hi)
            worst = max(worst, err)
        else:
            infeasible += 1
            assert status == piqp.PIQP_PRIMAL_INFEASIBLE, status
            assert rc == QP_INFEASIBLE, (rc, P, q, A, b, lo, hi)
    # Both kinds must be well represented for the check to mean anything.
    assert feasible > 3000 and infeasible > 3000, (feasible, infeasible, skipped)
    print(
        f"QP check: {feasible} feasible (worst |x_c - x_piqp| {worst:.1e}), "
        f"{infeasible} infeasible, {skipped} near the boundary not drawn"
    )


def test_min_relaxation_is_the_lp_optimum(c_qp):
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 300:
        _, _, A, b, lo, hi = random_problem(rng)
        m, n = A.shape
        # s* = min s subject to A u + b + s >= 0, lo <= u <= hi, s >= 0
        c = np.zeros(n + 1)
        c[-1] = 1.0
        res = linprog(
            c, A_ub=np.hstack([-A, -np.ones((m, 1))]), b_ub=b, bounds=[*zip(lo, hi), (0, None)]
        )
        rc, s_star, u = c_qp.min_relaxation(A, b, lo, hi)
        assert rc == QP_OK
        assert s_star == pytest.approx(res.fun, abs=1e-9)
        assert np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)
        assert max(0.0, float(-(A @ u + b).min())) == pytest.approx(s_star, abs=1e-9)
        checked += 1


def test_policy_matches_python_filter_qp(c_qp):
    """The C policy (unchanged / solved / infeasible_relaxed) against dobcbf.qp.CbfQp."""
    rng = np.random.default_rng(11)
    seen = {"unchanged": 0, "solved": 0, "infeasible_relaxed": 0}
    for _ in range(1500):
        m = int(rng.integers(1, 8))
        M = rng.normal(size=(2, 2))
        P = M @ M.T + rng.uniform(0.05, 3.0) * np.eye(2)
        lo, hi = -rng.uniform(0.2, 2.0, 2), rng.uniform(0.2, 2.0, 2)
        A, b = rng.normal(size=(m, 2)), rng.normal(size=m) + 0.5
        u_rl = rng.uniform(lo - 0.5, hi + 0.5)
        ref = CbfQp(P, lo, hi, m).solve(u_rl, A, b)
        status, u, slack = c_qp.safety_qp(P, u_rl, A, b, lo, hi)
        assert status == ref.status
        np.testing.assert_allclose(u, ref.u, atol=1e-6, rtol=0)
        assert slack == pytest.approx(ref.slack, abs=1e-6)
        assert np.all(u >= lo) and np.all(u <= hi)
        seen[status] += 1
    assert min(seen.values()) > 100, seen


def test_bad_input_is_rejected_not_solved(c_qp):
    P, A, b = np.eye(2), np.array([[1.0, 0.0]]), np.array([0.0])
    lo, hi = -np.ones(2), np.ones(2)
    assert c_qp.safety_qp(P, [np.nan, 0.0], A, b, lo, hi)[0] == "error"
    assert c_qp.safety_qp(-np.eye(2), [2.0, 0.0], A, b, lo, hi)[0] in ("error", "solver_failed")
    assert c_qp.safety_qp(P, [0.0, 0.0], A, b, hi, lo)[0] == "error"  # lo > hi
    rc, _ = c_qp.solve(np.diag([1.0, -1.0]), np.zeros(2), A, b, lo, hi)
    assert rc == 3  # not positive definite
