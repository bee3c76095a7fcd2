/* Triangular solves with an upper banded Cholesky factor U, eight right-hand sides at a
 * time, the factor's panel in cache for all of them (see estimation/solvers.py); and the
 * scatter of a penalty's entries into the band.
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
