/* A stand-in for the controller core of fmus/native/controller/mhhinf.h, for the tests of the
 * FMI adapter (fmus/native/controller_fmu.c) only: NOT Algorithm 1. tests/test_native_fmus.py
 * builds the native controller FMU with it when the real core (mhhinf.c) is absent.
 *
 * It keeps the contract's observable rules: a sampling instant every Ts from start_time, where it
 * "solves" (solves = 1, gamma changes, a new gain K), skipped instants and time going backwards
 * refused with the state unchanged, the eight as reference, torques clipped to tau_max with the
 * LIMITED bit, and its whole state (k, the last time, K, gamma) through get/set state.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mhhinf.h"

#define TOL 1e-9

struct mh_controller {
    mh_config cfg;
    double k;          /* instants solved so far */
    double last_t;     /* time of the last evaluation [s]; -inf: none */
    double K[10];      /* (2, 5) gain */
    double gamma;
};

void mh_config_default(mh_config *c) {
    static const double weights[5] = {2.0, 2.0, 0.7, 0.5, 0.5};
    memset(c, 0, sizeof *c);
    c->m = 80.0; c->I = 2.0; c->b = 0.075; c->l = 0.325;
    c->a1 = 2.0; c->a2 = 0.5; c->a3 = 7.0;
    c->Ts = 0.2; c->r_c = 1.0; c->q1 = 2.0; c->q2 = 1.0; c->tau_max = 4.0;
    memcpy(c->c, weights, sizeof weights);
    c->umax_grid = 11; c->lmi_margin = 1e-6; c->eps_margin = 1e-4; c->check_tol = 1e-7;
}

int mh_config_check(const mh_config *c, char *msg, size_t n) {
    struct { const char *name; double v; } pos[] = {
        {"m", c->m}, {"I", c->I}, {"b", c->b}, {"l", c->l}, {"a3", c->a3}, {"Ts", c->Ts}, {"r_c", c->r_c},
        {"q1", c->q1}, {"q2", c->q2}, {"tau_max", c->tau_max}, {"lmi_margin", c->lmi_margin},
        {"eps_margin", c->eps_margin}, {"check_tol", c->check_tol}};
    size_t i;
    int any = 0;
    for (i = 0; i < sizeof pos / sizeof pos[0]; ++i) {
        if (!(isfinite(pos[i].v) && pos[i].v > 0)) {
            snprintf(msg, n, "%s must be a positive finite number", pos[i].name);
            return MH_BAD_PARAMETER;
        }
    }
    for (i = 0; i < 5; ++i) {
        if (!(isfinite(c->c[i]) && c->c[i] >= 0)) {
            snprintf(msg, n, "c%d must be a non-negative finite number", (int)i + 1);
            return MH_BAD_PARAMETER;
        }
        any |= c->c[i] > 0;
    }
    if (!any) {
        snprintf(msg, n, "c1..c5 must not all be zero");
        return MH_BAD_PARAMETER;
    }
    if (c->umax_grid < 2) {
        snprintf(msg, n, "umax_grid must be an integer >= 2");
        return MH_BAD_PARAMETER;
    }
    if (c->reference != NULL && c->reference[0] != '\0' && c->reference[0] != '{') {
        snprintf(msg, n, "reference: not a JSON object");
        return MH_BAD_PARAMETER;
    }
    return MH_OK;
}

int mh_create(const mh_config *cfg, mh_controller **out, char *msg, size_t n) {
    mh_controller *c;
    *out = NULL;
    if (mh_config_check(cfg, msg, n) != MH_OK) {
        return MH_BAD_PARAMETER;
    }
    c = (mh_controller *)calloc(1, sizeof *c);
    if (c == NULL) {
        snprintf(msg, n, "out of memory");
        return MH_OUT_OF_MEMORY;
    }
    c->cfg = *cfg;
    c->cfg.reference = NULL; /* not kept: the stub has the eight only */
    mh_reset(c);
    *out = c;
    return MH_OK;
}

void mh_free(mh_controller *c) { free(c); }

void mh_reset(mh_controller *c) {
    c->k = 0;
    c->last_t = -INFINITY;
    memset(c->K, 0, sizeof c->K);
    c->gamma = NAN;
}

