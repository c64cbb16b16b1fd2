/* Port of the dobcbf/robust/ package (BrakingCertificate, candidate_inputs, filter_inputs) for
 * one state, and of RobustQuadrotorFilter's deployed loop (boxes, look-ahead, class monitor,
 * recovery). */
#include "robust.h"

#include <math.h>
#include <string.h>

#include "loop_bounds.h"
#include "qp.h"

#define PI 3.14159265358979323846
#define TWO_PI (2.0 * PI)

static double sign_of(double v) {
    return v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : 0.0);
}

static double max2(double a, double b) {
    return a >= b ? a : b;
}

static double min2(double a, double b) {
    return a <= b ? a : b;
}

static double clip(double v, double lo, double hi) {
    return min2(max2(v, lo), hi);
}

/* numpy's remainder: the result has the sign of the divisor. */
static double remainder_py(double a, double b) {
    double r = fmod(a, b);
    if (r != 0.0 && ((b < 0.0) != (r < 0.0))) {
        r += b;
    }
    return r;
}

static int compare_rows(const double *a, const double *b) {
    if (a[0] != b[0]) {
        return a[0] < b[0] ? -1 : 1;
    }
    if (a[1] != b[1]) {
        return a[1] < b[1] ? -1 : 1;
    }
    return 0;
}

/* Insert c into the first *n candidates, kept sorted (compare_rows) and unique. */
static void insert_candidate(RobustCertificate *cert, int *n, const double c[2]) {
    int k;
    for (k = 0; k < *n && compare_rows(cert->candidate[k], c) < 0; k++) {
    }
    if (k < *n && compare_rows(cert->candidate[k], c) == 0) {
        return;
    }
    memmove(cert->candidate[k + 1], cert->candidate[k],
            (size_t)(*n - k) * sizeof(cert->candidate[0]));
    cert->candidate[k][0] = c[0];
    cert->candidate[k][1] = c[1];
    (*n)++;
}

/* Tilt samples of the rotation-phase bound and the fallback candidates (as dobcbf/robust/). */
#define TILT_SAMPLES 121
static const double candidate_fracs[] = {-1.0, -0.5, 0.0, 0.5, 1.0};
#define N_FRACS ((int)(sizeof(candidate_fracs) / sizeof(candidate_fracs[0])))
#define N_THRUSTS 9
/* Local refinement when no fixed candidate is certified: a 7 x 7 grid of this half-width
 * (times u_max[1]), halved each round. */
#define REFINE_GRID 7
#define REFINE_SPAN 0.25
/* RATE_BAND_FACTOR and ENVELOPE_MOMENT_FACTOR of dobcbf/robust/certificate.py. */
#define RATE_BAND_FACTOR 1.5
#define ENVELOPE_MOMENT_FACTOR 1.02
/* ENVELOPE_MARGIN of dobcbf/robust/certificate.py: a certified successor keeps the envelope by
 * this much (rad). */
#define ENVELOPE_MARGIN 1e-9

static double wrap(double a) {
    return remainder_py(a + PI, TWO_PI) - PI;
}

static double tilt_sample(const RobustParams *p, int k) {
    const double step = (2.0 * p->tilt_max) / (TILT_SAMPLES - 1);
    return k == TILT_SAMPLES - 1 ? p->tilt_max : k * step + -p->tilt_max;
}

int robust_setup(RobustCertificate *cert, const RobustParams *p, const char **why) {
    const double lam = p->thrust_loss_max, tm = p->tilt_max;
    const int N = p->facets;
    double m_rot, thrusts[N_THRUSTS], umax;
    int i, j, k, n;

    memset(cert, 0, sizeof(*cert));
    cert->p = *p;
    if (N < 6 || N > ROBUST_MAX_FACETS) {
        *why = "robust.facets must be in [6, 64]";
        return -1;
    }
    if (p->loss_intervals < 1 || p->loss_intervals > ROBUST_MAX_LOSS_INTERVALS) {
        *why = "robust.loss_intervals must be in [1, 8]";
        return -1;
    }
    cert->rho = p->safe_radius * cos(PI / N);
    for (i = 0; i < N; i++) {
        double phi = TWO_PI * i / N;
        cert->normal[i][0] = cos(phi);
        cert->normal[i][1] = sin(phi);
        cert->wind_n[i] =
            fabs(cert->normal[i][0]) * p->wind_max[0] + fabs(cert->normal[i][1]) * p->wind_max[1];
    }
    /* Rotation phase: one rotor at t_rot gives at least rot_thrust_factor * alpha_rot. */
    m_rot = p->alpha_rot / ((1.0 - lam) * p->k_rot);
    cert->m_rot = m_rot;
    cert->m_env = ENVELOPE_MOMENT_FACTOR * m_rot;
    cert->t_rot = p->rot_thrust_factor * m_rot;
    /* The rotation plan rides a curve rate_band below the envelope's braking curve. */
    cert->rate_band = RATE_BAND_FACTOR * lam * p->alpha_rot * p->dt / (1.0 - lam);
    if (cert->t_rot > min2(p->u_max[0], p->u_max[1])) {
        *why = "robust.alpha_rot needs more thrust on one rotor than u_max allows";
        return -2;
    }
    for (i = 0; i < N; i++) {
        const double phi = TWO_PI * i / N;
        double push = -HUGE_VAL, need, best, a0, lo, hi, width;
        int inside = 0;
        for (k = 0; k < TILT_SAMPLES; k++) {
            double sn = sin(phi - tilt_sample(p, k));
            push = max2(push, sn > 0 ? sn : (1.0 - lam) * sn);
        }
        push = push * cert->t_rot / p->mass;
        cert->accel_rot[i] = push + cert->wind_n[i] - p->gravity * sin(phi);
        /* Braking arc: theta - phi in [-asin(sigma), pi + asin(sigma)] brakes at a_brake. No
         * zero-thrust arc: braking at the envelope's corner needs moment, hence thrust. */
        need = p->gravity * sin(phi) - cert->wind_n[i] - p->a_brake;
        best = -HUGE_VAL;
        for (k = 0; k <= ROBUST_BRAKE_THRUSTS + 1; k++) {
            double thrust = k == 0 ? cert->m_env : (k == 1 ? cert->t_rot : p->brake_thrusts[k - 2]);
            double f = thrust / p->mass;
            best = max2(best, need >= 0 ? need / f : need / ((1 - lam) * f));
        }
        if (best <= -1.0) {
            *why = "no braking attitude for some facet: raise robust.brake_thrust";
            return -3;
        }
        cert->edge[i] = 0.0;
        cert->side[i] = 0.0;
        if (best >= 1.0) {
            continue; /* any attitude brakes */
        }
        a0 = asin(best);
        lo = wrap(phi - a0);
        width = PI + 2 * a0;
        for (k = 0; k < TILT_SAMPLES; k++) {
            inside += remainder_py(wrap(tilt_sample(p, k) - lo), TWO_PI) <= width;
        }
        if (inside == TILT_SAMPLES) {
            continue;
        }
        if (inside == 0) {
            *why = "a facet cannot brake inside the tilt envelope: raise robust.tilt_max or "
                   "robust.brake_thrust";
            return -4;
        }
        hi = wrap(lo + width);
        if (fabs(lo) <= tm && fabs(hi) <= tm) {
            *why = "a braking arc lies inside the tilt envelope: raise robust.brake_thrust";
            return -5;
        }
        if (fabs(lo) <= tm + 1e-12) {
            cert->edge[i] = lo;
            cert->side[i] = 1.0;
        } else {
            cert->edge[i] = hi;
            cert->side[i] = -1.0;
        }
        cert->env[i] = tm - cert->side[i] * cert->edge[i];
        cert->u0[i] = sqrt(2 * p->alpha_rot * cert->env[i]);
        if (cert->u0[i] <= 2 * cert->rate_band) {
            *why = "a braking arc is too close to the tilt envelope's edge for the rate band: lower "
                   "robust.thrust_loss_max or raise robust.tilt_max";
            return -6;
        }
        cert->lg0[i] = log(cert->u0[i] - cert->rate_band);
    }
    /* Fallback candidates: thrust levels times moment fractions, clipped, sorted, unique. */
    umax = p->u_max[0];
    thrusts[0] = 0.0;
    thrusts[1] = 0.5 * cert->t_rot;
    thrusts[2] = cert->t_rot;
    thrusts[3] = 1.5 * cert->t_rot;
    thrusts[4] = 0.3;
    thrusts[5] = 0.6;
    thrusts[6] = 1.0;
    thrusts[7] = 2.0;
    thrusts[8] = 2 * umax;
    n = 0;
    for (i = 0; i < N_THRUSTS; i++) {
        double t = thrusts[i], lim = min2(t, 2 * umax - t);
        for (j = 0; j < N_FRACS; j++) {
            double mom = candidate_fracs[j] * lim;
            double c[2];
            c[0] = clip(0.5 * (t - mom), p->u_min[0], p->u_max[0]);
            c[1] = clip(0.5 * (t + mom), p->u_min[1], p->u_max[1]);
            insert_candidate(cert, &n, c);
        }
    }
    /* One rotor at m_env, just enough to follow the envelope's braking curve. */
    for (i = 0; i < 4; i++) {
        const double m_env = cert->m_env * (i < 2 ? 1.0 : 1.15);
        double c[2];
        c[0] = clip(i % 2 == 0 ? 0.0 : m_env, p->u_min[0], p->u_max[0]);
        c[1] = clip(i % 2 == 0 ? m_env : 0.0, p->u_min[1], p->u_max[1]);
        insert_candidate(cert, &n, c);
    }
    cert->n_candidates = n;
    *why = NULL;
    return 0;
}

