/* Hand-written peer of jaxphase's asymptotic-phase kernel (jaxphase/_phase.py `_kernel`), for
 * benchmarks/bench_isochrons.py only: the same algorithm, written as plain C, in lanes of L points
 * per OpenMP thread (the stages of all lanes at once, so the compiler vectorises them; each lane
 * with its own step size, refilled with the next point as soon as its point has a status). Built
 * by the benchmark with the system C compiler.
 *
 * Same as `_kernel`: the explicit Runge-Kutta tableau passed in (diffrax's Dopri8), every point with
 * its own step size; error norm max_i |err_i| / (atol scale_i + rtol max(|y_i|, |y1_i|)); accept at
 * norm <= 1; new step h 0.9 norm^(-1/order) clipped to [1, 10] (accepted) or [0.2, 0.9] (rejected);
 * a step clipped to land on the period end keeps the proposed step. At every multiple of the period:
 * nearest cycle point in scaled coordinates (brute force on every `stride`-th sample, then every
 * sample within one stride, then 4 Newton steps on the Hermite interpolant), phase by the linear
 * isochron theta* + Z(theta*) . (y - gamma(theta*)) - omega t, and the same convergence test
 * (distance <= 1e-3, successive estimates within 1e-3, geometric tail <= phase_tol). Escapes, a
 * point at rest and the period limit end a point as in `_kernel` (status codes of PhaseStatus).
 * Not included: the calibration lanes and error estimates of `asymptotic_phase` (they do not change
 * the phase), equilibrium classification (a point at rest gets status 4).
 *
 * The vector field is Van der Pol's, x' = v, v' = mu (1 - x^2) v - x (n = 2).
 */
#include <math.h>
#include <stdlib.h>

#define N 2
/* Stages: fixed at compile time (-DNS=..., the benchmark passes the tableau's) so that the stage
 * loops unroll. */
#ifndef NS
#define NS 14
#endif
#define NS_MAX NS

static const double TWO_PI = 6.283185307179586;

typedef struct {
    int ns;                      /* stages */
    const double *a;             /* ns x ns, a[i * ns + j]: stage i from stage j < i */
    const double *c, *bs, *be;   /* nodes, solution weights, error weights */
    int fsal;
    double order;                /* error order (exponent of the controller) */
} tableau_t;

typedef struct {
    int m, stride;
    const double *states, *slopes; /* (m, N): gamma and d gamma / d theta */
    const double *z, *zslopes;     /* (m, N): Z and d Z / d theta */
    const double *center, *scale;
    const double *scaled; /* (m, N): (states - center) / scale */
} cycle_t;

static inline void field(double mu, const double *y, double *f) {
    f[0] = y[1];
    f[1] = mu * (1.0 - y[0] * y[0]) * y[1] - y[0];
}

/* Periodic cubic Hermite interpolant of values/slopes at theta: value, d/dtheta, d2/dtheta2. */
static void hermite(int m, const double *v, const double *sl, double theta, double *val,
                    double *d1, double *d2) {
    double h = TWO_PI / m;
    double u = fmod(theta, TWO_PI);
    if (u < 0) u += TWO_PI;
    u /= h;
    int i = (int)floor(u);
    if (i < 0) i = 0;
    if (i > m - 1) i = m - 1;
    double s = u - i;
    int j = (i + 1) % m;
    double s2 = s * s, s3 = s2 * s;
    for (int q = 0; q < N; q++) {
        double p0 = v[i * N + q], p1 = v[j * N + q];
        double m0 = sl[i * N + q] * h, m1 = sl[j * N + q] * h;
        val[q] = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 +
                 (s3 - s2) * m1;
        if (d1)
            d1[q] = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * p1 +
                     (3 * s2 - 2 * s) * m1) / h;
        if (d2)
            d2[q] = ((12 * s - 6) * p0 + (6 * s - 4) * m0 + (-12 * s + 6) * p1 + (6 * s - 2) * m1) /
                    (h * h);
    }
}

/* Nearest cycle phase of y (scaled coordinates): returns theta, writes gamma(theta) and the
 * scaled distance. */
