/* A primal-dual interior-point method for small semidefinite programs: the controller's
 * solver for (31) (built by setup.py, called through ctypes by fmu_controller/ipm.py; built
 * and run on Linux x86-64, and in the native controller FMU as a win64 DLL under Wine).
 *
 *     minimise  cᵀx   subject to   G x + s = h,   s ∈ K = S₊^{n_1} × … × S₊^{n_p}
 *
 * with G given column by column (compressed sparse columns, as Clarabel takes it). A block
 * of size 1 is a nonnegative scalar. Vectors of the blocks are in Clarabel's svec: the upper
 * triangle column by column, off-diagonal entries times √2, so that the svec inner product
 * is the trace inner product. The dual is: maximise −hᵀz, Gᵀz + c = 0, z ∈ K.
 *
 * The method is the infeasible-start, Nesterov–Todd scaled predictor-corrector iteration of
 * Vandenberghe, "The CVXOPT linear and quadratic cone program solvers" (2010), sections 4–6,
 * for dense blocks of at most MAX_N rows:
 *   - NT scaling of a block: S = R Λ Rᵀ, Z = R⁻ᵀ Λ R⁻¹, Λ = diag(λ). Scaled quantities
 *     carry a tilde: s̃ = R⁻¹ S R⁻ᵀ, z̃ = Rᵀ Z R, Ĝ_j = R⁻¹ G_j R⁻ᵀ.
 *   - The Newton step solves, for right-hand sides r_x, r_z and the linearised
 *     complementarity λ∘(Δs̃ + Δz̃) = d (q: λ∘q = d),
 *         (ĜᵀĜ + δI) Δx = −r_x − Ĝᵀ(r̂_z + q),  Δz̃ = Ĝ Δx + r̂_z + q,  Δs̃ = q − Δz̃,
 *     with a static regularisation δ (Clarabel's static_regularization_constant plays the
 *     same part): the optimal Q of (31) is not unique, and ĜᵀĜ becomes singular on the
 *     optimal face. ĜᵀĜ is formed and factored in long double (a 64-bit mantissa on
 *     x86-64), and the corrector is refined against the unscaled Gᵀ Δz = −r_x.
 *   - The scaling is updated in the scaled space (their section 4.4), never recomputed from
 *     S and Z, which keeps it accurate as S Z → 0.
 * It claims only optimality. Any other outcome (iteration limit, a likely infeasible
 * problem, a failed factorisation) is returned as such, for the caller to hand the problem
 * to a general solver, which then decides.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define MAX_N 16   /* rows of a block */
#define MAX_VARS 64
#define MAX_SVEC (MAX_N * (MAX_N + 1) / 2)

enum { IPM_SOLVED = 0, IPM_MAX_ITER = 1, IPM_NUMERICAL = 2, IPM_INFEASIBLE = 3, IPM_BAD_INPUT = 4 };

typedef long double ext;

typedef struct {
    int n, d, off;  /* rows, svec length, first row in the svec vectors */
    int nvar;       /* variables that enter the block */
    int *var;       /* their indices, (nvar,) */
    double *Gm;     /* their matrices G_j, full and symmetric, (nvar, n, n) */
    int *nnz;       /* stored entries of each G_j, (nvar,) */
    int *ent;       /* the entries p·n + q of each, (nvar, n·n) */
    double *Gs;     /* the scaled Ĝ_j in svec, (nvar, d) */
    double Rinv[MAX_N * MAX_N], lam[MAX_N]; /* the scaling R⁻¹ and λ */
} Block;

typedef struct {
    int n, m, nb, nu;                   /* variables, rows, blocks, degree of K (Σ n_b) */
    Block *b;
    const int *colptr, *rowidx;         /* G in compressed sparse columns */
    const double *val, *h, *c;
    double delta;                       /* static regularisation of ĜᵀĜ */
} Problem;

/* ---- small dense kernels on row-major n×n matrices ------------------------------------ */

static void smat(int n, const double *v, double *M) { /* svec → full symmetric matrix */
    const double r = 1.0 / sqrt(2.0);
    int k = 0;
    for (int j = 0; j < n; j++)
        for (int i = 0; i <= j; i++, k++) {
            double a = (i == j) ? v[k] : v[k] * r;
            M[i * n + j] = a;
            M[j * n + i] = a;
        }
}

static void svec(int n, const double *M, double *v) { /* symmetric part of M → svec */
    const double r = sqrt(2.0);
    int k = 0;
    for (int j = 0; j < n; j++)
        for (int i = 0; i <= j; i++, k++) v[k] = (i == j) ? M[i * n + j] : 0.5 * r * (M[i * n + j] + M[j * n + i]);
}

/* C = op(A) op(B), op the transpose where the flag is set (each case its own loop, so that
 * the compiler can vectorise it) */
static void mul(int n, const double *A, int ta, const double *B, int tb, double *C) {
    memset(C, 0, sizeof(double) * n * n);
    if (!ta && !tb) {
        for (int i = 0; i < n; i++)
            for (int k = 0; k < n; k++) {
                const double a = A[i * n + k];
                for (int j = 0; j < n; j++) C[i * n + j] += a * B[k * n + j];
            }
    } else if (ta && !tb) {
        for (int k = 0; k < n; k++)
            for (int i = 0; i < n; i++) {
                const double a = A[k * n + i];
                for (int j = 0; j < n; j++) C[i * n + j] += a * B[k * n + j];
            }
    } else if (!ta) {
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double acc = 0.0;
                for (int k = 0; k < n; k++) acc += A[i * n + k] * B[j * n + k];
                C[i * n + j] = acc;
            }
    } else {
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double acc = 0.0;
                for (int k = 0; k < n; k++) acc += A[k * n + i] * B[j * n + k];
                C[i * n + j] = acc;
            }
    }
}