/* Time along the plan curve from envelope rate u to facet i's arc edge (_ride_time). */
static double ride_time(const RobustCertificate *cert, int i, double u) {
    const double beta = cert->rate_band;
    return ((u - cert->u0[i]) + beta * (log(max2(u - beta, 1e-300)) - cert->lg0[i])) /
           cert->p.alpha_rot;
}

/* Time until the attitude is aligned with facet i's braking arc (rotation_time): 0 if aligned
 * (inside, and the stopping point of full deceleration too), else the time at which the rotation
 * plan reaches the arc's edge: accelerate at alpha_rot until the rate meets the plan curve (the
 * envelope's braking curve u(psi) minus rate_band), then ride that curve; a state above the plan
 * curve rides it from where it is. */
static double rotation_time(const RobustCertificate *cert, int i, double theta, double omega,
                            double e_theta, double e_omega) {
    const double a = cert->p.alpha_rot, sd = cert->side[i], L = cert->env[i];
    const double beta = cert->rate_band;
    double psi, w, e0, u, u_s, t;
    if (sd == 0.0) {
        return 0.0;
    }
    /* e_theta, e_omega: half-widths of an attitude box; its worst corner lowers both. */
    psi = sd * (theta - cert->edge[i]) - e_theta;
    w = sd * omega - e_omega;
    if (psi >= 0 && psi + w * fabs(w) / (2 * a) >= 0) {
        return 0.0;
    }
    e0 = max2(w * w - 2 * a * psi, 0.0);
    u = sqrt(2 * a * max2(L - psi, 0.0));
    if (psi <= 0 && w > u - beta) {
        t = ride_time(cert, i, u);
    } else {
        /* The acceleration parabola meets the plan curve at envelope rate u_s. */
        u_s = 0.5 * (beta + sqrt(max2(2 * (e0 + 2 * a * L) - beta * beta, 0.0)));
        if (L - u_s * u_s / (2 * a) >= 0) {
            t = (sqrt(e0) - w) / a;
        } else {
            t = (u_s - beta - w) / a + ride_time(cert, i, u_s);
        }
    }
    if (psi >= 0) {
        /* In the arc, rotating out of it: only the excursion outside the arc counts. */
        t = t + (w + sqrt(e0)) / a;
    }
    return t;
}

/* Travel along the normal after rotating for s at acc, plus braking from there (_travel). */
static double travel(const RobustParams *prm, double vn, double acc, double s) {
    const double sp = max2(vn + acc * s, 0.0);
    return vn * s + 0.5 * acc * s * s + prm->tau * sp + sp * sp / (2 * prm->a_brake);
}

/* W_i for facet i from its ingredients (_facet_bound): offset y = n.p, normal speed vn, rotation
 * time t and the inward speeds ix, iz that set the drag bound; non-decreasing in each. */
static double facet_bound(const RobustCertificate *cert, int i, double y, double vn, double t,
                          double ix, double iz) {
    const RobustParams *prm = &cert->p;
    const double *n = cert->normal[i];
    const double mg = prm->drag_speed_margin;
    double acc, d;
    ix = ix + mg;
    iz = iz + mg;
    acc = cert->accel_rot[i] + prm->drag_max * (fabs(n[0]) * ix * ix + fabs(n[1]) * iz * iz);
    d = max2(0.0, travel(prm, vn, acc, t));
    if (acc < 0.0 && t > 0.0) {
        /* Pulled back while rotating: the travel peaks where the speed is q* (_peak_time). */
        double s = 0.0;
        if (acc > -prm->a_brake) {
            s = min2(max2((vn + acc * prm->tau / (1.0 + acc / prm->a_brake)) / -acc, 0.0), t);
        }
        d = max2(d, travel(prm, vn, acc, s));
    }
    return y + d;
}

static double offset(const RobustCertificate *cert, int i, double px, double pz) {
    const double *n = cert->normal[i];
    return (px - cert->p.center[0]) * n[0] + (pz - cert->p.center[1]) * n[1];
}

double robust_value(const RobustCertificate *cert, const double *x) {
    double w = -HUGE_VAL;
    int i;
    for (i = 0; i < cert->p.facets; i++) {
        const double *n = cert->normal[i];
        const double ix = max2(0.0, -sign_of(n[0]) * x[3]);
        const double iz = max2(0.0, -sign_of(n[1]) * x[4]);
        w = max2(w, facet_bound(cert, i, offset(cert, i, x[0], x[1]), x[3] * n[0] + x[4] * n[1],
                                rotation_time(cert, i, x[2], x[5], 0.0, 0.0), ix, iz));
    }
    return w;
}

static double envelope(const RobustCertificate *cert, double theta, double omega) {
    const double stop = theta + omega * fabs(omega) / (2 * cert->p.alpha_rot);
    return max2(fabs(theta), fabs(stop)) - cert->p.tilt_max;
}

/* What every input of one decision shares: sin and cos of the measured attitude, and the facet
 * whose bound last went over the limit, tried first (scalar_successor_value's _first). */
typedef struct {
    double s0, c0;
    int first;
} Probe;

static void probe_init(Probe *pr, const double *x) {
    pr->s0 = sin(x[2]);
    pr->c0 = cos(x[2]);
    pr->first = 0;
}

/* The facet loop's order: every facet once, from pr->first when the bound may stop at a limit,
 * else from 0 (the order of the exact value, whose max does not depend on it anyway). */
static int facet_start(const Probe *pr, double limit) {
    return limit < HUGE_VAL ? pr->first : 0;
}

/* The successor bound over the pieces of [0, thrust_loss_max] (successor_value): at each node
 * the one-step successor; per piece and facet, W_i at the larger end of offset, normal speed
 * (plus the chord gap of their curvature in lambda) and rotation time, and at the inward speeds
 * of the velocity's range over the piece.
 * limit: the bound stops once the running max plus the integration margin exceeds it and
 * returns that (above limit, at most the full bound); otherwise the full bound, bit for bit
 * (max2 does not depend on the facets' order). The running max never decreases, so "<= limit"
 * gets the full bound's answer, unless a facet bound is NaN (max2 drops it at the next facet;
 * only for intermediates beyond ~1e150): then a stop says "above limit" where the full bound
 * might not have. limit HUGE_VAL: the full bound, facets in their order. */
