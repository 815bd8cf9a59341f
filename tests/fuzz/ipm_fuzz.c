/*
 * Seeded random SDPs for fmu_controller/sdp_ipm.c, to be compiled together with it under
 * AddressSanitizer and UBSan (tests/test_ipm_fuzz.py: a small set in the suite;
 * benchmarks/ipm_fuzz.sh: the long run on demand):
 *
 *     gcc -std=c99 -Wall -Wextra -pedantic -g -O1 -fsanitize=address,undefined \
 *         -fno-sanitize-recover=all tests/fuzz/ipm_fuzz.c fmu_controller/sdp_ipm.c -lm
 *     ./a.out FIRST_SEED COUNT
 *
 * Each seed draws one problem  minimise cᵀx  s.t.  G x + s = h,  s ∈ K  (K: PSD blocks in
 * Clarabel's svec, block size 1 = a nonnegative row), of one of four kinds:
 *   0  strictly feasible and bounded by construction: h = G x0 + s0, c = −Gᵀ z0 with s0, z0
 *      in the interior of K. Then every optimum lies in [−hᵀz0, cᵀx0] (weak duality);
 *   1  the same with an inconsistent pair of rows (a scalar row s ≥ 0 and its negative with
 *      h < 0): primal infeasible;
 *   2  random h and c: feasible or not, bounded or not;
 *   3  one input made invalid (a NaN, a row index out of range or repeated, a block of size
 *      0 or 17, a colptr that decreases, a setting out of range): must return BAD_INPUT.
 * Every array is allocated to its exact size, so that a read or write past it is caught by
 * the sanitiser. Checks on every return: the code is one of the five; "solved" only with a
 * point that is finite, primal feasible (‖G x + s − h‖∞ small, s ∈ K by a Cholesky
 * factorisation of each block with a small shift), dual feasible (‖Gᵀz + c‖∞ small, z ∈ K),
 * with a duality gap |cᵀx + hᵀz| ≤ 1e-6 (1 + |cᵀx|), and for kind 0 an objective within the
 * weak-duality interval; kind 1 never "solved"; kind 3 always BAD_INPUT. The output ends with
 * the outcomes of each kind among the instances at the default limit of 50 iterations (a
 * quarter of kinds 0–2 get a limit of 0–7, for the limit's path), then the summary line.
 * Exit status 0 if every check held, 1 otherwise (the failing seed is printed); a sanitiser
 * error aborts the process.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* the entry point of sdp_ipm.c, as its comment documents it */
int sdp_ipm_solve(int n, int m, int nblocks, const int *sizes, const int *colptr, const int *rowidx,
                  const double *val, const double *h, const double *c, const double *settings, double *x,
                  double *s, double *z, double *info);

enum { SOLVED = 0, BAD_INPUT = 4, MAX_BLOCK = 16, MAX_VARS = 64 };

typedef struct { uint64_t state; } Rng;

