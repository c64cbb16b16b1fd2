/* The DOB-CBF filter's math in C: the same models, observer, barrier rows and QP policy as the
 * Python reference (dobcbf/models.py, observer.py, barriers.py, filter.py, qp.py). The shared
 * test vectors (tests/fmu/vectors) check that both agree within 1e-6.
 *
 * Everything is plain data and pure functions: no globals, no allocation.
 */
#ifndef DOBCBF_MATH_H
#define DOBCBF_MATH_H

#define DOBCBF_MAX_STATES 6
#define DOBCBF_MAX_INPUTS 2
#define DOBCBF_MAX_BARRIERS 8
/* slack of the robust configuration when no input keeps the attitude inside its envelope. */
#define DOBCBF_SLACK_OUTSIDE_ENVELOPE 1e300

struct RobustCertificateTag;

typedef enum { DYN_UNICYCLE, DYN_QUADROTOR } DynKind;

/* A control-affine model x_dot = f(x) + g(x) u (+ the plant's true disturbance). */
typedef struct {
    DynKind kind;
    int n, m;
    /* Quadrotor2D: mass [kg], inertia [kg m2], moment arm L / sqrt(2) [m], gravity [m/s2]. */
    double mass, inertia, arm, gravity;
    /* True disturbance (plants only): unicycle slip; quadrotor thrust loss, drag, wind. */
    int disturbance;
    double slip;
    double thrust_loss, drag, wind[2];
} Dyn;

void dyn_unicycle(Dyn *dyn);
void dyn_quadrotor(Dyn *dyn, double mass, double inertia, double arm_length, double gravity);

void dyn_f(const Dyn *dyn, const double *x, double *f);
/* g as an n x m row-major matrix. */
void dyn_g(const Dyn *dyn, const double *x, double *g);
void dyn_true_disturbance(const Dyn *dyn, const double *x, const double *u, double *d);
/* f + g u, plus the true disturbance when dyn->disturbance is set. */
void dyn_rate(const Dyn *dyn, const double *x, const double *u, double *xdot);
/* Classical RK4 over dt in `substeps` sub-steps with u held (dobcbf.models.simulate_step). */
void dyn_simulate_step(const Dyn *dyn, double *x, const double *u, double dt, int substeps);

/* Piecewise-constant disturbance observer (dobcbf.observer.DisturbanceObserver). */
typedef struct {
    double a;                   /* predictor gain [1/s] */
    int substeps;               /* exponential-integrator sub-steps per sampling period */
    double mask[DOBCBF_MAX_STATES]; /* 1 on the disturbance channels */
} ObsParams;

typedef struct {
    int started;                /* a first measurement has been taken */
    long steps;                 /* updates since the first measurement */
    double x_hat[DOBCBF_MAX_STATES];
    double x_prev[DOBCBF_MAX_STATES];
    double d_hat[DOBCBF_MAX_STATES];
} ObsState;

/* First measurement after a reset: x_hat = x, d_hat = 0 (update(x, None)). */
void obs_first(ObsState *obs, int n, const double *x);
/* New measurement x after `interval` seconds with input u applied (update(x, u_prev)). */
void obs_update(ObsState *obs, const Dyn *dyn, const ObsParams *p, const double *x,
                const double *u, double interval);

/* Barriers (dobcbf.barriers): each gives (phi_{m-1}, grad phi_{m-1}) and its value h. */
typedef enum { BARRIER_KEEP_OUT_DISC, BARRIER_KEEP_IN_DISC } BarrierKind;

typedef struct {
    BarrierKind kind;
    double center[2];
    double radius;
    double look_ahead; /* keep-out: look-ahead distance of the point kept out */
    double gain1;      /* keep-in (relative degree 2): linear class-K gain of phi_1 */
    double gain_last;  /* class-K gain of the last order: beta_m(s) = gain_last s^power_last */
    double power_last; /* its exponent (> 0; odd extension sign(s) |s|^power for s < 0) */
} Barrier;

double barrier_h(const Barrier *bar, const double *x);
void barrier_top(const Barrier *bar, int n, const double *x, double *phi, double *grad);

/* The filter's configuration and result of one step. */
typedef struct {
    int n, m;
    int n_barriers;
    Barrier barriers[DOBCBF_MAX_BARRIERS];
    int use_observer;                 /* 0: nominal CBF, d_hat = 0 and no tightening */
    ObsParams obs;
    double theta[DOBCBF_MAX_STATES];  /* per-channel error bound for the first period */
    double gamma[DOBCBF_MAX_STATES];  /* per-channel error bound afterwards */
    double P[DOBCBF_MAX_INPUTS * DOBCBF_MAX_INPUTS];
    double u_min[DOBCBF_MAX_INPUTS], u_max[DOBCBF_MAX_INPUTS];
    /* Robust configuration (robust.h): the certificate decides instead of the QP. */
    const struct RobustCertificateTag *robust;
} FilterConfig;

typedef struct {
    double u_safe[DOBCBF_MAX_INPUTS];
    double d_hat[DOBCBF_MAX_STATES];
    double h[DOBCBF_MAX_BARRIERS];
    double bound;
    double slack;
    int status; /* DOBCBF_STATUS_* (qp.h) */
    /* The rows A u + b >= 0 the QP met (A row-major n_rows x m); n_rows = 0 for the robust
     * configuration, whose certificate decides without rows. */
    int n_rows;
    double A[DOBCBF_MAX_BARRIERS * DOBCBF_MAX_INPUTS];
    double b[DOBCBF_MAX_BARRIERS];
} FilterOutput;

/* One step of DobCbfFilter.step: `obs` holds the observer before the measurement and is
 * updated in place; `u_prev` is the command applied over the last `interval` (NULL on the first
 * step). Returns the QP status; DOBCBF_STATUS_ERROR leaves `out` untouched. */
int filter_step(const FilterConfig *cfg, const Dyn *dyn, ObsState *obs, const double *x,
                const double *u_prev, double interval, const double *u_rl, FilterOutput *out);

#endif