static double project(const cycle_t *cy, const double *y, double *g, double *dist) {
    int m = cy->m, st = cy->stride;
    double u[N];
    for (int q = 0; q < N; q++) u[q] = (y[q] - cy->center[q]) / cy->scale[q];
    int best = 0;
    double bd = INFINITY;
    for (int j = 0; j < m; j += st) {
        double d2 = 0;
        for (int q = 0; q < N; q++) {
            double e = cy->scaled[j * N + q] - u[q];
            d2 += e * e;
        }
        if (d2 < bd) { bd = d2; best = j; }
    }
    if (st > 1) {
        int j0 = best;
        bd = INFINITY;
        for (int o = -st; o <= st; o++) {
            int j = ((j0 + o) % m + m) % m;
            double d2 = 0;
            for (int q = 0; q < N; q++) {
                double e = cy->scaled[j * N + q] - u[q];
                d2 += e * e;
            }
            if (d2 < bd) { bd = d2; best = j; }
        }
    }
    double h = TWO_PI / m, theta = best * h;
    double w[N];
    for (int q = 0; q < N; q++) w[q] = 1.0 / (cy->scale[q] * cy->scale[q]);
    for (int it = 0; it < 4; it++) {
        double v[N], g1[N], g2[N];
        hermite(m, cy->states, cy->slopes, theta, v, g1, g2);
        double f = 0, gg = 0, rg = 0;
        for (int q = 0; q < N; q++) {
            double r = v[q] - y[q];
            f += w[q] * r * g1[q];
            gg += w[q] * g1[q] * g1[q];
            rg += w[q] * r * g2[q];
        }
        double fp = gg + rg;
        if (!(fp > 0)) fp = gg; /* Gauss-Newton where the curvature term wins */
        double step = fp > 0 ? f / fp : 0.0;
        if (step > h) step = h;
        if (step < -h) step = -h;
        theta -= step;
    }
    theta = fmod(theta, TWO_PI);
    if (theta < 0) theta += TWO_PI;
    hermite(m, cy->states, cy->slopes, theta, g, 0, 0);
    double d2 = 0;
    for (int q = 0; q < N; q++) {
        double e = (y[q] - g[q]) / cy->scale[q];
        d2 += e * e;
    }
    *dist = sqrt(d2);
    return theta;
}

static inline double wrap(double x) {
    double r = fmod(x + M_PI, TWO_PI);
    if (r < 0) r += TWO_PI;
    return r - M_PI;
}

/* Lanes of L points per thread, each with its own step size, time and period count (as in
 * `_kernel`): the Runge-Kutta stages are computed for all L lanes at once (loops over the lane
 * index, which the compiler turns into SIMD), everything else lane by lane. A lane whose point has
 * a status takes the next point of the batch at once. */
#define L 8

typedef struct {
    int idx;                    /* point index, -1: idle */
    int kp;                     /* periods done */
    long steps, total;
    double t, dt, est, dist, moved, qq;
    double y_prev[N];
} lane_t;

typedef struct {
    const tableau_t *tb;
    const cycle_t *cy;
    double mu, T, omega, rtol, atol, phase_tol, rho2, d_floor, escape_radius, escape_speed, dt0;
    int max_periods;
    long max_steps;
    const double *y0s;
    double *phase, *time;
    int *status;
    long *steps;
} job_t;

static void finish(const job_t *jb, lane_t *ln, int status, double ph) {
    jb->status[ln->idx] = status;
    jb->phase[ln->idx] = ph;
    jb->time[ln->idx] = ln->t;
    jb->steps[ln->idx] = ln->total;
    ln->idx = -1;
}

