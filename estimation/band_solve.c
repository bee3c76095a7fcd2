/* The estimator's band routines (see estimation/solvers.py and estimation/band_kernels.py):
 * triangular solves with an upper banded Cholesky factor U, eight right-hand sides at a
 * time, the factor's panel in cache for all of them; the scatter of a penalty's entries into
 * the band; the real band unfolded from the complex one; the banded Cholesky factor of a
 * narrow band (four rows at a time); the complex Gram band A^H A of a sparse A.
 *
 * cb: U in LAPACK's upper band storage, (u + 1) x n, column-major: U[i, j] at
 * cb[u + i - j + j (u + 1)] for j - u <= i <= j. x: n x n_cols right-hand sides, row-major
 * with ld doubles from row to row; a chunk is W of them side by side, so the inner loops run
 * over W contiguous doubles (vectorised) and one band entry serves them all; the last chunk
 * takes what is left in blocks of 4, 2 and 1, so no right-hand side is padded.
 * Four partial sums per row break the chain of dependent multiply-adds. Where the
 * compiler can, the two kernels are built for AVX-512, AVX2 + FMA and plain x86-64 and the
 * CPU's best is picked at load time (on the 520k-unknown benchmark, 32 right-hand sides:
 * 5 ms per right-hand side against 12 ms for plain x86-64 and 38 ms for LAPACK's tbtrs).
 */
#include <math.h>
#include <stddef.h>

#if defined(__x86_64__) && ((defined(__clang__) && __clang_major__ >= 14) || \
                            (!defined(__clang__) && defined(__GNUC__) && __GNUC__ >= 11))
#define CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define CLONES
#endif

#define W 8

/* rows [s, e) of x <- U^-T x for the wc <= W right-hand sides at x, rows before s already
 * solved; inlined with wc = W for whole chunks (the loops then vectorise) */
static inline __attribute__((always_inline)) void forward_block(int s, int e, int u,
                                                                const double *cb, double *x,
                                                                size_t ld, int wc)
{
    for (int j = s; j < e; j++) {
        const double *col = cb + (size_t)j * (u + 1) + u - j;  /* col[i] = U[i, j] */
        double acc0[W], acc1[W] = {0}, acc2[W] = {0}, acc3[W] = {0};
        for (int c = 0; c < wc; c++) acc0[c] = x[j * ld + c];
        int i = j - u > 0 ? j - u : 0;
        for (; i + 3 < j; i += 4) {
            const double *xi = x + i * ld;
            double a0 = col[i], a1 = col[i + 1], a2 = col[i + 2], a3 = col[i + 3];
            for (int c = 0; c < wc; c++) {
                acc0[c] -= a0 * xi[c];
                acc1[c] -= a1 * xi[ld + c];
                acc2[c] -= a2 * xi[2 * ld + c];
                acc3[c] -= a3 * xi[3 * ld + c];
            }
        }
        for (; i < j; i++) {
            const double *xi = x + i * ld;
            for (int c = 0; c < wc; c++) acc0[c] -= col[i] * xi[c];
        }
        double d = 1.0 / col[j];
        for (int c = 0; c < wc; c++)
            x[j * ld + c] = (acc0[c] + ((acc1[c] + acc2[c]) + acc3[c])) * d;
    }
}

/* rows [s, e) of x <- U^-1 x for the wc <= W right-hand sides at x, rows from e on already
 * solved */
static inline __attribute__((always_inline)) void backward_block(int s, int e, int n, int u,
                                                                 const double *cb, double *x,
                                                                 size_t ld, int wc)
{
    for (int i = e - 1; i >= s; i--) {
        const double *row = cb + u + i;  /* U[i, j] = row[j u] */
        double acc0[W], acc1[W] = {0}, acc2[W] = {0}, acc3[W] = {0};
        for (int c = 0; c < wc; c++) acc0[c] = x[i * ld + c];
        int j1 = i + u < n - 1 ? i + u : n - 1;
        int j = i + 1;
        for (; j + 3 <= j1; j += 4) {
            const double *xj = x + j * ld;
            double a0 = row[(size_t)j * u], a1 = row[(size_t)(j + 1) * u];
            double a2 = row[(size_t)(j + 2) * u], a3 = row[(size_t)(j + 3) * u];
            for (int c = 0; c < wc; c++) {
                acc0[c] -= a0 * xj[c];
                acc1[c] -= a1 * xj[ld + c];
                acc2[c] -= a2 * xj[2 * ld + c];
                acc3[c] -= a3 * xj[3 * ld + c];
            }
        }
        for (; j <= j1; j++) {
            const double *xj = x + j * ld;
            for (int c = 0; c < wc; c++) acc0[c] -= row[(size_t)j * u] * xj[c];
        }
        double d = 1.0 / cb[(size_t)i * (u + 1) + u];
        for (int c = 0; c < wc; c++)
            x[i * ld + c] = (acc0[c] + ((acc1[c] + acc2[c]) + acc3[c])) * d;
    }
}

