/* The robust unicycle configuration in C: the same operations, in the same order, as
 * dobcbf/unicycle_robust.py (RobustUnicycleFilter), for one state at a time.
 * tests/fmu/test_unicycle_robust_c.py checks both agree within 1e-9.
 */
#include "unicycle_robust.h"

#include <math.h>
#include <string.h>

#define PI 3.14159265358979323846
#define TWO_PI (2.0 * PI)

size_t uni_robust_size(void) { return sizeof(UniRobust); }

static int bad(const char **why, const char *msg) {
    if (why != NULL) {
        *why = msg;
    }
    return -1;
}

/* numpy.linspace(a, b, n)[i]: i * ((b - a) / (n - 1)) + a, the last point exactly b. */
static double linspace_at(double a, double b, int n, int i) {
    if (n < 2) {
        return a;
    }
    if (i == n - 1) {
        return b;
    }
    return (double)i * ((b - a) / (double)(n - 1)) + a;
}

int uni_robust_setup(UniRobust *f, const UniRobustParams *p, const char **why) {
    int i, j, k;
    double half;
    memset(f, 0, sizeof(*f));
    if (!(p->dt > 0.0) || !isfinite(p->dt)) {
        return bad(why, "dt (dob.T) must be a finite number > 0");
    }
    if (!(p->slip_max >= 0.0) || !isfinite(p->slip_max)) {
        return bad(why, "slip_max (robust.slip_max) must be a finite number >= 0");
    }
    if (!(p->margin >= 1.0) || !isfinite(p->margin)) {
        return bad(why, "margin (cbf.margin) must be >= 1 (a factor on the radii)");
    }
    for (j = 0; j < 2; j++) {
        if (!isfinite(p->u_min[j]) || !isfinite(p->u_max[j]) || p->u_min[j] > p->u_max[j]) {
            return bad(why, "u_min must be <= u_max, both finite");
        }
    }
    f->turn_rate = p->turn_rate == 0.0 ? 0.9 * p->u_max[1] : p->turn_rate;
    if (!(f->turn_rate > 0.0) || !(f->turn_rate <= p->u_max[1])) {
        return bad(why, "turn_rate (robust.turn_rate) must be in (0, u_max[2]]");
    }
    half = 0.5 * p->slip_max;
    if (half > p->u_max[0] || -half < p->u_min[0]) {
        return bad(why, "the backup's speed (slip_max / 2) must lie in the speed limits");
    }
    if (!(p->latency >= 0.0) || !isfinite(p->latency)) {
        return bad(why, "latency must be a finite number >= 0");
    }
    if (p->latency > p->dt * (1 + 1e-12)) {
        return bad(why, "latency must be at most dt (dob.T) for the unicycle (one command in "
                        "the pipeline)");
    }
    if (!(p->latency_min >= 0.0) || !isfinite(p->latency_min)) {
        return bad(why, "latency_min must be a finite number >= 0");
    }
    if (p->latency_min > p->latency) {
        return bad(why, "latency_min must not exceed latency");
    }
    for (j = 0; j < 3; j++) {
        if (!(p->state_error[j] >= 0.0) || !isfinite(p->state_error[j])) {
            return bad(why, "state_error must be finite and >= 0 per state");
        }
    }
    if (p->n_obstacles < 1 || p->n_obstacles > UNI_ROBUST_MAX_OBSTACLES) {
        return bad(why, "the number of obstacles (obstacles.count) must be in [1, 8]");
    }
    for (k = 0; k < p->n_obstacles; k++) {
        if (!(p->obstacles[k][2] > 0.0) || !isfinite(p->obstacles[k][2]) ||
            !isfinite(p->obstacles[k][0]) || !isfinite(p->obstacles[k][1])) {
            return bad(why, "obstacle centres must be finite and radii finite and > 0");
        }
    }
    if (p->grid < 2 || p->grid > UNI_ROBUST_MAX_GRID) {
        return bad(why, "grid (robust.grid) must be in [2, 17]");
    }
    if (p->bisection_steps < 0 || p->bisection_steps > UNI_ROBUST_MAX_BISECTION) {
        return bad(why, "bisection_steps (robust.bisection_steps) must be in [0, 60]");
    }
    f->p = *p;
    f->kappa = half / f->turn_rate;
    f->d_lip = f->kappa + 0.5 * p->slip_max * p->dt;
    for (k = 0; k < p->n_obstacles; k++) {
        f->centre[k][0] = p->obstacles[k][0];
        f->centre[k][1] = p->obstacles[k][1];
        f->radius[k] = p->margin * p->obstacles[k][2];
    }
    f->n_nodes = p->latency > p->latency_min ? UNI_ROBUST_LATENCY_NODES : 1;
    for (i = 0; i < f->n_nodes; i++) {
        f->nodes[i] = linspace_at(p->latency_min, p->latency, f->n_nodes, i);
    }
    /* meshgrid(v, omega) raveled: row i is omega_i, column j is v_j. */
    f->n_grid = p->grid * p->grid;
    for (i = 0; i < p->grid; i++) {
        const double gw = linspace_at(0.0, 1.0, p->grid, i);
        for (j = 0; j < p->grid; j++) {
            const double gv = linspace_at(0.0, 1.0, p->grid, j);
            f->grid[i * p->grid + j][0] = p->u_min[0] + gv * (p->u_max[0] - p->u_min[0]);
            f->grid[i * p->grid + j][1] = p->u_min[1] + gw * (p->u_max[1] - p->u_min[1]);
        }
    }
    return 0;
}

