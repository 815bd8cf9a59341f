/* The moving-horizon H-infinity controller of Algorithm 1 (Chen et al. 2009), in C99.
 *
 * The contract between the controller core (mhhinf.c and what it includes) and the FMI
 * adapter of the native controller FMU (fmus/native/controller_fmu.c). No FMI here: the core
 * is a plain object, like fmu_controller.mh_hinf.MovingHorizonHinf, which it equals.
 *
 * Rules: C99, no global mutable state, every allocation checked, instance data only; every
 * function reports failure by its return value and a one-line message in msg (never abort,
 * exit or print).
 */
#ifndef MHHINF_H
#define MHHINF_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Status bits, as fmu_controller.base.Status. */
enum {
    MH_RELAXED = 1, MH_LIMITED = 2, MH_CHECK_FAILED = 4, MH_SOLVER_FAILED = 8,
    MH_LOW_SPEED_GUARD = 16, MH_RESTARTED = 32
};

/* Return codes. */
enum { MH_OK = 0, MH_BAD_PARAMETER = 1, MH_BAD_INPUT = 2, MH_OUT_OF_MEMORY = 3, MH_SKIPPED_INSTANT = 4 };

/* The parameters of MHHinfController.fmu, with its names, units and defaults
 * (fmus/mhhinf.py, fmus/controller.py). */
typedef struct {
    double m, I, b, l;          /* controller's robot model: kg, kg.m2, m, m */
    double a1, a2, a3;          /* the eight: m, m, s (used when reference is NULL or "") */
    const char *reference;      /* the String parameter "reference" (NULL or "": the eight) */
    double Ts, r_c, q1, q2, tau_max;   /* s, 1, 1, 1, N.m */
    double c[5];                /* c1..c5 of (7b) */
    int umax_grid;              /* points on [t_k, t_k + Ts] for (13), >= 2 */
    double lmi_margin, eps_margin, check_tol;
    double start_time;          /* t_0 of fmi2SetupExperiment [s] */
    /* S3's relaxation policy (MHHinfConfig.relaxation; appended, the fields above unchanged):
     * "least_r", "joint" or "ladder" (NULL: MHHinfConfig's default, see lmi_data.h; "" is refused),
     * the ladder's step of ε and its number of rungs after ε = 0. */
    const char *relaxation;
    double eps_step;
    int ladder_steps;
} mh_config;

/* The outputs of one evaluation (fmu_controller.base.ControllerOutput). */
typedef struct {
    double tau[2];              /* N.m */
    double xi_d[5];             /* m, m, rad, m/s, rad/s */
    int status;
    double gamma, eps, lyapunov_ratio, solve_time;  /* solve_time [s] of the solves at this call */
    int solves, iterations;
} mh_output;

typedef struct mh_controller mh_controller;

/* Defaults of every field (reference NULL, start_time 0, relaxation NULL: the default policy);
 * the tuning's defaults are MHHinfConfig's, generated into lmi_data.h. */
void mh_config_default(mh_config *cfg);

/* Checks every field; returns MH_OK or MH_BAD_PARAMETER with msg naming the parameter. */
int mh_config_check(const mh_config *cfg, char *msg, size_t msg_len);

/* A controller for cfg (copied: cfg->reference may be freed after the call). */
int mh_create(const mh_config *cfg, mh_controller **out, char *msg, size_t msg_len);
void mh_free(mh_controller *c);

/* S1: back to the state before the first sampling instant. */
void mh_reset(mh_controller *c);

/* The torque at communication point t [s] for the measurement xi (5,): at a sampling instant
 * Algorithm 1 solves (31) first. MH_BAD_INPUT for a non-finite xi or time going backwards,
 * MH_SKIPPED_INSTANT when t passed over the next sampling instant; the state is then unchanged. */
int mh_evaluate(mh_controller *c, double t, const double xi[5], mh_output *out, char *msg, size_t msg_len);

/* The reference at t without evaluating the controller (the outputs before the first call). */
int mh_reference_at(const mh_controller *c, double t, double xi_d[5], double u_d[2]);

/* t_k of the next sampling instant [s]. */
double mh_next_sample_time(const mh_controller *c);

/* The whole state (what the next call depends on) as doubles: mh_state_size() of them. */
size_t mh_state_size(const mh_controller *c);
void mh_get_state(const mh_controller *c, double *state);
int mh_set_state(mh_controller *c, const double *state, char *msg, size_t msg_len);


/* ---- for tests and tools (not needed by an FMI adapter) ---------------------------------- */

/* The conic data of problem `form` (2·with_12e + bounded; lmi_data.h) for one instance, as
 * fmu_controller.lmi._ConicForm.values / constant / c: G's stored values (nnz,), h (m,),
 * c (n,). Sizes in *nnz, *m, *n. MH_BAD_INPUT for a form outside 0..3. */
int mh_conic_data_of(mh_controller *c, int form, const double A[25], const double x_e[5], const double u_max[2],
                     double r_max, double dissipation, double *values, double *h, double *cost, int *nnz, int *m,
                     int *n);

/* The number of inequalities of (31) violated at the point z (27,) (HinfLMI.check_solution;
 * has_rmax/has_diss select r ≤ r_max and (12e)). */
int mh_check_point(const mh_controller *c, const double A[25], const double x_e[5], const double u_max[2],
                   int has_rmax, double r_max, int has_diss, double dissipation, const double z[27]);

/* One solve of problem `form` for one instance as mh_evaluate makes it (sdp_ipm with `first`,
 * the check, the certificate, sdp_ipm again with `retry`, the fallback to a checked last
 * iterate), with sdp_ipm's settings given (6 each, as sdp_ipm_solve takes them; NULL: the
 * controller's own). *taken is 1 with the point taken in z (Q, Y, g, r as fmu_controller.lmi.unpack), 0 if none
 * (z then holds the last, unchecked, iterate); the solve counts in mh_solver_verdicts. Settings
 * that sdp_ipm_solve refuses end that run as IPM_BAD_INPUT, with no point, as a failed run.
 * MH_BAD_INPUT for a form outside 0..3. Every pointer but first and retry must be valid. */
int mh_solve_instance(mh_controller *c, int form, const double A[25], const double x_e[5], const double u_max[2],
                      double r_max, double dissipation, const double first[6], const double retry[6], double z[27],
                      int *taken);

/* Whether y (m,), a dual point of problem `form` for one instance, is taken as a certificate
 * that the problem is infeasible: the test mh_evaluate applies to sdp_ipm's dual iterate when
 * sdp_ipm calls a problem likely infeasible (y/(−hᵀy) in K and Gᵀy/(−hᵀy) ≈ 0). *certified is
 * 1 or 0; MH_BAD_INPUT for a form outside 0..3 or m other than the form's rows. */
int mh_certifies_infeasible(mh_controller *c, int form, const double A[25], const double x_e[5],
                            const double u_max[2], double r_max, double dissipation, const double *y, int m,
                            int *certified);

/* How the solves of this controller since mh_create ended: [0] an optimum of sdp_ipm,
 * [1] a last iterate that passed the check (no certified optimum), [2] a verified certificate
 * of infeasibility, [3] no point. */
void mh_solver_verdicts(const mh_controller *c, long counts[4]);

#ifdef __cplusplus
}
#endif
#endif
