/* The flat reference ξ_d(t), u_d(t) of (33) for the native controller core (included by
 * mhhinf.c; not a translation unit of its own).
 *
 * The reference is the String parameter "reference" of MHHinfController.fmu: empty (the
 * eight of a1, a2, a3) or the JSON definition of references/library.py:
 *   {"kind": "eight", "a1": …, "a2": …, "a3": …}                       closed form, bitwise
 *   {"kind": "circle", "radius": …, "speed": …, "clockwise": false}    closed form, bitwise
 *   {"kind": "polyline", "points": [[x, y], …], "speed": …, "turn_distance": …, "closed": …}
 *   {"kind": "waypoints", "points": [[x, y], …], "speed": …, "closed": …}
 *       built here (lines and septic turn blends; the septic interpolating spline), equal to
 *       Python's up to round-off (≤ 1.2e-12 measured, tests/test_native_core.py);
 *   {"kind": "piecewise", "starts": [m], "end": …, "closed": …, "coefficients": [m][k+1][2]}
 *       references.paths.PiecewisePolynomial as the Python side prepares it for polyline and
 *       waypoints (binding.native_reference): bitwise;
 * each optionally with
 *   "time_scale": {"factor": c}                                        uniform, bitwise
 *   "time_scale": {"factor": c, "knots": […], "rates": […]}            along the path, the rate
 *       spline built here (round-off), or with the prepared "pieces": {"x": [n], "end": …,
 *       "sigma_end": …, "rate_end": …, "c": [4][n-1][deg+1]} (the σ, ρ, ρ', ρ'' PPoly of
 *       references.time_scaling.TimeMap, ascending, evaluated as scipy does): bitwise.
 * CSV waypoint tables reach the controller as "points" (the scenario loader reads them).
 * Every evaluation repeats the floating-point operations of the Python code.
 *
 * The heading φ_d = atan2(ẏ_d, ẋ_d) + 2πn is continuous: n from closed form for the eight,
 * otherwise from the heading unwrapped on the grid t_i = 0.01 i from t = 0 as
 * FlatReference.sample does (np.unwrap, np.interp, np.round), kept at checkpoints every
 * MH_CKPT grid points, filled lazily (a cache of the instance: not state).
 */

#include <locale.h>

#define MH_PI 3.14159265358979323846
#define MH_HEADING_STEP 0.01
#define MH_CKPT 64

enum { REF_EIGHT = 0, REF_CIRCLE = 1, REF_PIECEWISE = 2 };

typedef struct {
    int kind;
    double a1, a2, a3;          /* eight */
    double radius, speed;       /* circle */
    int clockwise;
    int m, k1, closed;          /* piecewise: pieces, coefficients per piece, closed */
    double *starts, end;
    double *coef[4];            /* (m, k1 − order, 2) per derivative order */
    int scaled, profile;        /* time scale: uniform factor, along-path profile */
    double factor;
    int np_, pdeg[4];           /* profile: breakpoints, coefficients per piece of σ, ρ, ρ', ρ'' */
    double *px, *pc[4], p_end, sigma_end, rate_end;
    double *ck_raw, *ck_cum;    /* heading checkpoints: raw atan2 and np.unwrap's correction */
    size_t n_ck, cap_ck;
} mh_reference;

static void mh_msg(char *msg, size_t len, const char *text) {
    if (msg && len) {
        strncpy(msg, text, len - 1);
        msg[len - 1] = '\0';
    }
}

/* np.mod(x, y) (the sign of the divisor, as Python) */
static double mh_mod(double x, double y) {
    double m = fmod(x, y);
    if (m != 0.0) {
        if ((y < 0) != (m < 0)) m += y;
    } else {
        m = copysign(0.0, y);
    }
    return m;
}

/* ---- a small JSON reader ------------------------------------------------------------------- */

enum { J_NULL, J_BOOL, J_NUM, J_STR, J_ARR, J_OBJ };

typedef struct {
    int type, n;             /* n: children (array, object: key/value pairs count as 2) */
    double num;
    const char *str;         /* J_STR: start (no escapes decoded; keys compared raw) */
    int len, first, next;    /* first child, next sibling (indices, −1: none) */
} jnode;

typedef struct {
    const char *s;
    jnode *nodes;
    int n, cap, depth;
} jparser;

static void jskip(jparser *p) {
    while (*p->s == ' ' || *p->s == '\t' || *p->s == '\n' || *p->s == '\r') p->s++;
}

static int jnew(jparser *p, int type) {
    if (p->n == p->cap) {
        int cap = p->cap ? 2 * p->cap : 64;
        jnode *nodes = realloc(p->nodes, sizeof(jnode) * (size_t)cap);
        if (!nodes) return -1;
        p->nodes = nodes;
        p->cap = cap;
    }
    jnode *j = &p->nodes[p->n];
    memset(j, 0, sizeof *j);
    j->type = type;
    j->first = j->next = -1;
    return p->n++;
}

static int jvalue(jparser *p);

static int jstring(jparser *p) {
    if (*p->s != '"') return -1;
    const char *start = ++p->s;
    while (*p->s && *p->s != '"') {
        if (*p->s == '\\' && p->s[1]) p->s++;
        p->s++;
    }
    if (*p->s != '"') return -1;
    int i = jnew(p, J_STR);
    if (i < 0) return -1;
    p->nodes[i].str = start;
    p->nodes[i].len = (int)(p->s - start);
    p->s++;
    return i;
}

static int jvalue(jparser *p) {
    jskip(p);
    if (++p->depth > 32) return -1;
    int i = -1;
    char ch = *p->s;
    if (ch == '{' || ch == '[') {
        int obj = ch == '{';
        i = jnew(p, obj ? J_OBJ : J_ARR);
        if (i < 0) return -1;
        p->s++;
        jskip(p);
        int last = -1;
        if (*p->s == (obj ? '}' : ']')) {
            p->s++;
        } else {
            for (;;) {
                int key = -1;
                if (obj) {
                    jskip(p);
                    key = jstring(p);
                    if (key < 0) return -1;
                    jskip(p);
                    if (*p->s++ != ':') return -1;
                }
                int v = jvalue(p);
                if (v < 0) return -1;
                if (obj) {
                    p->nodes[key].next = v;
                    v = key; /* the pair starts at its key */
                }
                if (last < 0) p->nodes[i].first = v;
                else if (obj) p->nodes[p->nodes[last].next].next = v;
                else p->nodes[last].next = v;
                last = v;
                p->nodes[i].n++;
                jskip(p);
                if (*p->s == ',') {
                    p->s++;
                    continue;
                }
                if (*p->s++ != (obj ? '}' : ']')) return -1;
                break;
            }
        }
    } else if (ch == '"') {
        i = jstring(p);
    } else if (!strncmp(p->s, "true", 4) || !strncmp(p->s, "false", 5)) {
        i = jnew(p, J_BOOL);
        if (i < 0) return -1;
        p->nodes[i].num = *p->s == 't';
        p->s += *p->s == 't' ? 4 : 5;
    } else if (!strncmp(p->s, "null", 4)) {
        i = jnew(p, J_NULL);
        p->s += 4;
    } else { /* a number, read with the C locale's '.' whatever the host's locale */
        char buf[64], *end;
        const char *point = localeconv()->decimal_point;
        size_t n = 0;
        while (n < sizeof buf - 1 && strchr("+-0123456789.eE", p->s[n]) && p->s[n]) {
            buf[n] = (p->s[n] == '.' && point && point[0]) ? point[0] : p->s[n];
            n++;
        }
        buf[n] = '\0';
        double v = strtod(buf, &end);
        if (end == buf || (size_t)(end - buf) != n) return -1;
        end = (char *)p->s + n;
        i = jnew(p, J_NUM);
        if (i < 0) return -1;
        p->nodes[i].num = v;
        p->s = end;
    }
    p->depth--;
    return i;
}