/* C = Aᵀ X A (ta = 1) or A X Aᵀ (ta = 0), X symmetric, C symmetrised */
static void congruence(int n, const double *A, int ta, const double *X, double *C) {
    double T[MAX_N * MAX_N];
    mul(n, X, 0, A, !ta, T);
    mul(n, A, ta, T, 0, C);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < i; j++) C[i * n + j] = C[j * n + i] = 0.5 * (C[i * n + j] + C[j * n + i]);
}

/* A = L Lᵀ, L lower, for A (n×n) in T; 0 if A ≻ 0. Made for double (the blocks, GᵀG) and
 * long double (ĜᵀĜ). */
#define DEFINE_CHOLESKY(NAME, T, SQRT)                                   \
    static int NAME(int n, const T *A, T *L) {                           \
        for (int i = 0; i < n * n; i++) L[i] = 0;                        \
        for (int j = 0; j < n; j++) {                                    \
            T d = A[j * n + j];                                          \
            for (int k = 0; k < j; k++) d -= L[j * n + k] * L[j * n + k]; \
            if (!(d > 0)) return 1;                                      \
            d = SQRT(d);                                                 \
            L[j * n + j] = d;                                            \
            int i = j + 1;                                               \
            for (; i + 1 < n; i += 2) { /* two rows side by side */      \
                T s0 = A[i * n + j], s1 = A[(i + 1) * n + j];            \
                for (int k = 0; k < j; k++) {                            \
                    s0 -= L[i * n + k] * L[j * n + k];                   \
                    s1 -= L[(i + 1) * n + k] * L[j * n + k];             \
                }                                                        \
                L[i * n + j] = s0 / d;                                   \
                L[(i + 1) * n + j] = s1 / d;                             \
            }                                                            \
            for (; i < n; i++) {                                         \
                T s = A[i * n + j];                                      \
                for (int k = 0; k < j; k++) s -= L[i * n + k] * L[j * n + k]; \
                L[i * n + j] = s / d;                                    \
            }                                                            \
        }                                                                \
        return 0;                                                        \
    }

/* y ← L⁻ᵀ L⁻¹ y for a Cholesky factor L in T, the substitutions carried out in T */
#define DEFINE_CHOL_SOLVE(NAME, T)                                       \
    static void NAME(int n, const T *L, double *y) {                     \
        T w[MAX_VARS];                                                   \
        int i = 0;                                                       \
        for (; i + 1 < n; i += 2) { /* rows i and i + 1 side by side */  \
            T s0 = y[i], s1 = y[i + 1];                                  \
            for (int k = 0; k < i; k++) {                                \
                s0 -= L[i * n + k] * w[k];                               \
                s1 -= L[(i + 1) * n + k] * w[k];                         \
            }                                                            \
            w[i] = s0 / L[i * n + i];                                    \
            s1 -= L[(i + 1) * n + i] * w[i];                             \
            w[i + 1] = s1 / L[(i + 1) * n + i + 1];                      \
        }                                                                \
        for (; i < n; i++) {                                             \
            T s = y[i];                                                  \
            for (int k = 0; k < i; k++) s -= L[i * n + k] * w[k];        \
            w[i] = s / L[i * n + i];                                     \
        }                                                                \
        for (i = n - 1; i >= 0; i--) {                                   \
            T s = w[i];                                                  \
            for (int k = i + 1; k < n; k++) s -= L[k * n + i] * w[k];    \
            w[i] = s / L[i * n + i];                                     \
        }                                                                \
        for (int r = 0; r < n; r++) y[r] = (double)w[r];                 \
    }

DEFINE_CHOLESKY(cholesky, double, sqrt)
DEFINE_CHOLESKY(cholesky_ext, ext, sqrtl)
DEFINE_CHOL_SOLVE(chol_solve, double)
DEFINE_CHOL_SOLVE(chol_solve_ext, ext)

/* One-sided Jacobi SVD (Hestenes) of an n×n M = U diag(s) Vᵀ: the singular values s and
 * Uᵀ (row i is the i-th left singular vector); V is not formed. The columns of M are worked
 * on as the rows of Mᵀ, which keeps each rotation in contiguous memory, and their squared
 * norms are kept and updated by each rotation. */
