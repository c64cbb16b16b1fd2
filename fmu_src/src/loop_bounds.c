/* Port of dobcbf/loop_bounds.py for one box: the same operations in the same order, so the
 * boxes agree with the reference to rounding (tests/fmu/test_robust_deployed.py). */
#include "loop_bounds.h"

#include <math.h>

#define PI 3.14159265358979323846

/* numpy's minimum / maximum: a NaN operand gives NaN (a NaN box never certifies anything). */
static double mn(double a, double b) {
    return (a < b || a != a) ? a : b;
}

static double mx(double a, double b) {
    return (a > b || a != a) ? a : b;
}

/* Interval product [alo, ahi] * [blo, bhi] (_mul). */
static void mul(double alo, double ahi, double blo, double bhi, double *lo, double *hi) {
    const double p0 = alo * blo, p1 = alo * bhi, p2 = ahi * blo, p3 = ahi * bhi;
    *lo = mn(mn(mn(p0, p1), p2), p3);
    *hi = mx(mx(mx(p0, p1), p2), p3);
}

/* Range of sin over [lo, hi]: extremes at the ends or at +-pi/2 + 2 pi k (sin_range). */
static void sin_range(double lo, double hi, double *smin, double *smax) {
    const double a = sin(lo), b = sin(hi), two_pi = 2.0 * PI;
    const int has_max = ceil((lo - 0.5 * PI) / two_pi) <= floor((hi - 0.5 * PI) / two_pi);
    const int has_min = ceil((lo + 0.5 * PI) / two_pi) <= floor((hi + 0.5 * PI) / two_pi);
    *smin = has_min ? -1.0 : mn(a, b);
    *smax = has_max ? 1.0 : mx(a, b);
}

static void cos_range(double lo, double hi, double *cmin, double *cmax) {
    sin_range(lo + 0.5 * PI, hi + 0.5 * PI, cmin, cmax);
}

/* A bound on |v_j| over a window of length s_hi under drag (_speed_bound); inf if none. */
static double speed_bound(double v0_abs, double accel, double s_hi, double drag_max) {
    const double c = v0_abs + s_hi * accel, q = drag_max * s_hi;
    const double disc = 1.0 - 4.0 * q * c;
    if (!(disc >= 0)) {
        return HUGE_VAL;
    }
    return q > 0 ? 2.0 * c / (1.0 + sqrt(disc)) : c;
}

/* Ranges of the translational accelerations over a window from [lo, hi] (_accel_range). */
static void accel_range(const LoopBounds *b, const double *lo, const double *hi, double th_lo,
                        double th_hi, double f_lo, double f_hi, double window, double *ax,
                        double *az) {
    double sn[2], cs[2], fx[2], fz[2], vmax_x, vmax_z, dx, dz;
    const double wx = b->wind_max[0], wz = b->wind_max[1];
    sin_range(th_lo, th_hi, &sn[0], &sn[1]);
    cos_range(th_lo, th_hi, &cs[0], &cs[1]);
    mul(f_lo, f_hi, -sn[1], -sn[0], &fx[0], &fx[1]);
    mul(f_lo, f_hi, cs[0], cs[1], &fz[0], &fz[1]);
    vmax_x = speed_bound(mx(fabs(lo[3]), fabs(hi[3])), f_hi + wx, window, b->drag_max);
    vmax_z = speed_bound(mx(fabs(lo[4]), fabs(hi[4])), f_hi + b->gravity + wz, window,
                         b->drag_max);
    dx = b->drag_max * vmax_x * vmax_x;
    dz = b->drag_max * vmax_z * vmax_z;
    ax[0] = fx[0] - wx - dx;
    ax[1] = fx[1] + wx + dx;
    az[0] = fz[0] - b->gravity - wz - dz;
    az[1] = fz[1] - b->gravity + wz + dz;
}

