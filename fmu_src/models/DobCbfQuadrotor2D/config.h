/* DobCbfQuadrotor2D: the safety filter for the planar quadrotor. Configurations as
 * DobCbfFilter.for_model(Quadrotor2D(), config=...): "robust" (default: the braking certificate
 * of dobcbf.robust), "paper" (DOB + keep-in disc HOCBF of relative degree 2, QP), "nominal". */
#ifndef DOBCBF_CONFIG_H
#define DOBCBF_CONFIG_H

#include <math.h>

#include "dobcbf_math.h"

#define MODEL_IDENTIFIER "DobCbfQuadrotor2D"
#define INSTANTIATION_TOKEN "{6f1b7c1e-4d0a-4c59-9b1e-d0bcbf000003}"
#define MODEL_DESCRIPTION                                                                          \
    "DOB-CBF safety filter for the planar quadrotor: inputs the measured state and the policy's "  \
    "rotor thrusts u_rl, outputs the minimally modified safe thrusts u_safe (keep-in disc)."
#define DEFAULT_STOP_TIME 4.0
#define DEFAULT_STEP_SIZE 0.01
#define OUTPUTS_DEPEND_ON_INPUTS 1
/* States the disturbance enters (Quadrotor2D.disturbance_channels) and barrier outputs h[k]. */
#define DISTURBANCE_CHANNELS {3, 4, 5}
#define N_BARRIER_OUTPUTS 2

#define MODEL_ENUM_TYPE "FilterConfiguration"
#define MODEL_ENUM_ITEMS(X)                                                                        \
    X(1, "paper", "the paper's DOB-CBF: disturbance observer and its empirical error bound")       \
    X(2, "nominal", "the same barrier with the nominal model only (no disturbance estimate)")     \
    X(3, "robust", "braking certificate checked one step ahead for a disturbance class "           \
                   "(dobcbf.robust); h[2] = rho - W(x)")
#define CONFIG_PAPER 1
#define CONFIG_NOMINAL 2
#define CONFIG_ROBUST 3