/* the value of key in object o, or −1 */
static int jget(const jparser *p, int o, const char *key) {
    if (o < 0 || p->nodes[o].type != J_OBJ) return -1;
    size_t n = strlen(key);
    for (int k = p->nodes[o].first; k >= 0; k = p->nodes[p->nodes[k].next].next)
        if ((size_t)p->nodes[k].len == n && !strncmp(p->nodes[k].str, key, n)) return p->nodes[k].next;
    return -1;
}

/* child i of array a, or −1 */
static int jat(const jparser *p, int a, int i) {
    if (a < 0 || p->nodes[a].type != J_ARR || i >= p->nodes[a].n) return -1;
    int c = p->nodes[a].first;
    while (i-- > 0) c = p->nodes[c].next;
    return c;
}

/* 0 if every key of object o is one of the NULL-terminated list, else 1 with msg naming it */
static int jonly(const jparser *p, int o, const char *const *keys, const char *what, char *msg, size_t len) {
    for (int k = p->nodes[o].first; k >= 0; k = p->nodes[p->nodes[k].next].next) {
        int known = 0;
        for (const char *const *q = keys; *q && !known; q++)
            known = (size_t)p->nodes[k].len == strlen(*q) && !strncmp(p->nodes[k].str, *q, strlen(*q));
        if (!known) {
            if (msg && len)
                snprintf(msg, len, "parameter reference: a %s reference has no parameter %.*s", what,
                         p->nodes[k].len < 40 ? p->nodes[k].len : 40, p->nodes[k].str);
            return 1;
        }
    }
    return 0;
}

/* ---- the kinds -------------------------------------------------------------------------------- */

static int mh_ref_error(char *msg, size_t len, const char *what) {
    if (msg && len) snprintf(msg, len, "parameter reference: %s", what);
    return 1;
}

/* a positive finite number at key of o into *v */
static int jpositive(const jparser *p, int o, const char *key, double *v, char *msg, size_t len) {
    int i = jget(p, o, key);
    if (i < 0 || p->nodes[i].type != J_NUM || !isfinite(p->nodes[i].num) || !(p->nodes[i].num > 0)) {
        if (msg && len) snprintf(msg, len, "parameter reference: %s must be a positive finite number", key);
        return 1;
    }
    *v = p->nodes[i].num;
    return 0;
}

/* an array of n numbers (n = −1: any length, returned) at node a into a new buffer */
static double *jnumbers(const jparser *p, int a, int *n) {
    if (a < 0 || p->nodes[a].type != J_ARR || (*n >= 0 && p->nodes[a].n != *n)) return NULL;
    *n = p->nodes[a].n;
    double *v = malloc(sizeof(double) * (size_t)(*n > 0 ? *n : 1));
    if (!v) return NULL;
    int i = 0;
    for (int c = p->nodes[a].first; c >= 0; c = p->nodes[c].next, i++) {
        if (p->nodes[c].type != J_NUM || !isfinite(p->nodes[c].num)) {
            free(v);
            return NULL;
        }
        v[i] = p->nodes[c].num;
    }
    return v;
}

static void mh_ref_free(mh_reference *r) {
    free(r->starts);
    for (int i = 0; i < 4; i++) {
        free(r->coef[i]);
        free(r->pc[i]);
    }
    free(r->px);
    free(r->ck_raw);
    free(r->ck_cum);
    memset(r, 0, sizeof *r);
}

/* "piecewise": PiecewisePolynomial(starts, end, coefficients, closed) */
static int mh_ref_piecewise(const jparser *p, int o, mh_reference *r, char *msg, size_t len) {
    int m = -1, st = jget(p, o, "starts"), co = jget(p, o, "coefficients"), cl = jget(p, o, "closed");
    r->starts = jnumbers(p, st, &m);
    if (!r->starts || m < 1 || r->starts[0] != 0.0) return mh_ref_error(msg, len, "starts must be times from 0");
    for (int i = 1; i < m; i++)
        if (!(r->starts[i] > r->starts[i - 1])) return mh_ref_error(msg, len, "starts must increase");
    if (jpositive(p, o, "end", &r->end, msg, len)) return 1;
    r->closed = cl >= 0 && p->nodes[cl].type == J_BOOL && p->nodes[cl].num != 0.0;
    if (co < 0 || p->nodes[co].type != J_ARR || p->nodes[co].n != m)
        return mh_ref_error(msg, len, "coefficients must be one list per piece");
    int k1 = p->nodes[jat(p, co, 0)].type == J_ARR ? p->nodes[jat(p, co, 0)].n : 0;
    if (k1 < 4 || k1 > 32) return mh_ref_error(msg, len, "coefficients must have 4 to 32 terms per piece");
    r->m = m;
    r->k1 = k1;
    for (int d = 0; d < 4; d++) {
        r->coef[d] = calloc((size_t)m * (size_t)k1 * 2, sizeof(double));
        if (!r->coef[d]) return mh_ref_error(msg, len, "out of memory");
    }
    for (int i = 0; i < m; i++) {
        int piece = jat(p, co, i);
        if (piece < 0 || p->nodes[piece].type != J_ARR || p->nodes[piece].n != k1)
            return mh_ref_error(msg, len, "coefficients must have as many terms in every piece");
        for (int j = 0; j < k1; j++) {
            int two = 2;
            double *xy = jnumbers(p, jat(p, piece, j), &two);
            if (!xy) return mh_ref_error(msg, len, "each coefficient must be [x, y] numbers");
            r->coef[0][(i * k1 + j) * 2] = xy[0];
            r->coef[0][(i * k1 + j) * 2 + 1] = xy[1];
            free(xy);
        }
    }
    /* derivative n + 1: prev[:, 1:, :] * powers (as PiecewisePolynomial.__init__) */
    for (int d = 1; d < 4; d++)
        for (int i = 0; i < m; i++)
            for (int j = 1; j < k1 - d + 1; j++)
                for (int a = 0; a < 2; a++)
                    r->coef[d][(i * k1 + j - 1) * 2 + a] = r->coef[d - 1][(i * k1 + j) * 2 + a] * (double)j;
    return 0;
}

/* the (n, 2) points at key "points" of o, n ≥ at_least, finite, none equal to the one before
 * (closed: nor the last to the first): references.paths._points. NULL with msg. */