static uint64_t next_u64(Rng *r) { /* splitmix64 */
    uint64_t z = (r->state += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

static double uniform(Rng *r) { return (double)(next_u64(r) >> 11) * (1.0 / 9007199254740992.0); }

static int below(Rng *r, int k) { return (int)(next_u64(r) % (uint64_t)k); } /* 0 … k−1 */

static double normal(Rng *r) { /* Box–Muller */
    double u = uniform(r), v = uniform(r);
    if (u < 1e-300) u = 1e-300;
    return sqrt(-2.0 * log(u)) * cos(6.283185307179586 * v);
}

/* svec of a random positive definite n×n matrix A Aᵀ + I/2 into v (n(n+1)/2,) */
static void random_pd_svec(Rng *r, int n, double *v) {
    double A[MAX_BLOCK * MAX_BLOCK], M[MAX_BLOCK * MAX_BLOCK];
    for (int i = 0; i < n * n; i++) A[i] = normal(r) / sqrt((double)n);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double acc = (i == j) ? 0.5 : 0.0;
            for (int k = 0; k < n; k++) acc += A[i * n + k] * A[j * n + k];
            M[i * n + j] = acc;
        }
    int p = 0;
    for (int j = 0; j < n; j++)
        for (int i = 0; i <= j; i++) v[p++] = M[i * n + j] * (i == j ? 1.0 : sqrt(2.0));
}

/* 1 if the block with svec v (n(n+1)/2,) plus shift·I is positive definite (Cholesky) */
static int in_cone(int n, const double *v, double shift) {
    double M[MAX_BLOCK * MAX_BLOCK];
    int p = 0;
    for (int j = 0; j < n; j++)
        for (int i = 0; i <= j; i++) {
            double e = v[p++] / (i == j ? 1.0 : sqrt(2.0));
            M[i * n + j] = M[j * n + i] = e;
        }
    for (int i = 0; i < n; i++) M[i * n + i] += shift;
    for (int j = 0; j < n; j++) {
        double d = M[j * n + j];
        for (int k = 0; k < j; k++) d -= M[j * n + k] * M[j * n + k];
        if (!(d > 0.0)) return 0;
        d = sqrt(d);
        M[j * n + j] = d;
        for (int i = j + 1; i < n; i++) {
            double e = M[i * n + j];
            for (int k = 0; k < j; k++) e -= M[i * n + k] * M[j * n + k];
            M[i * n + j] = e / d;
        }
    }
    return 1;
}

typedef struct {
    int n, m, nb, nnz;
    int *sizes, *colptr, *rowidx;
    double *val, *h, *c, settings[6];
    double *Gd; /* dense G, (m, n) row-major, for the checks */
    double lower, upper; /* kind 0: −hᵀz0 ≤ optimum ≤ cᵀx0; NaN otherwise */
} Instance;

static void free_instance(Instance *I) {
    free(I->sizes); free(I->colptr); free(I->rowidx); free(I->val); free(I->h); free(I->c); free(I->Gd);
    memset(I, 0, sizeof *I);
}

static void *checked(size_t count, size_t size) {
    void *p = calloc(count ? count : 1, size);
    if (!p) {
        fprintf(stderr, "out of memory\n");
        exit(2);
    }
    return p;
}

/* a random instance of `kind` (0 … 2, see the file's comment) */
static void draw(Rng *r, int kind, Instance *I) {
    memset(I, 0, sizeof *I);
    I->lower = I->upper = NAN;
    I->nb = 1 + below(r, 4);
    I->sizes = checked((size_t)I->nb + (kind == 1 ? 2 : 0), sizeof(int));
    for (int k = 0; k < I->nb; k++) I->sizes[k] = (below(r, 8) == 0) ? 1 + below(r, MAX_BLOCK) : 1 + below(r, 6);
    if (kind == 1) { /* two scalar rows s_a = x_0 − 1 ≥ 0 and s_b = −x_0 ≥ 0 … cannot both hold */
        I->sizes[I->nb++] = 1;
        I->sizes[I->nb++] = 1;
    }
    for (int k = 0; k < I->nb; k++) I->m += I->sizes[k] * (I->sizes[k] + 1) / 2;
    int cap = I->m < MAX_VARS ? I->m : MAX_VARS;
    I->n = 1 + below(r, cap < 12 ? cap : 12);
    int n = I->n, m = I->m;
    I->Gd = checked((size_t)m * n, sizeof(double));
    double density = 0.2 + 0.8 * uniform(r);
    for (int i = 0; i < m; i++)
        for (int j = 0; j < n; j++)
            if (uniform(r) < density) I->Gd[i * n + j] = normal(r);
    for (int j = 0; j < n; j++) I->Gd[below(r, m) * n + j] = 1.0 + uniform(r); /* no empty column */
    I->h = checked((size_t)m, sizeof(double));
    I->c = checked((size_t)n, sizeof(double));
    if (kind == 2) {
        for (int i = 0; i < m; i++) I->h[i] = normal(r);
        for (int j = 0; j < n; j++) I->c[j] = normal(r);
    } else {
        double *x0 = checked((size_t)n, sizeof(double)), *s0 = checked((size_t)m, sizeof(double));
        double *z0 = checked((size_t)m, sizeof(double));
        for (int j = 0; j < n; j++) x0[j] = normal(r);
        for (int k = 0, off = 0; k < I->nb; k++) {
            random_pd_svec(r, I->sizes[k], s0 + off);
            random_pd_svec(r, I->sizes[k], z0 + off);
            off += I->sizes[k] * (I->sizes[k] + 1) / 2;
        }
        if (kind == 1) { /* the last two rows: −x_0 + s = −1 and x_0 + s = 0 */
            for (int j = 0; j < n; j++) I->Gd[(m - 2) * n + j] = I->Gd[(m - 1) * n + j] = 0.0;
            I->Gd[(m - 2) * n] = -1.0;
            I->Gd[(m - 1) * n] = 1.0;
        }
        for (int i = 0; i < m; i++) {
            double acc = s0[i];
            for (int j = 0; j < n; j++) acc += I->Gd[i * n + j] * x0[j];
            I->h[i] = acc;
        }
        if (kind == 1) {
            I->h[m - 2] = -1.0;
            I->h[m - 1] = 0.0;
        }
        for (int j = 0; j < n; j++) {
            double acc = 0.0;
            for (int i = 0; i < m; i++) acc -= I->Gd[i * n + j] * z0[i];
            I->c[j] = acc;
        }
        if (kind == 0) {
            I->lower = I->upper = 0.0;
            for (int i = 0; i < m; i++) I->lower -= I->h[i] * z0[i];
            for (int j = 0; j < n; j++) I->upper += I->c[j] * x0[j];
        }
        free(x0); free(s0); free(z0);
    }
    I->colptr = checked((size_t)n + 1, sizeof(int));
    for (int j = 0; j < n; j++)
        for (int i = 0; i < m; i++)
            if (I->Gd[i * n + j] != 0.0) I->nnz++;
    I->rowidx = checked((size_t)I->nnz, sizeof(int));
    I->val = checked((size_t)I->nnz, sizeof(double));
    int p = 0;
    for (int j = 0; j < n; j++) {
        I->colptr[j] = p;
        for (int i = 0; i < m; i++)
            if (I->Gd[i * n + j] != 0.0) {
                I->rowidx[p] = i;
                I->val[p++] = I->Gd[i * n + j];
            }
    }
    I->colptr[n] = p;
    double defaults[6] = {1e-9, 1e-9, 1e-9, 50, 0.99, 1e-9};
    memcpy(I->settings, defaults, sizeof defaults);
    if (below(r, 4) == 0) I->settings[3] = below(r, 8); /* few iterations: the limit's path */
}

/* make one input of I invalid; returns what was done */
static const char *corrupt(Rng *r, Instance *I) {
    switch (below(r, 8)) {
    case 0: if (I->nnz) { I->val[below(r, I->nnz)] = NAN; return "NaN in G"; } /* fall through */
    case 1: I->h[below(r, I->m)] = INFINITY; return "inf in h";
    case 2: I->c[below(r, I->n)] = NAN; return "NaN in c";
    case 3: if (I->nnz) { I->rowidx[below(r, I->nnz)] = I->m + below(r, 3); return "row index beyond m"; }
        /* fall through */
    case 4: if (I->colptr[1] - I->colptr[0] >= 2) { I->rowidx[1] = I->rowidx[0]; return "repeated row"; }
        I->sizes[below(r, I->nb)] = 0; return "a block of size 0";
    case 5: I->sizes[below(r, I->nb)] = MAX_BLOCK + 1; return "a block of 17 rows";
    case 6: if (I->n >= 2) { I->colptr[1] = I->colptr[2] + 1; return "colptr decreasing"; }
        /* fall through */
    default: I->settings[4] = (below(r, 2) == 0) ? 1.0 : 0.0; return "step fraction outside (0, 1)";
    }
}

/* the checks of the file's comment; 0 if they hold */
static int check(const Instance *I, int kind, int code, const double *x, const double *s, const double *z,
                 long seed, const char *what) {
    (void)z;
    if (code < 0 || code > BAD_INPUT) {
        printf("seed %ld: unknown return code %d\n", seed, code);
        return 1;
    }
    if (kind == 3) {
        if (code != BAD_INPUT) {
            printf("seed %ld: %s accepted (code %d)\n", seed, what, code);
            return 1;
        }
        return 0;
    }
    if (code == BAD_INPUT) {
        printf("seed %ld: a valid instance refused as bad input\n", seed);
        return 1;
    }
    if (code != SOLVED) return 0;
    if (kind == 1) {
        printf("seed %ld: an infeasible instance claimed solved\n", seed);
        return 1;
    }
    double scale = 1.0;
    for (int i = 0; i < I->m; i++) scale = fmax(scale, fabs(I->h[i]));
    for (int j = 0; j < I->n; j++)
        if (!isfinite(x[j])) {
            printf("seed %ld: solved with x not finite\n", seed);
            return 1;
        }
    for (int i = 0; i < I->m; i++) {
        double acc = s[i] - I->h[i];
        for (int j = 0; j < I->n; j++) acc += I->Gd[i * I->n + j] * x[j];
        if (!(fabs(acc) <= 1e-6 * scale)) {
            printf("seed %ld: solved with |G x + s - h| = %g at row %d\n", seed, fabs(acc), i);
            return 1;
        }
    }
    for (int k = 0, off = 0; k < I->nb; k++) {
        int nk = I->sizes[k];
        if (!in_cone(nk, s + off, 1e-6 * scale)) {
            printf("seed %ld: solved with s outside K in block %d\n", seed, k);
            return 1;
        }
        if (!in_cone(nk, z + off, 1e-6 * scale)) {
            printf("seed %ld: solved with z outside K in block %d\n", seed, k);
            return 1;
        }
        off += nk * (nk + 1) / 2;
    }
    double cscale = 1.0, obj = 0.0, dual = 0.0;
    for (int j = 0; j < I->n; j++) cscale = fmax(cscale, fabs(I->c[j]));
    for (int j = 0; j < I->n; j++) { /* dual residual Gᵀz + c */
        double acc = I->c[j];
        for (int i = 0; i < I->m; i++) acc += I->Gd[i * I->n + j] * z[i];
        if (!(fabs(acc) <= 1e-6 * cscale)) {
            printf("seed %ld: solved with |G'z + c| = %g at column %d\n", seed, fabs(acc), j);
            return 1;
        }
        obj += I->c[j] * x[j];
    }
    for (int i = 0; i < I->m; i++) dual -= I->h[i] * z[i];
    double tol = 1e-6 * (1.0 + fabs(obj));
    if (!(fabs(obj - dual) <= tol)) {
        printf("seed %ld: solved with duality gap %g\n", seed, obj - dual);
        return 1;
    }
    if (kind == 0 && !(obj >= I->lower - tol && obj <= I->upper + tol)) {
        printf("seed %ld: optimum %.17g outside the weak-duality interval [%g, %g]\n", seed, obj, I->lower,
               I->upper);
        return 1;
    }
    return 0;
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s FIRST_SEED COUNT\n", argv[0]);
        return 2;
    }
    long first = strtol(argv[1], NULL, 10), count = strtol(argv[2], NULL, 10);
    int failures = 0, codes[5] = {0, 0, 0, 0, 0}, by_kind[4][5] = {{0}};
    for (long seed = first; seed < first + count; seed++) {
        Rng r = {(uint64_t)seed * 0x2545F4914F6CDD1DULL + 1};
        int kind = (int)(seed % 4);
        Instance I;
        draw(&r, kind == 3 ? below(&r, 3) : kind, &I);
        const char *what = kind == 3 ? corrupt(&r, &I) : "";
        double *x = checked((size_t)I.n, sizeof(double)), *s = checked((size_t)I.m, sizeof(double));
        double *z = checked((size_t)I.m, sizeof(double)), info[6];
        int code = sdp_ipm_solve(I.n, I.m, I.nb, I.sizes, I.colptr, I.rowidx, I.val, I.h, I.c, I.settings,
                                 x, s, z, info);
        if (code >= 0 && code <= BAD_INPUT) {
            codes[code]++;
            if (I.settings[3] >= 50) by_kind[kind][code]++;
        }
        failures += check(&I, kind, code, x, s, z, seed, what);
        free(x); free(s); free(z);
        free_instance(&I);
    }
    for (int k = 0; k < 4; k++)
        printf("kind %d at the default limit: solved %d, iteration limit %d, numerical %d, infeasible %d, "
               "bad input %d\n", k,
               by_kind[k][0], by_kind[k][1], by_kind[k][2], by_kind[k][3], by_kind[k][4]);
    printf("seeds %ld..%ld: solved %d, iteration limit %d, numerical %d, infeasible %d, bad input %d; "
           "%d failed checks\n", first, first + count - 1, codes[0], codes[1], codes[2], codes[3], codes[4],
           failures);
    return failures ? 1 : 0;
}
