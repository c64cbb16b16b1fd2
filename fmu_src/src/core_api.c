/* The exported core API (dobcbf_core.h) over the filter math shared with the FMUs: parameter
 * checks, one instance per filter, the observer committed only by a successful step. */
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#include "dobcbf_core.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "dobcbf_math.h"
#include "qp.h"
#include "robust.h"
#include "unicycle_robust.h"

struct DobcbfCore {
    int model, config, n, m;
    double obs_T;
    Dyn dyn;
    FilterConfig cfg;
    RobustCertificate cert;
    RobustLoop loop;      /* robust quadrotor: the loop as deployed, the class monitor */
    RobustLoopState lstate;
    int uni_robust; /* the robust unicycle: uni decides, uni_pending is the pending command */
    UniRobust uni;
    double uni_pending[2];
    ObsState obs;
    int is_reset, has_u_prev;
    double u_prev[DOBCBF_MAX_INPUTS];
    /* dobcbf_core_bind's buffers, for dobcbf_core_step_bound */
    const double *bound_x, *bound_u_rl;
    DobcbfCoreOutput *bound_out;
};

static double now_us(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e6 + (double)ts.tv_nsec * 1e-3;
}

static int fail(char *err, size_t err_len, const char *fmt, ...) {
    va_list args;
    if (err != NULL && err_len > 0) {
        va_start(args, fmt);
        vsnprintf(err, err_len, fmt, args);
        va_end(args);
    }
    return -1;
}

int dobcbf_core_abi(void) {
    return DOBCBF_CORE_ABI;
}

size_t dobcbf_core_params_size(void) {
    return sizeof(DobcbfCoreParams);
}

size_t dobcbf_core_output_size(void) {
    return sizeof(DobcbfCoreOutput);
}

int dobcbf_core_dims(int model, int *n, int *m) {
    int nn = model == DOBCBF_CORE_UNICYCLE ? 3 : (model == DOBCBF_CORE_QUADROTOR ? 6 : 0);
    if (n != NULL) {
        *n = nn;
    }
    if (m != NULL) {
        *m = nn ? 2 : 0;
    }
    return nn ? 0 : -1;
}

/* A named value that must be finite and > 0 (or >= 0 with strict = 0). */
static int check_value(const char *name, double v, int strict, char *err, size_t len) {
    if (!isfinite(v) || (strict ? !(v > 0.0) : !(v >= 0.0))) {
        return fail(err, len, "%s = %g must be finite and %s 0", name, v, strict ? ">" : ">=");
    }
    return 0;
}

static int check_barriers(const DobcbfCoreParams *p, int n, char *err, size_t len) {
    int k;
    if (p->n_barriers < 1 || p->n_barriers > DOBCBF_MAX_BARRIERS) {
        return fail(err, len, "n_barriers = %d must be in [1, %d]", p->n_barriers,
                    DOBCBF_MAX_BARRIERS);
    }
    for (k = 0; k < p->n_barriers; k++) {
        const DobcbfCoreBarrier *b = &p->barriers[k];
        char name[64];
        if (b->kind != DOBCBF_CORE_KEEP_OUT_DISC && b->kind != DOBCBF_CORE_KEEP_IN_DISC) {
            return fail(err, len, "barriers[%d].kind = %d is not a shipped barrier", k, b->kind);
        }
        if (b->kind == DOBCBF_CORE_KEEP_IN_DISC && n != 6) {
            return fail(err, len, "barriers[%d]: the keep-in disc needs the quadrotor", k);
        }
        if (b->kind == DOBCBF_CORE_KEEP_OUT_DISC && n != 3) {
            return fail(err, len, "barriers[%d]: the keep-out disc needs the unicycle", k);
        }
        if (!isfinite(b->center[0]) || !isfinite(b->center[1])) {
            return fail(err, len, "barriers[%d].center must be finite", k);
        }
        snprintf(name, sizeof(name), "barriers[%d].radius", k);
        if (check_value(name, b->radius, 1, err, len)) {
            return -1;
        }
        snprintf(name, sizeof(name), "barriers[%d].look_ahead", k);
        if (check_value(name, b->look_ahead, 0, err, len)) {
            return -1;
        }
        snprintf(name, sizeof(name), "barriers[%d].gain_last", k);
        if (check_value(name, b->gain_last, 1, err, len)) {
            return -1;
        }
        snprintf(name, sizeof(name), "barriers[%d].power_last", k);
        if (check_value(name, b->power_last, 1, err, len)) {
            return -1;
        }
        snprintf(name, sizeof(name), "barriers[%d].gain1", k);
        if (b->kind == DOBCBF_CORE_KEEP_IN_DISC && check_value(name, b->gain1, 1, err, len)) {
            return -1;
        }
    }
    return 0;
}