/* Period checkpoint of one lane at t = (kp + 1) T; returns 1 if the point has a status. */
static int checkpoint(const job_t *jb, lane_t *ln, const double *y) {
    const cycle_t *cy = jb->cy;
    const double *sc = cy->scale;
    double g[N], d, zt[N];
    double theta = project(cy, y, g, &d);
    hermite(cy->m, cy->z, cy->zslopes, theta, zt, 0, 0);
    double lin = theta - jb->omega * ln->t;
    for (int q = 0; q < N; q++) lin += zt[q] * (y[q] - g[q]);
    double e_new = fmod(lin, TWO_PI);
    if (e_new < 0) e_new += TWO_PI;
    double diff = fabs(wrap(e_new - ln->est));
    double obs = d / (ln->dist > 0 ? ln->dist : 1.0);
    obs *= obs;
    double r = d <= jb->d_floor ? jb->rho2 : fmax(jb->rho2, obs);
    double tail = r < 0.999 ? diff * r / (1.0 - r) : INFINITY;
    int conv = ln->kp >= 1 && d <= 1e-3 && diff < 1e-3 && tail <= jb->phase_tol;
    double mv = 0;
    for (int q = 0; q < N; q++) mv = fmax(mv, fabs(y[q] - ln->y_prev[q]) / sc[q]);
    double qn = mv / (ln->moved > 0 ? ln->moved : INFINITY);
    int geometric = ln->kp >= 2 && qn < 0.9 && ln->qq < 0.9;
    double remaining = mv * qn / (1.0 - fmin(qn, 0.9));
    if (conv) { finish(jb, ln, 0, e_new); return 1; }
    if (d > 1e-2 && (mv <= 1e-10 || (geometric && remaining <= 1e-3 * d))) {
        finish(jb, ln, 4, NAN);
        return 1;
    }
    if (ln->kp + 1 >= jb->max_periods) { finish(jb, ln, 1, NAN); return 1; }
    ln->est = e_new; ln->dist = d; ln->moved = mv; ln->qq = qn;
    for (int q = 0; q < N; q++) ln->y_prev[q] = y[q];
    ln->kp++;
    ln->steps = 0;
    return 0;
}

static void run_lanes(const job_t *jb, int npts, int *next) {
    const tableau_t *tb = jb->tb;
    const double *sc = jb->cy->scale;
    lane_t ln[L];
    double y[N][L], f[N][L], k[NS][N][L], yt[N][L], y1[N][L], err[N][L], h[L];
    int active = 0;
    for (int l = 0; l < L; l++) {
        ln[l].idx = -1;
        for (int q = 0; q < N; q++) y[q][l] = f[q][l] = 0.0;
    }
    for (;;) {
        /* Refill idle lanes. */
        for (int l = 0; l < L; l++) {
            if (ln[l].idx >= 0) continue;
            int p;
#pragma omp atomic capture
            p = (*next)++;
            if (p >= npts) continue;
            lane_t *a = &ln[l];
            a->idx = p; a->kp = 0; a->steps = a->total = 0;
            a->t = 0; a->dt = jb->dt0; a->est = a->dist = a->moved = a->qq = NAN;
            double y0[N], f0[N];
            for (int q = 0; q < N; q++) y0[q] = a->y_prev[q] = jb->y0s[p * N + q];
            field(jb->mu, y0, f0);
            for (int q = 0; q < N; q++) { y[q][l] = y0[q]; f[q][l] = f0[q]; }
        }
        active = 0;
        for (int l = 0; l < L; l++) {
            if (ln[l].idx >= 0) {
                active = 1;
                h[l] = fmin(ln[l].dt, (ln[l].kp + 1) * jb->T - ln[l].t);
            } else {
                h[l] = 0.0;
            }
        }
        if (!active) return;
        /* The stages, all lanes at once. */
        for (int q = 0; q < N; q++)
            for (int l = 0; l < L; l++) k[0][q][l] = f[q][l];
        for (int i = 1; i < NS; i++) {
            for (int q = 0; q < N; q++) {
                for (int l = 0; l < L; l++) {
                    double s = 0;
                    for (int j = 0; j < i; j++) s += tb->a[i * NS + j] * k[j][q][l];
                    yt[q][l] = y[q][l] + h[l] * s;
                }
            }
            for (int l = 0; l < L; l++) {
                k[i][0][l] = yt[1][l];
                k[i][1][l] = jb->mu * (1.0 - yt[0][l] * yt[0][l]) * yt[1][l] - yt[0][l];
            }
        }
        for (int q = 0; q < N; q++) {
            for (int l = 0; l < L; l++) {
                double s = 0, e = 0;
                for (int j = 0; j < NS; j++) {
                    s += tb->bs[j] * k[j][q][l];
                    e += tb->be[j] * k[j][q][l];
                }
                y1[q][l] = y[q][l] + h[l] * s;
                err[q][l] = h[l] * e;
            }
        }
        /* Control, lane by lane. */
        for (int l = 0; l < L; l++) {
            lane_t *a = &ln[l];
            if (a->idx < 0) continue;
            double t_end = (a->kp + 1) * jb->T, hh = h[l];
            int clipped = hh < a->dt;
            double f1[N], en = 0;
            int finite = 1;
            for (int q = 0; q < N; q++) {
                f1[q] = tb->fsal ? k[NS - 1][q][l] : 0.0;
            }
            if (!tb->fsal) {
                double yy[N];
                for (int q = 0; q < N; q++) yy[q] = y1[q][l];
                field(jb->mu, yy, f1);
            }
            for (int q = 0; q < N; q++) {
                double w = jb->atol * sc[q] + jb->rtol * fmax(fabs(y[q][l]), fabs(y1[q][l]));
                double r = fabs(err[q][l]) / w;
                if (r > en || isnan(r)) en = r;
                if (!isfinite(y1[q][l]) || !isfinite(f1[q])) finite = 0;
            }
            if (!finite || !isfinite(en)) en = INFINITY;
            a->steps++;
            a->total++;
            int accept = en <= 1.0;
            double base = en > 0 ? en : 1e-300;
            double fac = 0.9 * (tb->order == 8.0 ? 1.0 / sqrt(sqrt(sqrt(base)))
                                                 : pow(base, -1.0 / tb->order));
            if (accept) fac = fmin(fmax(fac, 1.0), 10.0);
            else fac = fmin(fmax(fac, 0.2), 0.9);
            double ndt = (accept && clipped) ? a->dt : hh * fac;
            if (accept) {
                a->t = clipped ? t_end : a->t + hh;
                double away = 0, fast = 0;
                for (int q = 0; q < N; q++) {
                    y[q][l] = y1[q][l];
                    f[q][l] = f1[q];
                    away = fmax(away, fabs(y[q][l] - jb->cy->center[q]) / sc[q]);
                    fast = fmax(fast, fabs(f[q][l]) / sc[q]);
                }
                if (away > jb->escape_radius || fast > jb->escape_speed) {
                    finish(jb, a, 2, NAN); /* DIVERGED */
                    continue;
                }
            }
            a->dt = ndt;
            if (a->steps >= jb->max_steps || a->dt < 1e-12 * jb->T) {
                finish(jb, a, 5, NAN); /* SOLVER_FAILED */
                continue;
            }
            if (a->t >= t_end) {
                double yy[N];
                for (int q = 0; q < N; q++) yy[q] = y[q][l];
                checkpoint(jb, a, yy);
            }
        }
    }
}

