/* model_* functions shared by the filter FMUs: parameters -> FilterConfig, one filter step per
 * communication point, the observer committed by doStep. */
#include "filter_fmu.h"

#include <math.h>
#include <string.h>

#include "qp.h"

#define V(vr) (inst->state.v[(vr)])

void model_apply_defaults(ModelInstance *inst) {
    (void)inst; /* every configuration shares the table's defaults */
}

int model_on_set(ModelInstance *inst, int vr) {
    if (dobcbf_variables[vr].causality == C_INPUT) {
        inst->state.data.inputs_set = 1; /* a measurement arrived, even one equal to the last */
    }
    return STATUS_OK;
}

/* Parameters -> configuration, checking the combinations a single range cannot express. */
static int build_config(ModelInstance *inst, FilterConfig *cfg, Dyn *dyn) {
    static const int channels[] = DISTURBANCE_CHANNELS;
    int i, rc;
    double det;
    memset(cfg, 0, sizeof(*cfg));
    cfg->robust = NULL;
    filter_model_dynamics(inst, dyn);
    cfg->n = dyn->n;
    cfg->m = dyn->m;
    cfg->use_observer = (int)V(VR_CONFIG) != CONFIG_NOMINAL;
    cfg->obs.a = V(VR_A);
    cfg->obs.substeps = (int)V(VR_SUBSTEPS);
    for (i = 0; i < (int)(sizeof(channels) / sizeof(channels[0])); i++) {
        cfg->obs.mask[channels[i]] = 1.0;
    }
    for (i = 0; i < cfg->n; i++) {
        cfg->theta[i] = V(VR_THETA + i);
        cfg->gamma[i] = V(VR_GAMMA + i);
    }
    for (i = 0; i < cfg->m; i++) {
        cfg->u_min[i] = V(VR_UMIN + i);
        cfg->u_max[i] = V(VR_UMAX + i);
        if (cfg->u_min[i] > cfg->u_max[i]) {
            model_log(inst, STATUS_ERROR, LOG_ERROR, "u_min[%d] = %g must be <= u_max[%d] = %g",
                      i + 1, cfg->u_min[i], i + 1, cfg->u_max[i]);
            return STATUS_ERROR;
        }
    }
    cfg->P[0] = V(VR_P11);
    cfg->P[1] = cfg->P[2] = V(VR_P12);
    cfg->P[3] = V(VR_P22);
    det = cfg->P[0] * cfg->P[3] - cfg->P[1] * cfg->P[2];
    if (!(cfg->P[0] > 0.0) || !(det > 0.0)) {
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "P[1,1] = %g, P[1,2] = %g, P[2,2] = %g is not positive definite", cfg->P[0],
                  cfg->P[1], cfg->P[3]);
        return STATUS_ERROR;
    }
    rc = filter_model_barriers(inst, cfg);
    if (rc >= STATUS_ERROR) {
        return rc;
    }
    robust_loop_defaults(&inst->state.data.loop);
    if (filter_model_loop(inst, &inst->state.data.loop) >= STATUS_ERROR) {
        return STATUS_ERROR;
    }
    if ((int)V(VR_CONFIG) != CONFIG_ROBUST && robust_loop_deployed(&inst->state.data.loop)) {
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "latency = %g s / state_error: only the robust configuration (config = 3) "
                  "certifies the loop as deployed; set them to 0 or config = robust",
                  inst->state.data.loop.latency);
        return STATUS_ERROR;
    }
    if ((int)V(VR_CONFIG) == CONFIG_ROBUST) {
        ModelData *data = &inst->state.data;
        RobustParams params;
        memset(&params, 0, sizeof(params));
        if (!filter_model_robust(inst, &params)) {
            return rc; /* no robust certificate for this model: the paper configuration */
        }
        memcpy(params.u_min, cfg->u_min, sizeof(params.u_min));
        memcpy(params.u_max, cfg->u_max, sizeof(params.u_max));
        memcpy(params.P, cfg->P, sizeof(params.P));
        /* The certificate's tables cost ~1000 sines: rebuild only when a parameter changed. */
        if (!data->robust_ready || memcmp(&params, &data->robust_key, sizeof(params)) != 0) {
            const char *why = NULL;
            if (robust_setup(&data->robust, &params, &why) != 0) {
                data->robust_ready = 0;
                model_log(inst, STATUS_ERROR, LOG_ERROR, "robust configuration: %s", why);
                return STATUS_ERROR;
            }
            memcpy(&data->robust_key, &params, sizeof(params));
            data->robust_ready = 1;
        }
        cfg->robust = &data->robust;
        {
            const char *why = NULL;
            if (robust_loop_check(&data->robust, &data->loop, &why) != 0) {
                model_log(inst, STATUS_ERROR, LOG_ERROR, "robust configuration: %s", why);
                return STATUS_ERROR;
            }
        }
    }
    return rc;
}