int mh_reference_at(const mh_controller *c, double t, double xi_d[5], double u_d[2]) {
    double a1 = c->cfg.a1, a2 = c->cfg.a2, a3 = c->cfg.a3;
    double dx = a1 / a3 * cos(t / a3), dy = a2 / (2 * a3) * cos(t / (2 * a3));
    double ddx = -a1 / (a3 * a3) * sin(t / a3), ddy = -a2 / (4 * a3 * a3) * sin(t / (2 * a3));
    double v = sqrt(dx * dx + dy * dy);
    xi_d[0] = a1 * sin(t / a3);
    xi_d[1] = a2 * sin(t / (2 * a3));
    xi_d[2] = atan2(dy, dx);
    xi_d[3] = v;
    xi_d[4] = (dx * ddy - ddx * dy) / (v * v);
    u_d[0] = u_d[1] = 0.1;
    return MH_OK;
}

double mh_next_sample_time(const mh_controller *c) { return c->cfg.start_time + c->k * c->cfg.Ts; }

static int same(double a, double b) {
    double s = fmin(fabs(a), fabs(b));
    return fabs(a - b) <= TOL * (s > 1 ? s : 1);
}

int mh_evaluate(mh_controller *c, double t, const double xi[5], mh_output *out, char *msg, size_t n) {
    double xi_d[5], u_d[2], next = mh_next_sample_time(c), e[5];
    int i, j, solved = 0;
    for (i = 0; i < 5; ++i) {
        if (!isfinite(xi[i])) {
            snprintf(msg, n, "xi[%d] is not finite", i);
            return MH_BAD_INPUT;
        }
    }
    if (t < c->last_t && !same(t, c->last_t)) {
        snprintf(msg, n, "time went backwards: t = %g s after %g s", t, c->last_t);
        return MH_BAD_INPUT;
    }
    if (t > next && !same(t, next)) {
        snprintf(msg, n, "t = %g s passed over the sampling instant %g s", t, next);
        return MH_SKIPPED_INSTANT;
    }
    if (same(t, next)) {
        t = next; /* an instant: at t_k itself, whatever the round-off of the host's time */
    }
    mh_reference_at(c, t, xi_d, u_d);
    for (i = 0; i < 5; ++i) e[i] = xi[i] - xi_d[i];
    if (same(t, next)) { /* a "solve": a gain that depends on the error and on k */
        for (j = 0; j < 10; ++j) c->K[j] = -0.1 * (1.0 + 0.01 * c->k) * (1.0 + 0.1 * tanh(e[j % 5]));
        c->gamma = 1.0 + 0.01 * c->k + 0.001 * (e[0] * e[0] + e[1] * e[1]);
        c->k += 1;
        solved = 1;
    }
    c->last_t = t;
    memset(out, 0, sizeof *out);
    for (i = 0; i < 2; ++i) {
        double u = u_d[i];
        for (j = 0; j < 5; ++j) u += c->K[5 * i + j] * e[j];
        if (fabs(u) > c->cfg.tau_max) {
            u = u > 0 ? c->cfg.tau_max : -c->cfg.tau_max;
            out->status |= MH_LIMITED;
        }
        out->tau[i] = u;
    }
    memcpy(out->xi_d, xi_d, sizeof xi_d);
    out->gamma = c->gamma;
    out->lyapunov_ratio = e[0] * e[0] + e[1] * e[1];
    out->solves = solved;
    out->iterations = solved ? 7 : 0;
    return MH_OK;
}

size_t mh_state_size(const mh_controller *c) {
    (void)c;
    return 13;
}

void mh_get_state(const mh_controller *c, double *s) {
    s[0] = c->k;
    s[1] = c->last_t;
    memcpy(s + 2, c->K, sizeof c->K);
    s[12] = c->gamma;
}

int mh_set_state(mh_controller *c, const double *s, char *msg, size_t n) {
    if (!(s[0] >= 0 && s[0] == floor(s[0]))) {
        snprintf(msg, n, "k must be a whole number");
        return MH_BAD_INPUT;
    }
    c->k = s[0];
    c->last_t = s[1];
    memcpy(c->K, s + 2, sizeof c->K);
    c->gamma = s[12];
    return MH_OK;
}