double uni_robust_travel_bound(const UniRobust *f, double theta) {
    const double c = fabs(cos(theta)), s = fabs(sin(theta));
    return f->kappa * (1.0 - s) + 0.5 * f->p.slip_max * f->p.dt * c;
}

double uni_robust_clearance(const UniRobust *f, const double *p) {
    double best = HUGE_VAL;
    int k;
    for (k = 0; k < f->p.n_obstacles; k++) {
        const double dx = p[0] - f->centre[k][0], dy = p[1] - f->centre[k][1];
        const double d = sqrt(dx * dx + dy * dy) - f->radius[k];
        best = d < best ? d : best;
    }
    return best;
}

double uni_robust_value(const UniRobust *f, const double *x) {
    return uni_robust_clearance(f, x) - uni_robust_travel_bound(f, x[2]);
}

void uni_robust_backup(const UniRobust *f, double theta, double *u) {
    const double target = sin(theta) >= 0 ? 0.5 * PI : -0.5 * PI;
    /* numpy's float remainder: the sign of the divisor */
    double err = fmod(target - theta + PI, TWO_PI), w;
    if (err != 0.0 && err < 0.0) {
        err += TWO_PI;
    }
    err -= PI;
    w = err / f->p.dt;
    w = w < -f->turn_rate ? -f->turn_rate : (w > f->turn_rate ? f->turn_rate : w);
    u[0] = 0.5 * f->p.slip_max * cos(theta);
    u[1] = w;
}

/* E1 = int_0^s (cos, sin)(theta + omega t) dt and E2 = int_0^s cos(.) (cos, sin)(.) dt. */
static void drift_integrals(double theta, double omega, double s, double *e1, double *e2) {
    if (fabs(omega * s) < 1e-6) {
        const double mid = theta + 0.5 * omega * s;
        const double c = cos(mid), sn = sin(mid);
        e1[0] = c * s;
        e1[1] = sn * s;
        e2[0] = c * c * s;
        e2[1] = c * sn * s;
    } else {
        const double th1 = theta + omega * s;
        e1[0] = (sin(th1) - sin(theta)) / omega;
        e1[1] = (cos(theta) - cos(th1)) / omega;
        e2[0] = 0.5 * s + (sin(2 * th1) - sin(2 * theta)) / (4 * omega);
        e2[1] = (cos(2 * theta) - cos(2 * th1)) / (4 * omega);
    }
}

/* Positions after holding (v, omega) for s from (p, theta): the segment [a, b] (slip 0 and
 * slip_max) and the new heading. p NULL: the origin. */
