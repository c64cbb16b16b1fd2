/* DobCbfUnicycle: the DOB-CBF safety filter for the unicycle (one keep-out disc per obstacle,
 * look-ahead point; robust: the certificate of unicycle_robust.h). Defaults are those of
 * DobCbfFilter.for_model(Unicycle()).
 */
#ifndef DOBCBF_CONFIG_H
#define DOBCBF_CONFIG_H

#include <math.h>

#include "filter_model.h"

#define MODEL_IDENTIFIER "DobCbfUnicycle"
#define INSTANTIATION_TOKEN "{c5e8f1a2-93d7-4b16-8e20-d0bcbf000004}"
#define MODEL_DESCRIPTION                                                                          \
    "DOB-CBF safety filter for the unicycle: inputs the measured pose and the policy's command "   \
    "u_rl = (v, omega), outputs the minimally modified safe command u_safe (keep-out discs)."
#define DEFAULT_STOP_TIME 12.0
#define DEFAULT_STEP_SIZE 0.2
#define OUTPUTS_DEPEND_ON_INPUTS 1
/* States the disturbance enters (Unicycle.disturbance_channels) and barrier outputs h[k]. */
#define DISTURBANCE_CHANNELS {0, 1}
/* The robust configuration runs RobustUnicycleFilter (filter_fmu.c, unicycle_robust.c). */
#define DOBCBF_UNICYCLE_ROBUST 1
#define N_BARRIER_OUTPUTS 8

#define MODEL_ENUM_TYPE "FilterConfiguration"
#define MODEL_ENUM_ITEMS(X)                                                                        \
    X(1, "paper", "the paper's DOB-CBF: disturbance observer and its empirical error bound")       \
    X(2, "nominal", "the same barriers with the nominal model only (no disturbance estimate)")     \
    X(3, "robust", "a stopping backup certifies any command against the slip class, with "       \
      "latency up to dob.T (dobcbf.unicycle_robust)")
#define CONFIG_PAPER 1
#define CONFIG_NOMINAL 2
#define CONFIG_ROBUST 3