static int check_common(const DobcbfCoreParams *p, int n, char *err, size_t len) {
    double det;
    int i;
    for (i = 0; i < 2; i++) {
        if (!isfinite(p->u_min[i]) || !isfinite(p->u_max[i]) || p->u_min[i] > p->u_max[i]) {
            return fail(err, len, "u_min[%d] = %g must be finite and <= u_max[%d] = %g", i,
                        p->u_min[i], i, p->u_max[i]);
        }
    }
    det = p->P[0] * p->P[3] - p->P[1] * p->P[2];
    if (!isfinite(det) || p->P[1] != p->P[2] || !(p->P[0] > 0.0) || !(det > 0.0)) {
        return fail(err, len, "P = [[%g, %g], [%g, %g]] must be symmetric positive definite",
                    p->P[0], p->P[1], p->P[2], p->P[3]);
    }
    if (check_value("dt", p->dt, 1, err, len)) {
        return -1;
    }
    if (p->observer) {
        if (check_value("obs_a", p->obs_a, 1, err, len) ||
            check_value("obs_T", p->obs_T, 1, err, len)) {
            return -1;
        }
        if (p->obs_substeps < 1) {
            return fail(err, len, "obs_substeps = %d must be >= 1", p->obs_substeps);
        }
        for (i = 0; i < n; i++) {
            if (check_value("theta", p->theta[i], 0, err, len) ||
                check_value("gamma", p->gamma[i], 0, err, len)) {
                return -1;
            }
        }
    }
    if (n == 6) {
        if (check_value("mass", p->mass, 1, err, len) ||
            check_value("inertia", p->inertia, 1, err, len) ||
            check_value("arm_length", p->arm_length, 1, err, len) ||
            check_value("gravity", p->gravity, 1, err, len) ||
            check_value("safe_radius", p->safe_radius, 1, err, len)) {
            return -1;
        }
    }
    return 0;
}

static void copy_barrier(Barrier *dst, const DobcbfCoreBarrier *src) {
    dst->kind = src->kind == DOBCBF_CORE_KEEP_IN_DISC ? BARRIER_KEEP_IN_DISC
                                                       : BARRIER_KEEP_OUT_DISC;
    dst->center[0] = src->center[0];
    dst->center[1] = src->center[1];
    dst->radius = src->radius;
    dst->look_ahead = src->look_ahead;
    dst->gain1 = src->gain1;
    dst->gain_last = src->gain_last;
    dst->power_last = src->power_last;
}