static double *mh_ref_points(const jparser *p, int o, int closed, int *n_out, char *msg, size_t len) {
    int arr = jget(p, o, "points"), n = arr >= 0 && p->nodes[arr].type == J_ARR ? p->nodes[arr].n : -1;
    int at_least = closed ? 3 : 2;
    if (n < at_least) {
        if (msg && len) snprintf(msg, len, "parameter reference: points must be at least %d [x, y] pairs", at_least);
        return NULL;
    }
    double *pts = malloc(sizeof(double) * 2 * (size_t)n);
    if (!pts) {
        mh_ref_error(msg, len, "out of memory");
        return NULL;
    }
    for (int i = 0; i < n; i++) {
        int two = 2;
        double *xy = jnumbers(p, jat(p, arr, i), &two);
        if (!xy) {
            free(pts);
            mh_ref_error(msg, len, "points must be [x, y] pairs of finite numbers");
            return NULL;
        }
        pts[2 * i] = xy[0];
        pts[2 * i + 1] = xy[1];
        free(xy);
    }
    for (int i = 0; i < (closed ? n : n - 1); i++) {
        int j = (i + 1) % n;
        if (hypot(pts[2 * j] - pts[2 * i], pts[2 * j + 1] - pts[2 * i + 1]) == 0.0) {
            if (msg && len)
                snprintf(msg, len, "parameter reference: points must differ from the one before, got point %d equal "
                         "to point %d", j, i);
            free(pts);
            return NULL;
        }
    }
    *n_out = n;
    return pts;
}

/* x (8, 2) with M x = rhs by Gaussian elimination with partial pivoting, M (8, 8) destroyed */
static int mh_solve8(double M[64], double rhs[16]) {
    for (int col = 0; col < 8; col++) {
        int piv = col;
        for (int i = col + 1; i < 8; i++)
            if (fabs(M[i * 8 + col]) > fabs(M[piv * 8 + col])) piv = i;
        if (!(M[piv * 8 + col] != 0.0)) return 1;
        for (int j = 0; j < 8 && piv != col; j++) {
            double t = M[col * 8 + j];
            M[col * 8 + j] = M[piv * 8 + j];
            M[piv * 8 + j] = t;
        }
        for (int a = 0; a < 2 && piv != col; a++) {
            double t = rhs[col * 2 + a];
            rhs[col * 2 + a] = rhs[piv * 2 + a];
            rhs[piv * 2 + a] = t;
        }
        for (int i = col + 1; i < 8; i++) {
            double f = M[i * 8 + col] / M[col * 8 + col];
            for (int j = col; j < 8; j++) M[i * 8 + j] -= f * M[col * 8 + j];
            for (int a = 0; a < 2; a++) rhs[i * 2 + a] -= f * rhs[col * 2 + a];
        }
    }
    for (int i = 7; i >= 0; i--)
        for (int a = 0; a < 2; a++) {
            double acc = rhs[i * 2 + a];
            for (int j = i + 1; j < 8; j++) acc -= M[i * 8 + j] * rhs[j * 2 + a];
            rhs[i * 2 + a] = acc / M[i * 8 + i];
        }
    return 0;
}

/* references.paths.hermite_blend: the septic from a (velocity va) to b (vb) in T, zero
 * acceleration and jerk at both ends; ascending coefficients (8, 2) into out */
static int mh_hermite_blend(const double a[2], const double va[2], const double b[2], const double vb[2], double T,
                            double out[16]) {
    static const double fact[8] = {1, 1, 2, 6, 24, 120, 720, 5040};
    double M[64];
    int row = 0;
    for (int end = 0; end < 2; end++) {
        double tt = end ? T : 0.0;
        const double *pv = end ? b : a, *vv = end ? vb : va;
        for (int order = 0; order < 4; order++, row++) {
            for (int j = 0; j < 8; j++)
                M[row * 8 + j] = j < order ? 0.0 : fact[j] / fact[j - order] * pow(tt, (double)(j - order));
            for (int c = 0; c < 2; c++) out[row * 2 + c] = order == 0 ? pv[c] : (order == 1 ? vv[c] : 0.0);
        }
    }
    return mh_solve8(M, out);
}

/* "polyline" in C: references.paths.PolylineReference, built into the piecewise form */
static int mh_ref_polyline(const jparser *p, int o, mh_reference *r, char *msg, size_t len) {
    int cl = jget(p, o, "closed"), n = 0;
    int closed = cl >= 0 && p->nodes[cl].type == J_BOOL && p->nodes[cl].num != 0.0;
    double v, d;
    if (jpositive(p, o, "speed", &v, msg, len) || jpositive(p, o, "turn_distance", &d, msg, len)) return 1;
    double *pts = mh_ref_points(p, o, closed, &n, msg, len);
    if (!pts) return 1;
    int n_legs = closed ? n : n - 1, max_pieces = 2 * n_legs + 1, rc = 1;
    double *dirs = malloc(sizeof(double) * 2 * (size_t)n_legs), *len_ = malloc(sizeof(double) * (size_t)n_legs);
    r->starts = malloc(sizeof(double) * (size_t)max_pieces);
    r->k1 = 8;
    for (int k = 0; k < 4; k++) r->coef[k] = calloc((size_t)max_pieces * 16, sizeof(double));
    if (!dirs || !len_ || !r->starts || !r->coef[0] || !r->coef[1] || !r->coef[2] || !r->coef[3]) {
        mh_ref_error(msg, len, "out of memory");
        goto done;
    }
    for (int i = 0; i < n_legs; i++) {
        int j = (i + 1) % n;
        double lx = pts[2 * j] - pts[2 * i], ly = pts[2 * j + 1] - pts[2 * i + 1];
        len_[i] = hypot(lx, ly);
        dirs[2 * i] = lx / len_[i];
        dirs[2 * i + 1] = ly / len_[i];
    }
    double t = 0.0;
    int m = 0;
    for (int i = 0; i < n_legs; i++) {
        int before = closed || i > 0, after = closed || i < n_legs - 1;
        double straight = len_[i] - d * (double)(before + after);
        if (straight < 0) {
            if (msg && len)
                snprintf(msg, len, "parameter reference: turn_distance must be at most half of every line between "
                         "two turns, got %.17g m with line %d %.6g m long", d, i, len_[i]);
            goto done;
        }
        if (straight / v > 0) {
            double *c = r->coef[0] + (size_t)m * 16;
            for (int a = 0; a < 2; a++) {
                c[a] = pts[2 * i + a] + (before ? d * dirs[2 * i + a] : 0.0);
                c[2 + a] = v * dirs[2 * i + a];
            }
            r->starts[m++] = t;
            t += straight / v;
        }
        if (after) {
            int j = (i + 1) % n_legs;
            const double *corner = pts + 2 * ((i + 1) % n);
            double a[2], b[2], va[2], vb[2], T = 2 * d / v;
            for (int q = 0; q < 2; q++) {
                a[q] = corner[q] - d * dirs[2 * i + q];
                b[q] = corner[q] + d * dirs[2 * j + q];
                va[q] = v * dirs[2 * i + q];
                vb[q] = v * dirs[2 * j + q];
            }
            if (T > 0) {
                if (mh_hermite_blend(a, va, b, vb, T, r->coef[0] + (size_t)m * 16)) {
                    mh_ref_error(msg, len, "a turn of the polyline could not be blended");
                    goto done;
                }
                r->starts[m++] = t;
                t += T;
            }
        }
    }
    if (!closed) {
        double *c = r->coef[0] + (size_t)m * 16;
        for (int a = 0; a < 2; a++) {
            c[a] = pts[2 * (n - 1) + a];
            c[2 + a] = v * dirs[2 * (n_legs - 1) + a];
        }
        r->starts[m++] = t;
    }
    r->m = m;
    r->end = t;
    r->closed = closed;
    for (int k = 1; k < 4; k++)
        for (int i = 0; i < m; i++)
            for (int j = 1; j < 8 - k + 1; j++)
                for (int a = 0; a < 2; a++)
                    r->coef[k][(i * 8 + j - 1) * 2 + a] = r->coef[k - 1][(i * 8 + j) * 2 + a] * (double)j;
    rc = 0;
done:
    free(pts);
    free(dirs);
    free(len_);
    return rc;
}