#if defined(DOBCBF_UNICYCLE_ROBUST)
static double masked_norm(int n, const double *v, const double *mask);

/* The unicycle's robust configuration from the parameters (cheap: no tables to keep). */
static int unicycle_robust_build(ModelInstance *inst, UniRobust *uni) {
    UniRobustParams params;
    const char *why = NULL;
    filter_model_unicycle_robust(inst, &params);
    if (uni_robust_setup(uni, &params, &why) != 0) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "robust configuration: %s", why);
        return STATUS_ERROR;
    }
    return STATUS_OK;
}

/* RobustUnicycleFilter.step: the observer fed the command returned last (diagnostic only: the
 * certificate uses the slip class), then decide with that command pending. */
static int unicycle_robust_step(ModelInstance *inst, const FilterConfig *cfg, const Dyn *dyn,
                                const UniRobust *uni, const double *x, const double *u_rl,
                                FilterOutput *out) {
    ModelData *data = &inst->state.data;
    const int n = cfg->n;
    double d_hat[DOBCBF_MAX_STATES] = {0.0}, delta[DOBCBF_MAX_STATES] = {0.0};
    double u[DOBCBF_MAX_INPUTS], pending[2] = {0.0, 0.0}, slack = 0.0, bound = 0.0, h0, h1;
    int i, k, status;
    if (cfg->use_observer) {
        const double *vec;
        if (!data->pending.started || !data->has_u_prev) {
            obs_first(&data->pending, n, x);
        } else {
            obs_update(&data->pending, dyn, &cfg->obs, x, data->u_prev, data->interval);
        }
        memcpy(d_hat, data->pending.d_hat, (size_t)n * sizeof(double));
        vec = data->pending.steps == 0 ? cfg->theta : cfg->gamma;
        for (i = 0; i < n; i++) {
            delta[i] = vec[i] * cfg->obs.mask[i];
        }
        bound = masked_norm(n, delta, cfg->obs.mask);
    }
    if (data->has_u_prev) {
        pending[0] = data->u_prev[0];
        pending[1] = data->u_prev[1];
    }
    status = uni_robust_decide(uni, x, u_rl, pending, u, &slack);
    h0 = uni_robust_clearance(uni, x);
    h1 = uni_robust_value(uni, x);
    if (!isfinite(slack) || !isfinite(u[0]) || !isfinite(u[1]) || !isfinite(h0) ||
        !isfinite(h1) || !isfinite(bound)) {
        return DOBCBF_STATUS_ERROR;
    }
    for (i = 0; i < n; i++) {
        if (!isfinite(d_hat[i])) {
            return DOBCBF_STATUS_ERROR;
        }
    }
    memcpy(out->u_safe, u, (size_t)cfg->m * sizeof(double));
    memcpy(out->d_hat, d_hat, (size_t)n * sizeof(double));
    for (k = 0; k < DOBCBF_MAX_BARRIERS; k++) {
        out->h[k] = 0.0;
    }
    out->h[0] = h0;
    out->h[1] = h1;
    out->bound = bound;
    out->slack = slack;
    out->status = status;
    out->n_rows = 0;
    return status;
}
#endif

int model_initialize(ModelInstance *inst) {
    FilterConfig cfg;
    Dyn dyn;
    int rc = build_config(inst, &cfg, &dyn);
    if (rc >= STATUS_ERROR) {
        return rc;
    }
#if defined(DOBCBF_UNICYCLE_ROBUST)
    if ((int)V(VR_CONFIG) == CONFIG_ROBUST) {
        UniRobust uni;
        if (unicycle_robust_build(inst, &uni) >= STATUS_ERROR) {
            return STATUS_ERROR;
        }
    }
#endif
    /* Fresh observer; the robust certificate built above is kept. */
    memset(&inst->state.data.committed, 0, sizeof(inst->state.data.committed));
    memset(&inst->state.data.pending, 0, sizeof(inst->state.data.pending));
    inst->state.data.has_u_prev = 0;
    inst->state.data.interval = 0.0;
    inst->state.data.warned_interval = 0;
    inst->state.data.held = 0;
    inst->state.data.computed = 0;
    inst->state.data.inputs_set = 0;
    {
        /* The actuators hold hover until the first u_safe arrives (reset(x0) of the reference). */
        const double hover[2] = {0.5 * dyn.mass * dyn.gravity, 0.5 * dyn.mass * dyn.gravity};
        robust_loop_reset(&inst->state.data.loop_committed, hover);
        inst->state.data.loop_pending = inst->state.data.loop_committed;
    }
    return STATUS_OK;
}