static double successor_bound(const RobustCertificate *cert, const double *x, Probe *pr,
                              double T, double M, double limit) {
    const RobustParams *prm = &cert->p;
    const double dt = prm->dt, g = prm->gravity;
    const double th = x[2], om = x[5], vx = x[3], vz = x[4];
    const int K = prm->loss_intervals;
    const double step = prm->thrust_loss_max / K;
    const double km = prm->k_rot * M;
    double node[ROBUST_MAX_LOSS_INTERVALS + 1][6]; /* p_x, p_z, theta, v_x, v_z, omega */
    const double s0 = pr->s0, c0 = pr->c0;
    const int N = prm->facets, start = facet_start(pr, limit);
    double c_h, c_1, curv_h, curv_1, f0, w2, dp, dv, worst = -HUGE_VAL;
    int k, i, j;
    /* The attitude first: it is monotone in lambda, so the envelope at the two ends decides for
     * the whole interval, and a successor leaving it costs no trigonometry. */
    for (k = 0; k <= K; k++) {
        const double alpha = km * (1.0 - step * k);
        node[k][2] = th + om * dt + 0.5 * dt * dt * alpha;
        node[k][5] = om + alpha * dt;
    }
    if (envelope(cert, node[0][2], node[0][5]) > -ENVELOPE_MARGIN ||
        envelope(cert, node[K][2], node[K][5]) > -ENVELOPE_MARGIN) {
        return HUGE_VAL + prm->integration_margin; /* never certified */
    }
    for (k = 0; k <= K; k++) {
        const double lamf = 1.0 - step * k;
        const double alpha = km * lamf, th1 = node[k][2];
        const double thh = th + 0.5 * om * dt + 0.125 * dt * dt * alpha;
        const double f = (T / prm->mass) * lamf;
        const double sh = sin(thh), ch = cos(thh), s1 = sin(th1), c1 = cos(th1);
        /* Simpson's rule for the thrust direction (-sin, cos) over the step. */
        const double k1 = f * (dt / 6.0), k2 = f * (dt * dt / 6.0);
        node[k][0] = x[0] + vx * dt - k2 * (s0 + 2.0 * sh);
        node[k][1] = x[1] + vz * dt + k2 * (c0 + 2.0 * ch) - 0.5 * g * dt * dt;
        node[k][3] = vx - k1 * (s0 + 4.0 * sh + s1);
        node[k][4] = vz + k1 * (c0 + 4.0 * ch + c1) - g * dt;
    }
    /* Chord gaps of the offset (dp) and velocity (dv) along any direction (_chord_gaps). */
    c_h = fabs(km) * (0.125 * dt * dt);
    c_1 = fabs(km) * (0.5 * dt * dt);
    curv_h = 2.0 * c_h + c_h * c_h;
    curv_1 = 2.0 * c_1 + c_1 * c_1;
    f0 = max2(T, 0.0) / prm->mass;
    w2 = step * step / 8.0;
    dv = f0 * (dt / 6.0) * (4.0 * curv_h + curv_1) * w2;
    dp = f0 * (dt * dt / 6.0) * (2.0 * curv_h) * w2;
    for (j = 0, i = start; j < N; j++, i = i + 1 < N ? i + 1 : 0) {
        const double *n = cert->normal[i];
        const double sx = sign_of(n[0]), sz = sign_of(n[1]);
        /* The facet's ingredients at the first node, then piece by piece to the next. */
        double y_a = offset(cert, i, node[0][0], node[0][1]);
        double v_a = node[0][3] * n[0] + node[0][4] * n[1];
        double t_a = rotation_time(cert, i, node[0][2], node[0][5], 0.0, 0.0);
        for (k = 0; k < K; k++) {
            const double *a = node[k], *b = node[k + 1];
            const double y_b = offset(cert, i, b[0], b[1]);
            const double v_b = b[3] * n[0] + b[4] * n[1];
            const double t_b = rotation_time(cert, i, b[2], b[5], 0.0, 0.0);
            const double vx_lo = min2(a[3], b[3]) - dv, vx_hi = max2(a[3], b[3]) + dv;
            const double vz_lo = min2(a[4], b[4]) - dv, vz_hi = max2(a[4], b[4]) + dv;
            /* Inward speeds over the piece (drag while rotating) and over the step (the
             * disturbance of this step: wind box plus drag on inward components). */
            const double ix = max2(0.0, max2(-sx * vx_lo, -sx * vx_hi));
            const double iz = max2(0.0, max2(-sz * vz_lo, -sz * vz_hi));
            const double qx = max2(ix, -sx * vx), qz = max2(iz, -sz * vz);
            const double d_n =
                cert->wind_n[i] + prm->drag_max * (fabs(n[0]) * qx * qx + fabs(n[1]) * qz * qz);
            const double y = max2(y_a, y_b) + dp + 0.5 * dt * dt * d_n;
            const double vn = max2(v_a, v_b) + dv + dt * d_n;
            worst = max2(worst, facet_bound(cert, i, y, vn, max2(t_a, t_b), ix, iz));
            if (worst + prm->integration_margin > limit) {
                pr->first = i;
                return worst + prm->integration_margin;
            }
            y_a = y_b;
            v_a = v_b;
            t_a = t_b;
        }
    }
    return worst + prm->integration_margin;
}

double robust_successor_value(const RobustCertificate *cert, const double *x, double T, double M) {
    Probe pr;
    probe_init(&pr, x);
    return successor_bound(cert, x, &pr, T, M, HUGE_VAL);
}

/* The successor bound of input u, exact up to limit (successor_bound). */
static double input_bound(const RobustCertificate *cert, const double *x, Probe *pr,
                          const double *u, double limit) {
    return successor_bound(cert, x, pr, u[0] + u[1], u[1] - u[0], limit);
}

static int certified(const RobustCertificate *cert, const double *x, Probe *pr, const double *u) {
    return input_bound(cert, x, pr, u, cert->rho) <= cert->rho;
}

/* The fallback candidates nearest the target first (P-weighted distance; ties: the lower
 * index, as a stable sort of the distances), one at a time from a binary heap: a decision that
 * stops at the first certified candidate pays for ordering only the ones it visits. */
typedef struct {
    double dist[ROBUST_MAX_CANDIDATES];
    int heap[ROBUST_MAX_CANDIDATES];
    int size;
} Nearest;

/* Candidate a comes before b (the distances are never NaN: P is positive definite). */
static int nearer(const Nearest *q, int a, int b) {
    return q->dist[a] < q->dist[b] || (q->dist[a] == q->dist[b] && a < b);
}

static void sift_down(Nearest *q, int i) {
    const int c = q->heap[i];
    for (;;) {
        int s = 2 * i + 1;
        if (s >= q->size) {
            break;
        }
        if (s + 1 < q->size && nearer(q, q->heap[s + 1], q->heap[s])) {
            s++;
        }
        if (!nearer(q, q->heap[s], c)) {
            break;
        }
        q->heap[i] = q->heap[s];
        i = s;
    }
    q->heap[i] = c;
}

static void nearest_init(Nearest *q, const RobustCertificate *cert, const double *target) {
    const double *P = cert->p.P;
    int c;
    q->size = cert->n_candidates;
    for (c = 0; c < q->size; c++) {
        const double *u = cert->candidate[c];
        const double d0 = u[0] - target[0], d1 = u[1] - target[1];
        q->dist[c] = d0 * (P[0] * d0 + P[1] * d1) + d1 * (P[2] * d0 + P[3] * d1);
        q->heap[c] = c;
    }
    for (c = q->size / 2 - 1; c >= 0; c--) {
        sift_down(q, c);
    }
}