/* The whole batch: npts points (npts, N) in y0s; writes phase, status, time and step counts. */
int peer_phase(int npts, const double *y0s, int ns, const double *a, const double *c,
               const double *bs, const double *be, int fsal, double order, int m, int stride,
               const double *states, const double *slopes, const double *z, const double *zslopes,
               const double *center, const double *scale, double mu, double T, double omega,
               double rtol, double atol, double phase_tol, double rho2, double escape_radius,
               double escape_speed, int max_periods, long max_steps, double dt0, int threads,
               double *phase, int *status, double *time, long *steps) {
    if (ns != NS) return -1;
    tableau_t tb = {ns, a, c, bs, be, fsal, order};
    double *scaled = malloc(sizeof(double) * m * N);
    if (!scaled) return -2;
    for (int j = 0; j < m; j++)
        for (int q = 0; q < N; q++) scaled[j * N + q] = (states[j * N + q] - center[q]) / scale[q];
    cycle_t cy = {m, stride, states, slopes, z, zslopes, center, scale, scaled};
    double d_floor = fmax(1e-2 * sqrt(phase_tol), 10 * fmax(rtol, atol));
    job_t jb = {&tb, &cy, mu, T, omega, rtol, atol, phase_tol, rho2, d_floor, escape_radius,
                escape_speed, dt0, max_periods, max_steps, y0s, phase, time, status, steps};
    int next = 0;
#pragma omp parallel num_threads(threads)
    run_lanes(&jb, npts, &next);
    free(scaled);
    return 0;
}
