/* A command-line driver of the controller core, for the sanitiser build
 * (fmus/native/sanitize_core.sh, tests/test_native_core.py).
 *
 * Usage: drive_core --references < lines: each line a reference string; prints "ok" or
 * "refused: <why>" per line (for fuzzing the reference reader), exit 0.
 * Usage: drive_core [reference [cycles]] < trajectory.txt (reference: the String parameter, ""
 * or absent: the eight; cycles: first create that many controllers, each
 * evaluating its reference (the first one the controller too) and freed). Reads lines "t x y phi v omega" (a measured trajectory, SI units) from stdin, evaluates the
 * controller with the default configuration at each, and prints one line per point:
 * "t status tau1 tau2 gamma eps solves iterations" (%.17g). After the last point it saves the
 * state, resets, restores the state and evaluates the last point again, which must give the
 * same torques (exit 3 otherwise). Exit 0 on success, 1 on a refused call, 2 on bad input.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mhhinf.h"

int main(int argc, char **argv) {
    mh_config cfg;
    mh_controller *c = NULL;
    char msg[256];
    mh_config_default(&cfg);
    if (argc > 1 && !strcmp(argv[1], "--references")) {
        static char line[1 << 20];
        while (fgets(line, sizeof line, stdin)) {
            line[strcspn(line, "\n")] = '\0';
            cfg.reference = line;
            if (mh_create(&cfg, &c, msg, sizeof msg) == MH_OK) {
                double xd[5], ud[2];
                int rc = mh_reference_at(c, 3.7, xd, ud);
                printf(rc == MH_OK ? "ok\n" : "ok (reference refused at t = 3.7)\n");
                mh_free(c);
                c = NULL;
            } else {
                printf("refused: %s\n", msg);
            }
        }
        return 0;
    }
    if (argc > 1 && argv[1][0]) cfg.reference = argv[1]; /* the reference string parameter */
    long cycles = argc > 2 ? strtol(argv[2], NULL, 10) : 0;
    for (long i = 0; i < cycles; i++) { /* create/free cycles: leaks show in the sanitiser's report */
        const double xi0[5] = {0.0, -1.0, 0.3, 0.6, 0.4};
        double xd[5], ud[2];
        mh_output o;
        if (mh_create(&cfg, &c, msg, sizeof msg) != MH_OK || mh_reference_at(c, 5.0, xd, ud) != MH_OK ||
            (i == 0 && mh_evaluate(c, 0.0, xi0, &o, msg, sizeof msg) != MH_OK)) {
            fprintf(stderr, "cycle %ld: %s\n", i, msg);
            mh_free(c);
            return 1;
        }
        mh_free(c);
        c = NULL;
    }
    if (mh_create(&cfg, &c, msg, sizeof msg) != MH_OK) {
        fprintf(stderr, "mh_create: %s\n", msg);
        return 1;
    }
    double t, xi[5], last_t = 0.0, last_xi[5] = {0}, last_tau[2] = {0};
    mh_output out;
    int n = 0;
    double *state = malloc(sizeof(double) * mh_state_size(c));
    double *before = malloc(sizeof(double) * mh_state_size(c));
    if (!state || !before) {
        mh_free(c);
        return 1;
    }
    while (scanf("%lf %lf %lf %lf %lf %lf", &t, &xi[0], &xi[1], &xi[2], &xi[3], &xi[4]) == 6) {
        mh_get_state(c, before);
        if (mh_evaluate(c, t, xi, &out, msg, sizeof msg) != MH_OK) {
            fprintf(stderr, "mh_evaluate at t = %g: %s\n", t, msg);
            free(state);
            free(before);
            mh_free(c);
            return 1;
        }
        printf("%.17g %d %.17g %.17g %.17g %.17g %d %d\n", t, out.status, out.tau[0], out.tau[1], out.gamma, out.eps,
               out.solves, out.iterations);
        last_t = t;
        memcpy(last_xi, xi, sizeof xi);
        memcpy(last_tau, out.tau, sizeof last_tau);
        n++;
    }
    int rc = n > 0 ? 0 : 2;
    if (n > 0) { /* the state before the last point, restored into a reset controller */
        mh_get_state(c, state);
        mh_reset(c);
        if (mh_set_state(c, before, msg, sizeof msg) != MH_OK ||
            mh_evaluate(c, last_t, last_xi, &out, msg, sizeof msg) != MH_OK ||
            memcmp(out.tau, last_tau, sizeof last_tau) != 0) {
            fprintf(stderr, "state round trip failed: %s\n", msg);
            rc = 3;
        }
    }
    free(state);
    free(before);
    mh_free(c);
    return rc;
}