#define MH_MAX_WAYPOINTS 65

/* x with M x = rhs (n×n, 2 right-hand sides) by Gaussian elimination with partial pivoting */
static int mh_solve_dense(int n, double *M, double *rhs) {
    for (int col = 0; col < n; col++) {
        int piv = col;
        for (int i = col + 1; i < n; i++)
            if (fabs(M[(size_t)i * n + col]) > fabs(M[(size_t)piv * n + col])) piv = i;
        if (!(M[(size_t)piv * n + col] != 0.0)) return 1;
        if (piv != col) {
            for (int j = 0; j < n; j++) {
                double t = M[(size_t)col * n + j];
                M[(size_t)col * n + j] = M[(size_t)piv * n + j];
                M[(size_t)piv * n + j] = t;
            }
            for (int a = 0; a < 2; a++) {
                double t = rhs[col * 2 + a];
                rhs[col * 2 + a] = rhs[piv * 2 + a];
                rhs[piv * 2 + a] = t;
            }
        }
        for (int i = col + 1; i < n; i++) {
            double f = M[(size_t)i * n + col] / M[(size_t)col * n + col];
            if (f == 0.0) continue;
            for (int j = col; j < n; j++) M[(size_t)i * n + j] -= f * M[(size_t)col * n + j];
            for (int a = 0; a < 2; a++) rhs[i * 2 + a] -= f * rhs[col * 2 + a];
        }
    }
    for (int i = n - 1; i >= 0; i--)
        for (int a = 0; a < 2; a++) {
            double acc = rhs[i * 2 + a];
            for (int j = i + 1; j < n; j++) acc -= M[(size_t)i * n + j] * rhs[j * 2 + a];
            rhs[i * 2 + a] = acc / M[(size_t)i * n + i];
        }
    return 0;
}

/* "waypoints" in C: references.paths.WaypointReference, the septic (C^6) interpolating spline
 * of position against time (scipy's make_interp_spline, k = 7) solved here piece by piece in
 * the normalised variable s = (t − t_i)/h_i: values at both ends of every piece, derivatives
 * 1..6 continuous at interior points (and across the closing point of a closed path), and at
 * the ends of an open path velocity v0, v1 with zero acceleration and jerk. The same spline
 * as Python's (unique), up to round-off. */
static int mh_ref_waypoints(const jparser *p, int o, mh_reference *r, char *msg, size_t len) {
    static const double fact[8] = {1, 1, 2, 6, 24, 120, 720, 5040};
    int cl = jget(p, o, "closed"), n0 = 0, rc = 1;
    int closed = cl >= 0 && p->nodes[cl].type == J_BOOL && p->nodes[cl].num != 0.0;
    double v;
    if (jpositive(p, o, "speed", &v, msg, len)) return 1;
    double *pts0 = mh_ref_points(p, o, closed, &n0, msg, len);
    if (!pts0) return 1;
    int n = closed ? n0 + 1 : n0, N = n - 1, size = 8 * N;
    if (n0 > MH_MAX_WAYPOINTS) {
        free(pts0);
        if (msg && len)
            snprintf(msg, len, "parameter reference: at most %d waypoints natively (more as the piecewise form of "
                     "binding.native_reference)", MH_MAX_WAYPOINTS);
        return 1;
    }
    double *pts = malloc(sizeof(double) * 2 * (size_t)n), *times = malloc(sizeof(double) * (size_t)n);
    double *M = calloc((size_t)size * (size_t)size, sizeof(double)), *rhs = calloc((size_t)size * 2, sizeof(double));
    r->starts = malloc(sizeof(double) * (size_t)(N + 1));
    r->k1 = 8;
    for (int k = 0; k < 4; k++) r->coef[k] = calloc((size_t)(N + 1) * 16, sizeof(double));
    if (!pts || !times || !M || !rhs || !r->starts || !r->coef[0] || !r->coef[1] || !r->coef[2] || !r->coef[3]) {
        mh_ref_error(msg, len, "out of memory");
        goto done;
    }
    memcpy(pts, pts0, sizeof(double) * 2 * (size_t)n0);
    if (closed) {
        pts[2 * n0] = pts0[0];
        pts[2 * n0 + 1] = pts0[1];
    }
    double cum = 0.0, chord0 = 0.0, chord1 = 0.0;
    times[0] = 0.0 / v;
    for (int i = 0; i < N; i++) { /* np.r_[0.0, np.cumsum(chords)] / speed */
        double c = hypot(pts[2 * i + 2] - pts[2 * i], pts[2 * i + 3] - pts[2 * i + 1]);
        if (i == 0) chord0 = c;
        chord1 = c;
        cum += c;
        times[i + 1] = cum / v;
    }
    int row = 0;
#define A_(i, j) M[(size_t)row * size + 8 * (i) + (j)]
    for (int i = 0; i < N; i++) { /* values at both ends of piece i */
        A_(i, 0) = 1.0;
        rhs[row * 2] = pts[2 * i];
        rhs[row * 2 + 1] = pts[2 * i + 1];
        row++;
        for (int j = 0; j < 8; j++) A_(i, j) = 1.0;
        rhs[row * 2] = pts[2 * i + 2];
        rhs[row * 2 + 1] = pts[2 * i + 3];
        row++;
    }
    for (int i = 0; i < (closed ? N : N - 1); i++) { /* derivatives 1..6 continuous from piece i to i + 1 */
        int q = (i + 1) % N;
        double ratio = (times[i + 1] - times[i]) / (times[q + 1] - times[q]);
        for (int d = 1; d <= 6; d++, row++) {
            for (int j = d; j < 8; j++) A_(i, j) = fact[j] / fact[j - d];
            A_(q, d) -= fact[d] * pow(ratio, (double)d);
        }
    }
    if (!closed) { /* v0, v1 with zero acceleration and jerk */
        double h0 = times[1] - times[0], h1 = times[N] - times[N - 1];
        for (int d = 1; d <= 3; d++, row++) {
            A_(0, d) = fact[d];
            for (int a = 0; a < 2 && d == 1; a++) rhs[row * 2 + a] = v * (pts[2 + a] - pts[a]) / chord0 * h0;
        }
        for (int d = 1; d <= 3; d++, row++) {
            for (int j = d; j < 8; j++) A_(N - 1, j) = fact[j] / fact[j - d];
            for (int a = 0; a < 2 && d == 1; a++)
                rhs[row * 2 + a] = v * (pts[2 * (n - 1) + a] - pts[2 * (n - 2) + a]) / chord1 * h1;
        }
    }
#undef A_
    if (row != size || mh_solve_dense(size, M, rhs)) {
        mh_ref_error(msg, len, "the waypoint spline could not be solved");
        goto done;
    }
    for (int i = 0; i < N; i++) { /* ascending coefficients in t − t_i */
        double h = times[i + 1] - times[i];
        r->starts[i] = times[i];
        for (int j = 0; j < 8; j++)
            for (int a = 0; a < 2; a++) r->coef[0][(i * 8 + j) * 2 + a] = rhs[(8 * i + j) * 2 + a] / pow(h, (double)j);
    }
    r->m = N;
    if (!closed) { /* on straight beyond the last point, at the spline's final velocity */
        double *c = r->coef[0] + (size_t)N * 16, h = times[N] - times[N - 1];
        for (int a = 0; a < 2; a++) {
            double vel = 0.0;
            for (int j = 1; j < 8; j++) vel += (double)j * rhs[(8 * (N - 1) + j) * 2 + a];
            c[a] = pts[2 * (n - 1) + a];
            c[2 + a] = vel / h;
        }
        r->starts[N] = times[N];
        r->m = N + 1;
    }
    r->end = times[N];
    r->closed = closed;
    for (int k = 1; k < 4; k++)
        for (int i = 0; i < r->m; i++)
            for (int j = 1; j < 8 - k + 1; j++)
                for (int a = 0; a < 2; a++)
                    r->coef[k][(i * 8 + j - 1) * 2 + a] = r->coef[k - 1][(i * 8 + j) * 2 + a] * (double)j;
    rc = 0;
done:
    free(pts0);
    free(pts);
    free(times);
    free(M);
    free(rhs);
    return rc;
}