/* The nearest candidate not yet taken; at most n_candidates calls. */
static int nearest_next(Nearest *q) {
    const int top = q->heap[0];
    q->heap[0] = q->heap[--q->size];
    if (q->size > 0) {
        sift_down(q, 0);
    }
    return top;
}

int robust_filter(const RobustCertificate *cert, const double *x, const double *u_rl,
                  double *u_safe, double *slack) {
    const RobustParams *p = &cert->p;
    const int in_box = u_rl[0] >= p->u_min[0] && u_rl[0] <= p->u_max[0] &&
                       u_rl[1] >= p->u_min[1] && u_rl[1] <= p->u_max[1];
    double target[2], lo[2], a_lo = 0.0, a_hi = 1.0, least_w = HUGE_VAL;
    int c, k, best = -1, least = 0, has;
    Probe pr;

    probe_init(&pr, x);
    *slack = 0.0;
    if (in_box && certified(cert, x, &pr, u_rl)) {
        u_safe[0] = u_rl[0];
        u_safe[1] = u_rl[1];
        return DOBCBF_STATUS_UNCHANGED;
    }
    target[0] = clip(u_rl[0], p->u_min[0], p->u_max[0]);
    target[1] = clip(u_rl[1], p->u_min[1], p->u_max[1]);
    {
        /* Candidates nearest first, stopping at the first certified one: the nearest certified
         * candidate without evaluating the others. If none is certified, every one has been
         * visited, and the least W over them (ties: the lower index) is the fallback's start:
         * their full bounds, in the visiting order. */
        int order[ROBUST_MAX_CANDIDATES], o;
        Nearest q;
        nearest_init(&q, cert, target);
        for (o = 0; o < cert->n_candidates && best < 0; o++) {
            order[o] = c = nearest_next(&q);
            if (certified(cert, x, &pr, cert->candidate[c])) {
                best = c;
            }
        }
        for (o = 0; best < 0 && o < cert->n_candidates; o++) {
            const double wc = input_bound(cert, x, &pr, cert->candidate[order[o]], HUGE_VAL);
            c = order[o];
            if (wc < least_w || (wc == least_w && c < least)) {
                least_w = wc;
                least = c;
            }
        }
    }
    has = best >= 0;
    lo[0] = cert->candidate[has ? best : least][0];
    lo[1] = cert->candidate[has ? best : least][1];
    if (!has) {
        /* Nothing in the fixed set certified: refine around the best candidate. */
        const double step = 2.0 / (REFINE_GRID - 1);
        double span = REFINE_SPAN * p->u_max[0];
        int r, gi, gj;
        for (r = 0; r < p->refine_rounds && !has; r++) {
            double wk = HUGE_VAL, ck[2] = {0.0, 0.0};
            for (gi = 0; gi < REFINE_GRID; gi++) {
                const double oz = gi == REFINE_GRID - 1 ? 1.0 : gi * step + -1.0;
                for (gj = 0; gj < REFINE_GRID; gj++) {
                    const double ox = gj == REFINE_GRID - 1 ? 1.0 : gj * step + -1.0;
                    double cand[2], w;
                    cand[0] = clip(lo[0] + span * ox, p->u_min[0], p->u_max[0]);
                    cand[1] = clip(lo[1] + span * oz, p->u_min[1], p->u_max[1]);
                    /* the full bound where it can win (w < wk), else stopped above wk */
                    w = input_bound(cert, x, &pr, cand, wk);
                    if (w < wk) {
                        wk = w;
                        ck[0] = cand[0];
                        ck[1] = cand[1];
                    }
                }
            }
            if (wk < least_w) {
                lo[0] = ck[0];
                lo[1] = ck[1];
                least_w = wk;
            }
            has = least_w <= cert->rho;
            span *= 0.5;
        }
    }
    if (has && !in_box && certified(cert, x, &pr, target)) {
        a_lo = 1.0; /* the box-projected command itself is certified */
    }
    for (k = 0; k < p->bisection_steps && has && a_lo < 1.0; k++) {
        const double mid = 0.5 * (a_lo + a_hi);
        double um[2];
        um[0] = lo[0] + mid * (target[0] - lo[0]);
        um[1] = lo[1] + mid * (target[1] - lo[1]);
        if (certified(cert, x, &pr, um)) {
            a_lo = mid;
        } else {
            a_hi = mid;
        }
    }
    u_safe[0] = clip(lo[0] + a_lo * (target[0] - lo[0]), p->u_min[0], p->u_max[0]);
    u_safe[1] = clip(lo[1] + a_lo * (target[1] - lo[1]), p->u_min[1], p->u_max[1]);
    if (!has) {
        *slack = least_w - cert->rho;
        return DOBCBF_STATUS_INFEASIBLE_RELAXED;
    }
    return DOBCBF_STATUS_SOLVED;
}

/* ---- the loop as deployed ------------------------------------------------------------------ */

/* LOOKAHEAD_FAIL of dobcbf/robust/search.py: what an input failing the look-ahead counts as
 * above rho. */
#define LOOKAHEAD_FAIL 1e-6

void robust_loop_defaults(RobustLoop *loop) {
    memset(loop, 0, sizeof(*loop));
    loop->attitude_box_max[0] = 0.03;
    loop->attitude_box_max[1] = 2.0;
    loop->monitor_steps = 3;
    loop->recovery = 1;
}

int robust_loop_check(const RobustCertificate *cert, const RobustLoop *loop, const char **why) {
    int j;
    *why = NULL;
    if (!(loop->latency >= 0.0) || loop->latency > 2.0 * cert->p.dt * (1 + 1e-12)) {
        *why = "latency must be in [0, 2 dt] (two commands in the pipeline at most)";
        return -1;
    }
    if (!(loop->latency_min >= 0.0) || loop->latency_min > loop->latency) {
        *why = "latency_min must be in [0, latency]";
        return -1;
    }
    for (j = 0; j < 6; j++) {
        if (!(loop->state_error[j] >= 0.0) || !isfinite(loop->state_error[j])) {
            *why = "state_error must be finite and >= 0 per state";
            return -1;
        }
    }
    if (!(loop->attitude_box_max[0] > 0.0) || !(loop->attitude_box_max[1] > 0.0)) {
        *why = "attitude_box_max must be two positive half-widths";
        return -1;
    }
    if (loop->monitor_steps < 1) {
        *why = "monitor_steps must be >= 1";
        return -1;
    }
    return 0;
}

int robust_loop_deployed(const RobustLoop *loop) {
    int j, any = loop->latency > 0.0;
    for (j = 0; j < 6; j++) {
        any |= loop->state_error[j] > 0.0;
    }
    return any;
}

void robust_loop_reset(RobustLoopState *st, const double *u0) {
    int k;
    memset(st, 0, sizeof(*st));
    for (k = 0; k < 3; k++) {
        st->applied[k][0] = u0[0];
        st->applied[k][1] = u0[1];
    }
}

/* round() of Python 3: halves to even. */
static int round_half_even(double v) {
    const double f = floor(v), d = v - f;
    int r = (int)f;
    if (d > 0.5 || (d == 0.5 && (r % 2) != 0)) {
        r++;
    }
    return r;
}

const double *robust_observed_input(const RobustCertificate *cert, const RobustLoop *loop,
                                    const RobustLoopState *st) {
    int lag = 0;
    if (!st->started) {
        return NULL;
    }
    if (robust_loop_deployed(loop)) {
        lag = round_half_even(loop->latency / cert->p.dt);
        lag = lag > 2 ? 2 : (lag < 0 ? 0 : lag);
    }
    return st->applied[lag];
}