CLONES static void forward_rows(int s, int e, int u, const double *cb, double *x, size_t ld,
                                int wc)
{
    switch (wc) {  /* constant widths, each vectorised: 8, then 4, 2, 1 for what is left */
    case W: forward_block(s, e, u, cb, x, ld, W); break;
    case 4: forward_block(s, e, u, cb, x, ld, 4); break;
    case 2: forward_block(s, e, u, cb, x, ld, 2); break;
    default: forward_block(s, e, u, cb, x, ld, 1);
    }
}

CLONES static void backward_rows(int s, int e, int n, int u, const double *cb, double *x,
                                size_t ld, int wc)
{
    switch (wc) {  /* constant widths, each vectorised: 8, then 4, 2, 1 for what is left */
    case W: backward_block(s, e, n, u, cb, x, ld, W); break;
    case 4: backward_block(s, e, n, u, cb, x, ld, 4); break;
    case 2: backward_block(s, e, n, u, cb, x, ld, 2); break;
    default: backward_block(s, e, n, u, cb, x, ld, 1);
    }
}

/* the columns of the next block when `left` remain: W, else the largest of 4, 2, 1 */
static int chunk(int left) { return left >= W ? W : left >= 4 ? 4 : left >= 2 ? 2 : 1; }

/* which: 1 forward (U^T y = x), 2 backward (U x = y), 3 both; panel: columns per pass.
 * x: n x n_cols, ld >= n_cols; the columns go W at a time, then 4, 2, 1 (see chunk). */
int band_solve(int n, int u, const double *cb, double *x, int n_cols, int ld, int which,
               int panel)
{
    if (n < 1 || u < 0 || n_cols < 0 || ld < n_cols || panel < 1 || which < 1 || which > 3)
        return 1;
    if (which & 1)
        for (int s = 0; s < n; s += panel) {
            int e = s + panel < n ? s + panel : n;
            for (int c = 0; c < n_cols; c += chunk(n_cols - c))
                forward_rows(s, e, u, cb, x + c, ld, chunk(n_cols - c));
        }
    if (which & 2)
        for (int e = n; e > 0; e -= panel) {
            int s = e - panel > 0 ? e - panel : 0;
            for (int c = 0; c < n_cols; c += chunk(n_cols - c))
                backward_rows(s, e, n, u, cb, x + c, ld, chunk(n_cols - c));
        }
    return 0;
}

int band_solve_width(void) { return W; }

/* Upper banded Cholesky K = U^T U in place (cb as above, K's upper band in, U out), four
 * rows of U at a time: the rows of a block, each with the updates of the block's earlier
 * rows, then one pass over the trailing triangle with all four (a load and a store of each
 * entry per four multiply-adds). LAPACK's pbtrf makes many small BLAS calls per block on a
 * band this narrow: about twice as slow at the estimator's u 40 (benchmarks/bench_factor.py);
 * from u ~ 160 on it is as fast or faster, and solvers.py calls it above u 128. Returns 0,
 * or j + 1 when the pivot of row j is not positive (LAPACK's info), or -1 for u >
 * BAND_CHOLESKY_MAX_U. */
#define BAND_CHOLESKY_MAX_U 512
#define NB 4

#pragma GCC push_options
#pragma GCC optimize("O3")  /* the loops vectorise; no reassociation (no -ffast-math) */

/* rows j0 .. j0 + nb - 1 of U; r[q][t] = U[j0 + q, j0 + q + t], 0 past the band's end */
static inline __attribute__((always_inline)) int block_rows(int n, int u, double *cb, size_t ld,
                                                             int j0, int nb,
                                                             double r[NB][BAND_CHOLESKY_MAX_U + NB])
{
    for (int q = 0; q < nb; q++) {
        int jq = j0 + q;
        int m = n - 1 - jq < u ? n - 1 - jq : u;
        for (int t = 0; t <= m; t++) {  /* A[jq, jq + t] less the block's earlier rows */
            double acc = 0.0;
            for (int p = 0; p < q; p++) acc += r[p][q - p] * r[p][q - p + t];
            cb[(size_t)(jq + t) * ld + u - t] -= acc;
        }
        double a = cb[(size_t)jq * ld + u];
        if (!(a > 0.0)) return jq + 1;
        double d = sqrt(a), inv = 1.0 / d;
        cb[(size_t)jq * ld + u] = d;
        r[q][0] = d;
        for (int t = 1; t <= m; t++) {
            double *p = cb + (size_t)(jq + t) * ld + u - t;
            *p *= inv;
            r[q][t] = *p;
        }
        for (int t = m + 1; t < u + NB; t++) r[q][t] = 0.0;
    }
    return 0;
}

