/* The robust quadrotor configuration (the dobcbf/robust/ package): a braking certificate W(x) whose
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

/* ---- the loop as deployed (RobustQuadrotorFilter with latency / state_error) ------------- */

/* Status of a step in recovery mode (info["status"] == "out_of_class"). */
#define ROBUST_STATUS_OUT_OF_CLASS 4

/* How the filter is deployed: the command returned for a measurement starts acting a latency
 * in [latency_min, latency] (s, at most 2 dt) after it; |measured - true| <= state_error per
 * state. The class monitor flags the disturbance out of class after monitor_steps consecutive
 * inconsistent estimates (latched until reset) and, with recovery set, then applies the input
 * with the least worst-case successor. */
typedef struct {
    double latency, latency_min;
    double state_error[6];
    double attitude_box_max[2]; /* look-ahead: largest attitude half-widths (rad, rad/s) */
    int monitor_steps;
    int recovery;
} RobustLoop;

/* Estimates the class monitor tests together when the measurements are off (MONITOR_WINDOW of
 * dobcbf/robust/filter.py): the measurement's share of the estimate telescopes over consecutive
 * steps. */
#define ROBUST_MONITOR_WINDOW 10

/* What the filter remembers between steps: the returned commands, newest first (the two
 * pending in the actuators and the one before, for the observer's input lag), the monitor
 * (with state_error: its last rows, newest first, as _monitor_row: per disturbed channel
 * a, d, g, s, and the measurement's weight c). */
typedef struct {
    double applied[3][2];
    int started; /* a command has been returned since the reset */
    int outside_run;
    int out_of_class;
    int monitor_count;
    double monitor_rows[ROBUST_MONITOR_WINDOW][3][4];
    double monitor_c[ROBUST_MONITOR_WINDOW];
} RobustLoopState;

typedef struct {
    int in_class;      /* info["disturbance_in_class"] */
    int out_of_class;  /* info["out_of_class"] (latched) */
    double loss_lo, loss_hi; /* thrust-loss interval explaining the estimate (in class only) */
} RobustStepInfo;

/* Default loop: the ideal one (no latency, exact state), attitude_box_max (0.03, 2.0),
 * monitor_steps 3, recovery on. */
DOBCBF_QP_API void robust_loop_defaults(RobustLoop *loop);
/* 0 if the loop's parameters are valid for cert (latency in [0, 2 dt], latency_min in
 * [0, latency], state_error >= 0, ...); otherwise -1 and *why names the parameter at fault. */
DOBCBF_QP_API int robust_loop_check(const RobustCertificate *cert, const RobustLoop *loop,
                                    const char **why);
/* Latency or measurement error: commands are certified from boxes of states. */
DOBCBF_QP_API int robust_loop_deployed(const RobustLoop *loop);
/* Start a run with u0 held by the actuators (reset(x0, u_applied)). */
DOBCBF_QP_API void robust_loop_reset(RobustLoopState *st, const double *u0);
/* The command that acted over the last sampling period (_observed_input); NULL before the first
 * returned command. */
DOBCBF_QP_API const double *robust_observed_input(const RobustCertificate *cert,
                                                  const RobustLoop *loop,
                                                  const RobustLoopState *st);

/* Worst W one step after any state of the box x +- err (_box_successor_value). */
DOBCBF_QP_API double robust_box_successor_value(const RobustCertificate *cert, const double *x,
                                                const double *err, double T, double M);
/* Whether the whole box x +- err lies in the certified set (box_contains). */
DOBCBF_QP_API int robust_box_contains(const RobustCertificate *cert, const double *x,
                                      const double *err);
/* The worst envelope value over an attitude box (box_envelope). */
DOBCBF_QP_API double robust_box_envelope(const RobustCertificate *cert, double theta,
                                         double omega, double e_theta, double e_omega);
/* The box a command computed from the measurement x starts acting from (deployed_boxes):
 * centre, half-widths; pending: the two commands in the pipeline as (u_1, u_2), newest first. */
DOBCBF_QP_API void robust_command_box(const RobustCertificate *cert, const RobustLoop *loop,
                                      const double *x, const double pending[2][2],
                                      double *centre, double *half);
/* filter_inputs with boxes for one measurement x (look-ahead included). */
DOBCBF_QP_API int robust_filter_deployed(const RobustCertificate *cert, const RobustLoop *loop,
                                         const double *x, const double pending[2][2],
                                         const double *u_rl, double *u_safe, double *slack);
/* class_consistency: 1 if d_hat (made under u_obs) is explained by the class within the
 * per-channel bound gam; writes the thrust-loss interval that explains it. */
DOBCBF_QP_API int robust_class_consistency(const RobustCertificate *cert, const double *x,
                                           const double *d_hat, const double *u_obs,
                                           const double *gam, double *loss_lo,
                                           double *loss_hi);
/* _recovery_command: the input (candidates and the box-projected command) with the least
 * worst-case successor; *slack = its W - rho. */
DOBCBF_QP_API void robust_recovery(const RobustCertificate *cert, const double *x,
                                   const double *u_rl, double *u_safe, double *slack);
/* One step of RobustQuadrotorFilter.step after the observer's update: the class monitor (d_hat
 * NULL: no observer; u_obs NULL: the first measurement; obs_a, obs_interval: the observer's
 * gain and the period its update spanned, which set how measurement error moves d_hat), the
 * decision (ideal or deployed), recovery; updates st. Returns DOBCBF_STATUS_* or
 * ROBUST_STATUS_OUT_OF_CLASS. */
DOBCBF_QP_API int robust_step(const RobustCertificate *cert, const RobustLoop *loop,
                              RobustLoopState *st, const double *x, const double *u_rl,
                              const double *d_hat, const double *gam, const double *u_obs,
                              double obs_a, double obs_interval, double *u_safe, double *slack,
                              RobustStepInfo *info);

#endif