static int svd(int n, const double *M, double *s, double *Ut) {
    double nrm[MAX_N], Mt[MAX_N * MAX_N];
    for (int j = 0; j < n; j++)
        for (int k = 0; k < n; k++) Mt[j * n + k] = M[k * n + j];
    for (int j = 0; j < n; j++) {
        double a = 0.0;
        for (int k = 0; k < n; k++) a += Mt[j * n + k] * Mt[j * n + k];
        nrm[j] = a;
    }
    for (int sweep = 0; sweep < 60; sweep++) {
        double off = 0.0;
        for (int p = 0; p < n - 1; p++)
            for (int q = p + 1; q < n; q++) {
                double *mp = Mt + p * n, *mq = Mt + q * n;
                double a = nrm[p], b = nrm[q], g = 0.0;
                for (int k = 0; k < n; k++) g += mp[k] * mq[k];
                if (g == 0.0) continue;
                const double ab = sqrt(a * b);
                if (fabs(g) <= 1e-16 * ab) continue;
                off = fmax(off, fabs(g) / ab);
                double zeta = (b - a) / (2.0 * g);
                double t = (zeta >= 0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double cs = 1.0 / sqrt(1.0 + t * t), sn = cs * t;
                for (int k = 0; k < n; k++) {
                    double x = mp[k], y = mq[k];
                    mp[k] = cs * x - sn * y;
                    mq[k] = sn * x + cs * y;
                }
                nrm[p] = a - t * g;
                nrm[q] = b + t * g;
            }
        if (off <= 1e-15) {
            for (int j = 0; j < n; j++) { /* the norms afresh, not as updated */
                double a = 0.0;
                for (int k = 0; k < n; k++) a += Mt[j * n + k] * Mt[j * n + k];
                a = sqrt(a);
                if (!(a > 0.0)) return 1;
                s[j] = a;
                for (int k = 0; k < n; k++) Ut[j * n + k] = Mt[j * n + k] / a;
            }
            return 0;
        }
    }
    return 1;
}

/* Householder tridiagonalisation of a symmetric A (destroyed): diagonal d, subdiagonal e */
static void tridiagonal(int n, double *A, double *d, double *e) {
    for (int k = 0; k < n - 2; k++) {
        double alpha = 0.0;
        for (int i = k + 1; i < n; i++) alpha += A[i * n + k] * A[i * n + k];
        alpha = sqrt(alpha);
        if (alpha == 0.0) continue;
        if (A[(k + 1) * n + k] > 0) alpha = -alpha;
        double v[MAX_N] = {0}, p[MAX_N], w[MAX_N], vv = 0.0, pv = 0.0;
        v[k + 1] = A[(k + 1) * n + k] - alpha;
        for (int i = k + 2; i < n; i++) v[i] = A[i * n + k];
        for (int i = k + 1; i < n; i++) vv += v[i] * v[i];
        if (vv == 0.0) continue;
        double beta = 2.0 / vv; /* A ← H A H, H = I − β v vᵀ, on rows and columns k.. */
        for (int i = k; i < n; i++) {
            double s = 0.0;
            for (int j = k + 1; j < n; j++) s += A[i * n + j] * v[j];
            p[i] = beta * s;
        }
        for (int i = k + 1; i < n; i++) pv += p[i] * v[i];
        for (int i = k; i < n; i++) w[i] = p[i] - 0.5 * beta * pv * v[i];
        for (int i = k; i < n; i++)
            for (int j = k; j < n; j++) A[i * n + j] -= v[i] * w[j] + w[i] * v[j];
    }
    for (int i = 0; i < n; i++) {
        d[i] = A[i * n + i];
        e[i] = (i + 1 < n) ? A[(i + 1) * n + i] : 0.0;
    }
}

/* Eigenvalues of the tridiagonal (d, e) below x (Sturm count) */
static int below(int n, const double *d, const double *e, double x) {
    double q = 1.0;
    int count = 0;
    for (int i = 0; i < n; i++) {
        q = d[i] - x - (i > 0 ? e[i - 1] * e[i - 1] / q : 0.0);
        if (q == 0.0) q = -1e-300;
        count += q < 0.0;
    }
    return count;
}

/* A lower bound on the least eigenvalue of a symmetric A (destroyed), found by bisection to
 * a relative width rtol, and never above `cap` (the search stops once it is known that
 * λ_min ≥ cap, and returns cap). */
static double least_eig(int n, double *A, double cap, double rtol) {
    double d[MAX_N], e[MAX_N], lo = 0.0, hi = 0.0;
    tridiagonal(n, A, d, e);
    for (int i = 0; i < n; i++) { /* Gershgorin */
        double r = fabs(e[i]) + (i > 0 ? fabs(e[i - 1]) : 0.0);
        if (i == 0 || d[i] - r < lo) lo = d[i] - r;
        if (i == 0 || d[i] + r > hi) hi = d[i] + r;
    }
    if (lo >= cap) return cap;
    if (hi > cap) {
        if (below(n, d, e, cap) == 0) return cap;
        hi = cap;
    }
    double scale = fmax(fabs(lo), fabs(hi));
    if (scale == 0.0) return 0.0;
    for (int it = 0; it < 200 && hi - lo > rtol * fmax(fabs(lo), 1e-300) && hi - lo > 1e-16 * scale; it++) {
        double x = 0.5 * (lo + hi);
        if (below(n, d, e, x) >= 1) hi = x;
        else lo = x;
    }
    return lo;
}

static double dot(int n, const double *a, const double *b) {
    double s = 0.0;
    for (int i = 0; i < n; i++) s += a[i] * b[i];
    return s;
}

static double norm_inf(int n, const double *a) {
    double s = 0.0;
    for (int i = 0; i < n; i++) s = fmax(s, fabs(a[i]));
    return s;
}

/* ---- the problem's data ---------------------------------------------------------------- */

static void G_times(const Problem *P, const double *x, double *w) { /* w = G x (m,) */
    memset(w, 0, sizeof(double) * P->m);
    for (int j = 0; j < P->n; j++)
        for (int k = P->colptr[j]; k < P->colptr[j + 1]; k++) w[P->rowidx[k]] += P->val[k] * x[j];
}

static void Gt_times(const Problem *P, const double *z, double *w) { /* w = Gᵀ z (n,) */
    for (int j = 0; j < P->n; j++) {
        double s = 0.0;
        for (int k = P->colptr[j]; k < P->colptr[j + 1]; k++) s += P->val[k] * z[P->rowidx[k]];
        w[j] = s;
    }
}

/* Each block's G_j, from the columns of G */
static int set_up_blocks(Problem *P) {
    for (int kb = 0; kb < P->nb; kb++) {
        Block *B = &P->b[kb];
        int n = B->n, nn = n * n;
        B->var = malloc(sizeof(int) * P->n);
        B->Gm = calloc((size_t)P->n * nn, sizeof(double));
        B->nnz = calloc((size_t)P->n, sizeof(int));
        B->ent = malloc(sizeof(int) * (size_t)P->n * nn);
        B->Gs = malloc(sizeof(double) * (size_t)P->n * B->d);
        if (!B->var || !B->Gm || !B->nnz || !B->ent || !B->Gs) return 1;
        for (int j = 0; j < P->n; j++) {
            double col[MAX_SVEC] = {0};
            int any = 0;
            for (int k = P->colptr[j]; k < P->colptr[j + 1]; k++) {
                int row = P->rowidx[k] - B->off;
                if (row >= 0 && row < B->d && P->val[k] != 0.0) {
                    col[row] = P->val[k];
                    any = 1;
                }
            }
            if (!any) continue;
            int v = B->nvar++;
            double *Gv = B->Gm + (size_t)v * nn;
            B->var[v] = j;
            smat(n, col, Gv);
            for (int e = 0; e < nn; e++)
                if (Gv[e] != 0.0) B->ent[v * nn + B->nnz[v]++] = e;
        }
    }
    return 0;
}

static void free_blocks(Problem *P) {
    for (int k = 0; k < P->nb; k++) {
        free(P->b[k].var);
        free(P->b[k].Gm);
        free(P->b[k].nnz);
        free(P->b[k].ent);
        free(P->b[k].Gs);
    }
}

/* ---- the steps of the method ----------------------------------------------------------- */

/* NT scaling of one block from (S̃, Z̃) given in the present scaled space: R ← R R̃ with
 * R̃⁻¹ S̃ R̃⁻ᵀ = Σ = R̃ᵀ Z̃ R̃, from S̃ = L₁L₁ᵀ, Z̃ = L₂L₂ᵀ, L₂ᵀL₁ = U Σ Vᵀ:
 * R̃ = L₁ V Σ^{-1/2}, R̃⁻¹ = Σ^{-1/2} Uᵀ L₂ᵀ (CVXOPT notes, section 4.4). The method uses
 * R⁻¹ only, so only R⁻¹ ← R̃⁻¹ R⁻¹ is kept, and V is not needed. */
static int rescale(Block *B, const double *St, const double *Zt) {
    int n = B->n;
    double L1[MAX_N * MAX_N], L2[MAX_N * MAX_N], M[MAX_N * MAX_N], Ut[MAX_N * MAX_N], s[MAX_N];
    double Rti[MAX_N * MAX_N], T[MAX_N * MAX_N];
    if (cholesky(n, St, L1) || cholesky(n, Zt, L2)) return 1;
    mul(n, L2, 1, L1, 0, M);
    if (svd(n, M, s, Ut)) return 1;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double b = 0.0;
            for (int k = 0; k < n; k++) b += Ut[i * n + k] * L2[j * n + k];
            Rti[i * n + j] = b / sqrt(s[i]);
        }
    mul(n, Rti, 0, B->Rinv, 0, T);
    memcpy(B->Rinv, T, sizeof(double) * n * n);
    memcpy(B->lam, s, sizeof(double) * n);
    return 0;
}

