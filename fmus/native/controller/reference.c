/* The flat reference ξ_d(t), u_d(t) of (33) for the native controller core (included by
 * mhhinf.c; not a translation unit of its own).
 *
 * The reference is the String parameter "reference" of MHHinfController.fmu: empty (the
 * eight of a1, a2, a3) or the JSON definition of references/library.py, of these kinds:
 *   {"kind": "eight", "a1": …, "a2": …, "a3": …}                       (in closed form)
 *   {"kind": "circle", "radius": …, "speed": …, "clockwise": false}    (in closed form)
 *   {"kind": "piecewise", "starts": [m], "end": …, "closed": false,
 *    "coefficients": [m][k+1][2]}                                        (prepared form)
 * the last being references.paths.PiecewisePolynomial (ascending coefficients in t − starts[i]),
 * which the Python side prepares for "polyline" and "waypoints" references
 * (fmus/native/controller/binding.py: native_reference). Each may carry
 *   "time_scale": {"factor": c}                                        (uniform), or
 *   "time_scale": {"factor": c, "pieces": {"x": [n], "end": …, "sigma_end": …, "rate_end": …,
 *                  "c": [4][n-1][deg+1]}}                              (prepared form)
 * the latter the four scipy PPoly pieces (σ, ρ, ρ', ρ'') of references.time_scaling.TimeMap,
 * ascending coefficients, evaluated as scipy does (sum of c_k s^k, s = x − x_i).
 * Every evaluation repeats the floating-point operations of the Python code.
 *
 * The heading φ_d = atan2(ẏ_d, ẋ_d) + 2πn is continuous: n from closed form for the eight,
 * otherwise from the heading unwrapped on the grid t_i = 0.01 i from t = 0 as
 * FlatReference.sample does (np.unwrap, np.interp, np.round), kept at checkpoints every
 * MH_CKPT grid points, filled lazily (a cache of the instance: not state).
 */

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
    } else {
        char *end;
        double v = strtod(p->s, &end);
        if (end == p->s) return -1;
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

static int mh_ref_time_scale(const jparser *p, int ts, mh_reference *r, char *msg, size_t len) {
    if (p->nodes[ts].type != J_OBJ) return mh_ref_error(msg, len, "time_scale must be an object");
    int f = jget(p, ts, "factor");
    r->factor = 1.0;
    if (f >= 0) {
        if (p->nodes[f].type != J_NUM || !isfinite(p->nodes[f].num) || !(p->nodes[f].num >= 1.0))
            return mh_ref_error(msg, len, "time_scale.factor must be a finite number >= 1");
        r->factor = p->nodes[f].num;
    }
    int pieces = jget(p, ts, "pieces");
    if (jget(p, ts, "knots") >= 0 && pieces < 0)
        return mh_ref_error(msg, len, "time_scale with knots and rates needs its prepared pieces "
                                      "(binding.native_reference)");
    r->scaled = !(r->factor == 1.0 && pieces < 0);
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
    } else if (kl == 9 && !strncmp(k, "piecewise", 9)) {
        r->kind = REF_PIECEWISE;
        if (mh_ref_piecewise(&p, root, r, msg, len)) goto done;
    } else {
        rc = mh_ref_error(msg, len, "kind must be eight, circle or piecewise (polyline and waypoints as "
                                    "the piecewise form of binding.native_reference)");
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
        int i = 0;
        while (i + 1 < r->m && r->starts[i + 1] <= tt) i++;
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
    int i = 0, n = r->np_;
    while (i + 1 < n - 1 && r->px[i + 1] <= xv) i++;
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
 * 1 if out of memory */
static int mh_grid_heading(mh_reference *r, size_t i, double *up) {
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
    for (size_t q = j * MH_CKPT + 1; q <= i; q++) {
        double raw = mh_raw_heading(r, (double)q * MH_HEADING_STEP);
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
    double f0, f1;
    if (mh_grid_heading(r, i, &f0) || mh_grid_heading(r, i + 1, &f1)) return -1e300;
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