double robust_box_envelope(const RobustCertificate *cert, double theta, double omega,
                           double e_theta, double e_omega) {
    const double a2 = 2 * cert->p.alpha_rot;
    const double lo_t = theta - e_theta, hi_t = theta + e_theta;
    const double lo_w = omega - e_omega, hi_w = omega + e_omega;
    const double s_lo = lo_t + lo_w * fabs(lo_w) / a2, s_hi = hi_t + hi_w * fabs(hi_w) / a2;
    const double tilt = max2(fabs(lo_t), fabs(hi_t));
    return max2(tilt, max2(fabs(s_lo), fabs(s_hi))) - cert->p.tilt_max;
}

/* robust_box_contains, the facets from pr->first: the envelope first, then the facets until
 * one takes the running max (NaN-sticky, never decreasing) over rho, which decides "no". */
static int box_contains(const RobustCertificate *cert, const double *x, const double *err,
                        Probe *pr) {
    const int N = cert->p.facets;
    double w = -HUGE_VAL;
    int i, j;
    if (!(robust_box_envelope(cert, x[2], x[5], err[2], err[5]) <= 0)) {
        return 0;
    }
    for (j = 0, i = pr->first; j < N; j++, i = i + 1 < N ? i + 1 : 0) {
        const double *n = cert->normal[i];
        const double ax = fabs(n[0]), az = fabs(n[1]);
        const double y = offset(cert, i, x[0], x[1]) + ax * err[0] + az * err[1];
        const double vn = x[3] * n[0] + x[4] * n[1] + ax * err[3] + az * err[4];
        const double ix = max2(0.0, -sign_of(n[0]) * x[3] + err[3]);
        const double iz = max2(0.0, -sign_of(n[1]) * x[4] + err[4]);
        const double t = rotation_time(cert, i, x[2], x[5], err[2], err[5]);
        const double wi = facet_bound(cert, i, y, vn, t, ix, iz);
        w = (wi > w || wi != wi) ? wi : w;
        if (w > cert->rho) {
            pr->first = i;
            return 0;
        }
    }
    return w <= cert->rho;
}

int robust_box_contains(const RobustCertificate *cert, const double *x, const double *err) {
    Probe pr;
    pr.first = 0;
    return box_contains(cert, x, err, &pr);
}

/* The successor bound over the box x +- err: offsets and speeds are affine in the initial
 * position and velocity; the attitude successor moves by at most e_theta + s e_omega at time s
 * and the thrust direction's projection is 1-Lipschitz in it (see dobcbf/robust/certificate.py).
 * limit: as successor_bound (the running max here is NaN-sticky, so it never decreases). */
static double box_successor_bound(const RobustCertificate *cert, const double *x,
                                  const double *err, Probe *pr, double T, double M,
                                  double limit) {
    const RobustParams *prm = &cert->p;
    const double dt = prm->dt, g = prm->gravity;
    const double th = x[2], om = x[5], vx = x[3], vz = x[4];
    const double e_px = err[0], e_pz = err[1], e_th = err[2];
    const double e_vx = err[3], e_vz = err[4], e_om = err[5];
    const double e_th1 = e_th + dt * e_om, e_thh = e_th + 0.5 * dt * e_om;
    const int K = prm->loss_intervals;
    const double step = prm->thrust_loss_max / K;
    const double km = prm->k_rot * M;
    double node[ROBUST_MAX_LOSS_INTERVALS + 1][6];
    double dir_v[ROBUST_MAX_LOSS_INTERVALS + 1], dir_p[ROBUST_MAX_LOSS_INTERVALS + 1];
    const double s0 = pr->s0, c0 = pr->c0;
    const int N = prm->facets, start = facet_start(pr, limit);
    double c_h, c_1, curv_h, curv_1, f0, w2, dp, dv, worst = -HUGE_VAL;
    int k, i, j;
    for (k = 0; k <= K; k++) {
        const double alpha = km * (1.0 - step * k);
        node[k][2] = th + om * dt + 0.5 * dt * dt * alpha;
        node[k][5] = om + alpha * dt;
    }
    if (!(robust_box_envelope(cert, node[0][2], node[0][5], e_th1, e_om) <= -ENVELOPE_MARGIN) ||
        !(robust_box_envelope(cert, node[K][2], node[K][5], e_th1, e_om) <= -ENVELOPE_MARGIN)) {
        return HUGE_VAL + prm->integration_margin;
    }
    f0 = max2(T, 0.0) / prm->mass;
    for (k = 0; k <= K; k++) {
        const double lamf = 1.0 - step * k;
        const double alpha = km * lamf, th1 = node[k][2];
        const double thh = th + 0.5 * om * dt + 0.125 * dt * dt * alpha;
        const double f = f0 * lamf;
        const double sh = sin(thh), ch = cos(thh), s1 = sin(th1), c1 = cos(th1);
        const double k1 = f * (dt / 6.0), k2 = f * (dt * dt / 6.0);
        node[k][0] = x[0] + vx * dt - k2 * (s0 + 2.0 * sh);
        node[k][1] = x[1] + vz * dt + k2 * (c0 + 2.0 * ch) - 0.5 * g * dt * dt;
        node[k][3] = vx - k1 * (s0 + 4.0 * sh + s1);
        node[k][4] = vz + k1 * (c0 + 4.0 * ch + c1) - g * dt;
        /* How far the thrust's contribution along any direction can move over the box. */
        dir_v[k] = k1 * (e_th + 4.0 * e_thh + e_th1);
        dir_p[k] = k2 * (e_th + 2.0 * e_thh);
    }
    c_h = fabs(km) * (0.125 * dt * dt);
    c_1 = fabs(km) * (0.5 * dt * dt);
    curv_h = 2.0 * c_h + c_h * c_h;
    curv_1 = 2.0 * c_1 + c_1 * c_1;
    w2 = step * step / 8.0;
    dv = f0 * (dt / 6.0) * (4.0 * curv_h + curv_1) * w2;
    dp = f0 * (dt * dt / 6.0) * (2.0 * curv_h) * w2;
    for (j = 0, i = start; j < N; j++, i = i + 1 < N ? i + 1 : 0) {
        const double *n = cert->normal[i];
        const double sx = sign_of(n[0]), sz = sign_of(n[1]);
        const double ax = fabs(n[0]), az = fabs(n[1]);
        const double y_box = ax * (e_px + dt * e_vx) + az * (e_pz + dt * e_vz);
        const double v_box = ax * e_vx + az * e_vz;
        double y_a = offset(cert, i, node[0][0], node[0][1]) + (y_box + dir_p[0]);
        double v_a = node[0][3] * n[0] + node[0][4] * n[1] + (v_box + dir_v[0]);
        double t_a = rotation_time(cert, i, node[0][2], node[0][5], e_th1, e_om);
        for (k = 0; k < K; k++) {
            const double *a = node[k], *b = node[k + 1];
            const double y_b = offset(cert, i, b[0], b[1]) + (y_box + dir_p[k + 1]);
            const double v_b = b[3] * n[0] + b[4] * n[1] + (v_box + dir_v[k + 1]);
            const double t_b = rotation_time(cert, i, b[2], b[5], e_th1, e_om);
            const double ex_p = max2(e_vx + dir_v[k], e_vx + dir_v[k + 1]);
            const double ez_p = max2(e_vz + dir_v[k], e_vz + dir_v[k + 1]);
            const double vx_lo = min2(a[3], b[3]) - dv - ex_p, vx_hi = max2(a[3], b[3]) + dv + ex_p;
            const double vz_lo = min2(a[4], b[4]) - dv - ez_p, vz_hi = max2(a[4], b[4]) + dv + ez_p;
            const double ix = max2(0.0, max2(-sx * vx_lo, -sx * vx_hi));
            const double iz = max2(0.0, max2(-sz * vz_lo, -sz * vz_hi));
            const double qx = max2(ix, -sx * vx + e_vx), qz = max2(iz, -sz * vz + e_vz);
            const double d_n = cert->wind_n[i] + prm->drag_max * (ax * qx * qx + az * qz * qz);
            const double y = max2(y_a, y_b) + dp + 0.5 * dt * dt * d_n;
            const double vn = max2(v_a, v_b) + dv + dt * d_n;
            const double wi = facet_bound(cert, i, y, vn, max2(t_a, t_b), ix, iz);
            worst = (wi > worst || wi != wi) ? wi : worst;
            if (worst + prm->integration_margin > limit) {
                pr->first = i;
                return worst + prm->integration_margin;
            }
            y_a = y_b;
            v_a = v_b;
            t_a = t_b;
        }
    }
    return worst + prm->integration_margin;
}