static int setup_robust(DobcbfCore *core, const DobcbfCoreParams *p, char *err, size_t len) {
    const DobcbfCoreRobust *r = &p->robust;
    RobustParams rp;
    const char *why = NULL;
    Barrier *disc = &core->cfg.barriers[0];
    memset(&rp, 0, sizeof(rp));
    rp.facets = r->facets;
    rp.alpha_rot = r->alpha_rot;
    rp.tilt_max = r->tilt_max;
    rp.a_brake = r->a_brake;
    rp.tau = r->tau;
    memcpy(rp.brake_thrusts, r->brake_thrusts, sizeof(rp.brake_thrusts));
    rp.drag_speed_margin = r->drag_speed_margin;
    rp.rot_thrust_factor = r->rot_thrust_factor;
    rp.bisection_steps = r->bisection_steps;
    rp.refine_rounds = r->refine_rounds;
    rp.integration_margin = r->integration_margin;
    rp.loss_intervals = r->loss_intervals;
    rp.thrust_loss_max = r->thrust_loss_max;
    rp.drag_max = r->drag_max;
    memcpy(rp.wind_max, r->wind_max, sizeof(rp.wind_max));
    rp.mass = p->mass;
    rp.gravity = p->gravity;
    rp.k_rot = (p->arm_length / sqrt(2.0)) / p->inertia;
    rp.dt = p->dt;
    rp.safe_radius = p->safe_radius;
    memcpy(rp.u_min, p->u_min, sizeof(rp.u_min));
    memcpy(rp.u_max, p->u_max, sizeof(rp.u_max));
    memcpy(rp.P, p->P, sizeof(rp.P));
    if (r->bisection_steps < 0 || r->refine_rounds < 0) {
        return fail(err, len, "robust.bisection_steps and robust.refine_rounds must be >= 0");
    }
    if (!(r->thrust_loss_max >= 0.0 && r->thrust_loss_max < 1.0)) {
        return fail(err, len, "robust.thrust_loss_max = %g must be in [0, 1)",
                    r->thrust_loss_max);
    }
    if (robust_setup(&core->cert, &rp, &why) != 0) {
        return fail(err, len, "robust configuration: %s", why);
    }
    robust_loop_defaults(&core->loop);
    core->loop.latency = p->loop.latency;
    core->loop.latency_min = p->loop.latency_min;
    memcpy(core->loop.state_error, p->loop.state_error, sizeof(core->loop.state_error));
    memcpy(core->loop.attitude_box_max, p->loop.attitude_box_max,
           sizeof(core->loop.attitude_box_max));
    core->loop.monitor_steps = p->loop.monitor_steps;
    core->loop.recovery = p->loop.recovery != 0;
    if (robust_loop_check(&core->cert, &core->loop, &why) != 0) {
        return fail(err, len, "robust loop (loop.*): %s", why);
    }
    core->cfg.robust = &core->cert;
    /* h[1]: the keep-in disc of the safe radius about the origin, as RobustQuadrotorFilter. */
    memset(disc, 0, sizeof(*disc));
    disc->kind = BARRIER_KEEP_IN_DISC;
    disc->radius = p->safe_radius;
    disc->gain1 = disc->gain_last = disc->power_last = 1.0;
    core->cfg.n_barriers = 1;
    return 0;
}

/* The robust unicycle (RobustUnicycleFilter): the stopping-backup certificate. */
static int setup_uni_robust(DobcbfCore *core, const DobcbfCoreParams *p, char *err, size_t len) {
    const DobcbfCoreUniRobust *u = &p->uni;
    UniRobustParams up;
    const char *why = NULL;
    int k, j;
    memset(&up, 0, sizeof(up));
    up.dt = p->dt;
    up.slip_max = u->slip_max;
    up.margin = u->margin;
    up.turn_rate = u->turn_rate;
    up.latency = p->loop.latency;
    up.latency_min = p->loop.latency_min;
    memcpy(up.state_error, p->loop.state_error, sizeof(up.state_error));
    if (u->n_obstacles < 1 || u->n_obstacles > UNI_ROBUST_MAX_OBSTACLES ||
        u->n_obstacles > DOBCBF_CORE_MAX_BARRIERS) {
        return fail(err, len, "uni.n_obstacles = %d must be in [1, %d]", u->n_obstacles,
                    UNI_ROBUST_MAX_OBSTACLES);
    }
    up.n_obstacles = u->n_obstacles;
    for (k = 0; k < u->n_obstacles; k++) {
        for (j = 0; j < 3; j++) {
            up.obstacles[k][j] = u->obstacles[k][j];
        }
    }
    memcpy(up.u_min, p->u_min, sizeof(up.u_min));
    memcpy(up.u_max, p->u_max, sizeof(up.u_max));
    up.grid = u->grid;
    up.bisection_steps = u->bisection_steps;
    if (uni_robust_setup(&core->uni, &up, &why) != 0) {
        return fail(err, len, "robust unicycle configuration: %s", why);
    }
    core->uni_robust = 1;
    core->cfg.robust = NULL;
    core->cfg.n_barriers = 0;
    return 0;
}