/* x with A x = b for an n×n matrix given as rows, row r holding w values from column
 * start[r] (vals[r·w …]), with nonzeros only within kl below and ku above the diagonal:
 * Gaussian elimination with partial pivoting in band storage (row r keeps the columns
 * [r − kl, r + kl + ku], room for the fill-in of pivoting). b (n,) overwritten by x. 0 on
 * success, 1 singular, 2 out of memory. */
static int mh_solve_band(int n, int w, const int *start, const double *vals, double *b) {
    int kl = 0, ku = 0;
    for (int r = 0; r < n; r++)
        for (int j = 0; j < w; j++)
            if (vals[(size_t)r * w + j] != 0.0) {
                int c = start[r] + j;
                if (r - c > kl) kl = r - c;
                if (c - r > ku) ku = c - r;
            }
    int W = 2 * kl + ku + 1;
    double *B = calloc((size_t)n * (size_t)W, sizeof(double));
    if (!B) return 2;
#define BAND(r, c) B[(size_t)(r) * W + ((c) - ((r) - kl))]
    for (int r = 0; r < n; r++)
        for (int j = 0; j < w; j++)
            if (vals[(size_t)r * w + j] != 0.0) BAND(r, start[r] + j) = vals[(size_t)r * w + j];
    int rc = 0;
    for (int col = 0; col < n && !rc; col++) {
        int piv = col, last = col + kl < n - 1 ? col + kl : n - 1, top = col + kl + ku < n - 1 ? col + kl + ku : n - 1;
        for (int i = col + 1; i <= last; i++)
            if (fabs(BAND(i, col)) > fabs(BAND(piv, col))) piv = i;
        if (!(BAND(piv, col) != 0.0)) {
            rc = 1;
            break;
        }
        if (piv != col) {
            for (int c = col; c <= top; c++) {
                double t = BAND(col, c);
                BAND(col, c) = BAND(piv, c);
                BAND(piv, c) = t;
            }
            double t = b[col];
            b[col] = b[piv];
            b[piv] = t;
        }
        for (int i = col + 1; i <= last; i++) {
            double f = BAND(i, col) / BAND(col, col);
            if (f == 0.0) continue;
            for (int c = col; c <= top; c++) BAND(i, c) -= f * BAND(col, c);
            b[i] -= f * b[col];
        }
    }
    for (int i = n - 1; i >= 0 && !rc; i--) {
        double acc = b[i];
        int top = i + kl + ku < n - 1 ? i + kl + ku : n - 1;
        for (int c = i + 1; c <= top; c++) acc -= BAND(i, c) * b[c];
        b[i] = acc / BAND(i, i);
    }
#undef BAND
    free(B);
    return rc;
}

/* The along-path rate profile in C (references.time_scaling.TimeMap): ρ the quintic (C^4)
 * interpolating spline of the rates at the knots with ρ' = ρ'' = 0 at both ends (scipy's
 * make_interp_spline, k = 5), solved piece by piece in s = (τ' − k_i)/h_i; σ = ∫ ρ from 0;
 * stored as the four pieces σ, ρ, ρ', ρ'' (ascending in τ' − k_i) that mh_ppoly evaluates. */
