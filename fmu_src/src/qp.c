/* Dense dual active-set QP (Goldfarb-Idnani) and the safety filter's infeasibility policy.
 *
 * Notation: every inequality is stored as a normal vector nrm_k and an offset off_k meaning
 * nrm_k . x + off_k >= 0. The solver keeps J with J J' = G^-1 and an upper-triangular R with
 * J' N = [R; 0] for the matrix N of active normals, updated by Givens rotations when a
 * constraint enters or leaves the active set.
 */
#include "qp.h"

#include <math.h>
#include <string.h>

#define QN DOBCBF_QP_MAX_N
#define QMAXC (DOBCBF_QP_MAX_ROWS + 2 * DOBCBF_QP_MAX_N + 1)

/* Tolerances. Feasibility is judged relative to the size of a row's terms. */
#define FEAS_TOL 1e-12
#define DEPENDENT_TOL 1e-12
#define UNCHANGED_TOL 1e-12
/* Second-stage relaxation beyond s*, as in dobcbf/qp.py. */
#define RELAX_TOL 1e-9

typedef struct {
    int n;
    int count;
    double nrm[QMAXC][QN];
    double off[QMAXC];
} Rows;

static int all_finite(const double *v, int k) {
    int i;
    for (i = 0; i < k; i++) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

static double dot(int n, const double *a, const double *b) {
    double s = 0.0;
    int i;
    for (i = 0; i < n; i++) {
        s += a[i] * b[i];
    }
    return s;
}

/* Collect the general rows (with an extra offset added to each) and the finite box bounds. */
static int build_rows(Rows *rows, int n, int m, const double *C, const double *d, double extra,
                      const double *lo, const double *hi) {
    int j, i;
    rows->n = n;
    rows->count = 0;
    for (j = 0; j < m; j++) {
        for (i = 0; i < n; i++) {
            rows->nrm[rows->count][i] = C[j * n + i];
        }
        rows->off[rows->count] = d[j] + extra;
        rows->count++;
    }
    for (i = 0; i < n; i++) {
        if (lo != NULL && lo[i] > -HUGE_VAL) {
            memset(rows->nrm[rows->count], 0, sizeof(rows->nrm[0]));
            rows->nrm[rows->count][i] = 1.0;
            rows->off[rows->count] = -lo[i];
            rows->count++;
        }
        if (hi != NULL && hi[i] < HUGE_VAL) {
            memset(rows->nrm[rows->count], 0, sizeof(rows->nrm[0]));
            rows->nrm[rows->count][i] = -1.0;
            rows->off[rows->count] = hi[i];
            rows->count++;
        }
    }
    return rows->count;
}

static double row_tolerance(const Rows *rows, int k, const double *x) {
    double scale = 1.0 + fabs(rows->off[k]);
    int i;
    for (i = 0; i < rows->n; i++) {
        scale += fabs(rows->nrm[k][i] * x[i]);
    }
    return FEAS_TOL * scale;
}

/* Givens rotation (c, s) with c a + s b = hypot(a, b) and -s a + c b = 0. */
static double givens(double a, double b, double *c, double *s) {
    double h = hypot(a, b);
    if (h == 0.0) {
        *c = 1.0;
        *s = 0.0;
    } else {
        *c = a / h;
        *s = b / h;
    }
    return h;
}

static void rotate_columns(int n, double J[QN][QN], int i1, int i2, double c, double s) {
    int r;
    for (r = 0; r < n; r++) {
        double a = J[r][i1];
        double b = J[r][i2];
        J[r][i1] = c * a + s * b;
        J[r][i2] = -s * a + c * b;
    }
}

static int gi_solve(int n, const double *G, const double *q, const Rows *rows, double *x,
                    int *iterations) {
    double L[QN][QN];
    double J[QN][QN];
    double R[QN][QN];
    double u[QN + 1];
    double dvec[QN], z[QN], r[QN];
    int active[QN];
    unsigned char is_active[QMAXC];
    int nact = 0;
    int iter = 0;
    const int max_iter = 10 * (rows->count + n) + 50;
    int i, j, k;

    /* Cholesky G = L L'. */
    memset(L, 0, sizeof(L));
    for (j = 0; j < n; j++) {
        double diag = G[j * n + j];
        for (k = 0; k < j; k++) {
            diag -= L[j][k] * L[j][k];
        }
        if (!(diag > 0.0)) {
            return DOBCBF_QP_BAD_INPUT;
        }
        L[j][j] = sqrt(diag);
        for (i = j + 1; i < n; i++) {
            double v = G[i * n + j];
            for (k = 0; k < j; k++) {
                v -= L[i][k] * L[j][k];
            }
            L[i][j] = v / L[j][j];
        }
    }
    /* J = L^-T: solve L' J = I column by column (J is upper triangular). */
    memset(J, 0, sizeof(J));
    for (j = 0; j < n; j++) {
        for (i = n - 1; i >= 0; i--) {
            double v = (i == j) ? 1.0 : 0.0;
            for (k = i + 1; k < n; k++) {
                v -= L[k][i] * J[k][j];
            }
            J[i][j] = v / L[i][i];
        }
    }
    /* Unconstrained optimum x = -G^-1 q = -J J' q. */
    for (i = 0; i < n; i++) {
        dvec[i] = 0.0;
        for (k = 0; k < n; k++) {
            dvec[i] += J[k][i] * q[k];
        }
    }
    for (i = 0; i < n; i++) {
        x[i] = 0.0;
        for (k = 0; k < n; k++) {
            x[i] -= J[i][k] * dvec[k];
        }
    }
    memset(is_active, 0, sizeof(is_active));
    memset(R, 0, sizeof(R));

    for (;;) {
        /* Step 1: the most violated inactive constraint (violation relative to its normal). */
        int p = -1;
        double worst = 0.0;
        double s_p;
        for (k = 0; k < rows->count; k++) {
            double s, nn;
            if (is_active[k]) {
                continue;
            }
            s = dot(n, rows->nrm[k], x) + rows->off[k];
            if (s >= -row_tolerance(rows, k, x)) {
                continue;
            }
            nn = sqrt(dot(n, rows->nrm[k], rows->nrm[k]));
            if (nn == 0.0) {
                return DOBCBF_QP_INFEASIBLE; /* 0 . x + off >= 0 with off < 0 */
            }
            if (s / nn < worst) {
                worst = s / nn;
                p = k;
            }
        }
        if (p < 0) {
            if (iterations != NULL) {
                *iterations = iter;
            }
            return DOBCBF_QP_OK;
        }
        s_p = dot(n, rows->nrm[p], x) + rows->off[p];
        u[nact] = 0.0;

        /* Step 2: move towards satisfying constraint p, dropping blocking constraints. */
        for (;;) {
            double t1 = HUGE_VAL, t2 = HUGE_VAL, t;
            double d2norm = 0.0, dnorm = 0.0;
            int kdrop = -1;
            if (++iter > max_iter) {
                return DOBCBF_QP_MAX_ITER;
            }
            for (i = 0; i < n; i++) {
                dvec[i] = 0.0;
                for (k = 0; k < n; k++) {
                    dvec[i] += J[k][i] * rows->nrm[p][k];
                }
                dnorm += dvec[i] * dvec[i];
                if (i >= nact) {
                    d2norm += dvec[i] * dvec[i];
                }
            }
            for (i = 0; i < n; i++) {
                z[i] = 0.0;
                for (k = nact; k < n; k++) {
                    z[i] += J[i][k] * dvec[k];
                }
            }
            for (i = nact - 1; i >= 0; i--) {
                double v = dvec[i];
                for (k = i + 1; k < nact; k++) {
                    v -= R[i][k] * r[k];
                }
                r[i] = v / R[i][i];
            }
            for (j = 0; j < nact; j++) {
                if (r[j] > 0.0) {
                    double ratio = u[j] / r[j];
                    if (ratio < t1) {
                        t1 = ratio;
                        kdrop = j;
                    }
                }
            }
            if (sqrt(d2norm) > DEPENDENT_TOL * sqrt(dnorm)) {
                t2 = -s_p / dot(n, z, rows->nrm[p]);
            }
            if (t1 == HUGE_VAL && t2 == HUGE_VAL) {
                return DOBCBF_QP_INFEASIBLE;
            }
            t = (t2 <= t1) ? t2 : t1;
            if (t2 < HUGE_VAL) {
                for (i = 0; i < n; i++) {
                    x[i] += t * z[i];
                }
            }
            for (j = 0; j < nact; j++) {
                u[j] -= t * r[j];
            }
            u[nact] += t;

            if (t2 <= t1) {
                /* Full step: p enters the active set. Rotate d so that only d[0..nact] remain. */
                for (i = n - 1; i > nact; i--) {
                    double c, s;
                    dvec[i - 1] = givens(dvec[i - 1], dvec[i], &c, &s);
                    dvec[i] = 0.0;
                    rotate_columns(n, J, i - 1, i, c, s);
                }
                for (i = 0; i <= nact; i++) {
                    R[i][nact] = dvec[i];
                }
                active[nact] = p;
                is_active[p] = 1;
                nact++;
                break;
            }

            /* Partial step: constraint kdrop leaves; restore R to triangular form. */
            is_active[active[kdrop]] = 0;
            for (j = kdrop; j < nact - 1; j++) {
                active[j] = active[j + 1];
                u[j] = u[j + 1];
                for (i = 0; i < n; i++) {
                    R[i][j] = R[i][j + 1];
                }
            }
            u[nact - 1] = u[nact];
            for (i = 0; i < n; i++) {
                R[i][nact - 1] = 0.0;
            }
            nact--;
            for (j = kdrop; j < nact; j++) {
                double c, s;
                R[j][j] = givens(R[j][j], R[j + 1][j], &c, &s);
                R[j + 1][j] = 0.0;
                for (k = j + 1; k < nact; k++) {
                    double a = R[j][k];
                    double b = R[j + 1][k];
                    R[j][k] = c * a + s * b;
                    R[j + 1][k] = -s * a + c * b;
                }
                rotate_columns(n, J, j, j + 1, c, s);
            }
            for (k = 0; k < n; k++) {
                R[nact][k] = 0.0;
            }
            s_p = dot(n, rows->nrm[p], x) + rows->off[p];
        }
    }
}

int dobcbf_qp_solve(int n, const double *G, const double *q, int m, const double *C,
                    const double *d, const double *lo, const double *hi, double *x,
                    int *iterations) {
    Rows rows;
    if (n < 1 || n > QN || m < 0 || m > DOBCBF_QP_MAX_ROWS || G == NULL || q == NULL ||
        x == NULL || (m > 0 && (C == NULL || d == NULL))) {
        return DOBCBF_QP_BAD_INPUT;
    }
    if (!all_finite(G, n * n) || !all_finite(q, n) || (m > 0 && !all_finite(C, m * n)) ||
        (m > 0 && !all_finite(d, m))) {
        return DOBCBF_QP_BAD_INPUT;
    }
    build_rows(&rows, n, m, C, d, 0.0, lo, hi);
    return gi_solve(n, G, q, &rows, x, iterations);
}

/* Solve the k x k system M y = rhs by Gaussian elimination with partial pivoting.
 * Returns 0 when M is (numerically) singular. */
static int solve_small(int k, double M[QN + 1][QN + 1], double *rhs, double *y) {
    int col, row, i;
    double scale = 0.0;
    for (row = 0; row < k; row++) {
        for (col = 0; col < k; col++) {
            if (fabs(M[row][col]) > scale) {
                scale = fabs(M[row][col]);
            }
        }
    }
    if (scale == 0.0) {
        return 0;
    }
    for (col = 0; col < k; col++) {
        int piv = col;
        for (row = col + 1; row < k; row++) {
            if (fabs(M[row][col]) > fabs(M[piv][col])) {
                piv = row;
            }
        }
        if (fabs(M[piv][col]) <= 1e-12 * scale) {
            return 0;
        }
        if (piv != col) {
            double tmp;
            for (i = 0; i < k; i++) {
                tmp = M[col][i];
                M[col][i] = M[piv][i];
                M[piv][i] = tmp;
            }
            tmp = rhs[col];
            rhs[col] = rhs[piv];
            rhs[piv] = tmp;
        }
        for (row = col + 1; row < k; row++) {
            double f = M[row][col] / M[col][col];
            for (i = col; i < k; i++) {
                M[row][i] -= f * M[col][i];
            }
            rhs[row] -= f * rhs[col];
        }
    }
    for (row = k - 1; row >= 0; row--) {
        double v = rhs[row];
        for (i = row + 1; i < k; i++) {
            v -= M[row][i] * y[i];
        }
        y[row] = v / M[row][row];
    }
    return 1;
}

int dobcbf_min_relaxation(int n, int m, const double *A, const double *b, const double *lo,
                          const double *hi, double *s_star, double *u) {
    /* LP in y = (u, s): minimize s subject to A_j u + s + b_j >= 0, the box and s >= 0.
     * The feasible set is bounded below in s and boxed in u, so the optimum is attained at a
     * vertex: enumerate all choices of n + 1 active constraints. */
    double nrm[QMAXC][QN + 1];
    double off[QMAXC];
    int count = 0, k = n + 1;
    int idx[QN + 1];
    double best_s = HUGE_VAL;
    double best_y[QN + 1];
    int i, j;

    if (n < 1 || n > QN || m < 0 || m > DOBCBF_QP_MAX_ROWS || s_star == NULL || lo == NULL ||
        hi == NULL || (m > 0 && (A == NULL || b == NULL))) {
        return DOBCBF_QP_BAD_INPUT;
    }
    if (!all_finite(lo, n) || !all_finite(hi, n) || (m > 0 && !all_finite(A, m * n)) ||
        (m > 0 && !all_finite(b, m))) {
        return DOBCBF_QP_BAD_INPUT;
    }
    for (j = 0; j < m; j++) {
        for (i = 0; i < n; i++) {
            nrm[count][i] = A[j * n + i];
        }
        nrm[count][n] = 1.0;
        off[count++] = b[j];
    }
    for (i = 0; i < n; i++) {
        memset(nrm[count], 0, sizeof(nrm[0]));
        nrm[count][i] = 1.0;
        off[count++] = -lo[i];
        memset(nrm[count], 0, sizeof(nrm[0]));
        nrm[count][i] = -1.0;
        off[count++] = hi[i];
    }
    memset(nrm[count], 0, sizeof(nrm[0]));
    nrm[count][n] = 1.0;
    off[count++] = 0.0;

    for (i = 0; i < k; i++) {
        idx[i] = i;
    }
    for (;;) {
        double M[QN + 1][QN + 1];
        double rhs[QN + 1];
        double y[QN + 1];
        for (i = 0; i < k; i++) {
            for (j = 0; j < k; j++) {
                M[i][j] = nrm[idx[i]][j];
            }
            rhs[i] = -off[idx[i]];
        }
        if (solve_small(k, M, rhs, y) && y[n] < best_s) {
            int feasible = 1;
            for (j = 0; j < count && feasible; j++) {
                double v = off[j], scale = 1.0 + fabs(off[j]);
                for (i = 0; i < k; i++) {
                    v += nrm[j][i] * y[i];
                    scale += fabs(nrm[j][i] * y[i]);
                }
                if (v < -1e-10 * scale) {
                    feasible = 0;
                }
            }
            if (feasible) {
                best_s = y[n];
                memcpy(best_y, y, sizeof(best_y));
            }
        }
        /* Next combination of k indices out of count. */
        i = k - 1;
        while (i >= 0 && idx[i] == count - k + i) {
            i--;
        }
        if (i < 0) {
            break;
        }
        idx[i]++;
        for (j = i + 1; j < k; j++) {
            idx[j] = idx[j - 1] + 1;
        }
    }
    if (best_s == HUGE_VAL) {
        return DOBCBF_QP_INFEASIBLE; /* only if lo > hi */
    }
    *s_star = best_s > 0.0 ? best_s : 0.0;
    if (u != NULL) {
        for (i = 0; i < n; i++) {
            u[i] = best_y[i];
        }
    }
    return DOBCBF_QP_OK;
}

static void clip_to_box(int n, const double *lo, const double *hi, double *u) {
    int i;
    for (i = 0; i < n; i++) {
        u[i] = u[i] < lo[i] ? lo[i] : (u[i] > hi[i] ? hi[i] : u[i]);
    }
}

static double worst_violation(int n, int m, const double *A, const double *b, const double *u) {
    double worst = 0.0;
    int j;
    for (j = 0; j < m; j++) {
        double v = -(dot(n, A + j * n, u) + b[j]);
        worst = v > worst ? v : worst;
    }
    return worst;
}

/* Last resort when the solver fails: the box vertex or the clipped u_ref with the smallest
 * worst-row violation (finite and inside the box). */
static void best_effort_box(int n, int m, const double *A, const double *b, const double *lo,
                            const double *hi, const double *u_ref, double *u) {
    double cand[QN], best = HUGE_VAL;
    int corner, i;
    for (corner = 0; corner <= (1 << n); corner++) {
        double v;
        for (i = 0; i < n; i++) {
            cand[i] = corner == (1 << n) ? u_ref[i] : (((corner >> i) & 1) ? hi[i] : lo[i]);
        }
        clip_to_box(n, lo, hi, cand);
        v = worst_violation(n, m, A, b, cand);
        if (v < best) {
            best = v;
            memcpy(u, cand, (size_t)n * sizeof(double));
        }
    }
}

int dobcbf_safety_qp(int n, const double *P, const double *u_ref, int m, const double *A,
                     const double *b, const double *lo, const double *hi, double *u,
                     double *slack) {
    double q[QN];
    double u_lp[QN];
    double s_star;
    int i, j, rc;
    int meets = 1;
    Rows rows;

    if (n < 1 || n > QN || m < 0 || m > DOBCBF_QP_MAX_ROWS || P == NULL || u_ref == NULL ||
        lo == NULL || hi == NULL || u == NULL || slack == NULL ||
        (m > 0 && (A == NULL || b == NULL))) {
        return DOBCBF_STATUS_ERROR;
    }
    if (!all_finite(P, n * n) || !all_finite(u_ref, n) || !all_finite(lo, n) ||
        !all_finite(hi, n) || (m > 0 && !all_finite(A, m * n)) || (m > 0 && !all_finite(b, m))) {
        return DOBCBF_STATUS_ERROR;
    }
    for (i = 0; i < n; i++) {
        if (!(lo[i] <= hi[i])) {
            return DOBCBF_STATUS_ERROR;
        }
    }
    *slack = 0.0;
    /* As the Python reference: rows within UNCHANGED_TOL, the box exactly. */
    for (i = 0; i < n && meets; i++) {
        if (u_ref[i] < lo[i] || u_ref[i] > hi[i]) {
            meets = 0;
        }
    }
    for (j = 0; j < m && meets; j++) {
        if (dot(n, A + j * n, u_ref) + b[j] < -UNCHANGED_TOL) {
            meets = 0;
        }
    }
    if (meets) {
        memcpy(u, u_ref, (size_t)n * sizeof(double));
        return DOBCBF_STATUS_UNCHANGED;
    }
    for (i = 0; i < n; i++) {
        q[i] = -dot(n, P + i * n, u_ref);
    }
    build_rows(&rows, n, m, A, b, 0.0, lo, hi);
    rc = gi_solve(n, P, q, &rows, u, NULL);
    if (rc == DOBCBF_QP_OK && !all_finite(u, n)) {
        rc = DOBCBF_QP_MAX_ITER; /* overflow inside the solve (rows near DBL_MAX): give up */
    }
    if (rc == DOBCBF_QP_OK) {
        clip_to_box(n, lo, hi, u);
        return DOBCBF_STATUS_SOLVED;
    }
    if (rc != DOBCBF_QP_INFEASIBLE ||
        dobcbf_min_relaxation(n, m, A, b, lo, hi, &s_star, u_lp) != DOBCBF_QP_OK) {
        best_effort_box(n, m, A, b, lo, hi, u_ref, u);
        *slack = worst_violation(n, m, A, b, u);
        return DOBCBF_STATUS_SOLVER_FAILED;
    }
    /* Relax every row by s* plus the reference's tolerance (the relaxed set is often a single
     * point at exactly s*); the LP minimizer is the answer if even that fails numerically. */
    build_rows(&rows, n, m, A, b, s_star + RELAX_TOL * (1.0 + s_star), lo, hi);
    if (gi_solve(n, P, q, &rows, u, NULL) != DOBCBF_QP_OK || !all_finite(u, n)) {
        memcpy(u, u_lp, (size_t)n * sizeof(double));
    }
    clip_to_box(n, lo, hi, u);
    *slack = worst_violation(n, m, A, b, u);
    if (!all_finite(u, n) || !isfinite(*slack)) {
        best_effort_box(n, m, A, b, lo, hi, u_ref, u);
        *slack = worst_violation(n, m, A, b, u);
        return DOBCBF_STATUS_SOLVER_FAILED;
    }
    return DOBCBF_STATUS_INFEASIBLE_RELAXED;
}