DobcbfCore *dobcbf_core_create(const DobcbfCoreParams *p, char *err, size_t err_len) {
    DobcbfCore *core;
    int n, m, i, k, robust;
    if (p == NULL) {
        fail(err, err_len, "params is NULL");
        return NULL;
    }
    if (p->abi != DOBCBF_CORE_ABI) {
        fail(err, err_len, "params.abi = %d, this library is ABI %d: rebuild the binding",
             p->abi, DOBCBF_CORE_ABI);
        return NULL;
    }
    if (dobcbf_core_dims(p->model, &n, &m) != 0) {
        fail(err, err_len, "model = %d: choose %d (unicycle) or %d (quadrotor)", p->model,
             DOBCBF_CORE_UNICYCLE, DOBCBF_CORE_QUADROTOR);
        return NULL;
    }
    if (p->config < DOBCBF_CORE_PAPER || p->config > DOBCBF_CORE_ROBUST) {
        fail(err, err_len, "config = %d: choose 1 (paper), 2 (nominal) or 3 (robust)",
             p->config);
        return NULL;
    }
    /* Robust: the quadrotor's braking certificate or the unicycle's stopping backup. */
    robust = p->config == DOBCBF_CORE_ROBUST;
    if (check_common(p, n, err, err_len) != 0 || (!robust && check_barriers(p, n, err, err_len))) {
        return NULL;
    }
    core = (DobcbfCore *)calloc(1, sizeof(*core));
    if (core == NULL) {
        fail(err, err_len, "out of memory");
        return NULL;
    }
    core->model = p->model;
    core->config = p->config;
    core->n = n;
    core->m = m;
    if (p->model == DOBCBF_CORE_QUADROTOR) {
        dyn_quadrotor(&core->dyn, p->mass, p->inertia, p->arm_length, p->gravity);
    } else {
        dyn_unicycle(&core->dyn);
    }
    core->cfg.n = n;
    core->cfg.m = m;
    core->cfg.use_observer = p->config != DOBCBF_CORE_NOMINAL && p->observer;
    core->cfg.obs.a = p->obs_a;
    core->cfg.obs.substeps = p->obs_substeps;
    core->obs_T = p->obs_T;
    /* Disturbance channels: the unicycle's positions, the quadrotor's velocities and rate. */
    for (i = 0; i < n; i++) {
        core->cfg.obs.mask[i] = (n == 3) ? (i < 2) : (i >= 3);
        core->cfg.theta[i] = p->theta[i];
        core->cfg.gamma[i] = p->gamma[i];
    }
    memcpy(core->cfg.P, p->P, sizeof(core->cfg.P));
    memcpy(core->cfg.u_min, p->u_min, sizeof(core->cfg.u_min));
    memcpy(core->cfg.u_max, p->u_max, sizeof(core->cfg.u_max));
    if (robust && p->model == DOBCBF_CORE_UNICYCLE) {
        if (setup_uni_robust(core, p, err, err_len) != 0) {
            free(core);
            return NULL;
        }
    } else if (robust) {
        if (setup_robust(core, p, err, err_len) != 0) {
            free(core);
            return NULL;
        }
    } else {
        core->cfg.robust = NULL;
        core->cfg.n_barriers = p->n_barriers;
        for (k = 0; k < p->n_barriers; k++) {
            copy_barrier(&core->cfg.barriers[k], &p->barriers[k]);
        }
    }
    return core;
}

void dobcbf_core_destroy(DobcbfCore *core) {
    free(core);
}