static int mh_ref_profile(const jparser *p, int ts, mh_reference *r, char *msg, size_t len) {
    static const double fact[6] = {1, 1, 2, 6, 24, 120};
    int n = -1, nr = -1, rc = 1;
    double *knots = jnumbers(p, jget(p, ts, "knots"), &n), *rates = jnumbers(p, jget(p, ts, "rates"), &nr);
    double *M = NULL, *rhs = NULL;
    if (!knots || !rates || n < 6 || nr != n || n > 1000000) {
        mh_ref_error(msg, len, "time_scale.knots must be at least 6 times, as many as the rates");
        goto done;
    }
    if (knots[0] != 0.0) {
        mh_ref_error(msg, len, "time_scale.knots must be finite increasing times from 0");
        goto done;
    }
    for (int i = 0; i < n; i++) {
        if (i > 0 && !(knots[i] > knots[i - 1])) {
            mh_ref_error(msg, len, "time_scale.knots must be finite increasing times from 0");
            goto done;
        }
        if (!(rates[i] > 0 && rates[i] <= 1)) {
            mh_ref_error(msg, len, "time_scale.rates must be in (0, 1]");
            goto done;
        }
    }
    int N = n - 1, size = 6 * N, row = 0;
    /* rows in band order: ρ' = ρ'' = 0 at the start, then per piece its two values and the
     * continuity of derivatives 1..4 into the next, then ρ' = ρ'' = 0 at the end */
    int *start = calloc((size_t)size, sizeof(int));
    M = calloc((size_t)size * 12, sizeof(double));
    rhs = calloc((size_t)size, sizeof(double));
    r->px = malloc(sizeof(double) * (size_t)n);
    const int deg1[4] = {7, 6, 5, 4};
    for (int d = 0; d < 4; d++) {
        r->pdeg[d] = deg1[d];
        r->pc[d] = calloc((size_t)N * (size_t)deg1[d], sizeof(double));
    }
    if (!start || !M || !rhs || !r->px || !r->pc[0] || !r->pc[1] || !r->pc[2] || !r->pc[3]) {
        free(start);
        mh_ref_error(msg, len, "out of memory");
        goto done;
    }
#define B_(i, j) M[(size_t)row * 12 + 6 * ((i) - start[row] / 6) + (j)]
    for (int d = 1; d <= 2; d++, row++) {
        start[row] = 0;
        B_(0, d) = fact[d];
    }
    for (int i = 0; i < N; i++) {
        start[row] = 6 * i;
        B_(i, 0) = 1.0;
        rhs[row++] = rates[i];
        start[row] = 6 * i;
        for (int j = 0; j < 6; j++) B_(i, j) = 1.0;
        rhs[row++] = rates[i + 1];
        if (i == N - 1) break;
        double ratio = (knots[i + 1] - knots[i]) / (knots[i + 2] - knots[i + 1]);
        for (int d = 1; d <= 4; d++, row++) {
            start[row] = 6 * i;
            for (int j = d; j < 6; j++) B_(i, j) = fact[j] / fact[j - d];
            B_(i + 1, d) -= fact[d] * pow(ratio, (double)d);
        }
    }
    for (int d = 1; d <= 2; d++, row++) {
        start[row] = 6 * (N - 1);
        for (int j = d; j < 6; j++) B_(N - 1, j) = fact[j] / fact[j - d];
    }
#undef B_
    int solved = row == size ? mh_solve_band(size, 12, start, M, rhs) : 1;
    free(start);
    if (solved) {
        mh_ref_error(msg, len, "the rate spline of time_scale could not be solved");
        goto done;
    }
    memcpy(r->px, knots, sizeof(double) * (size_t)n);
    double sigma0 = 0.0;
    for (int i = 0; i < N; i++) {
        double h = knots[i + 1] - knots[i], rho[6];
        for (int j = 0; j < 6; j++) rho[j] = rhs[6 * i + j] / pow(h, (double)j);
        double *S = r->pc[0] + 7 * i, *R0 = r->pc[1] + 6 * i, *R1 = r->pc[2] + 5 * i, *R2 = r->pc[3] + 4 * i;
        S[0] = sigma0;
        for (int j = 0; j < 6; j++) {
            S[j + 1] = rho[j] / (double)(j + 1);
            R0[j] = rho[j];
        }
        for (int j = 1; j < 6; j++) R1[j - 1] = rho[j] * (double)j;
        for (int j = 2; j < 6; j++) R2[j - 2] = rho[j] * (double)j * (double)(j - 1);
        double acc = 0.0, z = 1.0;
        for (int j = 0; j < 7; j++, z *= h) acc += S[j] * z;
        sigma0 = acc;
    }
    r->np_ = n;
    r->p_end = knots[N];
    r->sigma_end = sigma0;
    r->rate_end = rates[N];
    r->profile = 1;
    rc = 0;
done:
    free(knots);
    free(rates);
    free(M);
    free(rhs);
    return rc;
}

static int mh_ref_time_scale(const jparser *p, int ts, mh_reference *r, char *msg, size_t len) {
    static const char *const ts_keys[] = {"factor", "knots", "rates", "pieces", NULL};
    if (p->nodes[ts].type != J_OBJ) return mh_ref_error(msg, len, "time_scale must be an object");
    if (jonly(p, ts, ts_keys, "time_scale of a", msg, len)) return 1;
    int f = jget(p, ts, "factor");
    r->factor = 1.0;
    if (f >= 0) {
        if (p->nodes[f].type != J_NUM || !isfinite(p->nodes[f].num) || !(p->nodes[f].num >= 1.0))
            return mh_ref_error(msg, len, "time_scale.factor must be a finite number >= 1");
        r->factor = p->nodes[f].num;
    }
    int pieces = jget(p, ts, "pieces"), knots = jget(p, ts, "knots");
    r->scaled = !(r->factor == 1.0 && pieces < 0 && knots < 0);
    if (pieces < 0 && knots >= 0) return mh_ref_profile(p, ts, r, msg, len);
    if (pieces < 0) return 0;
    int n = -1;
    r->px = jnumbers(p, jget(p, pieces, "x"), &n);
    if (!r->px || n < 2) return mh_ref_error(msg, len, "time_scale.pieces.x must be breakpoints");
    r->np_ = n;
    if (jpositive(p, pieces, "end", &r->p_end, msg, len) || jpositive(p, pieces, "sigma_end", &r->sigma_end, msg, len) ||
        jpositive(p, pieces, "rate_end", &r->rate_end, msg, len))
        return 1;
    int cs = jget(p, pieces, "c");
    if (cs < 0 || p->nodes[cs].type != J_ARR || p->nodes[cs].n != 4)
        return mh_ref_error(msg, len, "time_scale.pieces.c must be four piecewise polynomials");
    for (int d = 0; d < 4; d++) {
        int arr = jat(p, cs, d);
        if (arr < 0 || p->nodes[arr].type != J_ARR || p->nodes[arr].n != n - 1)
            return mh_ref_error(msg, len, "time_scale.pieces.c: one coefficient list per interval");
        int deg1 = -1;
        for (int i = 0; i < n - 1; i++) {
            int k = deg1;
            double *v = jnumbers(p, jat(p, arr, i), &k);
            if (!v || k < 1) {
                free(v);
                return mh_ref_error(msg, len, "time_scale.pieces.c: numbers, as many per interval");
            }
            if (deg1 < 0) {
                deg1 = k;
                r->pdeg[d] = k;
                r->pc[d] = malloc(sizeof(double) * (size_t)k * (size_t)(n - 1));
                if (!r->pc[d]) {
                    free(v);
                    return mh_ref_error(msg, len, "out of memory");
                }
            }
            memcpy(r->pc[d] + (size_t)i * (size_t)k, v, sizeof(double) * (size_t)k);
            free(v);
        }
    }
    r->profile = 1;
    return 0;
}