/* Ĝ_j = R⁻¹ G_j R⁻ᵀ (svec) of every variable of a block, from the entries of G_j */
static void scale_columns(Block *B) {
    int n = B->n, nn = n * n;
    const double r2 = sqrt(2.0);
    for (int v = 0; v < B->nvar; v++) {
        const double *Gv = B->Gm + (size_t)v * nn;
        double T[MAX_N * MAX_N];
        int used[MAX_N] = {0}, cols[MAX_N], nc = 0;
        memset(T, 0, sizeof(double) * nn);
        for (int e = 0; e < B->nnz[v]; e++) { /* T = R⁻¹ G_j, by the columns q that G_j has */
            int idx = B->ent[v * nn + e], p = idx / n, q = idx % n;
            for (int i = 0; i < n; i++) T[i * n + q] += Gv[idx] * B->Rinv[i * n + p];
            if (!used[q]) {
                used[q] = 1;
                cols[nc++] = q;
            }
        }
        double *out = B->Gs + (size_t)v * B->d;
        int k = 0;
        for (int j = 0; j < n; j++)
            for (int i = 0; i <= j; i++, k++) { /* (T R⁻ᵀ)_ij */
                double acc = 0.0;
                for (int c = 0; c < nc; c++) acc += T[i * n + cols[c]] * B->Rinv[j * n + cols[c]];
                out[k] = (i == j) ? acc : r2 * acc;
            }
    }
}

