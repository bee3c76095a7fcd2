/* The simulator's event loop for hybrid models whose modes, guards and resets are affine
 * (vhop_casadi/compiled.py builds the matrices, compiles this file once and calls it).
 *
 * In a mode, zeta = [x, c, s, 1, v, sigma] obeys dzeta/dt = Abar zeta exactly: c, s the
 * clock, v the input interpolated linearly between samples, sigma its slope. A whole sample
 * interval is one product with E = expm(Abar h); a part of one (to an event, or after it) is
 * expm(Abar tau) zeta by a Taylor series of the balanced matrix on sub-steps with
 * ||B|| tau_sub <= 1/2. Events are
 * found, located and applied as in simulate.py's Python loop (the reference this file is
 * tested against): a guard fires when it goes from > 0 to <= 0; in an interval being
 * resolved, a guard at <= 0 at both ends (just reset onto it) is probed on 16 sub-intervals
 * for a short bounce.
 */
#include <math.h>
#include <string.h>

#define NA_MAX 64
#define N_PROBE 16

enum { OK = 0, ZENO = 1, EVENTS_FULL = 2, BAD_SIZE = 3 };

typedef struct {
    int n, na, n_modes, n_tr;
    const double *E, *B, *scale, *norm, *L, *R, *r;
    const int *src, *dst;
    double wp;
} Model;

/* out = expm(Abar_m tau) z = D expm(B tau) D^-1 z, B = D^-1 Abar D balanced (its norm near
 * the spectral radius: the VHOP's toe rows are 1e5 in the raw matrix, 400 balanced) */
static void partial(const Model *M, int m, const double *z, double tau, double *out) {
    int na = M->na, nsub, i, j, p;
    const double *B = M->B + (size_t)m * na * na, *D = M->scale + (size_t)m * na;
    double w[NA_MAX], term[NA_MAX], nxt[NA_MAX], dt;
    if (tau <= 0.0) {
        memcpy(out, z, sizeof(double) * na);
        return;
    }
    for (i = 0; i < na; i++) w[i] = z[i] / D[i];
    nsub = (int)ceil(M->norm[m] * tau / 0.5);
    if (nsub < 1) nsub = 1;
    dt = tau / nsub;
    for (int s = 0; s < nsub; s++) {
        memcpy(term, w, sizeof(double) * na);
        for (p = 1; p <= 24; p++) {
            double big = 0.0, size = 0.0;
            for (i = 0; i < na; i++) {
                double acc = 0.0;
                for (j = 0; j < na; j++) acc += B[i * na + j] * term[j];
                nxt[i] = acc * dt / p;
            }
            for (i = 0; i < na; i++) {
                term[i] = nxt[i];
                w[i] += nxt[i];
                if (fabs(nxt[i]) > big) big = fabs(nxt[i]);
                if (fabs(w[i]) > size) size = fabs(w[i]);
            }
            if (big <= 1e-18 * size) break;
        }
    }
    for (i = 0; i < na; i++) out[i] = w[i] * D[i];
}

static double dot(const double *a, const double *b, int n) {
    double s = 0.0;
    for (int i = 0; i < n; i++) s += a[i] * b[i];
    return s;
}

/* zeta at time t from the state, the clock and the input's value and slope */
static void make_zeta(const Model *M, const double *x, double t, double ua, double sigma,
                      double *z) {
    int n = M->n;
    memcpy(z, x, sizeof(double) * n);
    z[n] = cos(M->wp * t);
    z[n + 1] = sin(M->wp * t);
    z[n + 2] = 1.0;
    z[n + 3] = ua;
    z[n + 4] = sigma;
}

/* guard of transition q after tau from zeta z (mode m) */
static double guard_after(const Model *M, int m, int q, const double *z, double tau) {
    double w[NA_MAX];
    partial(M, m, z, tau, w);
    return dot(M->L + (size_t)q * M->na, w, M->na);
}

/* the root of the guard in (lo, hi]: bisection with secant steps (Illinois), to 1e-15 s */
static double locate(const Model *M, int m, int q, const double *z, double lo, double hi) {
    double glo = guard_after(M, m, q, z, lo), ghi = guard_after(M, m, q, z, hi);
    int side = 0;
    for (int it = 0; it < 200 && hi - lo > 1e-15; it++) {
        double mid = (glo - ghi) != 0.0 ? hi - ghi * (hi - lo) / (ghi - glo) : 0.5 * (lo + hi);
        if (!(mid > lo && mid < hi)) mid = 0.5 * (lo + hi);
        double g = guard_after(M, m, q, z, mid);
        if (g > 0.0) {
            lo = mid;
            glo = g;
            if (side == -1) ghi *= 0.5;
            side = -1;
        } else {
            hi = mid;
            ghi = g;
            if (side == 1) glo *= 0.5;
            side = 1;
        }
    }
    return hi;
}