/* The reference of the String parameter (NULL or "": the eight of a1, a2, a3). 0, or 1 with msg. */
static int mh_ref_parse(double a1, double a2, double a3, const char *text, mh_reference *r, char *msg, size_t len) {
    memset(r, 0, sizeof *r);
    r->kind = REF_EIGHT;
    r->a1 = a1;
    r->a2 = a2;
    r->a3 = a3;
    r->factor = 1.0;
    if (text == NULL || text[0] == '\0') return 0;
    jparser p = {text, NULL, 0, 0, 0};
    int root = jvalue(&p), rc = 1;
    jskip(&p);
    if (root < 0 || *p.s != '\0' || p.nodes[root].type != J_OBJ) {
        rc = mh_ref_error(msg, len, "not a JSON object");
        goto done;
    }
    int kind = jget(&p, root, "kind");
    if (kind < 0 || p.nodes[kind].type != J_STR) {
        rc = mh_ref_error(msg, len, "kind must be one of eight, circle, piecewise");
        goto done;
    }
    const char *k = p.nodes[kind].str;
    int kl = p.nodes[kind].len;
    static const char *const eight_keys[] = {"kind", "time_scale", "a1", "a2", "a3", NULL};
    static const char *const circle_keys[] = {"kind", "time_scale", "radius", "speed", "clockwise", NULL};
    static const char *const poly_keys[] = {"kind", "time_scale", "points", "speed", "turn_distance", "closed", NULL};
    static const char *const way_keys[] = {"kind", "time_scale", "points", "speed", "closed", NULL};
    static const char *const pw_keys[] = {"kind", "time_scale", "starts", "end", "closed", "coefficients", NULL};
    const char *const *keys = (kl == 5 && !strncmp(k, "eight", 5))       ? eight_keys
                              : (kl == 6 && !strncmp(k, "circle", 6))    ? circle_keys
                              : (kl == 8 && !strncmp(k, "polyline", 8))  ? poly_keys
                              : (kl == 9 && !strncmp(k, "waypoints", 9)) ? way_keys
                                                                         : pw_keys;
    char kind_name[16];
    snprintf(kind_name, sizeof kind_name, "%.*s", kl < 15 ? kl : 15, k);
    if (jonly(&p, root, keys, kind_name, msg, len)) goto done;
    if (kl == 5 && !strncmp(k, "eight", 5)) {
        r->kind = REF_EIGHT;
        if (jpositive(&p, root, "a1", &r->a1, msg, len) || jpositive(&p, root, "a2", &r->a2, msg, len) ||
            jpositive(&p, root, "a3", &r->a3, msg, len))
            goto done;
    } else if (kl == 6 && !strncmp(k, "circle", 6)) {
        r->kind = REF_CIRCLE;
        int cw = jget(&p, root, "clockwise");
        if (jpositive(&p, root, "radius", &r->radius, msg, len) || jpositive(&p, root, "speed", &r->speed, msg, len))
            goto done;
        r->clockwise = cw >= 0 && p.nodes[cw].type == J_BOOL && p.nodes[cw].num != 0.0;
    } else if (kl == 8 && !strncmp(k, "polyline", 8)) {
        r->kind = REF_PIECEWISE;
        if (mh_ref_polyline(&p, root, r, msg, len)) goto done;
    } else if (kl == 9 && !strncmp(k, "waypoints", 9)) {
        r->kind = REF_PIECEWISE;
        if (mh_ref_waypoints(&p, root, r, msg, len)) goto done;
    } else if (kl == 9 && !strncmp(k, "piecewise", 9)) {
        r->kind = REF_PIECEWISE;
        if (mh_ref_piecewise(&p, root, r, msg, len)) goto done;
    } else {
        rc = mh_ref_error(msg, len, "kind must be eight, circle, polyline, waypoints or piecewise");
        goto done;
    }
    int ts = jget(&p, root, "time_scale");
    if (ts >= 0 && mh_ref_time_scale(&p, ts, r, msg, len)) goto done;
    rc = 0;
done:
    free(p.nodes);
    if (rc) mh_ref_free(r);
    return rc;
}

/* ---- evaluation ---------------------------------------------------------------------------------- */

/* the base's flat outputs and derivatives (rows x, ẋ, ẍ, x⃛) at t */
static void mh_base_flat(const mh_reference *r, double t, double x[4], double y[4]) {
    if (r->kind == REF_EIGHT) { /* EightReference.flat_outputs */
        double wx = 1.0 / r->a3, wy = 1.0 / (2.0 * r->a3);
        double sx = sin(wx * t), cx = cos(wx * t), sy = sin(wy * t), cy = cos(wy * t);
        double a1 = r->a1, a2 = r->a2;
        x[0] = a1 * sx;
        x[1] = a1 * wx * cx;
        x[2] = -a1 * pow(wx, 2.0) * sx;
        x[3] = -a1 * pow(wx, 3.0) * cx;
        y[0] = a2 * sy;
        y[1] = a2 * wy * cy;
        y[2] = -a2 * pow(wy, 2.0) * sy;
        y[3] = -a2 * pow(wy, 3.0) * cy;
    } else if (r->kind == REF_CIRCLE) { /* CircleReference.flat_outputs */
        double R = r->radius, v = r->speed, w = v / R, th = w * t, s = sin(th), c = cos(th);
        double sign = r->clockwise ? -1.0 : 1.0;
        x[0] = R * s;
        x[1] = v * c;
        x[2] = -v * w * s;
        x[3] = -v * w * w * c;
        y[0] = sign * (R * (1.0 - c));
        y[1] = sign * (v * s);
        y[2] = sign * (v * w * c);
        y[3] = sign * (-v * w * w * s);
    } else { /* PiecewisePolynomial.evaluate */
        double tt = r->closed ? mh_mod(t, r->end) : t;
        int lo = 0, hi = r->m - 1; /* the last start ≤ tt (np.searchsorted(…, "right") − 1, clipped) */
        while (lo < hi) {
            int mid = (lo + hi + 1) / 2;
            if (r->starts[mid] <= tt) lo = mid;
            else hi = mid - 1;
        }
        int i = lo;
        double u = tt - r->starts[i];
        for (int d = 0; d < 4; d++) {
            int n = r->k1 - d;
            const double *c = r->coef[d] + (size_t)i * (size_t)r->k1 * 2;
            double ax = c[(n - 1) * 2], ay = c[(n - 1) * 2 + 1];
            for (int j = n - 2; j >= 0; j--) {
                ax = ax * u + c[j * 2];
                ay = ay * u + c[j * 2 + 1];
            }
            x[d] = ax;
            y[d] = ay;
        }
    }
}

/* scipy's PPoly at xv (extrapolating), ascending coefficients: Σ c_k s^k in scipy's order */
static double mh_ppoly(const mh_reference *r, int d, double xv) {
    int lo = 0, hi = r->np_ - 2; /* the last breakpoint ≤ xv among the first n − 1 */
    while (lo < hi) {
        int mid = (lo + hi + 1) / 2;
        if (r->px[mid] <= xv) lo = mid;
        else hi = mid - 1;
    }
    int i = lo;
    double s = xv - r->px[i], res = 0.0, z = 1.0;
    const double *c = r->pc[d] + (size_t)i * (size_t)r->pdeg[d];
    for (int k = 0; k < r->pdeg[d]; k++) {
        res = res + c[k] * z * 1.0;
        if (k < r->pdeg[d] - 1) z *= s;
    }
    return res;
}

/* the flat outputs of the (time-scaled) reference at t (TimeScaledReference.flat_outputs) */
static void mh_flat(const mh_reference *r, double t, double x[4], double y[4]) {
    if (!r->scaled) {
        mh_base_flat(r, t, x, y);
        return;
    }
    double c = r->factor, tp = t / c, g, g1, g2, g3;
    if (!r->profile) {
        g = tp;
        g1 = 1.0 / c;
        g2 = g3 = 0.0;
    } else {
        double inside = fmin(tp, r->p_end);
        double sigma = mh_ppoly(r, 0, inside), rho = mh_ppoly(r, 1, inside), d_rho = mh_ppoly(r, 2, inside),
               dd_rho = mh_ppoly(r, 3, inside);
        if (tp > r->p_end) {
            sigma = r->sigma_end + r->rate_end * (tp - r->p_end);
            rho = r->rate_end;
            d_rho = dd_rho = 0.0;
        }
        g = sigma;
        g1 = rho / c;
        g2 = d_rho / pow(c, 2.0);
        g3 = dd_rho / pow(c, 3.0);
    }
    double px[4], py[4];
    mh_base_flat(r, g, px, py);
    const double *pp[2] = {px, py};
    double *out[2] = {x, y};
    for (int a = 0; a < 2; a++) {
        const double *q = pp[a];
        out[a][0] = q[0];
        out[a][1] = q[1] * g1;
        out[a][2] = q[2] * g1 * g1 + q[1] * g2;
        out[a][3] = q[3] * pow(g1, 3.0) + 3.0 * q[2] * g1 * g2 + q[1] * g3;
    }
}