/* out += Ĝ d, per block in svec (length Σ d_b, at the blocks' offsets) */
static void add_Gs(const Problem *P, const double *d, double *out) {
    for (int k = 0; k < P->nb; k++) {
        const Block *B = &P->b[k];
        for (int v = 0; v < B->nvar; v++) {
            double a = d[B->var[v]];
            const double *g = B->Gs + (size_t)v * B->d;
            for (int i = 0; i < B->d; i++) out[B->off + i] += a * g[i];
        }
    }
}

/* w = −r_x − Ĝᵀ y, y in svec at the blocks' offsets */
static void minus_rx_Gst(const Problem *P, const double *rx, const double *y, double *w) {
    for (int j = 0; j < P->n; j++) w[j] = -rx[j];
    for (int k = 0; k < P->nb; k++) {
        const Block *B = &P->b[k];
        for (int v = 0; v < B->nvar; v++) w[B->var[v]] -= dot(B->d, B->Gs + (size_t)v * B->d, y + B->off);
    }
}

/* H = ĜᵀĜ + δI in long double, and its Cholesky factor; 0 on success. Each entry of a
 * block is one sum over the svec rows in order; four of them are summed side by side, which
 * hides the latency of the additions and changes no rounding. */
static int factor_H(const Problem *P, ext *H, ext *L) {
    int n = P->n;
    for (int i = 0; i < n * n; i++) H[i] = 0.0L;
    for (int k = 0; k < P->nb; k++) {
        const Block *B = &P->b[k];
        const int d = B->d;
        for (int v = 0; v < B->nvar; v++) {
            const double *gv = B->Gs + (size_t)v * d;
            const int b = B->var[v];
            int u = 0;
            for (; u + 3 <= v; u += 4) {
                const double *g0 = B->Gs + (size_t)u * d, *g1 = g0 + d, *g2 = g1 + d, *g3 = g2 + d;
                ext a0 = 0.0L, a1 = 0.0L, a2 = 0.0L, a3 = 0.0L;
                for (int i = 0; i < d; i++) {
                    const ext w = gv[i];
                    a0 += (ext)g0[i] * w;
                    a1 += (ext)g1[i] * w;
                    a2 += (ext)g2[i] * w;
                    a3 += (ext)g3[i] * w;
                }
                const ext acc[4] = {a0, a1, a2, a3};
                for (int t = 0; t < 4; t++) {
                    const int a = B->var[u + t];
                    H[a * n + b] += acc[t];
                    if (a != b) H[b * n + a] += acc[t];
                }
            }
            for (; u <= v; u++) {
                const double *gu = B->Gs + (size_t)u * d;
                ext acc = 0.0L;
                for (int i = 0; i < d; i++) acc += (ext)gu[i] * gv[i];
                const int a = B->var[u];
                H[a * n + b] += acc;
                if (a != b) H[b * n + a] += acc;
            }
        }
    }
    for (int i = 0; i < n; i++) H[i * n + i] += P->delta;
    return cholesky_ext(n, H, L);
}

/* The Newton step in the scaled space (svec at the blocks' offsets): given r̂_z and q,
 * Δx = H⁻¹(−r_x − Ĝᵀ(r̂_z + q)), Δz̃ = Ĝ Δx + r̂_z + q, Δs̃ = q − Δz̃. */
static void newton_scaled(const Problem *P, const ext *L, const double *rx, const double *rzs, const double *q,
                          double *dx, double *dst, double *dzt) {
    for (int i = 0; i < P->m; i++) dzt[i] = rzs[i] + q[i];
    minus_rx_Gst(P, rx, dzt, dx);
    chol_solve_ext(P->n, L, dx);
    add_Gs(P, dx, dzt);
    for (int i = 0; i < P->m; i++) dst[i] = q[i] - dzt[i];
}

/* Unscaled Δz = R⁻ᵀ Δz̃ R⁻¹ of the blocks (svec), added to dz if add is set */
static void unscale_z(const Problem *P, const double *dzt, double *dz, int add) {
    for (int k = 0; k < P->nb; k++) {
        const Block *B = &P->b[k];
        double M[MAX_N * MAX_N], T[MAX_N * MAX_N], v[MAX_SVEC];
        smat(B->n, dzt + B->off, M);
        congruence(B->n, B->Rinv, 1, M, T);
        svec(B->n, T, v);
        for (int i = 0; i < B->d; i++) dz[B->off + i] = (add ? dz[B->off + i] : 0.0) + v[i];
    }
}

/* The full step: the scaled step, then Δz unscaled, refined against Gᵀ Δz = −r_x (the
 * iterate takes the unscaled Δz), and Δs = −r_z − G Δx. */
static void newton(const Problem *P, const ext *L, const double *rx, const double *rz, const double *rzs,
                   const double *q, double *dx, double *ds, double *dz, double *dst, double *dzt, double *work) {
    newton_scaled(P, L, rx, rzs, q, dx, dst, dzt);
    unscale_z(P, dzt, dz, 0);
    for (int pass = 0; pass < 2; pass++) {
        double d[MAX_VARS];
        Gt_times(P, dz, d);
        for (int j = 0; j < P->n; j++) d[j] = -rx[j] - d[j];
        chol_solve_ext(P->n, L, d);
        for (int j = 0; j < P->n; j++) dx[j] += d[j];
        memset(work, 0, sizeof(double) * P->m);
        add_Gs(P, d, work); /* Ĝ d */
        for (int i = 0; i < P->m; i++) {
            dzt[i] += work[i];
            dst[i] -= work[i];
        }
        unscale_z(P, work, dz, 1);
    }
    G_times(P, dx, ds);
    for (int i = 0; i < P->m; i++) ds[i] = -rz[i] - ds[i];
}