static int all_finite(const double *v, int n) {
    int i;
    for (i = 0; i < n; i++) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

/* The command the actuators hold: u (if given), else the quadrotor's hover. */
static void held_command(const DobcbfCore *core, const double *u, double *held) {
    int i;
    for (i = 0; i < core->m; i++) {
        held[i] = u != NULL ? u[i] : 0.5 * core->dyn.mass * core->dyn.gravity;
    }
}

int dobcbf_core_reset(DobcbfCore *core, const double *x0, const double *u_applied) {
    double held[DOBCBF_MAX_INPUTS] = {0.0};
    if (!all_finite(x0, core->n) || (u_applied != NULL && !all_finite(u_applied, core->m))) {
        return DOBCBF_CORE_NON_FINITE;
    }
    memset(&core->obs, 0, sizeof(core->obs));
    held_command(core, u_applied, held);
    robust_loop_reset(&core->lstate, held);
    core->uni_pending[0] = u_applied != NULL ? u_applied[0] : 0.0;
    core->uni_pending[1] = u_applied != NULL ? u_applied[1] : 0.0;
    core->has_u_prev = 0;
    core->is_reset = 1;
    return DOBCBF_CORE_OK;
}

static void copy_output(const DobcbfCore *core, const FilterOutput *fo, DobcbfCoreOutput *out) {
    memcpy(out->u_safe, fo->u_safe, sizeof(out->u_safe));
    memcpy(out->d_hat, fo->d_hat, sizeof(out->d_hat));
    memcpy(out->h, fo->h, sizeof(out->h));
    out->n_h = core->cfg.robust != NULL ? 2 : (core->uni_robust ? 1 : core->cfg.n_barriers);
    out->bound = fo->bound;
    out->slack = fo->slack;
    out->margin = (core->cfg.robust != NULL || core->uni_robust) ? fo->h[1] : 0.0;
    out->status = fo->status;
    out->n_rows = fo->n_rows;
    memcpy(out->A, fo->A, sizeof(out->A));
    memcpy(out->b, fo->b, sizeof(out->b));
}

static double masked_norm(int n, const double *v, const double *mask) {
    double s = 0.0;
    int i;
    for (i = 0; i < n; i++) {
        s += v[i] * mask[i] * v[i] * mask[i];
    }
    return sqrt(s);
}

/* The observer's update with the last applied command (filter_step's), into d_hat / delta. */
static double observe(const DobcbfCore *core, ObsState *obs, const double *x, double *d_hat,
                      double *delta) {
    const FilterConfig *cfg = &core->cfg;
    const double *vec;
    int i;
    if (!cfg->use_observer) {
        return 0.0;
    }
    if (!obs->started || !core->has_u_prev) {
        obs_first(obs, cfg->n, x);
    } else {
        obs_update(obs, &core->dyn, &cfg->obs, x, core->u_prev, core->obs_T);
    }
    memcpy(d_hat, obs->d_hat, (size_t)cfg->n * sizeof(double));
    vec = obs->steps == 0 ? cfg->theta : cfg->gamma;
    for (i = 0; i < cfg->n; i++) {
        delta[i] = vec[i] * cfg->obs.mask[i];
    }
    return masked_norm(cfg->n, delta, cfg->obs.mask);
}

/* The robust unicycle's step (RobustUnicycleFilter.step; unicycle_robust_step of filter_fmu.c):
 * the observer fed the command returned last (diagnostic only), then the decision with the
 * pending command; h = [clearance], margin = W. */
static int uni_core_step(const DobcbfCore *core, ObsState *obs, const double *x,
                         const double *u_rl, FilterOutput *out) {
    double d_hat[DOBCBF_MAX_STATES] = {0.0}, delta[DOBCBF_MAX_STATES] = {0.0};
    double u[DOBCBF_MAX_INPUTS], slack = 0.0, bound, h0, h1;
    int status;
    bound = observe(core, obs, x, d_hat, delta);
    status = uni_robust_decide(&core->uni, x, u_rl, core->uni_pending, u, &slack);
    h0 = uni_robust_clearance(&core->uni, x);
    h1 = uni_robust_value(&core->uni, x);
    if (!isfinite(slack) || !isfinite(u[0]) || !isfinite(u[1]) || !isfinite(h0) ||
        !isfinite(h1) || !isfinite(bound) || !all_finite(d_hat, core->n)) {
        return DOBCBF_STATUS_ERROR;
    }
    memset(out, 0, sizeof(*out));
    memcpy(out->u_safe, u, sizeof(u));
    memcpy(out->d_hat, d_hat, (size_t)core->n * sizeof(double));
    out->h[0] = h0;
    out->h[1] = h1;
    out->bound = bound;
    out->slack = slack;
    out->status = status;
    return status;
}

/* The robust quadrotor's step (RobustQuadrotorFilter.step; robust_fmu_step of filter_fmu.c
 * over the core's state): the observer fed the command that acted over the last period (lagged
 * by the latency), then robust_step (class monitor, ideal or deployed decision, recovery).
 * obs and st are the caller's copies, committed only if this succeeds. */
static int robust_core_step(const DobcbfCore *core, ObsState *obs, RobustLoopState *st,
                            const double *x, const double *u_rl, FilterOutput *out,
                            RobustStepInfo *info) {
    const FilterConfig *cfg = &core->cfg;
    const RobustCertificate *cert = cfg->robust;
    const int n = cfg->n;
    const double *u_obs = robust_observed_input(cert, &core->loop, st);
    double delta[DOBCBF_MAX_STATES] = {0.0}, d_hat[DOBCBF_MAX_STATES] = {0.0};
    double u[DOBCBF_MAX_INPUTS], slack = 0.0, bound = 0.0, h0, h1;
    int i, status;
    if (cfg->use_observer) {
        const double *vec;
        if (!obs->started || u_obs == NULL) {
            obs_first(obs, n, x);
        } else {
            obs_update(obs, &core->dyn, &cfg->obs, x, u_obs, core->obs_T);
        }
        memcpy(d_hat, obs->d_hat, (size_t)n * sizeof(double));
        vec = obs->steps == 0 ? cfg->theta : cfg->gamma;
        for (i = 0; i < n; i++) {
            delta[i] = vec[i] * cfg->obs.mask[i];
        }
        bound = masked_norm(n, delta, cfg->obs.mask);
    }
    h0 = barrier_h(&cfg->barriers[0], x);
    h1 = cert->rho - robust_value(cert, x);
    status = robust_step(cert, &core->loop, st, x, u_rl, cfg->use_observer ? d_hat : NULL, delta,
                         u_obs, cfg->obs.a, core->obs_T, u, &slack, info);
    if (slack == HUGE_VAL) {
        slack = DOBCBF_SLACK_OUTSIDE_ENVELOPE; /* as filter_step: a finite sentinel */
    }
    if (!isfinite(slack) || !isfinite(u[0]) || !isfinite(u[1]) || !isfinite(h0) ||
        !isfinite(h1) || !isfinite(bound) || !all_finite(d_hat, n)) {
        return DOBCBF_STATUS_ERROR;
    }
    memset(out, 0, sizeof(*out));
    memcpy(out->u_safe, u, (size_t)cfg->m * sizeof(double));
    memcpy(out->d_hat, d_hat, (size_t)n * sizeof(double));
    out->h[0] = h0;
    out->h[1] = h1;
    out->bound = bound;
    out->slack = slack;
    out->status = status;
    return status;
}

int dobcbf_core_step(DobcbfCore *core, const double *x, const double *u_rl,
                     DobcbfCoreOutput *out) {
    FilterOutput fo;
    ObsState obs;
    RobustLoopState lstate;
    RobustStepInfo info;
    double t0;
    int status;
    if (!core->is_reset) {
        return DOBCBF_CORE_NOT_RESET;
    }
    if (!all_finite(x, core->n) || !all_finite(u_rl, core->m)) {
        return DOBCBF_CORE_NON_FINITE;
    }
    t0 = now_us();
    obs = core->obs; /* committed only if the step succeeds */
    lstate = core->lstate;
    info.in_class = 1;
    info.out_of_class = 0;
    info.loss_lo = info.loss_hi = 0.0;
    if (core->cfg.robust != NULL) {
        status = robust_core_step(core, &obs, &lstate, x, u_rl, &fo, &info);
    } else if (core->uni_robust) {
        status = uni_core_step(core, &obs, x, u_rl, &fo);
    } else {
        status = filter_step(&core->cfg, &core->dyn, &obs, x,
                             core->has_u_prev ? core->u_prev : NULL, core->obs_T, u_rl, &fo);
    }
    if (status == DOBCBF_STATUS_ERROR) {
        return DOBCBF_CORE_OVERFLOW;
    }
    core->obs = obs;
    core->lstate = lstate;
    memcpy(core->uni_pending, fo.u_safe, sizeof(core->uni_pending));
    memcpy(core->u_prev, fo.u_safe, sizeof(core->u_prev));
    core->has_u_prev = 1;
    copy_output(core, &fo, out);
    out->in_class = info.in_class;
    out->out_of_class = info.out_of_class;
    out->loss_lo = info.loss_lo;
    out->loss_hi = info.loss_hi;
    out->solve_us = now_us() - t0;
    return DOBCBF_CORE_OK;
}

int dobcbf_core_bind(DobcbfCore *core, const double *x, const double *u_rl,
                     DobcbfCoreOutput *out) {
    if (core == NULL || x == NULL || u_rl == NULL || out == NULL) {
        return DOBCBF_CORE_BAD_ARGUMENT;
    }
    core->bound_x = x;
    core->bound_u_rl = u_rl;
    core->bound_out = out;
    return DOBCBF_CORE_OK;
}

int dobcbf_core_step_bound(DobcbfCore *core) {
    if (core == NULL || core->bound_out == NULL) {
        return DOBCBF_CORE_BAD_ARGUMENT;
    }
    return dobcbf_core_step(core, core->bound_x, core->bound_u_rl, core->bound_out);
}

/* The checks dobcbf_core_step makes, for every instance before any steps. */
static int check_batch(DobcbfCore *const *cores, int n, const double *x, const double *u_rl,
                       const double *u_safe, const int *status, int *failed) {
    int i, nx, m;
    if (n < 0 || (n > 0 && (cores == NULL || x == NULL || u_rl == NULL || u_safe == NULL ||
                            status == NULL))) {
        return DOBCBF_CORE_BAD_ARGUMENT;
    }
    for (i = 0; i < n; i++) {
        if (cores[i] == NULL || cores[i]->model != cores[0]->model) {
            *failed = i;
            return DOBCBF_CORE_BAD_ARGUMENT;
        }
    }
    nx = n > 0 ? cores[0]->n : 0;
    m = n > 0 ? cores[0]->m : 0;
    for (i = 0; i < n; i++) {
        if (!cores[i]->is_reset) {
            *failed = i;
            return DOBCBF_CORE_NOT_RESET;
        }
        if (!all_finite(x + (size_t)i * nx, nx) || !all_finite(u_rl + (size_t)i * m, m)) {
            *failed = i;
            return DOBCBF_CORE_NON_FINITE;
        }
    }
    return DOBCBF_CORE_OK;
}

int dobcbf_core_step_batch(DobcbfCore *const *cores, int n, const double *x, const double *u_rl,
                           double *u_safe, int *status, double *slack, int *flags, int *failed) {
    DobcbfCoreOutput out;
    int i, j, nx, m, rc, where = -1;
    rc = check_batch(cores, n, x, u_rl, u_safe, status, &where);
    for (i = 0; rc == DOBCBF_CORE_OK && i < n; i++) {
        nx = cores[i]->n;
        m = cores[i]->m;
        rc = dobcbf_core_step(cores[i], x + (size_t)i * nx, u_rl + (size_t)i * m, &out);
        if (rc != DOBCBF_CORE_OK) {
            where = i;
            break;
        }
        for (j = 0; j < m; j++) {
            u_safe[(size_t)i * m + j] = out.u_safe[j];
        }
        status[i] = out.status;
        if (slack != NULL) {
            slack[i] = out.slack;
        }
        if (flags != NULL) {
            flags[i] = (out.in_class ? 1 : 0) | (out.out_of_class ? 2 : 0);
        }
    }
    if (failed != NULL) {
        *failed = where;
    }
    return rc;
}

int dobcbf_core_set_applied(DobcbfCore *core, const double *u) {
    if (!core->is_reset || !core->has_u_prev) {
        return DOBCBF_CORE_NOT_RESET;
    }
    if (!all_finite(u, core->m)) {
        return DOBCBF_CORE_NON_FINITE;
    }
    memcpy(core->u_prev, u, (size_t)core->m * sizeof(double));
    /* the robust loop's pipeline and observer input: what the actuators really got */
    memcpy(core->lstate.applied[0], u, (size_t)core->m * sizeof(double));
    memcpy(core->uni_pending, u, (size_t)core->m * sizeof(double));
    return DOBCBF_CORE_OK;
}

/* The robust certificate's attitude envelope E <= 0 (BrakingCertificate.envelope). */
static double envelope(const RobustCertificate *cert, double theta, double omega) {
    const double stop = theta + omega * fabs(omega) / (2 * cert->p.alpha_rot);
    const double worst = fabs(theta) >= fabs(stop) ? fabs(theta) : fabs(stop);
    return worst - cert->p.tilt_max;
}

/* The deployed certified set (certified_mask): the box the next command starts from, with
 * u held in the actuators, lies in S, and some input is certified from it. */
static int certified_deployed(const DobcbfCore *core, const double *x, const double *u) {
    const RobustCertificate *cert = core->cfg.robust;
    double pending[2][2], centre[6], half[6], u_safe[2], slack;
    int k;
    for (k = 0; k < 2; k++) {
        pending[k][0] = u[0];
        pending[k][1] = u[1];
    }
    robust_command_box(cert, &core->loop, x, (const double(*)[2])pending, centre, half);
    if (!robust_box_contains(cert, centre, half)) {
        return 0;
    }
    return robust_filter_deployed(cert, &core->loop, x, (const double(*)[2])pending, u, u_safe,
                                  &slack) != DOBCBF_STATUS_INFEASIBLE_RELAXED;
}

int dobcbf_core_certified(DobcbfCore *core, const double *x, const double *u_applied) {
    FilterOutput fo;
    ObsState fresh;
    double centre[DOBCBF_MAX_INPUTS];
    int k, status;
    if (!all_finite(x, core->n) || (u_applied != NULL && !all_finite(u_applied, core->m))) {
        return DOBCBF_CORE_NON_FINITE;
    }
    if (core->uni_robust) {
        return uni_robust_certified(&core->uni, x, u_applied);
    }
    if (core->cfg.robust != NULL) {
        const RobustCertificate *cert = core->cfg.robust;
        if (robust_loop_deployed(&core->loop)) {
            double held[DOBCBF_MAX_INPUTS] = {0.0};
            held_command(core, u_applied, held);
            return certified_deployed(core, x, held);
        }
        return robust_value(cert, x) <= cert->rho && envelope(cert, x[2], x[5]) <= 0.0;
    }
    for (k = 0; k < core->cfg.n_barriers; k++) {
        if (!(barrier_h(&core->cfg.barriers[k], x) >= 0.0)) {
            return 0;
        }
    }
    /* The first step's rows after reset(x) (d_hat = 0, the first period's bound) must admit an
     * input in the box: the filter's own QP from the box's centre decides. */
    for (k = 0; k < core->m; k++) {
        centre[k] = 0.5 * (core->cfg.u_min[k] + core->cfg.u_max[k]);
    }
    memset(&fresh, 0, sizeof(fresh));
    status = filter_step(&core->cfg, &core->dyn, &fresh, x, NULL, core->obs_T, centre, &fo);
    return status == DOBCBF_STATUS_UNCHANGED || status == DOBCBF_STATUS_SOLVED;
}