void lb_hold_box(const LoopBounds *b, const double *lo, const double *hi, double T, double M,
                 double s_lo, double s_hi, double *out_lo, double *out_hi) {
    const double t = mx(T, 0.0), kM = b->k_rot * M;
    const double w1 = s_hi; /* the whole window [0, s_hi], for the ranges the integrals see */
    const double f_lo = t / b->mass * (1.0 - b->lam_hi), f_hi = t / b->mass * (1.0 - b->lam_lo);
    const double a_lo = mn(kM * (1.0 - b->lam_lo), kM * (1.0 - b->lam_hi));
    const double a_hi = mx(kM * (1.0 - b->lam_lo), kM * (1.0 - b->lam_hi));
    const double th_lo = lo[2], th_hi = hi[2], om_lo = lo[5], om_hi = hi[5];
    double dth_w[2], dq_w[2], dth[2], dq[2], dom[2], ax[2], az[2], win_lo, win_hi;
    int j;
    mul(om_lo, om_hi, 0.0, w1, &dth_w[0], &dth_w[1]);
    mul(0.5 * a_lo, 0.5 * a_hi, 0.0, w1 * w1, &dq_w[0], &dq_w[1]);
    win_lo = th_lo + dth_w[0] + dq_w[0];
    win_hi = th_hi + dth_w[1] + dq_w[1];
    mul(om_lo, om_hi, s_lo, s_hi, &dth[0], &dth[1]);
    mul(0.5 * a_lo, 0.5 * a_hi, s_lo * s_lo, s_hi * s_hi, &dq[0], &dq[1]);
    mul(a_lo, a_hi, s_lo, s_hi, &dom[0], &dom[1]);
    accel_range(b, lo, hi, win_lo, win_hi, f_lo, f_hi, w1, ax, az);
    for (j = 0; j < 2; j++) {
        const int p = j, v = j + 3;
        const double *a = j == 0 ? ax : az;
        double dv[2], dpv[2], dpa[2];
        mul(a[0], a[1], s_lo, s_hi, &dv[0], &dv[1]);
        mul(lo[v], hi[v], s_lo, s_hi, &dpv[0], &dpv[1]);
        mul(0.5 * a[0], 0.5 * a[1], s_lo * s_lo, s_hi * s_hi, &dpa[0], &dpa[1]);
        out_lo[p] = lo[p] + dpv[0] + dpa[0];
        out_hi[p] = hi[p] + dpv[1] + dpa[1];
        out_lo[v] = lo[v] + dv[0];
        out_hi[v] = hi[v] + dv[1];
    }
    out_lo[2] = th_lo + dth[0] + dq[0];
    out_hi[2] = th_hi + dth[1] + dq[1];
    out_lo[5] = om_lo + dom[0];
    out_hi[5] = om_hi + dom[1];
    if (s_lo == 0.0) { /* the window's start belongs to the union */
        for (j = 0; j < 6; j++) {
            out_lo[j] = mn(out_lo[j], lo[j]);
            out_hi[j] = mx(out_hi[j], hi[j]);
        }
    }
}

void lb_two_phase_box(const LoopBounds *b, const double *lo, const double *hi, double T1,
                      double M1, double T2, double M2, double l_lo, double l_hi, double *out_lo,
                      double *out_hi) {
    const double dt = b->dt, k = b->k_rot;
    const double t1 = mx(T1, 0.0), t2 = mx(T2, 0.0), km1 = k * M1, km2 = k * M2;
    const double ls[2] = {mx(l_lo, 0.0), mn(l_hi, dt)};
    const double lams[2] = {b->lam_lo, b->lam_hi};
    const double th_lo = lo[2], th_hi = hi[2], om_lo = lo[5], om_hi = hi[5];
    double dom_lo = HUGE_VAL, dom_hi = -HUGE_VAL, dth_lo = HUGE_VAL, dth_hi = -HUGE_VAL;
    double a_lo = HUGE_VAL, a_hi = -HUGE_VAL, drift[2], quad[2], ax[2], az[2], f_lo, f_hi;
    int i, j;
    for (i = 0; i < 2; i++) {
        const double l = ls[i];
        for (j = 0; j < 2; j++) {
            const double g = 1.0 - lams[j];
            const double om = g * (km1 * l + km2 * (dt - l));
            const double th = g * (km1 * (l * dt - 0.5 * l * l) + km2 * 0.5 * ((dt - l) * (dt - l)));
            dom_lo = (i | j) ? mn(dom_lo, om) : om;
            dom_hi = (i | j) ? mx(dom_hi, om) : om;
            dth_lo = (i | j) ? mn(dth_lo, th) : th;
            dth_hi = (i | j) ? mx(dth_hi, th) : th;
        }
    }
    /* the attitude over the step: drift over [0, dt] plus the largest angular acceleration's */
    for (i = 0; i < 2; i++) {
        const double km = i == 0 ? km1 : km2;
        for (j = 0; j < 2; j++) {
            const double a = (1.0 - lams[j]) * km;
            a_lo = (i | j) ? mn(a_lo, a) : a;
            a_hi = (i | j) ? mx(a_hi, a) : a;
        }
    }
    mul(om_lo, om_hi, 0.0, dt, &drift[0], &drift[1]);
    mul(0.5 * a_lo, 0.5 * a_hi, 0.0, dt * dt, &quad[0], &quad[1]);
    f_lo = mn(t1, t2) / b->mass * (1.0 - b->lam_hi);
    f_hi = mx(t1, t2) / b->mass * (1.0 - b->lam_lo);
    accel_range(b, lo, hi, th_lo + drift[0] + quad[0], th_hi + drift[1] + quad[1], f_lo, f_hi,
                dt, ax, az);
    for (j = 0; j < 2; j++) {
        const int p = j, v = j + 3;
        const double *a = j == 0 ? ax : az;
        out_lo[p] = lo[p] + lo[v] * dt + 0.5 * dt * dt * a[0];
        out_hi[p] = hi[p] + hi[v] * dt + 0.5 * dt * dt * a[1];
        out_lo[v] = lo[v] + a[0] * dt;
        out_hi[v] = hi[v] + a[1] * dt;
    }
    out_lo[2] = th_lo + om_lo * dt + dth_lo;
    out_hi[2] = th_hi + om_hi * dt + dth_hi;
    out_lo[5] = om_lo + dom_lo;
    out_hi[5] = om_hi + dom_hi;
}

