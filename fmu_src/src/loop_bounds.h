/* Reachable boxes of the planar quadrotor under held commands (dobcbf/loop_bounds.py): the
 * deployed-loop part of the robust certificate (latency, measurement error). One box at a time,
 * plain interval arithmetic, no allocation. A box is lo[6], hi[6] over
 * [p_x, p_z, theta, v_x, v_z, omega]; a command is (T, M) = (u_1 + u_2, u_2 - u_1).
 */
#ifndef DOBCBF_LOOP_BOUNDS_H
#define DOBCBF_LOOP_BOUNDS_H

#include "qp.h" /* DOBCBF_QP_API */

/* The model and the disturbance class the boxes are sound for: every thrust loss in
 * [lam_lo, lam_hi], wind in the box |w_j| <= wind_max[j], drag coefficient in [0, drag_max]. */
typedef struct {
    double mass, gravity, k_rot, dt;
    double lam_lo, lam_hi, drag_max, wind_max[2];
} LoopBounds;

/* States reached from [lo, hi] with (T, M) held for any time in [s_lo, s_hi] (hold_box). */
DOBCBF_QP_API void lb_hold_box(const LoopBounds *b, const double *lo, const double *hi, double T, double M,
                 double s_lo, double s_hi, double *out_lo, double *out_hi);

/* States exactly dt after [lo, hi] with (T1, M1) held until a switch at any time in
 * [l_lo, l_hi] (within [0, dt]) and (T2, M2) from then on (two_phase_box). */
DOBCBF_QP_API void lb_two_phase_box(const LoopBounds *b, const double *lo, const double *hi, double T1,
                      double M1, double T2, double M2, double l_lo, double l_hi, double *out_lo,
                      double *out_hi);

/* True states when a command computed from the measurement box [lo, hi] starts acting, for every
 * latency in [l_min, l_max] (l_max <= 2 dt); pending[0], pending[1]: the two commands in the
 * pipeline as (T, M), newest first (command_start_box). */
DOBCBF_QP_API void lb_command_start_box(const LoopBounds *b, const double *lo, const double *hi,
                          const double pending[2][2], double l_min, double l_max, double *out_lo,
                          double *out_hi);

/* True states at the next measurement if (T, M) is returned now (next_measurement_box). */
DOBCBF_QP_API void lb_next_measurement_box(const LoopBounds *b, const double *lo, const double *hi, double T,
                             double M, const double pending[2][2], double l_min, double l_max,
                             double *out_lo, double *out_hi);

/* Centre and half-widths of [lo, hi], the half-widths rounded up (box_centre). */
DOBCBF_QP_API void lb_box_centre(const double *lo, const double *hi, double *centre, double *half);

#endif