/* The largest α ≤ cap with λ + α Δs̃ ∈ K and λ + α Δz̃ ∈ K (svec, scaled space) */
static double step_to_boundary(const Problem *P, const double *dst, const double *dzt, double cap) {
    double alpha = cap;
    for (int k = 0; k < P->nb; k++) {
        const Block *B = &P->b[k];
        int n = B->n;
        for (int which = 0; which < 2; which++) {
            double A[MAX_N * MAX_N];
            smat(n, (which ? dzt : dst) + B->off, A);
            for (int i = 0; i < n; i++)
                for (int j = 0; j < n; j++) A[i * n + j] /= sqrt(B->lam[i] * B->lam[j]);
            /* I + α A ⪰ 0 for α ≤ −1/λ_min(A) */
            double e = least_eig(n, A, -1.0 / alpha, 1e-7);
            if (e < -1.0 / alpha) alpha = -1.0 / e;
        }
    }
    return alpha;
}

/* v ← v + (1 + t) e where t = −λ_min(v) ≥ 0 (CVXOPT's start), in place */
static void into_cone(const Problem *P, double *v) {
    double t = -1e300;
    for (int k = 0; k < P->nb; k++) {
        const Block *B = &P->b[k];
        double M[MAX_N * MAX_N];
        smat(B->n, v + B->off, M);
        t = fmax(t, -least_eig(B->n, M, 1e300, 1e-12));
    }
    if (t >= -1e-8 * fmax(1.0, norm_inf(P->m, v))) {
        double shift = 1.0 + fmax(t, 0.0);
        for (int k = 0; k < P->nb; k++)
            for (int j = 0; j < P->b[k].n; j++) v[P->b[k].off + j * (j + 1) / 2 + j] += shift;
    }
}

/*
 * Solve the problem. Arguments:
 *   n, m: variables and rows; nblocks, sizes: the blocks of K in order (Σ n_b(n_b+1)/2 = m);
 *   colptr (n+1,), rowidx, val: G in compressed sparse columns, the rows of a column
 *                  increasing; h (m,), c (n,);
 *   settings (6,): tol_gap_abs, tol_gap_rel, tol_feas (≥ 0), max_iter (0 … 1000), step
 *                  fraction (0 < · < 1), static regularisation δ (≥ 0);
 *   x (n,), s (m,), z (m,): the point reached;
 *   info (6,): iterations, primal objective, dual objective, primal and dual residual, sᵀz.
 * Returns one of the IPM_* codes.
 */
#if defined(__GNUC__)
__attribute__((noinline)) /* the call is what keeps the solve's arithmetic after the fldcw */
#endif
static int ipm_solve(int n, int m, int nblocks, const int *sizes, const int *colptr, const int *rowidx,
                     const double *val, const double *h, const double *c, const double *settings, double *x,
                     double *s, double *z, double *info);

/* The x87 unit's precision control: long double (ext) has its 64-bit mantissa only while the
 * control word says so. Linux starts every thread so; Windows' default is 53 bits (control word
 * 0x27F; a mingw-w64 host linked with CRT_fp8.o starts so too, tests/test_win64.py), and any
 * host may set it as it likes. With GCC or Clang on x86 the solve sets 64 bits and puts the
 * host's control word back (tests/test_ipm.py); with MSVC long double is double, and nothing is
 * done. (On i386, where double arithmetic is x87 too, the whole solve then runs extended.) */
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
static unsigned short x87_extended(void) {
    unsigned short old, extended;
    __asm__ __volatile__("fnstcw %0" : "=m"(old) : : "memory");
    extended = (unsigned short)(old | 0x300u); /* precision control 11: 64-bit mantissa */
    __asm__ __volatile__("fldcw %0" : : "m"(extended) : "memory");
    return old;
}
static void x87_restore(unsigned short old) { __asm__ __volatile__("fldcw %0" : : "m"(old) : "memory"); }
#else
static unsigned short x87_extended(void) { return 0; }
static void x87_restore(unsigned short old) { (void)old; }
#endif

#if defined(_WIN32)
__declspec(dllexport)
#endif
int sdp_ipm_solve(int n, int m, int nblocks, const int *sizes, const int *colptr, const int *rowidx,
                  const double *val, const double *h, const double *c, const double *settings, double *x,
                  double *s, double *z, double *info) {
    unsigned short control = x87_extended();
    int status = ipm_solve(n, m, nblocks, sizes, colptr, rowidx, val, h, c, settings, x, s, z, info);
    x87_restore(control);
    return status;
}