double robust_box_successor_value(const RobustCertificate *cert, const double *x,
                                  const double *err, double T, double M) {
    Probe pr;
    probe_init(&pr, x);
    return box_successor_bound(cert, x, err, &pr, T, M, HUGE_VAL);
}

/* One deployed decision's fixed inputs (DeployedBoxes for one row); pr: of the box's centre
 * (box_successor_bound), look: the facet order of the look-ahead's containment. */
typedef struct {
    const RobustCertificate *cert;
    const RobustLoop *loop;
    LoopBounds lb;
    double centre[6], half[6], meas_lo[6], meas_hi[6];
    double pending[2][2]; /* (T, M), newest first */
    Probe pr, look;
} Deployed;

static void loop_bounds_of(const RobustCertificate *cert, LoopBounds *lb) {
    lb->mass = cert->p.mass;
    lb->gravity = cert->p.gravity;
    lb->k_rot = cert->p.k_rot;
    lb->dt = cert->p.dt;
    lb->lam_lo = 0.0;
    lb->lam_hi = cert->p.thrust_loss_max;
    lb->drag_max = cert->p.drag_max;
    lb->wind_max[0] = cert->p.wind_max[0];
    lb->wind_max[1] = cert->p.wind_max[1];
}

static void deployed_setup(Deployed *d, const RobustCertificate *cert, const RobustLoop *loop,
                           const double *x, const double pending[2][2]) {
    double s_lo[6], s_hi[6];
    int j;
    d->cert = cert;
    d->loop = loop;
    loop_bounds_of(cert, &d->lb);
    for (j = 0; j < 6; j++) {
        d->meas_lo[j] = x[j] - loop->state_error[j];
        d->meas_hi[j] = x[j] + loop->state_error[j];
    }
    for (j = 0; j < 2; j++) {
        d->pending[j][0] = pending[j][0] + pending[j][1];
        d->pending[j][1] = pending[j][1] - pending[j][0];
    }
    lb_command_start_box(&d->lb, d->meas_lo, d->meas_hi, (const double(*)[2])d->pending,
                         loop->latency_min, loop->latency, s_lo, s_hi);
    lb_box_centre(s_lo, s_hi, d->centre, d->half);
    probe_init(&d->pr, d->centre);
    d->look.first = 0;
}

void robust_command_box(const RobustCertificate *cert, const RobustLoop *loop, const double *x,
                        const double pending[2][2], double *centre, double *half) {
    Deployed d;
    deployed_setup(&d, cert, loop, x, pending);
    memcpy(centre, d.centre, sizeof(d.centre));
    memcpy(half, d.half, sizeof(d.half));
}

/* lookahead_ok: after (T, M), the box the next command starts from lies in S, and the box one
 * next measurement gives has attitude half-widths within attitude_box_max. */
static int lookahead_ok(Deployed *d, double T, double M) {
    const RobustLoop *loop = d->loop;
    const double *se = loop->state_error;
    double n_lo[6], n_hi[6], s_lo[6], s_hi[6], cc[6], ee[6], c_lo[6], c_hi[6];
    double pend[2][2];
    int j;
    lb_next_measurement_box(&d->lb, d->meas_lo, d->meas_hi, T, M,
                            (const double(*)[2])d->pending, loop->latency_min, loop->latency,
                            n_lo, n_hi);
    pend[0][0] = T;
    pend[0][1] = M;
    pend[1][0] = d->pending[0][0];
    pend[1][1] = d->pending[0][1];
    for (j = 0; j < 6; j++) {
        double nc;
        n_lo[j] = n_lo[j] - se[j];
        n_hi[j] = n_hi[j] + se[j];
        nc = 0.5 * (n_lo[j] + n_hi[j]);
        c_lo[j] = nc - se[j];
        c_hi[j] = nc + se[j];
    }
    /* The next step's own box grows from one measurement (the centre), not from the spread of
     * all possible next measurements, which only the containment must cover. */
    lb_command_start_box(&d->lb, c_lo, c_hi, (const double(*)[2])pend, loop->latency_min,
                         loop->latency, s_lo, s_hi);
    lb_box_centre(s_lo, s_hi, cc, ee);
    if (!(ee[2] <= loop->attitude_box_max[0]) || !(ee[5] <= loop->attitude_box_max[1])) {
        return 0;
    }
    lb_command_start_box(&d->lb, n_lo, n_hi, (const double(*)[2])pend, loop->latency_min,
                         loop->latency, s_lo, s_hi);
    lb_box_centre(s_lo, s_hi, cc, ee);
    return box_contains(d->cert, cc, ee, &d->look);
}

/* succ of filter_inputs with boxes: the box successor, an input failing the look-ahead just
 * above rho; exact where it is <= limit, else some value above limit: limit rho, the verdict
 * (the look-ahead only where it can change it, w <= rho); a least value so far, whether this
 * input beats it; HUGE_VAL, the value. */
static double deployed_value(Deployed *d, const double *u, double limit) {
    const double T = u[0] + u[1], M = u[1] - u[0], rho = d->cert->rho;
    const double w = box_successor_bound(d->cert, d->centre, d->half, &d->pr, T, M, limit);
    if (d->loop->latency == 0.0 || !(w <= limit) || !(w < HUGE_VAL)) {
        return w; /* latency 0: the next box is the next measurement's error box alone */
    }
    return lookahead_ok(d, T, M) ? w : max2(w, rho) + LOOKAHEAD_FAIL;
}

