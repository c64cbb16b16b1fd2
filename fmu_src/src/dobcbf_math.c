/* Models, observer, barrier rows and one filter step: a port of the Python reference's math. */
#include "dobcbf_math.h"

#include <math.h>
#include <string.h>

#include "qp.h"
#include "robust.h"

void dyn_unicycle(Dyn *dyn) {
    memset(dyn, 0, sizeof(*dyn));
    dyn->kind = DYN_UNICYCLE;
    dyn->n = 3;
    dyn->m = 2;
}

void dyn_quadrotor(Dyn *dyn, double mass, double inertia, double arm_length, double gravity) {
    memset(dyn, 0, sizeof(*dyn));
    dyn->kind = DYN_QUADROTOR;
    dyn->n = 6;
    dyn->m = 2;
    dyn->mass = mass;
    dyn->inertia = inertia;
    dyn->arm = arm_length / sqrt(2.0);
    dyn->gravity = gravity;
}

void dyn_f(const Dyn *dyn, const double *x, double *f) {
    if (dyn->kind == DYN_UNICYCLE) {
        f[0] = f[1] = f[2] = 0.0;
        return;
    }
    f[0] = x[3];
    f[1] = x[4];
    f[2] = x[5];
    f[3] = 0.0;
    f[4] = 0.0 - dyn->gravity;
    f[5] = 0.0;
}

void dyn_g(const Dyn *dyn, const double *x, double *g) {
    if (dyn->kind == DYN_UNICYCLE) {
        g[0] = cos(x[2]);
        g[1] = 0.0;
        g[2] = sin(x[2]);
        g[3] = 0.0;
        g[4] = 0.0;
        g[5] = 1.0;
        return;
    }
    {
        double s = -sin(x[2]) / dyn->mass;
        double c = cos(x[2]) / dyn->mass;
        double k = dyn->arm / dyn->inertia;
        int i;
        for (i = 0; i < 6; i++) {
            g[2 * i] = g[2 * i + 1] = 0.0;
        }
        g[6] = s;
        g[7] = s;
        g[8] = c;
        g[9] = c;
        g[10] = 0.0 - k;
        g[11] = 0.0 + k;
    }
}

void dyn_true_disturbance(const Dyn *dyn, const double *x, const double *u, double *d) {
    if (dyn->kind == DYN_UNICYCLE) {
        double d_m = -dyn->slip * cos(x[2]);
        d[0] = d_m * cos(x[2]);
        d[1] = d_m * sin(x[2]);
        d[2] = 0.0;
        return;
    }
    {
        double loss1 = -dyn->thrust_loss * u[0];
        double loss2 = -dyn->thrust_loss * u[1];
        double total = (loss1 + loss2) / dyn->mass;
        d[0] = d[1] = d[2] = 0.0;
        d[3] = -sin(x[2]) * total - dyn->drag * x[3] * fabs(x[3]) + dyn->wind[0];
        d[4] = cos(x[2]) * total - dyn->drag * x[4] * fabs(x[4]) + dyn->wind[1];
        d[5] = (loss2 - loss1) * dyn->arm / dyn->inertia;
    }
}

/* f(x) + g(x) u without the disturbance. */
static void nominal_rate(const Dyn *dyn, const double *x, const double *u, double *xdot) {
    double g[DOBCBF_MAX_STATES * DOBCBF_MAX_INPUTS];
    int i, j;
    dyn_f(dyn, x, xdot);
    dyn_g(dyn, x, g);
    for (i = 0; i < dyn->n; i++) {
        double gu = 0.0;
        for (j = 0; j < dyn->m; j++) {
            gu += g[i * dyn->m + j] * u[j];
        }
        xdot[i] += gu;
    }
}

void dyn_rate(const Dyn *dyn, const double *x, const double *u, double *xdot) {
    nominal_rate(dyn, x, u, xdot);
    if (dyn->disturbance) {
        double d[DOBCBF_MAX_STATES];
        int i;
        dyn_true_disturbance(dyn, x, u, d);
        for (i = 0; i < dyn->n; i++) {
            xdot[i] += d[i];
        }
    }
}