static double phase(const UniRobust *f, const double *p, double theta, double v, double w,
                    double s, double *a, double *b) {
    double e1[2], e2[2];
    int j;
    drift_integrals(theta, w, s, e1, e2);
    for (j = 0; j < 2; j++) {
        a[j] = p != NULL ? p[j] + v * e1[j] : v * e1[j];
        b[j] = a[j] - f->p.slip_max * e2[j];
    }
    return theta + w * s;
}

/* min_i (distance from c_i to the segment [a, b] - margin r_i). */
static double segment_clearance(const UniRobust *f, const double *a, const double *b) {
    const double ab0 = b[0] - a[0], ab1 = b[1] - a[1];
    double den = ab0 * ab0 + ab1 * ab1, best = HUGE_VAL;
    int k;
    den = den > 1e-300 ? den : 1e-300;
    for (k = 0; k < f->p.n_obstacles; k++) {
        const double *c = f->centre[k];
        double t = ((c[0] - a[0]) * ab0 + (c[1] - a[1]) * ab1) / den, dx, dy, d;
        t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
        dx = a[0] + t * ab0 - c[0];
        dy = a[1] + t * ab1 - c[1];
        d = sqrt(dx * dx + dy * dy) - f->radius[k];
        best = d < best ? d : best;
    }
    return best;
}

static double min2(double a, double b) { return b < a ? b : a; }

double uni_robust_worst_margin(const UniRobust *f, const double *x, const double *u,
                               const double *pending) {
    const double dt = f->p.dt, sm = f->p.slip_max;
    const double *e = f->p.state_error;
    const double vp = pending[0], wp = pending[1], v = u[0], w = u[1];
    double worst_m = HUGE_VAL, worst_s = HUGE_VAL, speed, horizon, err;
    int n;
    for (n = 0; n < f->n_nodes; n++) {
        const double ell = f->nodes[n];
        double a1[2], b1[2], a2[2], b2[2], a3[2], b3[2], ma[2], mb[2], sa[2], sb[2];
        double th1, th3;
        int j;
        th1 = phase(f, x, x[2], vp, wp, ell, a1, b1);
        /* the next measurement: the new command for dt - ell after the switch */
        (void)phase(f, NULL, th1, v, w, dt - ell, a2, b2);
        /* where the next command starts: the new command for a whole dt */
        th3 = phase(f, NULL, th1, v, w, dt, a3, b3);
        for (j = 0; j < 2; j++) {
            ma[j] = a1[j] + a2[j];
            mb[j] = b1[j] + b2[j];
            sa[j] = a1[j] + a3[j];
            sb[j] = b1[j] + b3[j];
        }
        worst_m = min2(worst_m, segment_clearance(f, ma, mb));
        worst_s = min2(worst_s, segment_clearance(f, sa, sb) - uni_robust_travel_bound(f, th3));
    }
    /* gaps between the latency nodes and the measurement error (Lipschitz bounds) */
    if (f->n_nodes > 1) {
        const double half = 0.5 * (f->nodes[1] - f->nodes[0]);
        const double rate_m = fabs(vp - v) + (fabs(v) + sm) * fabs(wp - w) * dt;
        const double rate_s =
            fabs(vp) + fabs(v) + 2 * sm + (fabs(v) + sm) * fabs(wp - w) * dt;
        worst_m = worst_m - half * rate_m;
        worst_s = worst_s - half * (rate_s + f->d_lip * fabs(wp));
    }
    speed = fabs(vp) + fabs(v) + 2.0 * sm;
    horizon = f->p.latency + dt;
    err = hypot(e[0], e[1]) + e[2] * (horizon * speed + f->d_lip);
    return min2(worst_m, worst_s) - err;
}