int robust_filter_deployed(const RobustCertificate *cert, const RobustLoop *loop,
                           const double *x, const double pending[2][2], const double *u_rl,
                           double *u_safe, double *slack) {
    const RobustParams *p = &cert->p;
    const int in_box = u_rl[0] >= p->u_min[0] && u_rl[0] <= p->u_max[0] &&
                       u_rl[1] >= p->u_min[1] && u_rl[1] <= p->u_max[1];
    double target[2], lo[2], a_lo = 0.0, a_hi = 1.0, least_w = HUGE_VAL;
    int c, k, best = -1, least = 0, has;
    Deployed d;

    deployed_setup(&d, cert, loop, x, pending);
    *slack = 0.0;
    if (in_box && deployed_value(&d, u_rl, cert->rho) <= cert->rho) {
        u_safe[0] = u_rl[0];
        u_safe[1] = u_rl[1];
        return DOBCBF_STATUS_UNCHANGED;
    }
    target[0] = clip(u_rl[0], p->u_min[0], p->u_max[0]);
    target[1] = clip(u_rl[1], p->u_min[1], p->u_max[1]);
    {
        /* Nearest first, stopping at the first certified candidate (filter_inputs' choice). */
        Nearest q;
        int o;
        nearest_init(&q, cert, target);
        for (o = 0; o < cert->n_candidates && best < 0; o++) {
            c = nearest_next(&q);
            if (deployed_value(&d, cert->candidate[c], cert->rho) <= cert->rho) {
                best = c;
            }
        }
        if (best < 0) { /* none certified: the least W, look-ahead included, over all */
            for (c = 0; c < cert->n_candidates; c++) {
                const double wc = deployed_value(&d, cert->candidate[c], least_w);
                if (wc < least_w) {
                    least_w = wc;
                    least = c;
                }
            }
        }
    }
    has = best >= 0;
    lo[0] = cert->candidate[has ? best : least][0];
    lo[1] = cert->candidate[has ? best : least][1];
    if (!has) {
        const double gstep = 2.0 / (REFINE_GRID - 1);
        double span = REFINE_SPAN * p->u_max[0];
        int r, gi, gj;
        for (r = 0; r < p->refine_rounds && !has; r++) {
            double wk = HUGE_VAL, ck[2] = {0.0, 0.0};
            for (gi = 0; gi < REFINE_GRID; gi++) {
                const double oz = gi == REFINE_GRID - 1 ? 1.0 : gi * gstep + -1.0;
                for (gj = 0; gj < REFINE_GRID; gj++) {
                    const double ox = gj == REFINE_GRID - 1 ? 1.0 : gj * gstep + -1.0;
                    double cand[2], w;
                    cand[0] = clip(lo[0] + span * ox, p->u_min[0], p->u_max[0]);
                    cand[1] = clip(lo[1] + span * oz, p->u_min[1], p->u_max[1]);
                    w = deployed_value(&d, cand, wk);
                    if (w < wk) {
                        wk = w;
                        ck[0] = cand[0];
                        ck[1] = cand[1];
                    }
                }
            }
            if (wk < least_w) {
                lo[0] = ck[0];
                lo[1] = ck[1];
                least_w = wk;
            }
            has = least_w <= cert->rho;
            span *= 0.5;
        }
    }
    if (has && !in_box && deployed_value(&d, target, cert->rho) <= cert->rho) {
        a_lo = 1.0;
    }
    for (k = 0; k < p->bisection_steps && has && a_lo < 1.0; k++) {
        const double mid = 0.5 * (a_lo + a_hi);
        double um[2];
        um[0] = lo[0] + mid * (target[0] - lo[0]);
        um[1] = lo[1] + mid * (target[1] - lo[1]);
        if (deployed_value(&d, um, cert->rho) <= cert->rho) {
            a_lo = mid;
        } else {
            a_hi = mid;
        }
    }
    u_safe[0] = clip(lo[0] + a_lo * (target[0] - lo[0]), p->u_min[0], p->u_max[0]);
    u_safe[1] = clip(lo[1] + a_lo * (target[1] - lo[1]), p->u_min[1], p->u_max[1]);
    if (!has) {
        *slack = least_w - cert->rho;
        return DOBCBF_STATUS_INFEASIBLE_RELAXED;
    }
    return DOBCBF_STATUS_SOLVED;
}

static void sort2(double a, double b, double *lo, double *hi) {
    *lo = a <= b ? a : b;
    *hi = a <= b ? b : a;
}

int robust_class_consistency(const RobustCertificate *cert, const double *x, const double *d_hat,
                             const double *u_obs, const double *gam, double *loss_lo,
                             double *loss_hi) {
    const RobustParams *p = &cert->p;
    const double T = u_obs[0] + u_obs[1], M = u_obs[1] - u_obs[0];
    const double th = x[2], vx = x[3], vz = x[4], cd = p->drag_max;
    double dx[2], dz[2], rows[3][5], lo = 0.0, hi = p->thrust_loss_max;
    int r;
    /* Each disturbed channel is affine in the loss lambda: d = lambda a + (drag + wind). */
    sort2(0.0, -cd * vx * fabs(vx), &dx[0], &dx[1]);
    sort2(0.0, -cd * vz * fabs(vz), &dz[0], &dz[1]);
    rows[0][0] = T * sin(th) / p->mass;
    rows[0][1] = dx[0] - p->wind_max[0];
    rows[0][2] = dx[1] + p->wind_max[0];
    rows[1][0] = -T * cos(th) / p->mass;
    rows[1][1] = dz[0] - p->wind_max[1];
    rows[1][2] = dz[1] + p->wind_max[1];
    rows[2][0] = -p->k_rot * M;
    rows[2][1] = 0.0;
    rows[2][2] = 0.0;
    for (r = 0; r < 3; r++) {
        const double a = rows[r][0], d = d_hat[3 + r], g = gam[3 + r];
        const double r_lo = d - rows[r][2] - g, r_hi = d - rows[r][1] + g;
        double l1, l2;
        if (fabs(a) < 1e-12) {
            if (!(r_lo <= 0.0 && 0.0 <= r_hi)) {
                *loss_lo = *loss_hi = NAN;
                return 0;
            }
            continue;
        }
        sort2(r_lo / a, r_hi / a, &l1, &l2);
        lo = lo >= l1 ? lo : l1;
        hi = hi <= l2 ? hi : l2;
    }
    if (lo <= hi) {
        *loss_lo = lo;
        *loss_hi = hi;
        return 1;
    }
    *loss_lo = *loss_hi = NAN;
    return 0;
}

void robust_recovery(const RobustCertificate *cert, const double *x, const double *u_rl,
                     double *u_safe, double *slack) {
    const RobustParams *p = &cert->p;
    double target[2], best_w = HUGE_VAL;
    const double *best = NULL;
    int c;
    target[0] = clip(u_rl[0], p->u_min[0], p->u_max[0]);
    target[1] = clip(u_rl[1], p->u_min[1], p->u_max[1]);
    for (c = 0; c <= cert->n_candidates; c++) {
        const double *u = c < cert->n_candidates ? cert->candidate[c] : target;
        const double w = robust_successor_value(cert, x, u[0] + u[1], u[1] - u[0]);
        if (best == NULL || w < best_w) {
            best = u;
            best_w = w;
        }
    }
    u_safe[0] = best[0];
    u_safe[1] = best[1];
    *slack = best_w - cert->rho;
}

/* What the estimate may be off by when the input that acted over the last period is not known
 * exactly (a latency window: the switch between two returned commands falls anywhere in it):
 * per channel the largest |g(x) (u - u_obs)| over the commands that may have acted. */
static void mix_tolerance(const RobustCertificate *cert, const RobustLoop *loop,
                          const RobustLoopState *st, const double *x, const double *u_obs,
                          double *tol) {
    const double dt = cert->p.dt;
    double s_th, c_th;
    int j, j_lo, j_hi;
    tol[0] = tol[1] = tol[2] = 0.0;
    if (!robust_loop_deployed(loop) || loop->latency == 0.0) {
        return;
    }
    /* the attitude is measured: |sin| and |cos| over theta +- e_theta (1-Lipschitz) */
    s_th = min2(fabs(sin(x[2])) + loop->state_error[2], 1.0);
    c_th = min2(fabs(cos(x[2])) + loop->state_error[2], 1.0);
    j_lo = (int)floor(loop->latency_min / dt + 1e-9);
    j_hi = (int)ceil(loop->latency / dt - 1e-9);
    j_hi = j_hi > 2 ? 2 : j_hi;
    for (j = j_lo; j <= j_hi; j++) {
        const double *u = st->applied[j];
        const double d_t = fabs((u[0] + u[1]) - (u_obs[0] + u_obs[1]));
        const double d_m = fabs((u[1] - u[0]) - (u_obs[1] - u_obs[0]));
        tol[0] = max2(tol[0], s_th * d_t / cert->p.mass);
        tol[1] = max2(tol[1], c_th * d_t / cert->p.mass);
        tol[2] = max2(tol[2], cert->p.k_rot * d_m);
    }
}

/* _monitor_row of dobcbf/robust/filter.py: with measurement error, this step's row of the class
 * monitor (per disturbed channel: loss coefficient a, estimate d, tolerance g, s = v |v|; and c,
 * the measurement's weight exp(-a T) / T in the estimate), stored newest first. */