#define INF HUGE_VAL
/* id, name, type, causality, variability, start, min, max, unit, description */
#define MODEL_VARIABLES(X) \
    X(VR_TIME, "time", T_REAL, C_INDEPENDENT, V_CONTINUOUS, 0, -INF, INF, "s",                                        \
      "Simulation time") \
    X(VR_X, "x.p_x", T_REAL, C_INPUT, V_CONTINUOUS, -2.5, -INF, INF, "m",                                        \
      "Measured position x") \
    X(VR_X_PY, "x.p_y", T_REAL, C_INPUT, V_CONTINUOUS, -2.5, -INF, INF, "m",                                        \
      "Measured position y") \
    X(VR_X_TH, "x.theta", T_REAL, C_INPUT, V_CONTINUOUS, 0, -INF, INF, "rad",                                        \
      "Measured heading") \
    X(VR_URL, "u_rl[1]", T_REAL, C_INPUT, V_CONTINUOUS, 0, -INF, INF, "m/s",                                        \
      "Policy command: speed v") \
    X(VR_URL2, "u_rl[2]", T_REAL, C_INPUT, V_CONTINUOUS, 0, -INF, INF, "rad/s",                                        \
      "Policy command: turn rate omega") \
    X(VR_USAFE, "u_safe[1]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m/s",                                        \
      "Safe speed (apply over the coming step)") \
    X(VR_USAFE2, "u_safe[2]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "rad/s",                                        \
      "Safe turn rate (apply over the coming step)") \
    X(VR_DHAT, "d_hat.p_x", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m/s",                                        \
      "Disturbance estimate on dp_x/dt") \
    X(VR_DHAT_PY, "d_hat.p_y", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m/s",                                        \
      "Disturbance estimate on dp_y/dt") \
    X(VR_DHAT_TH, "d_hat.theta", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "rad/s",                                        \
      "Disturbance estimate on dtheta/dt") \
    X(VR_H, "h[1]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m2",                                        \
      "Barrier value of obstacle 1: 0.5 (|q - c|^2 - (margin r)^2), q the look-ahead point (0 beyond obstacles.count); robust configuration: the clearance min_k (|p - c_k| - margin r_k), in m") \
    X(VR_H2, "h[2]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m2",                                        \
      "Barrier value of obstacle 2: 0.5 (|q - c|^2 - (margin r)^2), q the look-ahead point (0 beyond obstacles.count); robust configuration: the certificate W(x) = clearance - D(theta), in m (>= 0: certified in the ideal loop)") \
    X(VR_H3, "h[3]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m2",                                        \
      "Barrier value of obstacle 3: 0.5 (|q - c|^2 - (margin r)^2), q the look-ahead point (0 beyond obstacles.count)") \
    X(VR_H4, "h[4]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m2",                                        \
      "Barrier value of obstacle 4: 0.5 (|q - c|^2 - (margin r)^2), q the look-ahead point (0 beyond obstacles.count)") \
    X(VR_H5, "h[5]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m2",                                        \
      "Barrier value of obstacle 5: 0.5 (|q - c|^2 - (margin r)^2), q the look-ahead point (0 beyond obstacles.count)") \
    X(VR_H6, "h[6]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m2",                                        \
      "Barrier value of obstacle 6: 0.5 (|q - c|^2 - (margin r)^2), q the look-ahead point (0 beyond obstacles.count)") \
    X(VR_H7, "h[7]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m2",                                        \
      "Barrier value of obstacle 7: 0.5 (|q - c|^2 - (margin r)^2), q the look-ahead point (0 beyond obstacles.count)") \
    X(VR_H8, "h[8]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m2",                                        \
      "Barrier value of obstacle 8: 0.5 (|q - c|^2 - (margin r)^2), q the look-ahead point (0 beyond obstacles.count)") \
    X(VR_INTERVENED, "intervened", T_BOOLEAN, C_OUTPUT, V_DISCRETE, 0, 0, 1, "",                                        \
      "u_safe differs from u_rl (the QP was solved)") \
    X(VR_SLACK, "slack", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "",                                        \
      "Largest barrier-row violation of u_safe (0 unless qp_status = 2)") \
    X(VR_STATUS, "qp_status", T_INTEGER, C_OUTPUT, V_DISCRETE, 0, -1, 3, "",                                        \
      "0 unchanged, 1 solved, 2 infeasible_relaxed, 3 solver_failed, -1 error") \
    X(VR_BOUND, "bound", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "",                                        \
      "Norm of the observer error bound in force (0 for the nominal configuration)") \
    X(VR_CONFIG, "config", T_ENUM, C_PARAMETER, V_FIXED, 1, 1, 3, "",                                        \
      "Shipped configuration (DobCbfFilter.for_model config=)") \
    X(VR_A, "dob.a", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 1e-6, 1e6, "1/s",                                        \
      "Observer predictor gain a (> 0)") \
    X(VR_T, "dob.T", T_REAL, C_PARAMETER, V_FIXED, 0.2, 1e-9, 1e3, "s",                                        \
      "Observer sampling time T: one measurement per communication step of this size") \
    X(VR_SUBSTEPS, "dob.substeps", T_INTEGER, C_PARAMETER, V_FIXED, 4, 1, 64, "",                                        \
      "Exponential-integrator sub-steps of the observer predictor per step") \
    X(VR_THETA, "dob.theta.p_x", T_REAL, C_PARAMETER, V_TUNABLE, 0.6, 0, INF, "m/s",                                        \
      "Error bound on channel p_x before the first full period") \
    X(VR_THETA_P_Y, "dob.theta.p_y", T_REAL, C_PARAMETER, V_TUNABLE, 0.6, 0, INF, "m/s",                                        \
      "Error bound on channel p_y before the first full period") \
    X(VR_THETA_THETA, "dob.theta.theta", T_REAL, C_PARAMETER, V_TUNABLE, 0, 0, INF, "rad/s",                                        \
      "Error bound on channel theta before the first full period (not a disturbance channel)") \
    X(VR_GAMMA, "dob.gamma.p_x", T_REAL, C_PARAMETER, V_TUNABLE, 0.2, 0, INF, "m/s",                                        \
      "Error bound on channel p_x after the first period") \
    X(VR_GAMMA_P_Y, "dob.gamma.p_y", T_REAL, C_PARAMETER, V_TUNABLE, 0.2, 0, INF, "m/s",                                        \
      "Error bound on channel p_y after the first period") \
    X(VR_GAMMA_THETA, "dob.gamma.theta", T_REAL, C_PARAMETER, V_TUNABLE, 0, 0, INF, "rad/s",                                        \
      "Error bound on channel theta after the first period (not a disturbance channel)") \
    X(VR_CBF_GAMMA, "cbf.gamma", T_REAL, C_PARAMETER, V_TUNABLE, 20.0, 1e-9, 1e6, "",                                        \
      "Class-K gain of the barrier rows: beta(h) = cbf.gamma sign(h) |h|^cbf.power (unit m^(2 - 2 cbf.power)/s)") \
    X(VR_MARGIN, "cbf.margin", T_REAL, C_PARAMETER, V_TUNABLE, 1.2, 1e-9, 1e6, "",                                        \
      "Safety margin: each obstacle radius is multiplied by it") \
    X(VR_LOOK_AHEAD, "cbf.look_ahead", T_REAL, C_PARAMETER, V_TUNABLE, 0.03, 0, 1e6, "m",                                        \
      "Look-ahead distance of the point kept out of the obstacles") \
    X(VR_N_OBST, "obstacles.count", T_INTEGER, C_PARAMETER, V_TUNABLE, 5, 1, 8, "",                                        \
      "Number of obstacles used (the first obstacles.count of obstacle[1..8])") \
    X(VR_OBST, "obstacle[1].x", T_REAL, C_PARAMETER, V_TUNABLE, 0.0, -1e6, 1e6, "m",                                        \
      "Obstacle 1: centre x") \
    X(VR_OBST_Y, "obstacle[1].y", T_REAL, C_PARAMETER, V_TUNABLE, 0.0, -1e6, 1e6, "m",                                        \
      "Obstacle 1: centre y") \
    X(VR_OBST_R, "obstacle[1].radius", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 1e-9, 1e6, "m",                                        \
      "Obstacle 1: radius (> 0)") \
    X(VR_OBST2_X, "obstacle[2].x", T_REAL, C_PARAMETER, V_TUNABLE, 1.5, -1e6, 1e6, "m",                                        \
      "Obstacle 2: centre x") \
    X(VR_OBST2_Y, "obstacle[2].y", T_REAL, C_PARAMETER, V_TUNABLE, 1.5, -1e6, 1e6, "m",                                        \
      "Obstacle 2: centre y") \
    X(VR_OBST2_R, "obstacle[2].radius", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 1e-9, 1e6, "m",                                        \
      "Obstacle 2: radius (> 0)") \
    X(VR_OBST3_X, "obstacle[3].x", T_REAL, C_PARAMETER, V_TUNABLE, -1.5, -1e6, 1e6, "m",                                        \
      "Obstacle 3: centre x") \
    X(VR_OBST3_Y, "obstacle[3].y", T_REAL, C_PARAMETER, V_TUNABLE, 1.5, -1e6, 1e6, "m",                                        \
      "Obstacle 3: centre y") \
    X(VR_OBST3_R, "obstacle[3].radius", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 1e-9, 1e6, "m",                                        \
      "Obstacle 3: radius (> 0)") \
    X(VR_OBST4_X, "obstacle[4].x", T_REAL, C_PARAMETER, V_TUNABLE, 1.5, -1e6, 1e6, "m",                                        \
      "Obstacle 4: centre x") \
    X(VR_OBST4_Y, "obstacle[4].y", T_REAL, C_PARAMETER, V_TUNABLE, -1.5, -1e6, 1e6, "m",                                        \
      "Obstacle 4: centre y") \
    X(VR_OBST4_R, "obstacle[4].radius", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 1e-9, 1e6, "m",                                        \
      "Obstacle 4: radius (> 0)") \
    X(VR_OBST5_X, "obstacle[5].x", T_REAL, C_PARAMETER, V_TUNABLE, -1.5, -1e6, 1e6, "m",                                        \
      "Obstacle 5: centre x") \
    X(VR_OBST5_Y, "obstacle[5].y", T_REAL, C_PARAMETER, V_TUNABLE, -1.5, -1e6, 1e6, "m",                                        \
      "Obstacle 5: centre y") \
    X(VR_OBST5_R, "obstacle[5].radius", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 1e-9, 1e6, "m",                                        \
      "Obstacle 5: radius (> 0)") \
    X(VR_OBST6_X, "obstacle[6].x", T_REAL, C_PARAMETER, V_TUNABLE, 0.0, -1e6, 1e6, "m",                                        \
      "Obstacle 6: centre x") \
    X(VR_OBST6_Y, "obstacle[6].y", T_REAL, C_PARAMETER, V_TUNABLE, 0.0, -1e6, 1e6, "m",                                        \
      "Obstacle 6: centre y") \
    X(VR_OBST6_R, "obstacle[6].radius", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 1e-9, 1e6, "m",                                        \
      "Obstacle 6: radius (> 0)") \
    X(VR_OBST7_X, "obstacle[7].x", T_REAL, C_PARAMETER, V_TUNABLE, 0.0, -1e6, 1e6, "m",                                        \
      "Obstacle 7: centre x") \
    X(VR_OBST7_Y, "obstacle[7].y", T_REAL, C_PARAMETER, V_TUNABLE, 0.0, -1e6, 1e6, "m",                                        \
      "Obstacle 7: centre y") \
    X(VR_OBST7_R, "obstacle[7].radius", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 1e-9, 1e6, "m",                                        \
      "Obstacle 7: radius (> 0)") \
    X(VR_OBST8_X, "obstacle[8].x", T_REAL, C_PARAMETER, V_TUNABLE, 0.0, -1e6, 1e6, "m",                                        \
      "Obstacle 8: centre x") \
    X(VR_OBST8_Y, "obstacle[8].y", T_REAL, C_PARAMETER, V_TUNABLE, 0.0, -1e6, 1e6, "m",                                        \
      "Obstacle 8: centre y") \
    X(VR_OBST8_R, "obstacle[8].radius", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 1e-9, 1e6, "m",                                        \
      "Obstacle 8: radius (> 0)") \
    X(VR_UMIN, "u_min[1]", T_REAL, C_PARAMETER, V_TUNABLE, -1.5, -1e6, 1e6, "m/s",                                        \
      "Lower limit of the speed") \
    X(VR_UMIN2, "u_min[2]", T_REAL, C_PARAMETER, V_TUNABLE, -1.5, -1e6, 1e6, "rad/s",                                        \
      "Lower limit of the turn rate") \
    X(VR_UMAX, "u_max[1]", T_REAL, C_PARAMETER, V_TUNABLE, 1.5, -1e6, 1e6, "m/s",                                        \
      "Upper limit of the speed") \
    X(VR_UMAX2, "u_max[2]", T_REAL, C_PARAMETER, V_TUNABLE, 1.5, -1e6, 1e6, "rad/s",                                        \
      "Upper limit of the turn rate") \
    X(VR_P11, "P[1,1]", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, -1e6, 1e6, "",                                        \
      "QP weight (symmetric positive definite)") \
    X(VR_P12, "P[1,2]", T_REAL, C_PARAMETER, V_TUNABLE, 0.0, -1e6, 1e6, "",                                        \
      "QP weight, off-diagonal (P[2,1] = P[1,2])") \
    X(VR_P22, "P[2,2]", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, -1e6, 1e6, "",                                        \
      "QP weight (symmetric positive definite)") \
    X(VR_CBF_POWER, "cbf.power", T_REAL, C_PARAMETER, V_TUNABLE, 3.0, 1e-9, 1e6, "",                                        \
      "Class-K exponent of the barrier rows (> 0; 1 linear; default 3 with cbf.gamma = 20: the authors' draft code's 20 h^3)") \
    X(VR_LATENCY, "latency", T_REAL, C_PARAMETER, V_FIXED, 0, 0, 1, "s",                           \
      "Robust: largest delay from the measurement x to u_safe acting on the plant (<= dob.T); "   \
      "a Jacobi master's is one communication step (Gauss-Seidel: 0); paper and nominal: 0 only") \
    X(VR_LATENCY_MIN, "latency_min", T_REAL, C_PARAMETER, V_FIXED, 0, 0, 1, "s",                   \
      "Robust: smallest such delay (<= latency; = latency for a fixed-step Jacobi master)")       \
    X(VR_SE, "state_error.p_x", T_REAL, C_PARAMETER, V_FIXED, 0, 0, 1e3, "m",                      \
      "Robust: bound on |measured - true| of p_x")                                                 \
    X(VR_SE_PY, "state_error.p_y", T_REAL, C_PARAMETER, V_FIXED, 0, 0, 1e3, "m",                   \
      "Robust: bound on |measured - true| of p_y")                                                 \
    X(VR_SE_TH, "state_error.theta", T_REAL, C_PARAMETER, V_FIXED, 0, 0, 1e3, "rad",               \
      "Robust: bound on |measured - true| of theta")                                               \
    X(VR_R_SLIP, "robust.slip_max", T_REAL, C_PARAMETER, V_TUNABLE, 0.4, 0, 1e6, "m/s",            \
      "Robust slip class: d = -s cos(theta) (cos theta, sin theta), s in [0, robust.slip_max]")   \
    X(VR_R_TURN, "robust.turn_rate", T_REAL, C_PARAMETER, V_TUNABLE, 0, 0, 1e6, "rad/s",           \
      "Robust: the backup's turn rate (<= u_max[2]; 0: 0.9 u_max[2])")                             \
    X(VR_R_GRID, "robust.grid", T_INTEGER, C_PARAMETER, V_TUNABLE, 9, 2, 17, "",                   \
      "Robust: candidate grid points per input over the input box")                                \
    X(VR_R_BIS, "robust.bisection_steps", T_INTEGER, C_PARAMETER, V_TUNABLE, 5, 0, 60, "",         \
      "Robust: bisection steps from the chosen candidate towards u_rl")

#endif