void dyn_simulate_step(const Dyn *dyn, double *x, const double *u, double dt, int substeps) {
    double k1[DOBCBF_MAX_STATES], k2[DOBCBF_MAX_STATES], k3[DOBCBF_MAX_STATES];
    double k4[DOBCBF_MAX_STATES], tmp[DOBCBF_MAX_STATES];
    double h = dt / substeps;
    int s, i, n = dyn->n;
    for (s = 0; s < substeps; s++) {
        dyn_rate(dyn, x, u, k1);
        for (i = 0; i < n; i++) {
            tmp[i] = x[i] + 0.5 * h * k1[i];
        }
        dyn_rate(dyn, tmp, u, k2);
        for (i = 0; i < n; i++) {
            tmp[i] = x[i] + 0.5 * h * k2[i];
        }
        dyn_rate(dyn, tmp, u, k3);
        for (i = 0; i < n; i++) {
            tmp[i] = x[i] + h * k3[i];
        }
        dyn_rate(dyn, tmp, u, k4);
        for (i = 0; i < n; i++) {
            x[i] = x[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
}

void obs_first(ObsState *obs, int n, const double *x) {
    memset(obs, 0, sizeof(*obs));
    memcpy(obs->x_hat, x, (size_t)n * sizeof(double));
    memcpy(obs->x_prev, x, (size_t)n * sizeof(double));
    obs->started = 1;
}

void obs_update(ObsState *obs, const Dyn *dyn, const ObsParams *p, const double *x,
                const double *u, double interval) {
    /* Predictor xhat_dot = f(x) + g(x) u + d_hat - a (xhat - x) with x linearly interpolated
     * between the two measurements; each sub-step integrated exactly (see observer.py). */
    const int n = dyn->n, S = p->substeps;
    const double a = p->a;
    const double h = interval / S, ah = a * h;
    const double decay = exp(-ah);
    const double c0 = -expm1(-ah) / a;
    const double c1 = c0 - (1.0 - exp(-ah) * (1.0 + ah)) / (a * a * h);
    const double w_left = c0 - c1, w_right = c1;
    const double gain = a / expm1(a * interval);
    const double node_step = 1.0 / S;
    double xs[DOBCBF_MAX_STATES], f_left[DOBCBF_MAX_STATES], f_right[DOBCBF_MAX_STATES];
    int k, i;

    for (k = 0; k <= S; k++) {
        double node = (k == S) ? 1.0 : k * node_step;
        for (i = 0; i < n; i++) {
            xs[i] = obs->x_prev[i] + node * (x[i] - obs->x_prev[i]);
        }
        nominal_rate(dyn, xs, u, f_right);
        for (i = 0; i < n; i++) {
            f_right[i] = f_right[i] + obs->d_hat[i] + a * xs[i];
        }
        if (k > 0) {
            for (i = 0; i < n; i++) {
                obs->x_hat[i] = decay * obs->x_hat[i] + w_left * f_left[i] + w_right * f_right[i];
            }
        }
        memcpy(f_left, f_right, sizeof(f_left));
    }
    for (i = 0; i < n; i++) {
        obs->d_hat[i] = -gain * (obs->x_hat[i] - x[i]) * p->mask[i];
        obs->x_prev[i] = x[i];
    }
    obs->steps++;
}

double barrier_h(const Barrier *bar, const double *x) {
    if (bar->kind == BARRIER_KEEP_IN_DISC) {
        double ex = x[0] - bar->center[0], ez = x[1] - bar->center[1];
        return 0.5 * (bar->radius * bar->radius - (ex * ex + ez * ez));
    } else {
        double ex = x[0] + bar->look_ahead * cos(x[2]) - bar->center[0];
        double ey = x[1] + bar->look_ahead * sin(x[2]) - bar->center[1];
        return 0.5 * ((ex * ex + ey * ey) - bar->radius * bar->radius);
    }
}

void barrier_top(const Barrier *bar, int n, const double *x, double *phi, double *grad) {
    int i;
    for (i = 0; i < n; i++) {
        grad[i] = 0.0;
    }
    if (bar->kind == BARRIER_KEEP_IN_DISC) {
        /* Position (x0, x1), velocity (x3, x4): phi_1 = -(e . v) + beta_1(h). */
        double ex = x[0] - bar->center[0], ez = x[1] - bar->center[1];
        double vx = x[3], vz = x[4];
        double h = 0.5 * (bar->radius * bar->radius - (ex * ex + ez * ez));
        grad[0] = -vx - bar->gain1 * ex;
        grad[1] = -vz - bar->gain1 * ez;
        grad[3] = -ex;
        grad[4] = -ez;
        *phi = -(ex * vx + ez * vz) + bar->gain1 * h;
    } else {
        double th = x[2];
        double ex = x[0] + bar->look_ahead * cos(th) - bar->center[0];
        double ey = x[1] + bar->look_ahead * sin(th) - bar->center[1];
        grad[0] = ex;
        grad[1] = ey;
        grad[2] = bar->look_ahead * (ey * cos(th) - ex * sin(th));
        *phi = 0.5 * ((ex * ex + ey * ey) - bar->radius * bar->radius);
    }
}

/* beta_m(phi) = gain sign(phi) |phi|^power (dobcbf.barriers.ClassK); exactly gain * phi for
 * power 1, as in the reference. */
static double class_k_last(const Barrier *bar, double phi) {
    double sign;
    if (bar->power_last == 1.0) {
        return bar->gain_last * phi;
    }
    sign = phi > 0.0 ? 1.0 : (phi < 0.0 ? -1.0 : 0.0);
    return bar->gain_last * sign * pow(fabs(phi), bar->power_last);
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

int filter_step(const FilterConfig *cfg, const Dyn *dyn, ObsState *obs, const double *x,
                const double *u_prev, double interval, const double *u_rl, FilterOutput *out) {
    const int n = cfg->n, m = cfg->m;
    double d_hat[DOBCBF_MAX_STATES] = {0.0};
    double delta[DOBCBF_MAX_STATES] = {0.0};
    double fx[DOBCBF_MAX_STATES], gx[DOBCBF_MAX_STATES * DOBCBF_MAX_INPUTS];
    double A[DOBCBF_MAX_BARRIERS * DOBCBF_MAX_INPUTS], b[DOBCBF_MAX_BARRIERS];
    double u[DOBCBF_MAX_INPUTS], slack = 0.0, bound = 0.0;
    int i, j, k, status;

    if (cfg->use_observer) {
        const double *vec;
        if (!obs->started || u_prev == NULL) {
            obs_first(obs, n, x);
        } else {
            obs_update(obs, dyn, &cfg->obs, x, u_prev, interval);
        }
        memcpy(d_hat, obs->d_hat, (size_t)n * sizeof(double));
        /* Bound in force: theta before the first full period (steps == 0), gamma after. */
        vec = obs->steps == 0 ? cfg->theta : cfg->gamma;
        for (i = 0; i < n; i++) {
            delta[i] = vec[i] * cfg->obs.mask[i];
        }
        bound = masked_norm(n, delta, cfg->obs.mask);
    }
    if (cfg->robust != NULL) {
        /* Robust configuration: the braking certificate decides; h = [keep-in disc, rho - W]. */
        const RobustCertificate *cert = cfg->robust;
        const double h0 = barrier_h(&cfg->barriers[0], x);
        const double h1 = cert->rho - robust_value(cert, x);
        status = robust_filter(cert, x, u_rl, u, &slack);
        if (slack == HUGE_VAL) {
            /* Every input's worst successor leaves the attitude envelope: the reference reports
             * slack = inf; hand out a finite sentinel instead (documented). */
            slack = DOBCBF_SLACK_OUTSIDE_ENVELOPE;
        }
        if (!isfinite(slack) || !isfinite(u[0]) || !isfinite(u[1]) || !isfinite(h0) ||
            !isfinite(h1)) {
            return DOBCBF_STATUS_ERROR; /* state near overflow */
        }
        for (i = 0; i < n; i++) {
            if (!isfinite(d_hat[i])) {
                return DOBCBF_STATUS_ERROR;
            }
        }
        memcpy(out->u_safe, u, (size_t)m * sizeof(double));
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
    dyn_f(dyn, x, fx);
    dyn_g(dyn, x, gx);
    for (k = 0; k < cfg->n_barriers; k++) {
        const Barrier *bar = &cfg->barriers[k];
        double phi, grad[DOBCBF_MAX_STATES], tightening = 0.0, drift = 0.0;
        barrier_top(bar, n, x, &phi, grad);
        for (i = 0; i < n; i++) {
            tightening += fabs(grad[i]) * delta[i];
            drift += grad[i] * (fx[i] + d_hat[i]);
        }
        for (j = 0; j < m; j++) {
            double a = 0.0;
            for (i = 0; i < n; i++) {
                a += grad[i] * gx[i * m + j];
            }
            A[k * m + j] = a;
        }
        b[k] = drift - tightening + class_k_last(bar, phi);
    }
    status = dobcbf_safety_qp(m, cfg->P, u_rl, cfg->n_barriers, A, b, cfg->u_min, cfg->u_max, u,
                              &slack);
    if (status == DOBCBF_STATUS_ERROR) {
        return status;
    }
    /* Never hand out a non-finite number: with states near overflow, report an error. */
    for (k = 0; k < cfg->n_barriers; k++) {
        if (!isfinite(barrier_h(&cfg->barriers[k], x))) {
            return DOBCBF_STATUS_ERROR;
        }
    }
    for (i = 0; i < n; i++) {
        if (!isfinite(d_hat[i])) {
            return DOBCBF_STATUS_ERROR;
        }
    }
    for (j = 0; j < m; j++) {
        if (!isfinite(u[j])) {
            return DOBCBF_STATUS_ERROR;
        }
    }
    if (!isfinite(slack) || !isfinite(bound)) {
        return DOBCBF_STATUS_ERROR;
    }
    memcpy(out->u_safe, u, (size_t)m * sizeof(double));
    memcpy(out->d_hat, d_hat, (size_t)n * sizeof(double));
    for (k = 0; k < DOBCBF_MAX_BARRIERS; k++) {
        out->h[k] = k < cfg->n_barriers ? barrier_h(&cfg->barriers[k], x) : 0.0;
    }
    out->bound = bound;
    out->slack = slack;
    out->status = status;
    out->n_rows = cfg->n_barriers;
    memcpy(out->A, A, (size_t)(cfg->n_barriers * m) * sizeof(double));
    memcpy(out->b, b, (size_t)cfg->n_barriers * sizeof(double));
    return status;
}