static void monitor_push(const RobustCertificate *cert, const RobustLoop *loop,
                         RobustLoopState *st, const double *x, const double *d_hat,
                         const double *u_obs, const double *gam, double obs_a, double obs_T) {
    const RobustParams *p = &cert->p;
    const double *e = loop->state_error;
    const double decay = exp(-obs_a * obs_T);
    const double th = x[2], t_u = u_obs[0] + u_obs[1], m_u = u_obs[1] - u_obs[0];
    const double lift = fabs(t_u) / p->mass * min2(e[2], 2.0);
    const double a[2] = {t_u * sin(th) / p->mass, -t_u * cos(th) / p->mass};
    int k, ch;
    for (k = ROBUST_MONITOR_WINDOW - 1; k > 0; k--) {
        memcpy(st->monitor_rows[k], st->monitor_rows[k - 1], sizeof(st->monitor_rows[k]));
        st->monitor_c[k] = st->monitor_c[k - 1];
    }
    for (ch = 0; ch < 2; ch++) {
        const double v = x[3 + ch], ev = e[3 + ch];
        double *row = st->monitor_rows[0][ch];
        row[0] = a[ch];
        row[1] = d_hat[3 + ch];
        row[2] = gam[3 + ch] + (decay + p->thrust_loss_max) * lift +
                 p->drag_max * (2 * fabs(v) + ev) * ev;
        row[3] = v * fabs(v);
    }
    st->monitor_rows[0][2][0] = -p->k_rot * m_u;
    st->monitor_rows[0][2][1] = d_hat[5];
    st->monitor_rows[0][2][2] = gam[5];
    st->monitor_rows[0][2][3] = 0.0;
    st->monitor_c[0] = decay / obs_T;
    if (st->monitor_count < ROBUST_MONITOR_WINDOW) {
        st->monitor_count++;
    }
}

/* window_consistency of dobcbf/robust/filter.py: the class test over the last 1 .. monitor_count
 * rows (the class member's constants summed, the measurement's part telescoping). */
static int window_consistency(const RobustCertificate *cert, const RobustLoop *loop,
                              const RobustLoopState *st, double *loss_lo, double *loss_hi) {
    const RobustParams *p = &cert->p;
    const double wind[3] = {p->wind_max[0], p->wind_max[1], 0.0};
    double lo = 0.0, hi = p->thrust_loss_max;
    int ch, n;
    for (ch = 0; ch < 3; ch++) {
        const double e_j = loop->state_error[3 + ch], c_new = st->monitor_c[0];
        double a_sum = 0.0, d_sum = 0.0, g_sum = 0.0, s_sum = 0.0, var = 0.0;
        for (n = 1; n <= st->monitor_count; n++) {
            const double *row = st->monitor_rows[n - 1][ch], c = st->monitor_c[n - 1];
            double tol, drag, b_lo, b_hi, r_lo, r_hi, l1, l2;
            a_sum += row[0];
            d_sum += row[1];
            g_sum += row[2];
            s_sum += row[3];
            if (n > 1) {
                var += fabs(st->monitor_c[n - 2] - c);
            }
            tol = g_sum + e_j * (c_new + c + var);
            drag = -p->drag_max * s_sum;
            b_lo = -n * wind[ch] + min2(0.0, drag);
            b_hi = n * wind[ch] + max2(0.0, drag);
            r_lo = d_sum - b_hi - tol;
            r_hi = d_sum - b_lo + tol;
            if (fabs(a_sum) < 1e-12) {
                if (!(r_lo <= 0.0 && 0.0 <= r_hi)) {
                    *loss_lo = *loss_hi = NAN;
                    return 0;
                }
                continue;
            }
            sort2(r_lo / a_sum, r_hi / a_sum, &l1, &l2);
            lo = lo >= l1 ? lo : l1;
            hi = hi <= l2 ? hi : l2;
        }
    }
    if (lo <= hi) {
        *loss_lo = lo;
        *loss_hi = hi;
        return 1;
    }
    *loss_lo = *loss_hi = NAN;
    return 0;
}

static int has_state_error(const RobustLoop *loop) {
    int j, any = 0;
    for (j = 0; j < 6; j++) {
        any |= loop->state_error[j] > 0.0;
    }
    return any;
}

/* robust_recovery from the box the command starts from (the deployed loop). */
static void recovery_box(const RobustCertificate *cert, const RobustLoop *loop,
                         const RobustLoopState *st, const double *x, const double *u_rl,
                         double *u_safe, double *slack) {
    const RobustParams *p = &cert->p;
    double target[2], centre[6], half[6], best_w = HUGE_VAL;
    const double *best = NULL;
    int c;
    robust_command_box(cert, loop, x, (const double(*)[2])st->applied, centre, half);
    target[0] = clip(u_rl[0], p->u_min[0], p->u_max[0]);
    target[1] = clip(u_rl[1], p->u_min[1], p->u_max[1]);
    for (c = 0; c <= cert->n_candidates; c++) {
        const double *u = c < cert->n_candidates ? cert->candidate[c] : target;
        const double w =
            robust_box_successor_value(cert, centre, half, u[0] + u[1], u[1] - u[0]);
        if (best == NULL || w < best_w) {
            best = u;
            best_w = w;
        }
    }
    u_safe[0] = best[0];
    u_safe[1] = best[1];
    *slack = best_w - cert->rho;
}

int robust_step(const RobustCertificate *cert, const RobustLoop *loop, RobustLoopState *st,
                const double *x, const double *u_rl, const double *d_hat, const double *gam,
                const double *u_obs, double obs_a, double obs_interval, double *u_safe,
                double *slack, RobustStepInfo *info) {
    int status, k;
    info->in_class = 1;
    info->loss_lo = 0.0;
    info->loss_hi = cert->p.thrust_loss_max;
    if (d_hat != NULL) { /* the observer as class monitor */
        if (u_obs != NULL) {
            double tol[3], gam_mix[6];
            int j;
            mix_tolerance(cert, loop, st, x, u_obs, tol);
            for (j = 0; j < 6; j++) {
                gam_mix[j] = (gam != NULL ? gam[j] : 0.0) + (j >= 3 ? tol[j - 3] : 0.0);
            }
            if (!has_state_error(loop)) {
                info->in_class = robust_class_consistency(cert, x, d_hat, u_obs, gam_mix,
                                                          &info->loss_lo, &info->loss_hi);
            } else { /* measurement error: the test over the last ROBUST_MONITOR_WINDOW */
                monitor_push(cert, loop, st, x, d_hat, u_obs, gam_mix, obs_a, obs_interval);
                info->in_class = window_consistency(cert, loop, st, &info->loss_lo,
                                                    &info->loss_hi);
            }
        }
        st->outside_run = info->in_class ? 0 : st->outside_run + 1;
        if (st->outside_run >= loop->monitor_steps) {
            st->out_of_class = 1; /* latched until reset: an operator's decision */
        }
    }
    if (robust_loop_deployed(loop)) {
        status = robust_filter_deployed(cert, loop, x, (const double(*)[2])st->applied, u_rl,
                                        u_safe, slack);
    } else {
        status = robust_filter(cert, x, u_rl, u_safe, slack);
    }
    if (st->out_of_class && loop->recovery) {
        if (robust_loop_deployed(loop)) {
            recovery_box(cert, loop, st, x, u_rl, u_safe, slack);
        } else {
            robust_recovery(cert, x, u_rl, u_safe, slack);
        }
        status = ROBUST_STATUS_OUT_OF_CLASS;
    }
    for (k = 2; k > 0; k--) {
        st->applied[k][0] = st->applied[k - 1][0];
        st->applied[k][1] = st->applied[k - 1][1];
    }
    st->applied[0][0] = u_safe[0];
    st->applied[0][1] = u_safe[1];
    st->started = 1;
    info->out_of_class = st->out_of_class;
    return status;
}