double uni_robust_switch_value(const UniRobust *f, const double *x, const double *pending) {
    const double vp = pending[0], wp = pending[1], sm = f->p.slip_max;
    const double *e = f->p.state_error;
    double worst = HUGE_VAL, speed, gap = 0.0, err;
    int n;
    for (n = 0; n < f->n_nodes; n++) {
        double a[2], b[2];
        const double th1 = phase(f, x, x[2], vp, wp, f->nodes[n], a, b);
        worst = min2(worst, segment_clearance(f, a, b) - uni_robust_travel_bound(f, th1));
    }
    speed = fabs(vp) + sm;
    if (f->n_nodes > 1) {
        gap = 0.5 * (f->nodes[1] - f->nodes[0]) * (speed + f->d_lip * fabs(wp));
    }
    err = hypot(e[0], e[1]) + e[2] * (f->p.latency * speed + f->d_lip);
    return worst - gap - err;
}

int uni_robust_certified(const UniRobust *f, const double *x, const double *u_applied) {
    static const double zero[2] = {0.0, 0.0};
    const double *pend = u_applied != NULL ? u_applied : zero;
    const double *e = f->p.state_error;
    double back[2];
    if (f->p.latency == 0.0 && !(e[0] != 0.0 || e[1] != 0.0 || e[2] != 0.0)) {
        return uni_robust_value(f, x) >= 0.0;
    }
    /* the first switch: no earlier step checked it */
    if (!(uni_robust_switch_value(f, x, pend) >= 0.0)) {
        return 0;
    }
    uni_robust_backup(f, x[2] + pend[1] * f->p.latency, back);
    return uni_robust_worst_margin(f, x, back, pend) >= 0;
}

int uni_robust_decide(const UniRobust *f, const double *x, const double *u_rl,
                      const double *pending, double *u_safe, double *slack) {
    const double *lo = f->p.u_min, *hi = f->p.u_max;
    double back[2], target[2], best_u[2] = {0.0, 0.0}, best = HUGE_VAL, a_lo = 0.0, a_hi = 1.0;
    int in_box = 1, j, k, s;
    for (j = 0; j < 2; j++) {
        in_box &= u_rl[j] >= lo[j] && u_rl[j] <= hi[j];
    }
    if (in_box && uni_robust_worst_margin(f, x, u_rl, pending) >= 0) {
        u_safe[0] = u_rl[0];
        u_safe[1] = u_rl[1];
        *slack = 0.0;
        return DOBCBF_STATUS_UNCHANGED;
    }
    uni_robust_backup(f, x[2] + pending[1] * 0.5 * (f->p.latency + f->p.latency_min), back);
    for (j = 0; j < 2; j++) {
        target[j] = u_rl[j] < lo[j] ? lo[j] : (u_rl[j] > hi[j] ? hi[j] : u_rl[j]);
    }
    /* the passing candidate (grid, then the backup) closest to the target; the first on ties */
    for (k = 0; k <= f->n_grid; k++) {
        const double *c = k < f->n_grid ? f->grid[k] : back;
        const double d0 = c[0] - target[0], d1 = c[1] - target[1];
        const double dist = d0 * d0 + d1 * d1;
        if (dist < best && uni_robust_worst_margin(f, x, c, pending) >= 0) {
            best = dist;
            best_u[0] = c[0];
            best_u[1] = c[1];
        }
    }
    if (!(best < HUGE_VAL)) {
        const double wm = uni_robust_worst_margin(f, x, back, pending);
        u_safe[0] = back[0];
        u_safe[1] = back[1];
        *slack = -wm > 0.0 ? -wm : 0.0;
        return DOBCBF_STATUS_INFEASIBLE_RELAXED;
    }
    for (s = 0; s < f->p.bisection_steps; s++) {
        const double mid = 0.5 * (a_lo + a_hi);
        double um[2];
        for (j = 0; j < 2; j++) {
            um[j] = best_u[j] + mid * (target[j] - best_u[j]);
        }
        if (uni_robust_worst_margin(f, x, um, pending) >= 0) {
            a_lo = mid;
        } else {
            a_hi = mid;
        }
    }
    for (j = 0; j < 2; j++) {
        u_safe[j] = best_u[j] + a_lo * (target[j] - best_u[j]);
    }
    *slack = 0.0;
    return DOBCBF_STATUS_SOLVED;
}
