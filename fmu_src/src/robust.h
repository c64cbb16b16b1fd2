/* The robust quadrotor configuration (dobcbf/robust.py): a braking certificate W(x) whose
 * sublevel set {W <= rho} is robustly invariant for a disturbance class, checked one step ahead
 * for the command; a fixed candidate set and a bisection give the fallback input.
 * Plain data, no allocation: all arrays are sized by ROBUST_MAX_FACETS / ROBUST_MAX_CANDIDATES.
 */
#ifndef DOBCBF_ROBUST_H
#define DOBCBF_ROBUST_H

#include "qp.h" /* DOBCBF_QP_API */

#define ROBUST_MAX_FACETS 64
#define ROBUST_MAX_CANDIDATES 49
#define ROBUST_BRAKE_THRUSTS 2
#define ROBUST_MAX_LOSS_INTERVALS 8

/* Design parameters (RobustParams, DisturbanceClass) and the model they certify. */
typedef struct {
    int facets;
    double alpha_rot, tilt_max, a_brake, tau;
    double brake_thrusts[ROBUST_BRAKE_THRUSTS];
    double drag_speed_margin, rot_thrust_factor;
    int bisection_steps;
    int refine_rounds;
    double integration_margin; /* added to every worst successor (Simpson's rule error) */
    int loss_intervals;        /* pieces of [0, thrust_loss_max] the successor is bounded on */
    double thrust_loss_max, drag_max, wind_max[2];
    /* model */
    double mass, gravity, k_rot, dt, safe_radius, center[2];
    double u_min[2], u_max[2];
    double P[4];
} RobustParams;

/* Everything BrakingCertificate.__init__ and _candidate_inputs precompute. */
typedef struct RobustCertificateTag {
    RobustParams p;
    double rho, t_rot;
    double normal[ROBUST_MAX_FACETS][2];
    double wind_n[ROBUST_MAX_FACETS];
    double accel_rot[ROBUST_MAX_FACETS];
    /* The one edge of each facet's braking arc that matters inside the tilt envelope:
     * aligned iff side (theta - edge) >= 0 (side 0: always aligned). */
    double edge[ROBUST_MAX_FACETS];
    double side[ROBUST_MAX_FACETS];
    double env[ROBUST_MAX_FACETS]; /* edge to the envelope's edge on the arc's side (> 0) */
    double u0[ROBUST_MAX_FACETS];  /* envelope braking-curve rate at the arc's edge */
    double lg0[ROBUST_MAX_FACETS]; /* log(u0 - rate_band) */
    double rate_band;              /* the rotation plan's rate margin below that curve */
    double m_rot, m_env;
    int n_candidates;
    double candidate[ROBUST_MAX_CANDIDATES][2];
} RobustCertificate;

/* Build the certificate. Returns 0 on success; otherwise a negative code and *why points at a
 * static message naming the parameter at fault. */
DOBCBF_QP_API int robust_setup(RobustCertificate *cert, const RobustParams *p, const char **why);

/* W(x) = max_i W_i(x) for a state [p_x, p_z, theta, v_x, v_z, omega]. */
DOBCBF_QP_API double robust_value(const RobustCertificate *cert, const double *x);

/* Worst W after one step of dt with thrust T = u_1 + u_2 and moment M = u_2 - u_1 held. */
DOBCBF_QP_API double robust_successor_value(const RobustCertificate *cert, const double *x, double T, double M);

/* filter_inputs for one state: writes u_safe, *slack; returns DOBCBF_STATUS_* (qp.h). */
DOBCBF_QP_API int robust_filter(const RobustCertificate *cert, const double *x, const double *u_rl,
                  double *u_safe, double *slack);

#endif
