"""The DOB-CBF QP: optimal on random problems (independent exact solver by active-set
enumeration, plus scipy's LP for the infeasible case), unchanged when already safe."""

import itertools

import numpy as np
from scipy.optimize import linprog

from dobcbf.qp import CbfQp


def _enumerate_qp(P, u_rl, A, b, lo, hi):
    """Exact solution of min 1/2 (u-u_rl)' P (u-u_rl) s.t. A u + b >= 0, lo <= u <= hi, by trying
    every active set of up to m constraints (fine for m = 2). None if infeasible."""
    m = len(u_rl)
    rows = [(A[j], -b[j]) for j in range(len(b))]  # a.u >= -b
    rows += [(np.eye(m)[i], lo[i]) for i in range(m)] + [(-np.eye(m)[i], -hi[i]) for i in range(m)]
    best, best_val = None, np.inf
    for k in range(m + 1):
        for act in itertools.combinations(range(len(rows)), k):
            C = np.array([rows[i][0] for i in act]).reshape(k, m)
            d = np.array([rows[i][1] for i in act])
            K = np.block([[P, -C.T], [C, np.zeros((k, k))]])
            rhs = np.concatenate([P @ u_rl, d])
            try:
                sol = np.linalg.solve(K, rhs)
            except np.linalg.LinAlgError:
                continue
            u = sol[:m]
            if all(r @ u >= v - 1e-9 for r, v in rows):
                val = 0.5 * (u - u_rl) @ P @ (u - u_rl)
                if val < best_val - 1e-15:
                    best, best_val = u, val
    return best


def _random_problem(rng, rows):
    m = 2
    L = rng.normal(size=(m, m))
    P = L @ L.T + 0.1 * np.eye(m)
    lo = rng.uniform(-2, 0, m)
    hi = lo + rng.uniform(0.5, 3, m)
    A = rng.normal(size=(rows, m))
    b = rng.normal(size=rows)
    u_rl = rng.uniform(lo - 1, hi + 1)
    return P, u_rl, A, b, lo, hi


def test_optimal_on_1000_random_problems():
    rng = np.random.default_rng(0)
    checked = {"solved": 0, "infeasible_relaxed": 0, "unchanged": 0}
    for _ in range(1000):
        rows = int(rng.integers(1, 6))
        P, u_rl, A, b, lo, hi = _random_problem(rng, rows)
        res = CbfQp(P, lo, hi, rows).solve(u_rl, A, b)
        assert np.all(np.isfinite(res.u)) and np.all(res.u >= lo) and np.all(res.u <= hi)
        checked[res.status] += 1
        ref = _enumerate_qp(P, u_rl, A, b, lo, hi)
        if res.status in ("solved", "unchanged"):
            assert ref is not None
            np.testing.assert_allclose(res.u, ref, atol=1e-6)
            assert res.slack == 0.0
        else:
            assert res.status == "infeasible_relaxed"
            # minimal uniform relaxation by an LP over (u, s): min s, -a.u - s <= b, box, s >= 0
            lp = linprog(
                c=[0, 0, 1],
                A_ub=np.hstack([-A, -np.ones((rows, 1))]),
                b_ub=b,
                bounds=[(lo[0], hi[0]), (lo[1], hi[1]), (0, None)],
            )
            assert lp.status == 0 and lp.x[2] > 0
            assert abs(res.slack - lp.x[2]) < 1e-6
            ref = _enumerate_qp(P, u_rl, A, b + lp.x[2] + 1e-9, lo, hi)
            np.testing.assert_allclose(res.u, ref, atol=1e-5)
    assert min(checked.values()) >= 30, checked  # every branch exercised


def test_safe_command_is_returned_unchanged():
    rng = np.random.default_rng(1)
    for _ in range(200):
        P, _, A, b, lo, hi = _random_problem(rng, 3)
        u_rl = rng.uniform(lo, hi)
        b = np.maximum(b, -(A @ u_rl))  # make u_rl satisfy every row
        res = CbfQp(P, lo, hi, 3).solve(u_rl, A, b)
        assert res.status == "unchanged"
        assert np.array_equal(res.u, u_rl)


def test_kkt_conditions_hold():
    rng = np.random.default_rng(2)
    for _ in range(300):
        P, u_rl, A, b, lo, hi = _random_problem(rng, 4)
        res = CbfQp(P, lo, hi, 4).solve(u_rl, A, b)
        if res.status != "solved":
            continue
        u = res.u
        active = np.abs(A @ u + b) < 1e-7
        box_lo, box_hi = np.abs(u - lo) < 1e-7, np.abs(u - hi) < 1e-7
        # stationarity: P (u - u_rl) = sum lam_j a_j + mu_lo - mu_hi with all multipliers >= 0
        C = np.vstack([A[active], np.eye(2)[box_lo], -np.eye(2)[box_hi]])
        if C.shape[0] == 0:
            np.testing.assert_allclose(u, u_rl, atol=1e-7)
            continue
        lam, *_ = np.linalg.lstsq(C.T, P @ (u - u_rl), rcond=None)
        np.testing.assert_allclose(C.T @ lam, P @ (u - u_rl), atol=1e-6)
        assert np.all(lam >= -1e-6)


def test_badly_scaled_feasible_problems_are_solved_not_relaxed():
    """Rows from 1e-3 to 1e7 in size, some tight at a feasible point: every one is labelled
    solved and optimal. (Unscaled, piqp failed on about 3 % of these and the QP reported them
    as infeasible or as a solver failure.)"""
    rng = np.random.default_rng(0)
    lo, hi, P = np.array([-1.5, -1.5]), np.array([1.5, 1.5]), np.eye(2)
    qp = CbfQp(P, lo, hi, 3)
    for _ in range(500):
        size = 10 ** rng.uniform(-3, 7)
        A = rng.normal(size=(3, 2)) * size
        u_feasible = rng.uniform(lo, hi)
        b = -(A @ u_feasible) + np.abs(rng.normal(size=3)) * size * rng.choice([0, 1e-9, 1e-3], 3)
        u_rl = rng.uniform(lo, hi) * 1.2
        res = qp.solve(u_rl, A, b)
        assert res.status in ("solved", "unchanged"), (res.status, size)
        assert res.slack == 0.0
        assert np.min((A @ res.u + b) / np.abs(A).max(axis=1)) >= -1e-8
        ref = _enumerate_qp(P, u_rl, A / size, b / size, lo, hi)
        np.testing.assert_allclose(res.u, ref, atol=1e-6)
