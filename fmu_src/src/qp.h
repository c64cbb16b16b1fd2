/* Small dense QP solver for the safety filter (a few inputs, a few dozen rows).
 *
 *   minimize    1/2 x' G x + q' x
 *   subject to  C x + d >= 0          (m general rows, C row-major m x n)
 *               lo <= x <= hi         (box; +-HUGE_VAL entries are ignored)
 *
 * G must be symmetric positive definite. The method is the dual active-set method of
 * Goldfarb and Idnani: exact up to rounding, iterations bounded, no allocation (all
 * work arrays live on the stack and are sized by DOBCBF_QP_MAX_N / DOBCBF_QP_MAX_ROWS).
 */
#ifndef DOBCBF_QP_H
#define DOBCBF_QP_H

#define DOBCBF_QP_MAX_N 4
#define DOBCBF_QP_MAX_ROWS 48

#if defined(DOBCBF_QP_EXPORT)
#define DOBCBF_QP_API __attribute__((visibility("default")))
#else
#define DOBCBF_QP_API
#endif

/* Return codes of dobcbf_qp_solve. */
enum {
    DOBCBF_QP_OK = 0,
    DOBCBF_QP_INFEASIBLE = 1,
    DOBCBF_QP_MAX_ITER = 2,
    DOBCBF_QP_BAD_INPUT = 3 /* sizes out of range, G not positive definite, non-finite data */
};

/* Status of the safety-filter policy (dobcbf_safety_qp); values match the FMU output qp_status. */
enum {
    DOBCBF_STATUS_UNCHANGED = 0,          /* u_ref met every row and the box: returned as is */
    DOBCBF_STATUS_SOLVED = 1,             /* QP solved, u is its optimum */
    DOBCBF_STATUS_INFEASIBLE_RELAXED = 2, /* rows relaxed uniformly by the smallest slack */
    DOBCBF_STATUS_SOLVER_FAILED = 3,      /* solver failed: best box vertex (never expected) */
    DOBCBF_STATUS_ERROR = -1              /* bad input (sizes, non-finite data, lo > hi) */
};

/* Solve the QP above. On DOBCBF_QP_OK, x holds the optimum; *iterations (if not NULL) the
 * number of active-set changes. */
DOBCBF_QP_API int dobcbf_qp_solve(int n, const double *G, const double *q, int m, const double *C,
                                  const double *d, const double *lo, const double *hi, double *x,
                                  int *iterations);

/* Smallest uniform relaxation s* = min over lo <= u <= hi of max_j max(0, -(A_j u + b_j)).
 * Writes a minimizer to u (may be NULL). Exact: vertex enumeration of the LP in (u, s). */
DOBCBF_QP_API int dobcbf_min_relaxation(int n, int m, const double *A, const double *b,
                                        const double *lo, const double *hi, double *s_star,
                                        double *u);

/* The filter's policy (the same as dobcbf/qp.py): rows A u + b >= 0, box lo <= u <= hi,
 * objective 1/2 (u - u_ref)' P (u - u_ref).
 *  - u_ref meets every row within 1e-12 and the box: u = u_ref, slack 0, UNCHANGED;
 *  - else the QP is solved (result clipped to the box against rounding): SOLVED, slack 0;
 *  - if it is infeasible: s* = dobcbf_min_relaxation, u = argmin of the objective subject to
 *    A u + b + s* + 1e-9 (1 + s*) >= 0 and the box; slack = the largest row violation of u
 *    (s* up to that tolerance): INFEASIBLE_RELAXED.
 * Returns one of the DOBCBF_STATUS_* values. */
DOBCBF_QP_API int dobcbf_safety_qp(int n, const double *P, const double *u_ref, int m,
                                   const double *A, const double *b, const double *lo,
                                   const double *hi, double *u, double *slack);

#endif
