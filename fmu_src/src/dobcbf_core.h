/* The public C API of the compiled filter core (libdobcbf_core): the same filter as the FMUs
 * and as dobcbf.filter / dobcbf.robust, without any FMI dependency.
 *
 *   DobcbfCoreParams p;            fill every field (dobcbf/core.py does, from the Python
 *                                  reference's parameters), p.abi = DOBCBF_CORE_ABI
 *   DobcbfCore *c = dobcbf_core_create(&p, err, sizeof err);   NULL + message on bad params
 *   dobcbf_core_reset(c, x0, NULL);                           NULL: the actuators hold hover
 *   dobcbf_core_step(c, x, u_rl, &out);                       once per sampling period
 *   dobcbf_core_bind(c, x, u_rl, &out); dobcbf_core_step_bound(c);   or through bound buffers
 *   dobcbf_core_step_batch(cs, n, x, u_rl, u, status, ...);   or n instances in one call
 *   dobcbf_core_destroy(c);
 *
 * Shipped models and configurations: unicycle paper / nominal / robust (the stopping-backup
 * certificate of dobcbf.unicycle_robust), quadrotor paper / nominal / robust. Only the functions declared here are exported; the
 * library needs libc and libm only. Instances share nothing: several may run in one process.
 */
#ifndef DOBCBF_CORE_H
#define DOBCBF_CORE_H

#include <stddef.h>

#if defined(DOBCBF_CORE_BUILD)
#define DOBCBF_CORE_API __attribute__((visibility("default")))
#else
#define DOBCBF_CORE_API
#endif

/* Bumped whenever a struct below changes layout or the exported functions change; create
 * refuses a mismatch. 4: dobcbf_core_step_batch, DOBCBF_CORE_BAD_ARGUMENT. 5:
 * dobcbf_core_bind, dobcbf_core_step_bound. */
#define DOBCBF_CORE_ABI 5

enum { DOBCBF_CORE_UNICYCLE = 1, DOBCBF_CORE_QUADROTOR = 2 };
/* The same codes as the FMUs' FilterConfiguration enumeration. */
enum { DOBCBF_CORE_PAPER = 1, DOBCBF_CORE_NOMINAL = 2, DOBCBF_CORE_ROBUST = 3 };
enum { DOBCBF_CORE_KEEP_OUT_DISC = 0, DOBCBF_CORE_KEEP_IN_DISC = 1 };

#define DOBCBF_CORE_MAX_STATES 6
#define DOBCBF_CORE_MAX_INPUTS 2
#define DOBCBF_CORE_MAX_BARRIERS 8

/* One barrier (dobcbf.barriers.KeepOutDisc / KeepInDisc with power-law class-K functions). */
typedef struct {
    int kind;
    double center[2];
    double radius;     /* already times the unicycle's margin */
    double look_ahead; /* keep-out only */
    double gain1;      /* keep-in: linear class-K gain of phi_1 */
    double gain_last;  /* class-K of the last order: gain_last sign(s) |s|^power_last */
    double power_last;
} DobcbfCoreBarrier;

/* dobcbf.robust.RobustParams and its DisturbanceClass (quadrotor robust configuration). */
typedef struct {
    int facets;
    double alpha_rot, tilt_max, a_brake, tau;
    double brake_thrusts[2];
    double drag_speed_margin, rot_thrust_factor;
    int bisection_steps, refine_rounds;
    double integration_margin;
    int loss_intervals;
    double thrust_loss_max, drag_max, wind_max[2];
} DobcbfCoreRobust;

/* The robust unicycle (dobcbf.unicycle_robust.RobustUnicycleFilter): its slip class, margin,
 * backup turn rate, candidate grid and obstacles (centre x, y and radius before the margin);
 * latency, latency_min and state_error come from DobcbfCoreLoop. */
typedef struct {
    double slip_max, margin, turn_rate;
    int grid, bisection_steps;
    int n_obstacles;
    double obstacles[DOBCBF_CORE_MAX_BARRIERS][3];
} DobcbfCoreUniRobust;

/* The robust configurations' loop as deployed: latency, latency_min, state_error (both models;
 * the unicycle uses the first 3 state errors), and the quadrotor's look-ahead cap and class
 * monitor (RobustQuadrotorFilter's attitude_box_max, monitor_steps, recovery). All zero but
 * attitude_box_max, monitor_steps: the ideal loop. */
typedef struct {
    double latency, latency_min; /* s, latency_min <= latency <= 2 dt */
    double state_error[6];       /* |measured - true| per state, >= 0 */
    double attitude_box_max[2];  /* look-ahead cap on the attitude half-widths (rad, rad/s) */
    int monitor_steps;           /* inconsistent estimates in a row that latch out_of_class */
    int recovery;                /* out of class: apply the least-worst-successor input */
} DobcbfCoreLoop;

typedef struct {
    int abi; /* DOBCBF_CORE_ABI */
    int model, config;
    /* Quadrotor2D's nominal model and keep-in radius (ignored for the unicycle). */
    double mass, inertia, arm_length, gravity, safe_radius;
    double dt; /* the model's sampling time (the robust certificate's step) */
    /* Observer (paper configuration; the robust one runs it alongside unless off). */
    int observer;
    double obs_a, obs_T;
    int obs_substeps;
    double theta[DOBCBF_CORE_MAX_STATES], gamma[DOBCBF_CORE_MAX_STATES]; /* per channel */
    /* Barriers and QP (paper / nominal). */
    int n_barriers;
    DobcbfCoreBarrier barriers[DOBCBF_CORE_MAX_BARRIERS];
    double P[4]; /* row-major, symmetric positive definite */
    double u_min[2], u_max[2];
    DobcbfCoreRobust robust;
    DobcbfCoreUniRobust uni; /* robust unicycle only */
    DobcbfCoreLoop loop;     /* robust configurations only (ignored otherwise) */
} DobcbfCoreParams;