static int ipm_solve(int n, int m, int nblocks, const int *sizes, const int *colptr, const int *rowidx,
                     const double *val, const double *h, const double *c, const double *settings, double *x,
                     double *s, double *z, double *info) {
    for (int i = 0; i < 6; i++) info[i] = (i == 0) ? 0.0 : NAN; /* until an iterate has them */
    if (n < 1 || n > MAX_VARS || nblocks < 1 || m < 1 || colptr[0] != 0) return IPM_BAD_INPUT;
    int total = 0, nu = 0;
    for (int k = 0; k < nblocks; k++) {
        if (sizes[k] < 1 || sizes[k] > MAX_N) return IPM_BAD_INPUT;
        total += sizes[k] * (sizes[k] + 1) / 2;
        nu += sizes[k];
    }
    if (total != m) return IPM_BAD_INPUT;
    for (int j = 0; j < n; j++) /* colptr first: rowidx and val hold colptr[n] entries, and a */
        if (colptr[j + 1] < colptr[j]) return IPM_BAD_INPUT; /* colptr[j] beyond it is no index */
    for (int j = 0; j < n; j++) {
        if (!isfinite(c[j])) return IPM_BAD_INPUT;
        for (int k = colptr[j]; k < colptr[j + 1]; k++) /* rows in range, increasing in a column */
            if (rowidx[k] < 0 || rowidx[k] >= m || (k > colptr[j] && rowidx[k] <= rowidx[k - 1]) ||
                !isfinite(val[k]))
                return IPM_BAD_INPUT;
    }
    for (int i = 0; i < m; i++)
        if (!isfinite(h[i])) return IPM_BAD_INPUT;
    for (int i = 0; i < 6; i++)
        if (!isfinite(settings[i])) return IPM_BAD_INPUT;
    if (settings[0] < 0 || settings[1] < 0 || settings[2] < 0 || settings[3] < 0 || settings[3] > 1000 ||
        !(settings[4] > 0 && settings[4] < 1) || settings[5] < 0)
        return IPM_BAD_INPUT;
    const double tol_abs = settings[0], tol_rel = settings[1], tol_feas = settings[2];
    const int max_iter = (int)settings[3];
    const double fraction = settings[4];

    Problem P = {n, m, nblocks, nu, NULL, colptr, rowidx, val, h, c, settings[5]};
    P.b = calloc((size_t)nblocks, sizeof(Block));
    double *work = calloc(12 * (size_t)m, sizeof(double));
    ext *H = malloc(sizeof(ext) * n * n), *LH = malloc(sizeof(ext) * n * n);
    int status = IPM_NUMERICAL;
    if (!P.b || !work || !H || !LH) goto done;
    double *rz = work, *rzs = rz + m, *q = rzs + m, *dsa = q + m, *dza = dsa + m, *ds = dza + m;
    double *dz = ds + m, *dst = dz + m, *dzt = dst + m, *gx = dzt + m, *tmp = gx + m, *qa = tmp + m;
    double rx[MAX_VARS], dx[MAX_VARS], dxa[MAX_VARS];
    for (int k = 0, off = 0; k < nblocks; k++) {
        P.b[k].n = sizes[k];
        P.b[k].d = sizes[k] * (sizes[k] + 1) / 2;
        P.b[k].off = off;
        off += P.b[k].d;
    }
    if (set_up_blocks(&P)) goto done;

    /* the start (CVXOPT's): x = argmin ‖G x − h‖, s = h − G x, z = −G (GᵀG)⁻¹ c, both
     * shifted into K; identity scaling, then the NT scaling of (s, z) */
    {
        double GtG[MAX_VARS * MAX_VARS], Lg[MAX_VARS * MAX_VARS], w[MAX_VARS];
        for (int i = 0; i < n; i++)
            for (int j = 0; j <= i; j++) {
                double acc = 0.0; /* columns i and j of G: merge their sorted rows */
                int a = colptr[i], b = colptr[j];
                while (a < colptr[i + 1] && b < colptr[j + 1]) {
                    if (rowidx[a] == rowidx[b]) acc += val[a++] * val[b++];
                    else if (rowidx[a] < rowidx[b]) a++;
                    else b++;
                }
                GtG[i * n + j] = GtG[j * n + i] = acc;
            }
        for (int i = 0; i < n; i++) GtG[i * n + i] *= 1.0 + 1e-12;
        if (cholesky(n, GtG, Lg)) goto done;
        Gt_times(&P, h, x);
        chol_solve(n, Lg, x);
        G_times(&P, x, gx);
        for (int i = 0; i < m; i++) s[i] = h[i] - gx[i];
        for (int j = 0; j < n; j++) w[j] = -c[j];
        chol_solve(n, Lg, w);
        G_times(&P, w, z);
        into_cone(&P, s);
        into_cone(&P, z);
        for (int k = 0; k < nblocks; k++) {
            Block *B = &P.b[k];
            double St[MAX_N * MAX_N], Zt[MAX_N * MAX_N];
            memset(B->Rinv, 0, sizeof B->Rinv);
            for (int i = 0; i < B->n; i++) B->Rinv[i * B->n + i] = 1.0;
            smat(B->n, s + B->off, St);
            smat(B->n, z + B->off, Zt);
            if (rescale(B, St, Zt)) goto done;
        }
    }

    const double norm_h = fmax(1.0, norm_inf(m, h)), norm_c = fmax(1.0, norm_inf(n, c));
    int it;
    status = IPM_MAX_ITER;
    for (it = 0; it <= max_iter; it++) {
        /* residuals, and the test of convergence */
        G_times(&P, x, gx);
        for (int i = 0; i < m; i++) rz[i] = gx[i] + s[i] - h[i];
        Gt_times(&P, z, rx);
        for (int j = 0; j < n; j++) rx[j] += c[j];
        double pobj = dot(n, c, x), dobj = -dot(m, h, z), gap = dot(m, s, z);
        double pres = norm_inf(m, rz) / fmax(norm_h, fmax(norm_inf(m, gx), norm_inf(m, s)));
        double dres = norm_inf(n, rx) / norm_c;
        double gap_abs = fabs(pobj - dobj), gap_rel = gap_abs / fmax(1.0, fmin(fabs(pobj), fabs(dobj)));
        info[0] = it;
        info[1] = pobj;
        info[2] = dobj;
        info[3] = pres;
        info[4] = dres;
        info[5] = gap;
        if (pres <= tol_feas && dres <= tol_feas && gap <= fmax(tol_abs, tol_rel * fabs(pobj)) &&
            (gap_abs <= tol_abs || gap_rel <= tol_rel)) {
            status = IPM_SOLVED;
            break;
        }
        if (it == max_iter) break;
        /* a certificate in the making: z grows along a ray with Gᵀz → 0 and hᵀz < 0 (primal
         * infeasible), or x along one with cᵀx < 0 (dual infeasible) */
        if (it >= 8) {
            double hz = dot(m, h, z), cx = dot(n, c, x), gz[MAX_VARS];
            Gt_times(&P, z, gz);
            if ((hz < 0 && norm_inf(n, gz) <= 1e-7 * -hz && -hz > 1e6 * norm_c) ||
                (cx < 0 && -cx > 1e6 * norm_h && norm_inf(m, gx) > 1e6 * norm_h)) {
                status = IPM_INFEASIBLE;
                break;
            }
        }
        double mu = gap / P.nu;

        /* Ĝ, H and r̂_z = R⁻¹ r_z R⁻ᵀ for this iterate */
        for (int k = 0; k < nblocks; k++) {
            Block *B = &P.b[k];
            double M[MAX_N * MAX_N], T[MAX_N * MAX_N];
            scale_columns(B);
            smat(B->n, rz + B->off, M);
            congruence(B->n, B->Rinv, 0, M, T);
            svec(B->n, T, rzs + B->off);
        }
        if (factor_H(&P, H, LH)) {
            status = IPM_NUMERICAL;
            break;
        }

        /* predictor: λ∘(Δs̃ + Δz̃) = −λ∘λ, i.e. q = −λ */
        memset(qa, 0, sizeof(double) * m);
        for (int k = 0; k < nblocks; k++)
            for (int i = 0; i < P.b[k].n; i++) qa[P.b[k].off + i * (i + 1) / 2 + i] = -P.b[k].lam[i];
        newton_scaled(&P, LH, rx, rzs, qa, dxa, dsa, dza);
        double alpha = step_to_boundary(&P, dsa, dza, 1.0);
        double dsdz = dot(m, dsa, dza);
        /* σ = ρ³ by two products, not pow(ρ, 3): C libraries round pow differently (glibc's is
         * correctly rounded, mingw-w64's is not), and the LMI turns that last bit into 1e-6 N·m
         * of torque; the products give every platform the same bits */
        double rho = fmin(1.0, fmax(0.0, 1.0 - alpha + dsdz / gap * alpha * alpha)), sigma = rho * rho * rho;

        /* corrector: λ∘(Δs̃ + Δz̃) = −λ∘λ + σμ e − Δs̃ₐ∘Δz̃ₐ, solved for q by λ∘q = d */
        for (int k = 0; k < nblocks; k++) {
            const Block *B = &P.b[k];
            int nb = B->n;
            double A[MAX_N * MAX_N], Bz[MAX_N * MAX_N], D[MAX_N * MAX_N];
            smat(nb, dsa + B->off, A);
            smat(nb, dza + B->off, Bz);
            for (int i = 0; i < nb; i++)
                for (int j = 0; j <= i; j++) {
                    double sym = 0.0;
                    for (int l = 0; l < nb; l++) sym += A[i * nb + l] * Bz[l * nb + j] + Bz[i * nb + l] * A[l * nb + j];
                    double d = -0.5 * sym + (i == j ? sigma * mu - B->lam[i] * B->lam[i] : 0.0);
                    D[i * nb + j] = D[j * nb + i] = 2.0 * d / (B->lam[i] + B->lam[j]);
                }
            svec(nb, D, q + B->off);
        }
        newton(&P, LH, rx, rz, rzs, q, dx, ds, dz, dst, dzt, tmp);
        alpha = fmin(1.0, fraction * step_to_boundary(&P, dst, dzt, 1.0 / fraction));

        /* the step, and the scaling updated from the scaled step */
        for (int j = 0; j < n; j++) x[j] += alpha * dx[j];
        for (int i = 0; i < m; i++) {
            s[i] += alpha * ds[i];
            z[i] += alpha * dz[i];
        }
        for (int k = 0; k < nblocks; k++) {
            Block *B = &P.b[k];
            int nb = B->n;
            double St[MAX_N * MAX_N], Zt[MAX_N * MAX_N];
            smat(nb, dst + B->off, St);
            smat(nb, dzt + B->off, Zt);
            for (int i = 0; i < nb * nb; i++) {
                St[i] *= alpha;
                Zt[i] *= alpha;
            }
            for (int i = 0; i < nb; i++) {
                St[i * nb + i] += B->lam[i];
                Zt[i * nb + i] += B->lam[i];
            }
            if (rescale(B, St, Zt)) {
                status = IPM_NUMERICAL;
                goto done;
            }
        }
    }
    info[0] = it;

done:
    if (P.b) free_blocks(&P);
    free(P.b);
    free(work);
    free(H);
    free(LH);
    return status;
}