/* n for the eight in closed form, with θ = t/(2 a3): ẋ ∝ cos 2θ, ẏ ∝ cos θ. The continuous
 * heading stays in (π/2, 3π/2) while ẋ < 0 (n = 1 where atan2 < 0; at the cut atan2 = +π, as
 * Python's guide puts it), and near 2π while ẋ ≥ 0 with θ mod 2π within π/4 of π (n = 1),
 * near 0 within π/4 of 0 (n = 0), away from the cut. */
static double mh_turns_eight(const mh_reference *r, double t, double dx, double raw) {
    if (dx < 0.0) return raw < 0.0 ? 1.0 : 0.0;
    double theta = mh_mod(t / (2.0 * r->a3), 2.0 * MH_PI);
    return (theta > 0.5 * MH_PI && theta < 1.5 * MH_PI) ? 1.0 : 0.0;
}

static double mh_raw_heading(const mh_reference *r, double t) {
    double x[4], y[4];
    mh_flat(r, t, x, y);
    return atan2(y[1], x[1]);
}

/* np.unwrap's correction of one step dd (its period 2π, discont π) */
static double mh_unwrap_step(double dd) {
    double ddmod = mh_mod(dd + MH_PI, 2.0 * MH_PI) - MH_PI;
    if (ddmod == -MH_PI && dd > 0) ddmod = MH_PI;
    double corr = ddmod - dd;
    return fabs(dd) < MH_PI ? 0.0 : corr;
}

/* the unwrapped heading at grid index i (the grid of FlatReference._extend_heading_grid);
 * and at i + 1 (up_next); 1 if out of memory */
static int mh_grid_heading(mh_reference *r, size_t i, double *up, double *up_next) {
    size_t j = i / MH_CKPT;
    while (r->n_ck <= j) { /* extend the checkpoints */
        if (r->n_ck == r->cap_ck) {
            size_t cap = r->cap_ck ? 2 * r->cap_ck : 64;
            double *a = realloc(r->ck_raw, sizeof(double) * cap);
            if (!a) return 1;
            r->ck_raw = a;
            double *b = realloc(r->ck_cum, sizeof(double) * cap);
            if (!b) return 1;
            r->ck_cum = b;
            r->cap_ck = cap;
        }
        if (r->n_ck == 0) {
            r->ck_raw[0] = mh_raw_heading(r, 0.0);
            r->ck_cum[0] = 0.0;
        } else {
            size_t base = (r->n_ck - 1) * MH_CKPT;
            double prev = r->ck_raw[r->n_ck - 1], cum = r->ck_cum[r->n_ck - 1];
            for (size_t q = base + 1; q <= base + MH_CKPT; q++) {
                double raw = mh_raw_heading(r, (double)q * MH_HEADING_STEP);
                cum += mh_unwrap_step(raw - prev);
                prev = raw;
            }
            r->ck_raw[r->n_ck] = prev;
            r->ck_cum[r->n_ck] = cum;
        }
        r->n_ck++;
    }
    double prev = r->ck_raw[j], cum = r->ck_cum[j];
    for (size_t q = j * MH_CKPT + 1; q <= i + 1; q++) {
        double raw = mh_raw_heading(r, (double)q * MH_HEADING_STEP);
        if (q == i + 1) { /* the next grid point too */
            *up_next = raw + (cum + mh_unwrap_step(raw - prev));
            break;
        }
        cum += mh_unwrap_step(raw - prev);
        prev = raw;
    }
    *up = prev + cum;
    return 0;
}

/* n of φ_d = raw + 2πn: closed form for the eight, the unwrapped grid otherwise; −1e300 if out
 * of memory */
static double mh_turns(mh_reference *r, double t, double dx, double raw) {
    if (r->kind == REF_EIGHT && !r->scaled) return mh_turns_eight(r, t, dx, raw);
    size_t i = (size_t)floor(t / MH_HEADING_STEP);
    while (i > 0 && (double)i * MH_HEADING_STEP > t) i--;
    while ((double)(i + 1) * MH_HEADING_STEP <= t) i++;
    double f0 = 0.0, f1 = 0.0;
    if (mh_grid_heading(r, i, &f0, &f1)) return -1e300;
    double x0 = (double)i * MH_HEADING_STEP, x1 = (double)(i + 1) * MH_HEADING_STEP;
    double guide = t == x0 ? f0 : (f1 - f0) / (x1 - x0) * (t - x0) + f0; /* np.interp */
    return nearbyint((guide - raw) / (2.0 * MH_PI));
}

/* ξ_d (5,), u_d (2,) of (33) at t ≥ 0 (FlatReference.sample), β1, β2 of the model. 0, or 1
 * with msg. The heading checkpoints are filled on the way (r is the instance's cache). */
static int mh_ref_eval(mh_reference *r, const double beta[2], double t, double xi_d[5], double u_d[2], char *msg,
                       size_t len) {
    double x[4], y[4];
    if (!(t >= 0.0) || !isfinite(t)) {
        mh_msg(msg, len, "reference times must be finite and non-negative");
        return 1;
    }
    mh_flat(r, t, x, y);
    double dx = x[1], ddx = x[2], dddx = x[3], dy = y[1], ddy = y[2], dddy = y[3];
    double speed2 = dx * dx + dy * dy;
    if (!(speed2 > 0.0) || !isfinite(speed2)) {
        mh_msg(msg, len, "the reference stops (v_d = 0): flatness (33) is singular there");
        return 1;
    }
    double v_d = sqrt(speed2);
    double cross = dx * ddy - ddx * dy, dot_ = dx * ddx + dy * ddy;
    double omega_d = cross / speed2, dv_d = dot_ / v_d;
    double domega_d = (dx * dddy - dddx * dy) / speed2 - 2.0 * cross * dot_ / (speed2 * speed2);
    double s1 = dv_d / beta[0], s2 = domega_d / beta[1];
    u_d[0] = (s1 + s2) / 2.0;
    u_d[1] = (s1 - s2) / 2.0;
    double raw = atan2(dy, dx), n = mh_turns(r, t, dx, raw);
    if (n == -1e300) {
        mh_msg(msg, len, "out of memory (heading grid of the reference)");
        return 1;
    }
    xi_d[0] = x[0];
    xi_d[1] = y[0];
    xi_d[2] = raw + 2.0 * MH_PI * n;
    xi_d[3] = v_d;
    xi_d[4] = omega_d;
    return 0;
}