CLONES int band_cholesky(int n, int u, double *cb)
{
    double r[NB][BAND_CHOLESKY_MAX_U + NB];
    if (n < 0 || u < 0 || u > BAND_CHOLESKY_MAX_U) return -1;
    size_t ld = (size_t)u + 1;
    for (int j = 0; j < n; j += NB) {
        int nb = n - j < NB ? n - j : NB;
        int info = block_rows(n, u, cb, ld, j, nb, r);
        if (info || nb < NB) return info;  /* nothing trails the last rows */
        /* A[i, k] -= sum_q U[j + q, i] U[j + q, k] for j + NB <= i <= k, k - i <= u */
        int k1 = j + NB - 1 + u < n - 1 ? j + NB - 1 + u : n - 1;
        const double *r0 = r[0] - j, *r1 = r[1] - (j + 1), *r2 = r[2] - (j + 2),
                     *r3 = r[3] - (j + 3);
        for (int k = j + NB; k <= k1; k++) {
            double *ck = cb + (size_t)k * ld + u - k;  /* ck[i] = A[i, k] */
            double u0 = r0[k], u1 = r1[k], u2 = r2[k], u3 = r3[k];
            int top = k - u > j + NB ? k - u : j + NB;
            for (int i = top; i <= k; i++)
                ck[i] -= ((r0[i] * u0 + r1[i] * u1) + r2[i] * u2) + r3[i] * u3;
        }
    }
    return 0;
}

#pragma GCC pop_options


/* flat[at[i]] += alpha v[i]: a penalty's entries added into the band (positions distinct) */
void band_scatter_add(double *flat, const long long *at, const double *v, double alpha, long long n)
{
    for (long long i = 0; i < n; i++) flat[at[i]] += alpha * v[i];
}

/* The real band (u + 1 rows, column-major, n_t columns) of a Hermitian matrix kept as its
 * complex upper band bc (uc + 1 rows, column-major, re and im interleaved): real column
 * c = q + d of out column q is part c % 2 of complex column c / 2, whose entries
 * [[re, -im], [im, re]] fill rows top.. u of the real band; the rows above are 0. */
void band_unfold(double *out, const double *bc, int u, int uc, int top, long long n_t,
                 long long d)
{
    for (long long q = 0; q < n_t; q++) {
        long long c = q + d;
        double *o = out + q * (u + 1);
        const double *z = bc + (c >> 1) * 2 * (uc + 1);
        if (c & 1) {
            for (int r = 0; r < top; r++) o[r] = 0.0;
            for (int i = 0; i <= uc; i++) {
                o[top + 2 * i] = -z[2 * i + 1];
                o[top + 2 * i + 1] = z[2 * i];
            }
        } else {
            for (int r = 0; r <= top; r++) o[r] = 0.0;
            for (int i = 0; i <= uc; i++) o[top + 1 + 2 * i] = z[2 * i];
            for (int i = 0; i < uc; i++) o[top + 2 + 2 * i] = z[2 * i + 1];
        }
    }
}

/* B += A^H A in complex upper band storage (uc + 1 rows, column-major, re and im
 * interleaved: K[i, j] at b[2 (uc + i - j + j (uc + 1))]) for the complex CSR matrix A of
 * n_rows rows (indptr, indices sorted within each row, data interleaved): each row adds
 * conj(a_p) a_q at (c_p, c_q) for its entries p <= q, rows in order. Returns 0, or 1 when a
 * row spans more than uc + 1 columns. */
int gram_band(long long n_rows, const long long *indptr, const int *indices, const double *data,
              int uc, double *b)
{
    for (long long r = 0; r < n_rows; r++) {
        long long p0 = indptr[r], p1 = indptr[r + 1];
        if (p1 > p0 && indices[p1 - 1] - indices[p0] > uc) return 1;
        for (long long q = p0; q < p1; q++) {
            double qr = data[2 * q], qi = data[2 * q + 1];
            long long cq = indices[q];
            double *col = b + 2 * ((long long)uc - cq + cq * (uc + 1LL));  /* col[2 c] = K[c, cq] */
            for (long long p = p0; p <= q; p++) {
                double pr = data[2 * p], pi = data[2 * p + 1];
                long long c = indices[p];
                col[2 * c] += pr * qr + pi * qi;
                col[2 * c + 1] += pr * qi - pi * qr;
            }
        }
    }
    return 0;
}
