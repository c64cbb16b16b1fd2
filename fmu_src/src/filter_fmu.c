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
    (void)inst;
    (void)vr;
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
    }
    return rc;
}

int model_initialize(ModelInstance *inst) {
    FilterConfig cfg;
    Dyn dyn;
    int rc = build_config(inst, &cfg, &dyn);
    if (rc >= STATUS_ERROR) {
        return rc;
    }
    /* Fresh observer; the robust certificate built above is kept. */
    memset(&inst->state.data.committed, 0, sizeof(inst->state.data.committed));
    memset(&inst->state.data.pending, 0, sizeof(inst->state.data.pending));
    inst->state.data.has_u_prev = 0;
    inst->state.data.interval = 0.0;
    inst->state.data.warned_interval = 0;
    return STATUS_OK;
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
    data->pending = data->committed;
    status = filter_step(&cfg, &dyn, &data->pending, x, data->has_u_prev ? data->u_prev : NULL,
                         data->interval, u_rl, &out);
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
    data->committed = data->pending;
    for (i = 0; i < VR_DHAT - VR_USAFE; i++) {
        data->u_prev[i] = V(VR_USAFE + i);
    }
    data->has_u_prev = 1;
    data->interval = h;
    return rc;
}