void lb_command_start_box(const LoopBounds *b, const double *lo, const double *hi,
                          const double pending[2][2], double l_min, double l_max, double *out_lo,
                          double *out_hi) {
    const double dt = b->dt;
    int j, have = 0;
    if (l_max <= 0.0) {
        for (j = 0; j < 6; j++) {
            out_lo[j] = lo[j];
            out_hi[j] = hi[j];
        }
        return;
    }
    if (l_min <= dt) { /* the switch within the newest pending command's first step */
        lb_hold_box(b, lo, hi, pending[0][0], pending[0][1], l_min, mn(l_max, dt), out_lo,
                    out_hi);
        have = 1;
    }
    if (l_max > dt) { /* the older one acts first, for l - dt */
        double o_lo[6], o_hi[6], c_lo[6], c_hi[6];
        lb_hold_box(b, lo, hi, pending[1][0], pending[1][1], mx(l_min - dt, 0.0), l_max - dt,
                    o_lo, o_hi);
        lb_hold_box(b, o_lo, o_hi, pending[0][0], pending[0][1], dt, dt, c_lo, c_hi);
        for (j = 0; j < 6; j++) {
            out_lo[j] = have ? mn(out_lo[j], c_lo[j]) : c_lo[j];
            out_hi[j] = have ? mx(out_hi[j], c_hi[j]) : c_hi[j];
        }
    }
}

void lb_next_measurement_box(const LoopBounds *b, const double *lo, const double *hi, double T,
                             double M, const double pending[2][2], double l_min, double l_max,
                             double *out_lo, double *out_hi) {
    const double dt = b->dt;
    int j, have = 0;
    if (l_min <= dt) {
        lb_two_phase_box(b, lo, hi, pending[0][0], pending[0][1], T, M, l_min, l_max, out_lo,
                         out_hi);
        have = 1;
    }
    if (l_max > dt) {
        double c_lo[6], c_hi[6];
        lb_two_phase_box(b, lo, hi, pending[1][0], pending[1][1], pending[0][0], pending[0][1],
                         mx(l_min - dt, 0.0), l_max - dt, c_lo, c_hi);
        for (j = 0; j < 6; j++) {
            out_lo[j] = have ? mn(out_lo[j], c_lo[j]) : c_lo[j];
            out_hi[j] = have ? mx(out_hi[j], c_hi[j]) : c_hi[j];
        }
    }
}

void lb_box_centre(const double *lo, const double *hi, double *centre, double *half) {
    int j;
    for (j = 0; j < 6; j++) {
        const double c = 0.5 * (lo[j] + hi[j]);
        centre[j] = c;
        half[j] = mx(hi[j] - c, c - lo[j]) * (1.0 + 1e-12) + 1e-15;
    }
}