static double masked_norm(int n, const double *v, const double *mask) {
    double s = 0.0;
    int i;
    for (i = 0; i < n; i++) {
        double w = v[i] * mask[i];
        s += w * w;
    }
    return sqrt(s);
}

/* The robust configuration's step (RobustQuadrotorFilter.step): the observer fed the command
 * that acted over the last period (lagged by the latency), then robust_step (class monitor,
 * ideal or deployed decision, recovery). The same operations as filter_step for the ideal loop. */
static int robust_fmu_step(ModelInstance *inst, const FilterConfig *cfg, const Dyn *dyn,
                           const double *x, const double *u_rl, FilterOutput *out,
                           RobustStepInfo *info) {
    ModelData *data = &inst->state.data;
    const RobustCertificate *cert = cfg->robust;
    const int n = cfg->n;
    const double *u_obs;
    double delta[DOBCBF_MAX_STATES] = {0.0}, d_hat[DOBCBF_MAX_STATES] = {0.0};
    double u[DOBCBF_MAX_INPUTS], slack = 0.0, bound = 0.0, h0, h1;
    int i, k, status;
    data->loop_pending = data->loop_committed;
    u_obs = robust_observed_input(cert, &data->loop, &data->loop_pending);
    if (cfg->use_observer) {
        const double *vec;
        if (!data->pending.started || u_obs == NULL) {
            obs_first(&data->pending, n, x);
        } else {
            obs_update(&data->pending, dyn, &cfg->obs, x, u_obs, data->interval);
        }
        memcpy(d_hat, data->pending.d_hat, (size_t)n * sizeof(double));
        vec = data->pending.steps == 0 ? cfg->theta : cfg->gamma;
        for (i = 0; i < n; i++) {
            delta[i] = vec[i] * cfg->obs.mask[i];
        }
        bound = masked_norm(n, delta, cfg->obs.mask);
    }
    h0 = barrier_h(&cfg->barriers[0], x);
    h1 = cert->rho - robust_value(cert, x);
    status = robust_step(cert, &data->loop, &data->loop_pending, x, u_rl,
                         cfg->use_observer ? d_hat : NULL, delta, u_obs, cfg->obs.a,
                         data->interval, u, &slack, info);
    if (slack == HUGE_VAL) {
        slack = DOBCBF_SLACK_OUTSIDE_ENVELOPE; /* as filter_step: a finite sentinel */
    }
    if (!isfinite(slack) || !isfinite(u[0]) || !isfinite(u[1]) || !isfinite(h0) ||
        !isfinite(h1) || !isfinite(bound)) {
        return DOBCBF_STATUS_ERROR;
    }
    for (i = 0; i < n; i++) {
        if (!isfinite(d_hat[i])) {
            return DOBCBF_STATUS_ERROR;
        }
    }
    memcpy(out->u_safe, u, (size_t)cfg->m * sizeof(double));
    memcpy(out->d_hat, d_hat, (size_t)n * sizeof(double));
    for (k = 0; k < DOBCBF_MAX_BARRIERS; k++) {
        out->h[k] = 0.0;
    }
    out->h[0] = h0;
    out->h[1] = h1;
    out->bound = bound;
    out->slack = slack;
    out->status = status;
    out->n_rows = 0;
    return status;
}