/* Simulate n_samples samples. X (n_samples x n) holds x0 in its first row, modes[0] the
 * first mode. Events are written to ev_* (at most max_events). Returns OK, ZENO (k_stop:
 * the sample interval where it happened, events so far written) or EVENTS_FULL. */
int event_loop(int n, int n_modes, int n_tr, const double *E, const double *B,
               const double *scale, const double *norm, const int *src, const int *dst,
               const double *L, const double *R, const double *r, const double *u, int n_samples,
               double h,
               double t0, double wp, double period, int max_events_per_period, double *X,
               signed char *modes, int max_events, double *ev_t, int *ev_q, double *ev_xm,
               double *ev_xp, int *n_events, int *k_stop) {
    Model M = {n, n + 5, n_modes, n_tr, E, B, scale, norm, L, R, r, src, dst, wp};
    int na = n + 5, mode = modes[0], ne = 0;
    double z[NA_MAX], ze[NA_MAX], x[NA_MAX], xm[NA_MAX];
    if (na > NA_MAX) return BAD_SIZE;
    *n_events = 0;
    *k_stop = 0;
    memcpy(x, X, sizeof(double) * n);
    for (int k = 0; k < n_samples - 1; k++) {
        double ta = t0 + k * h, ua = u[k], sigma = (u[k + 1] - u[k]) / h, dt = h;
        for (;;) {
            make_zeta(&M, x, ta, ua, sigma, z);
            if (dt == h) {
                const double *Em = E + (size_t)mode * na * na;
                for (int i = 0; i < na; i++) ze[i] = dot(Em + i * na, z, na);
            } else {
                partial(&M, mode, z, dt, ze);
            }
            int best = -1, crossed = dt < h;
            double best_tau = 0.0;
            /* a whole interval is resolved only when some guard crosses in it (as the Python
             * loop scans samples first); after an event, every guard is looked at */
            for (int q = 0; q < n_tr && !crossed; q++) {
                const double *Lq = L + (size_t)q * na;
                crossed = src[q] == mode && dot(Lq, z, na) > 0.0 && dot(Lq, ze, na) <= 0.0;
            }
            for (int q = 0; q < n_tr && crossed; q++) {
                if (src[q] != mode) continue;
                const double *Lq = L + (size_t)q * na;
                double g0 = dot(Lq, z, na), g1 = dot(Lq, ze, na), lo = 0.0;
                if (g0 <= 0.0 && g1 <= 0.0) {
                    /* just reset onto this guard: a crossing can still follow (a bounce) */
                    int pos = -1, later = 0;
                    for (int j = 1; j <= N_PROBE; j++) {
                        double g = guard_after(&M, mode, q, z, dt * j / N_PROBE);
                        if (pos < 0 && g > 0.0) pos = j;
                        else if (pos >= 0 && g <= 0.0) later = 1;
                    }
                    if (pos < 0 || !later) continue;
                    lo = dt * pos / N_PROBE;
                } else if (!(g0 > 0.0 && g1 <= 0.0)) {
                    continue;
                }
                double tau = locate(&M, mode, q, z, lo, dt);
                if (best < 0 || tau < best_tau) {
                    best = q;
                    best_tau = tau;
                }
            }
            if (best < 0) {
                memcpy(x, ze, sizeof(double) * n);
                break;
            }
            if (ne >= max_events) {
                *k_stop = k;
                *n_events = ne;
                return EVENTS_FULL;
            }
            partial(&M, mode, z, best_tau, ze);
            memcpy(xm, ze, sizeof(double) * n);
            const double *Rq = R + (size_t)best * n * n, *rq = r + (size_t)best * n;
            for (int i = 0; i < n; i++) x[i] = dot(Rq + i * n, xm, n) + rq[i];
            double te = ta + best_tau;
            ev_t[ne] = te;
            ev_q[ne] = best;
            memcpy(ev_xm + (size_t)ne * n, xm, sizeof(double) * n);
            memcpy(ev_xp + (size_t)ne * n, x, sizeof(double) * n);
            ne++;
            /* more than max_events_per_period events within one period ending at te */
            int within = 0;
            for (int e = ne - 1; e >= 0 && ev_t[e] >= te - period; e--) within++;
            if (within > max_events_per_period) {
                *k_stop = k;
                *n_events = ne;
                return ZENO;
            }
            mode = dst[best];
            ua += sigma * best_tau;
            ta = te;
            dt -= best_tau;
        }
        memcpy(X + (size_t)(k + 1) * n, x, sizeof(double) * n);
        modes[k + 1] = (signed char)mode;
    }
    *n_events = ne;
    *k_stop = n_samples - 1;
    return OK;
}