typedef struct {
    double u_safe[DOBCBF_CORE_MAX_INPUTS];
    double d_hat[DOBCBF_CORE_MAX_STATES];
    double h[DOBCBF_CORE_MAX_BARRIERS]; /* n_h values */
    int n_h;
    double bound;  /* norm of the observer error bound in force */
    double slack;  /* 1e300 where the robust configuration finds no input in the envelope */
    double margin; /* robust quadrotor: rho - W(x); robust unicycle: W(x); 0 otherwise */
    double solve_us;
    /* 0 unchanged, 1 solved, 2 infeasible_relaxed, 3 solver_failed, 4 out_of_class (robust
     * recovery) */
    int status;
    int n_rows; /* paper / nominal: the rows A u + b >= 0 of the step */
    double A[DOBCBF_CORE_MAX_BARRIERS * DOBCBF_CORE_MAX_INPUTS];
    double b[DOBCBF_CORE_MAX_BARRIERS];
    /* Robust quadrotor's class monitor: the estimate explained by the class (in_class, with the
     * thrust-loss interval [loss_lo, loss_hi] explaining it), out_of_class latched. */
    int in_class, out_of_class;
    double loss_lo, loss_hi;
} DobcbfCoreOutput;

typedef struct DobcbfCore DobcbfCore;

/* Return codes of step / reset. */
enum {
    DOBCBF_CORE_OK = 0,
    DOBCBF_CORE_NOT_RESET = -1,  /* step before reset */
    DOBCBF_CORE_NON_FINITE = -2, /* x or u_rl not finite */
    DOBCBF_CORE_OVERFLOW = -3,   /* the state is so large that the rows overflow */
    DOBCBF_CORE_BAD_ARGUMENT = -4 /* step_batch: a NULL pointer, n < 0, mixed models; bind */
};

DOBCBF_CORE_API int dobcbf_core_abi(void);
DOBCBF_CORE_API size_t dobcbf_core_params_size(void);
DOBCBF_CORE_API size_t dobcbf_core_output_size(void);
/* The dimensions of a model: n states, m inputs (0 for an unknown model). */
DOBCBF_CORE_API int dobcbf_core_dims(int model, int *n, int *m);

/* NULL on bad parameters, with a message naming the parameter in err (if not NULL). */
DOBCBF_CORE_API DobcbfCore *dobcbf_core_create(const DobcbfCoreParams *params, char *err,
                                               size_t err_len);
DOBCBF_CORE_API void dobcbf_core_destroy(DobcbfCore *core);
/* Start a run at x0: fresh observer, class monitor cleared; u_applied (m values) is what the
 * actuators hold until the first returned command acts (robust quadrotor with latency, NULL:
 * hover; robust unicycle: the pending command, NULL: (0, 0); ignored otherwise). */
DOBCBF_CORE_API int dobcbf_core_reset(DobcbfCore *core, const double *x0,
                                      const double *u_applied);
/* One filter step: the observer takes x and the last u_safe, then the QP / certificate. */
DOBCBF_CORE_API int dobcbf_core_step(DobcbfCore *core, const double *x, const double *u_rl,
                                     DobcbfCoreOutput *out);
/* dobcbf_core_step through buffers given once: bind x (n values), u_rl (m values) and out to
 * the instance (they must outlive it or the next bind), then each dobcbf_core_step_bound(core)
 * is dobcbf_core_step(core, x, u_rl, out) with them, its codes included. One argument per
 * step: what a binding such as ctypes pays per argument adds up at the step rate.
 * DOBCBF_CORE_BAD_ARGUMENT: a NULL argument, or step_bound before any bind. */
DOBCBF_CORE_API int dobcbf_core_bind(DobcbfCore *core, const double *x, const double *u_rl,
                                     DobcbfCoreOutput *out);
DOBCBF_CORE_API int dobcbf_core_step_bound(DobcbfCore *core);
/* dobcbf_core_step for n instances of one model in one call (a sweep's rollouts, each its own
 * instance with its own observer and pipeline): instance i reads row i of x (n rows of the
 * model's states) and u_rl (n rows of its inputs) and writes row i of u_safe, status[i] (as
 * DobcbfCoreOutput.status) and, where not NULL, slack[i] (1e300: outside the envelope) and
 * flags[i] (bit 0: in_class, bit 1: out_of_class). Before stepping any instance it checks them
 * all (non-NULL, one model, reset, finite inputs) and returns that check's code with *failed
 * (if not NULL) the first instance at fault, nothing stepped; DOBCBF_CORE_OVERFLOW at instance
 * *failed leaves the instances before it stepped and the rest untouched. *failed = -1 on
 * DOBCBF_CORE_OK. */
DOBCBF_CORE_API int dobcbf_core_step_batch(DobcbfCore *const *cores, int n, const double *x,
                                           const double *u_rl, double *u_safe, int *status,
                                           double *slack, int *flags, int *failed);
/* The command actually applied over the step that follows the last dobcbf_core_step, when it
 * is not the returned u_safe (a saturated actuator, a failsafe): the observer's next update
 * integrates this one (robust quadrotor: it also replaces the newest command in the actuator
 * pipeline the deployed loop certifies from). DOBCBF_CORE_NOT_RESET before the first step. */
DOBCBF_CORE_API int dobcbf_core_set_applied(DobcbfCore *core, const double *u);
/* certified_set(x, u_applied): 1 if x is in the set the configuration's guarantee starts from
 * (robust with latency / state_error: with u_applied in the actuators, NULL as for reset). */
DOBCBF_CORE_API int dobcbf_core_certified(DobcbfCore *core, const double *x,
                                          const double *u_applied);

#endif