int model_compute_outputs(ModelInstance *inst) {
    FilterConfig cfg;
    Dyn dyn;
    FilterOutput out;
    ModelData *data = &inst->state.data;
    double x[DOBCBF_MAX_STATES], u_rl[DOBCBF_MAX_INPUTS];
    int i, rc, status;

    rc = build_config(inst, &cfg, &dyn);
    if (rc >= STATUS_ERROR) {
        return rc;
    }
    for (i = 0; i < cfg.n; i++) {
        x[i] = V(VR_X + i);
    }
    for (i = 0; i < cfg.m; i++) {
        u_rl[i] = V(VR_URL + i);
    }
    if (data->has_u_prev && !data->computed && !data->inputs_set) {
        /* A master that exchanges the previous step's outputs (Jacobi) reads u_safe after doStep
         * before it sets the new measurement: the outputs hold the decision made for it. */
        data->held = 1;
        return STATUS_OK;
    }
    data->held = 0;
    data->computed = 1;
    memcpy(data->pending_x, x, (size_t)cfg.n * sizeof(double));
    memcpy(data->pending_u_rl, u_rl, (size_t)cfg.m * sizeof(double));
    data->pending = data->committed;
    if (cfg.robust != NULL) {
        RobustStepInfo info;
        status = robust_fmu_step(inst, &cfg, &dyn, x, u_rl, &out, &info);
        if (status != DOBCBF_STATUS_ERROR) {
            filter_model_monitor_outputs(inst, &info);
        }
    } else {
#if defined(DOBCBF_UNICYCLE_ROBUST)
        if ((int)V(VR_CONFIG) == CONFIG_ROBUST) {
            UniRobust uni;
            if (unicycle_robust_build(inst, &uni) >= STATUS_ERROR) {
                return STATUS_ERROR;
            }
            status = unicycle_robust_step(inst, &cfg, &dyn, &uni, x, u_rl, &out);
        } else
#endif
        status = filter_step(&cfg, &dyn, &data->pending, x,
                             data->has_u_prev ? data->u_prev : NULL, data->interval, u_rl, &out);
    }
    if (status == DOBCBF_STATUS_ERROR) {
        V(VR_STATUS) = DOBCBF_STATUS_ERROR;
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "t = %g: the barrier rows are not finite (state too large?); outputs keep their "
                  "previous values",
                  inst->state.time);
        return STATUS_ERROR;
    }
    for (i = 0; i < cfg.m; i++) {
        V(VR_USAFE + i) = out.u_safe[i];
    }
    for (i = 0; i < cfg.n; i++) {
        V(VR_DHAT + i) = out.d_hat[i];
    }
    for (i = 0; i < N_BARRIER_OUTPUTS; i++) {
        V(VR_H + i) = out.h[i];
    }
    V(VR_INTERVENED) = status != DOBCBF_STATUS_UNCHANGED;
    V(VR_SLACK) = out.slack;
    V(VR_STATUS) = status;
    V(VR_BOUND) = out.bound;
    if (out.slack >= DOBCBF_SLACK_OUTSIDE_ENVELOPE) {
        model_log(inst, STATUS_OK, LOG_FILTER,
                  "t = %g: attitude outside the robust envelope for every input (slack = 1e300)",
                  inst->state.time);
    } else if (status == DOBCBF_STATUS_INFEASIBLE_RELAXED ||
               status == DOBCBF_STATUS_SOLVER_FAILED) {
        model_log(inst, STATUS_OK, LOG_FILTER,
                  "t = %g: QP infeasible under the input limits, rows relaxed by %g (status %d)",
                  inst->state.time, out.slack, status);
    } else if (status == ROBUST_STATUS_OUT_OF_CLASS) {
        model_log(inst, STATUS_OK, LOG_FILTER,
                  "t = %g: disturbance out of its class: recovery, u_rl (%g, %g) -> (%g, %g)",
                  inst->state.time, u_rl[0], u_rl[1], out.u_safe[0], out.u_safe[1]);
    } else if (status == DOBCBF_STATUS_SOLVED) {
        model_log(inst, STATUS_OK, LOG_FILTER, "t = %g: intervened, u_rl (%g, %g) -> (%g, %g)",
                  inst->state.time, u_rl[0], u_rl[1], out.u_safe[0], out.u_safe[1]);
    }
    return STATUS_OK;
}

int model_do_step(ModelInstance *inst, double h) {
    ModelData *data = &inst->state.data;
    int i, rc = STATUS_OK;
    const double T = V(VR_T);
    /* The observer's law assumes one measurement per sampling time T; it integrates over the
     * actual step, which is exact only for h = T (the Python reference's set-up). */
    if (fabs(h - T) > 1e-9 * T && !data->warned_interval) {
        model_log(inst, STATUS_WARNING, LOG_WARNING,
                  "communication step %g differs from dob.T = %g: the observer integrates over the "
                  "actual step",
                  h, T);
        data->warned_interval = 1;
        rc = STATUS_WARNING;
    }
    if (data->held) {
        /* No new measurement this step: u_safe keeps acting, the observer's next update spans
         * this step too. */
        data->interval += h;
        return rc;
    }
    data->committed = data->pending;
    data->loop_committed = data->loop_pending;
    memcpy(data->decided_x, data->pending_x, sizeof(data->decided_x));
    memcpy(data->decided_u_rl, data->pending_u_rl, sizeof(data->decided_u_rl));
    data->computed = 0;
    data->inputs_set = 0;
    for (i = 0; i < VR_DHAT - VR_USAFE; i++) {
        data->u_prev[i] = V(VR_USAFE + i);
    }
    data->has_u_prev = 1;
    data->interval = h;
    return rc;
}