#define INF HUGE_VAL
/* id, name, type, causality, variability, start, min, max, unit, description */
#define MODEL_VARIABLES(X)                                                                         \
    X(VR_TIME, "time", T_REAL, C_INDEPENDENT, V_CONTINUOUS, 0, -INF, INF, "s", "Simulation time") \
    X(VR_X, "x.p_x", T_REAL, C_INPUT, V_CONTINUOUS, 0, -INF, INF, "m", "Measured position x")      \
    X(VR_X_PZ, "x.p_z", T_REAL, C_INPUT, V_CONTINUOUS, 0.1, -INF, INF, "m", "Measured height z")   \
    X(VR_X_TH, "x.theta", T_REAL, C_INPUT, V_CONTINUOUS, 0, -INF, INF, "rad", "Measured pitch")    \
    X(VR_X_VX, "x.v_x", T_REAL, C_INPUT, V_CONTINUOUS, 0, -INF, INF, "m/s", "Measured velocity x") \
    X(VR_X_VZ, "x.v_z", T_REAL, C_INPUT, V_CONTINUOUS, 0, -INF, INF, "m/s", "Measured velocity z") \
    X(VR_X_OM, "x.omega", T_REAL, C_INPUT, V_CONTINUOUS, 0, -INF, INF, "rad/s",                    \
      "Measured pitch rate")                                                                       \
    X(VR_URL, "u_rl[1]", T_REAL, C_INPUT, V_CONTINUOUS, 0.132435, -INF, INF, "N",                  \
      "Policy command: thrust of rotor 1")                                                         \
    X(VR_URL2, "u_rl[2]", T_REAL, C_INPUT, V_CONTINUOUS, 0.132435, -INF, INF, "N",                 \
      "Policy command: thrust of rotor 2")                                                         \
    X(VR_USAFE, "u_safe[1]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "N",                    \
      "Safe thrust of rotor 1 (apply over the coming step)")                                       \
    X(VR_USAFE2, "u_safe[2]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "N",                   \
      "Safe thrust of rotor 2 (apply over the coming step)")                                       \
    X(VR_DHAT, "d_hat.p_x", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m/s",                   \
      "Disturbance estimate on dp_x/dt")                                                           \
    X(VR_DHAT_PZ, "d_hat.p_z", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m/s",                \
      "Disturbance estimate on dp_z/dt")                                                           \
    X(VR_DHAT_TH, "d_hat.theta", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "rad/s",            \
      "Disturbance estimate on dtheta/dt")                                                         \
    X(VR_DHAT_VX, "d_hat.v_x", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m/s2",               \
      "Disturbance estimate on dv_x/dt")                                                           \
    X(VR_DHAT_VZ, "d_hat.v_z", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m/s2",               \
      "Disturbance estimate on dv_z/dt")                                                           \
    X(VR_DHAT_OM, "d_hat.omega", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "rad/s2",           \
      "Disturbance estimate on domega/dt")                                                         \
    X(VR_H, "h[1]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m2",                            \
      "Barrier value 0.5 (r^2 - |p - c|^2) at the measurement (>= 0: inside the safe disc)")       \
    X(VR_H2, "h[2]", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m",                            \
      "Robust configuration: certificate margin rho - W(x) (>= 0: certified); 0 otherwise")       \
    X(VR_INTERVENED, "intervened", T_BOOLEAN, C_OUTPUT, V_DISCRETE, 0, 0, 1, "",                   \
      "u_safe differs from u_rl (the QP was solved)")                                              \
    X(VR_SLACK, "slack", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "",                         \
      "Largest barrier-row violation of u_safe (0 unless qp_status = 2)")                          \
    X(VR_STATUS, "qp_status", T_INTEGER, C_OUTPUT, V_DISCRETE, 0, -1, 4, "",                       \
      "0 unchanged, 1 solved, 2 infeasible_relaxed, 3 solver_failed, 4 out_of_class (robust "      \
      "recovery), -1 error")                                                                       \
    X(VR_BOUND, "bound", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "",                         \
      "Norm of the observer error bound in force (0 for the nominal configuration)")               \
    X(VR_CONFIG, "config", T_ENUM, C_PARAMETER, V_FIXED, 3, 1, 3, "",                              \
      "Shipped configuration (DobCbfFilter.for_model config=; default robust, as there)")                                   \
    X(VR_A, "dob.a", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 1e-6, 1e6, "1/s",                        \
      "Observer predictor gain a (> 0)")                                                           \
    X(VR_T, "dob.T", T_REAL, C_PARAMETER, V_FIXED, 0.01, 1e-9, 1e3, "s",                           \
      "Observer sampling time T: one measurement per communication step of this size")            \
    X(VR_SUBSTEPS, "dob.substeps", T_INTEGER, C_PARAMETER, V_FIXED, 4, 1, 64, "",                  \
      "Exponential-integrator sub-steps of the observer predictor per step")                      \
    X(VR_THETA, "dob.theta.p_x", T_REAL, C_PARAMETER, V_TUNABLE, 0, 0, INF, "m/s",                 \
      "Error bound on channel p_x before the first full period (not a disturbance channel)")      \
    X(VR_THETA_PZ, "dob.theta.p_z", T_REAL, C_PARAMETER, V_TUNABLE, 0, 0, INF, "m/s",              \
      "Error bound on channel p_z before the first full period (not a disturbance channel)")      \
    X(VR_THETA_TH, "dob.theta.theta", T_REAL, C_PARAMETER, V_TUNABLE, 0, 0, INF, "rad/s",          \
      "Error bound on channel theta before the first full period (not a disturbance channel)")    \
    X(VR_THETA_VX, "dob.theta.v_x", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 0, INF, "m/s2",           \
      "Error bound on channel v_x before the first full period")                                  \
    X(VR_THETA_VZ, "dob.theta.v_z", T_REAL, C_PARAMETER, V_TUNABLE, 4.0, 0, INF, "m/s2",           \
      "Error bound on channel v_z before the first full period")                                  \
    X(VR_THETA_OM, "dob.theta.omega", T_REAL, C_PARAMETER, V_TUNABLE, 250.0, 0, INF, "rad/s2",     \
      "Error bound on channel omega before the first full period")                                \
    X(VR_GAMMA, "dob.gamma.p_x", T_REAL, C_PARAMETER, V_TUNABLE, 0, 0, INF, "m/s",                 \
      "Error bound on channel p_x after the first period (not a disturbance channel)")            \
    X(VR_GAMMA_PZ, "dob.gamma.p_z", T_REAL, C_PARAMETER, V_TUNABLE, 0, 0, INF, "m/s",              \
      "Error bound on channel p_z after the first period (not a disturbance channel)")            \
    X(VR_GAMMA_TH, "dob.gamma.theta", T_REAL, C_PARAMETER, V_TUNABLE, 0, 0, INF, "rad/s",          \
      "Error bound on channel theta after the first period (not a disturbance channel)")          \
    X(VR_GAMMA_VX, "dob.gamma.v_x", T_REAL, C_PARAMETER, V_TUNABLE, 0.3, 0, INF, "m/s2",           \
      "Error bound on channel v_x after the first period")                                        \
    X(VR_GAMMA_VZ, "dob.gamma.v_z", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 0, INF, "m/s2",           \
      "Error bound on channel v_z after the first period")                                        \
    X(VR_GAMMA_OM, "dob.gamma.omega", T_REAL, C_PARAMETER, V_TUNABLE, 150.0, 0, INF, "rad/s2",     \
      "Error bound on channel omega after the first period")                                      \
    X(VR_CBF_GAMMA, "cbf.gamma", T_REAL, C_PARAMETER, V_TUNABLE, 20.0, 1e-9, 1e6, "1/s",           \
      "Linear class-K gain of both HOCBF orders")                                                  \
    X(VR_RADIUS, "cbf.radius", T_REAL, C_PARAMETER, V_TUNABLE, 0.85, 1e-9, 1e6, "m",               \
      "Radius of the keep-in disc")                                                                \
    X(VR_CENTER_X, "cbf.center_x", T_REAL, C_PARAMETER, V_TUNABLE, 0, -1e6, 1e6, "m",              \
      "Centre of the keep-in disc, x")                                                             \
    X(VR_CENTER_Z, "cbf.center_z", T_REAL, C_PARAMETER, V_TUNABLE, 0, -1e6, 1e6, "m",              \
      "Centre of the keep-in disc, z")                                                             \
    X(VR_UMIN, "u_min[1]", T_REAL, C_PARAMETER, V_TUNABLE, 0, -1e6, 1e6, "N",                      \
      "Lower thrust limit of rotor 1")                                                             \
    X(VR_UMIN2, "u_min[2]", T_REAL, C_PARAMETER, V_TUNABLE, 0, -1e6, 1e6, "N",                     \
      "Lower thrust limit of rotor 2")                                                             \
    X(VR_UMAX, "u_max[1]", T_REAL, C_PARAMETER, V_TUNABLE, 2.0, -1e6, 1e6, "N",                    \
      "Upper thrust limit of rotor 1")                                                             \
    X(VR_UMAX2, "u_max[2]", T_REAL, C_PARAMETER, V_TUNABLE, 2.0, -1e6, 1e6, "N",                   \
      "Upper thrust limit of rotor 2")                                                             \
    X(VR_P11, "P[1,1]", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, -1e6, 1e6, "",                        \
      "QP weight (symmetric positive definite)")                                                   \
    X(VR_P12, "P[1,2]", T_REAL, C_PARAMETER, V_TUNABLE, 0.0, -1e6, 1e6, "",                        \
      "QP weight, off-diagonal (P[2,1] = P[1,2])")                                                 \
    X(VR_P22, "P[2,2]", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, -1e6, 1e6, "",                        \
      "QP weight (symmetric positive definite)")                                                   \
    X(VR_MASS, "model.mass", T_REAL, C_PARAMETER, V_FIXED, 0.027, 1e-9, 1e6, "kg",                 \
      "Nominal model: mass")                                                                       \
    X(VR_INERTIA, "model.inertia", T_REAL, C_PARAMETER, V_FIXED, 1.4e-5, 1e-12, 1e6, "kg.m2",      \
      "Nominal model: pitch inertia I_yy")                                                         \
    X(VR_ARM, "model.arm_length", T_REAL, C_PARAMETER, V_FIXED, 0.046, 1e-9, 1e6, "m",             \
      "Nominal model: arm length L (moment arm L / sqrt(2))")                                      \
    X(VR_GRAVITY, "model.gravity", T_REAL, C_PARAMETER, V_FIXED, 9.81, 1e-9, 1e6, "m/s2",          \
      "Nominal model: gravity") \
    X(VR_R_FACETS, "robust.facets", T_INTEGER, C_PARAMETER, V_TUNABLE, 16, 6, 64, "",              \
      "Robust: sides of the polygon inscribed in the keep-in disc")                               \
    X(VR_R_ALPHA, "robust.alpha_rot", T_REAL, C_PARAMETER, V_TUNABLE, 150.0, 1e-9, 1e9, "rad/s2",   \
      "Robust: angular acceleration of the rotation phase at the worst thrust loss")              \
    X(VR_R_TILT, "robust.tilt_max", T_REAL, C_PARAMETER, V_TUNABLE, 0.55, 1e-9, 1.5707963267948,   \
      "rad", "Robust: attitude envelope |theta| <= tilt_max")                                      \
    X(VR_R_BRAKE, "robust.a_brake", T_REAL, C_PARAMETER, V_TUNABLE, 3.0, 1e-9, 1e6, "m/s2",         \
      "Robust: braking deceleration once aligned")                                                 \
    X(VR_R_TAU, "robust.tau", T_REAL, C_PARAMETER, V_TUNABLE, 0.05, 0, 1e6, "s",                   \
      "Robust: linear braking-distance term")                                                      \
    X(VR_R_BT1, "robust.brake_thrust[1]", T_REAL, C_PARAMETER, V_TUNABLE, 0.4, 1e-9, 1e6, "N",     \
      "Robust: first total thrust a facet may brake with")                                         \
    X(VR_R_BT2, "robust.brake_thrust[2]", T_REAL, C_PARAMETER, V_TUNABLE, 0.6, 1e-9, 1e6, "N",     \
      "Robust: second total thrust a facet may brake with")                                        \
    X(VR_R_DSM, "robust.drag_speed_margin", T_REAL, C_PARAMETER, V_TUNABLE, 0.5, 0, 1e6, "m/s",    \
      "Robust: velocity change allowed for in the drag bound of the rotation phase")              \
    X(VR_R_RTF, "robust.rot_thrust_factor", T_REAL, C_PARAMETER, V_TUNABLE, 1.3, 1, 1e6, "",       \
      "Robust: rotation-phase thrust over the minimum giving alpha_rot (>= 1)")                    \
    X(VR_R_BIS, "robust.bisection_steps", T_INTEGER, C_PARAMETER, V_TUNABLE, 5, 0, 60, "",         \
      "Robust: bisection steps from the certified candidate towards u_rl")                        \
    X(VR_R_REFINE, "robust.refine_rounds", T_INTEGER, C_PARAMETER, V_TUNABLE, 3, 0, 30, "",        \
      "Robust: rounds of local grid refinement when no fixed candidate is certified")             \
    X(VR_R_IMARGIN, "robust.integration_margin", T_REAL, C_PARAMETER, V_TUNABLE, 1e-4, 0, 1e6, "m",\
      "Robust: margin added to the worst successor for the one-step integration error")          \
    X(VR_R_LINT, "robust.loss_intervals", T_INTEGER, C_PARAMETER, V_TUNABLE, 1, 1, 8, "",          \
      "Robust: pieces of the thrust-loss interval the worst successor is bounded on")             \
    X(VR_R_LOSS, "robust.thrust_loss_max", T_REAL, C_PARAMETER, V_TUNABLE, 0.25, 0, 0.999999, "",  \
      "Robust disturbance class: largest rotor thrust loss")                                       \
    X(VR_R_DRAG, "robust.drag_max", T_REAL, C_PARAMETER, V_TUNABLE, 0.3, 0, 1e6, "",               \
      "Robust disturbance class: largest quadratic drag coefficient [1/m]")                        \
    X(VR_R_WX, "robust.wind_max_x", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 0, 1e6, "m/s2",           \
      "Robust disturbance class: largest wind acceleration along x")                               \
    X(VR_R_WZ, "robust.wind_max_z", T_REAL, C_PARAMETER, V_TUNABLE, 1.0, 0, 1e6, "m/s2",           \
      "Robust disturbance class: largest wind acceleration along z")                               \
    X(VR_LATENCY, "latency", T_REAL, C_PARAMETER, V_FIXED, 0, 0, 1, "s",                            \
      "Robust: largest delay from the measurement x to u_safe acting on the plant (<= 2 dob.T); "  \
      "a Jacobi master's is one communication step (Gauss-Seidel: 0)")                            \
    X(VR_LATENCY_MIN, "latency_min", T_REAL, C_PARAMETER, V_FIXED, 0, 0, 1, "s",                    \
      "Robust: smallest such delay (<= latency; = latency for a fixed-step Jacobi master)")        \
    X(VR_SE, "state_error.p_x", T_REAL, C_PARAMETER, V_FIXED, 0, 0, 1e3, "m",                      \
      "Robust: bound on |measured - true| of p_x")                                                 \
    X(VR_SE_PZ, "state_error.p_z", T_REAL, C_PARAMETER, V_FIXED, 0, 0, 1e3, "m",                   \
      "Robust: bound on |measured - true| of p_z")                                                 \
    X(VR_SE_TH, "state_error.theta", T_REAL, C_PARAMETER, V_FIXED, 0, 0, 1e3, "rad",               \
      "Robust: bound on |measured - true| of theta")                                               \
    X(VR_SE_VX, "state_error.v_x", T_REAL, C_PARAMETER, V_FIXED, 0, 0, 1e3, "m/s",                 \
      "Robust: bound on |measured - true| of v_x")                                                 \
    X(VR_SE_VZ, "state_error.v_z", T_REAL, C_PARAMETER, V_FIXED, 0, 0, 1e3, "m/s",                 \
      "Robust: bound on |measured - true| of v_z")                                                 \
    X(VR_SE_OM, "state_error.omega", T_REAL, C_PARAMETER, V_FIXED, 0, 0, 1e3, "rad/s",             \
      "Robust: bound on |measured - true| of omega")                                               \
    X(VR_R_MONITOR, "robust.monitor_steps", T_INTEGER, C_PARAMETER, V_FIXED, 3, 1, 1000000, "",    \
      "Robust: consecutive steps the estimate must leave the class before out_of_class latches")  \
    X(VR_R_RECOVERY, "robust.recovery", T_BOOLEAN, C_PARAMETER, V_FIXED, 1, 0, 1, "",              \
      "Robust: once out_of_class, apply the input with the least worst-case successor W")          \
    X(VR_IN_CLASS, "disturbance_in_class", T_BOOLEAN, C_OUTPUT, V_DISCRETE, 1, 0, 1, "",           \
      "Robust: the observer's estimate is explained by the declared class within its bound")      \
    X(VR_OUT_OF_CLASS, "out_of_class", T_BOOLEAN, C_OUTPUT, V_DISCRETE, 0, 0, 1, "",               \
      "Robust: the estimate left the class for robust.monitor_steps steps (latched; recovery)")

#include "filter_model.h"

#endif
