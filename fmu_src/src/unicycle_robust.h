/* The robust unicycle configuration (dobcbf/unicycle_robust.py): a drift-cancelling, stopping
 * backup, the certificate W = clearance - D(theta), one step's worst-case test (exact slip
 * segments, latency nodes with rate gaps, measurement error) and the decision (u_rl if it
 * passes; else the passing point of a grid over the box plus the backup closest to u_rl, moved
 * towards it by bisection; nothing passes: the backup, infeasible_relaxed).
 * Plain data, no allocation, fixed loops: arrays are sized by the UNI_ROBUST_MAX_* constants.
 */
#ifndef DOBCBF_UNICYCLE_ROBUST_H
#define DOBCBF_UNICYCLE_ROBUST_H

#include <stddef.h>

#include "qp.h" /* DOBCBF_QP_API, DOBCBF_STATUS_* */

#define UNI_ROBUST_MAX_OBSTACLES 8
#define UNI_ROBUST_MAX_GRID 17       /* points per input of the candidate grid */
#define UNI_ROBUST_LATENCY_NODES 11  /* LATENCY_NODES of the reference */
#define UNI_ROBUST_MAX_BISECTION 60

/* RobustUnicycleFilter's arguments and the model they certify. */
typedef struct {
    double dt;        /* control period (s) */
    double slip_max;  /* slip class: d = -s cos(theta) (cos theta, sin theta), s in [0, slip_max] */
    double margin;    /* factor on the radii (>= 1) */
    double turn_rate; /* backup turn rate omega_b; <= 0: 0.9 u_max[1] (the reference's None) */
    double latency, latency_min; /* the next command starts acting within [latency_min, latency] */
    double state_error[3];       /* |measured - true| per state */
    int n_obstacles;
    double obstacles[UNI_ROBUST_MAX_OBSTACLES][3]; /* centre x, y, radius (before the margin) */
    double u_min[2], u_max[2];
    int grid;            /* candidate grid points per input (>= 2) */
    int bisection_steps; /* towards u_rl from the chosen candidate */
} UniRobustParams;

/* Everything RobustUnicycleFilter.__init__ precomputes. */
typedef struct {
    UniRobustParams p;
    double turn_rate, kappa, d_lip; /* kappa = (slip_max / 2) / turn_rate, d_lip = |dD/dtheta| */
    double centre[UNI_ROBUST_MAX_OBSTACLES][2];
    double radius[UNI_ROBUST_MAX_OBSTACLES]; /* margin * radius */
    int n_nodes;
    double nodes[UNI_ROBUST_LATENCY_NODES]; /* latencies the window is covered at */
    int n_grid;
    double grid[UNI_ROBUST_MAX_GRID * UNI_ROBUST_MAX_GRID][2]; /* (v, omega), v fastest */
} UniRobust;

/* sizeof(UniRobust), for bindings that hold it as an opaque buffer. */
DOBCBF_QP_API size_t uni_robust_size(void);

/* Build the filter from its parameters. Returns 0 on success; otherwise -1 and *why points at a
 * static message naming the parameter at fault. */
DOBCBF_QP_API int uni_robust_setup(UniRobust *f, const UniRobustParams *p, const char **why);

/* D(theta): how far the backup can still travel from heading theta. */
DOBCBF_QP_API double uni_robust_travel_bound(const UniRobust *f, double theta);
/* min_i (|p - c_i| - margin r_i) of the position p (2). */
DOBCBF_QP_API double uni_robust_clearance(const UniRobust *f, const double *p);
/* W(x) = clearance - D(theta) of the pose x (3). */
DOBCBF_QP_API double uni_robust_value(const UniRobust *f, const double *x);
/* The backup command (2) at heading theta. */
DOBCBF_QP_API void uni_robust_backup(const UniRobust *f, double theta, double *u);
/* The step's test value (>= 0: accepted) of command u (2) at measurement x (3) with the command
 * pending (2) still acting until the latency has elapsed. */
DOBCBF_QP_API double uni_robust_worst_margin(const UniRobust *f, const double *x, const double *u,
                                             const double *pending);
/* The least W where the first returned command starts acting, pending acting until then. */
DOBCBF_QP_API double uni_robust_switch_value(const UniRobust *f, const double *x,
                                             const double *pending);
/* certified_set(x, u_applied): 1 if x is certified with u_applied (NULL: (0, 0)) pending. */
DOBCBF_QP_API int uni_robust_certified(const UniRobust *f, const double *x,
                                       const double *u_applied);
/* decide for one state: writes u_safe (2) and *slack; returns DOBCBF_STATUS_UNCHANGED, _SOLVED
 * or _INFEASIBLE_RELAXED (qp.h). pending: the command returned for the previous measurement
 * ((0, 0) before the first). */
DOBCBF_QP_API int uni_robust_decide(const UniRobust *f, const double *x, const double *u_rl,
                                    const double *pending, double *u_safe, double *slack);

#endif
