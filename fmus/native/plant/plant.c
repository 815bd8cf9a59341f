/* The native robot FMU: eq. (1) of Chen et al. 2009 with the actuator saturation (2), advanced
 * by classical RK4 with the inputs held over each communication step.
 *
 * The same doubles as plant_models/robot.py (Robot.do_step, _rk4_floats): every operation is
 * the one the Python code does, in the same order, and the build compiles without contraction
 * into fused multiply-adds (-ffp-contract=off) and without fast-math; sin and cos come from the
 * same libm as Python's math module on the same machine.
 *
 * State ξ = [x m, y m, φ rad, v m/s, ω rad/s]; inputs τ1, τ2 [N·m] (commanded), w1 [N],
 * w2 [N·m]; outputs ξ and the applied torques clip(τ_j, ±tau_max) (2). Parameters m [kg],
 * I [kg·m²], b [m], l [m], tau_max [N·m] (m, I and tau_max tunable), the initial state x0 …
 * omega0 and the longest internal step integration_step [s]. The variables are those of the
 * pythonfmu WMRPlant (fmu_variables.h, generated from its modelDescription.xml).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "cosim.h"
#include "fmu_variables.h"

/* Most internal RK4 steps in one communication step: a longer step is discarded rather than
 * left to run for minutes. */
#define MAX_SUBSTEPS 100000000.0

typedef struct {
    int built;      /* xi holds the robot's state (else: the initial state, built at first use) */
    double xi[5];   /* ξ = [x, y, φ, v, ω] */
    double time;    /* s, the robot's own clock (Robot.time) */
} plant;

static const fmu_variable VARIABLES[] = FMU_VARIABLE_TABLE;

static double clip(double value, double limit) { /* (2): min(max(value, -limit), limit) */
    double lower = (-limit > value) ? -limit : value;
    return (limit < lower) ? limit : lower;
}

static void initial_state(const fmu_instance *inst, double xi[5]) {
    const double *v = inst->value;
    xi[0] = v[FMU_VR_x0];
    xi[1] = v[FMU_VR_y0];
    xi[2] = v[FMU_VR_phi0];
    xi[3] = v[FMU_VR_v0];
    xi[4] = v[FMU_VR_omega0];
}

static plant *robot(fmu_instance *inst) {
    plant *p = (plant *)inst->model;
    if (!p->built) {
        initial_state(inst, p->xi);
        p->time = 0.0;
        p->built = 1;
    }
    return p;
}

/* n RK4 steps of length h [s] of (1) with constant accelerations dv [m/s²], domega [rad/s²]
 * (plant_models.robot._rk4_floats, operation for operation). */
static void rk4(double xi[5], double dv, double domega, long n, double h) {
    double x = xi[0], y = xi[1], phi = xi[2], v = xi[3], omega = xi[4];
    double half = 0.5 * h, sixth = h / 6.0;
    double v_half = half * dv, v_full = h * dv;
    double omega_half = half * domega, omega_full = h * domega;
    double dv_sum = sixth * (((dv + 2.0 * dv) + 2.0 * dv) + dv);
    double domega_sum = sixth * (((domega + 2.0 * domega) + 2.0 * domega) + domega);
    long i;
    for (i = 0; i < n; ++i) {
        double k1p = omega;
        double v2 = v + v_half, phi2 = phi + half * k1p, k2p = omega + omega_half;
        double phi3 = phi + half * k2p, k3p = omega + omega_half;
        double v4 = v + v_full, phi4 = phi + h * k3p, k4p = omega + omega_full;
        double k1x = v * cos(phi), k1y = v * sin(phi);
        double k2x = v2 * cos(phi2), k2y = v2 * sin(phi2);
        double k3x = v2 * cos(phi3), k3y = v2 * sin(phi3);
        double k4x = v4 * cos(phi4), k4y = v4 * sin(phi4);
        x = x + sixth * (((k1x + 2.0 * k2x) + 2.0 * k3x) + k4x);
        y = y + sixth * (((k1y + 2.0 * k2y) + 2.0 * k3y) + k4y);
        phi = phi + sixth * (((k1p + 2.0 * k2p) + 2.0 * k3p) + k4p);
        v = v + dv_sum;
        omega = omega + domega_sum;
    }
    xi[0] = x;
    xi[1] = y;
    xi[2] = phi;
    xi[3] = v;
    xi[4] = omega;
}

static int create(fmu_instance *inst, char *msg) {
    inst->model = calloc(1, sizeof(plant));
    if (inst->model == NULL) {
        snprintf(msg, FMU_MSG_LEN, "out of memory");
        return 1;
    }
    return 0;
}

static void destroy(fmu_instance *inst) {
    free(inst->model);
    inst->model = NULL;
}

static void invalidate(fmu_instance *inst) { ((plant *)inst->model)->built = 0; }

static int retune(fmu_instance *inst, const fmu_variable *var, char *msg) {
    (void)inst; (void)var; (void)msg; /* m, I, tau_max are read from the values at each use */
    return 0;
}

static int prepare(fmu_instance *inst, char *msg) {
    (void)msg;
    robot(inst);
    return 0;
}

static int refresh(fmu_instance *inst, char *msg) {
    (void)inst; (void)msg; /* the outputs are computed from the state and the inputs when read */
    return 0;
}

static double output(fmu_instance *inst, const fmu_variable *var) {
    const double *v = inst->value;
    plant *p = robot(inst);
    switch (var->vr) {
    case FMU_VR_x: return p->xi[0];
    case FMU_VR_y: return p->xi[1];
    case FMU_VR_phi: return p->xi[2];
    case FMU_VR_v: return p->xi[3];
    case FMU_VR_omega: return p->xi[4];
    case FMU_VR_tau1_applied: return clip(v[FMU_VR_tau1], v[FMU_VR_tau_max]);
    case FMU_VR_tau2_applied: return clip(v[FMU_VR_tau2], v[FMU_VR_tau_max]);
    default: return 0.0;
    }
}

static int advance(fmu_instance *inst, double t, double h, char *msg) {
    const double *v = inst->value;
    plant *p = robot(inst);
    double m = v[FMU_VR_m], I = v[FMU_VR_I], b = v[FMU_VR_b], l = v[FMU_VR_l], tau_max = v[FMU_VR_tau_max];
    double beta1 = 1.0 / (b * m), beta2 = l / (b * I), beta3 = 1.0 / m, beta4 = 1.0 / I;
    double tau0 = clip(v[FMU_VR_tau1], tau_max), tau1 = clip(v[FMU_VR_tau2], tau_max);
    double dv = beta1 * (tau0 + tau1) + beta3 * v[FMU_VR_w1];
    double domega = beta2 * (tau0 - tau1) + beta4 * v[FMU_VR_w2];
    double ratio = h / v[FMU_VR_integration_step], steps = ceil(ratio - 1e-9);
    long n;
    if (!(steps <= MAX_SUBSTEPS)) {
        snprintf(msg, FMU_MSG_LEN,
                 "step from t = %g s by %g s refused: it needs more than %.0f RK4 steps of integration_step = %g s",
                 t, h, MAX_SUBSTEPS, v[FMU_VR_integration_step]);
        return FMU_STEP_DISCARD;
    }
    n = steps < 1.0 ? 1 : (long)steps;
    rk4(p->xi, dv, domega, n, h / (double)n);
    p->time += h;
    return FMU_STEP_DONE;
}

static size_t state_size(const fmu_instance *inst) {
    (void)inst;
    return 7;
}

static void save(const fmu_instance *inst, double *state) {
    const plant *p = (const plant *)inst->model;
    int i;
    if (p->built) {
        for (i = 0; i < 5; ++i) state[1 + i] = p->xi[i];
        state[6] = p->time;
    } else {
        initial_state(inst, state + 1);
        state[6] = 0.0;
    }
    state[0] = 1.0;
}

static int restore(fmu_instance *inst, const double *state, size_t n, char *msg) {
    plant *p = (plant *)inst->model;
    int i;
    if (n != 7 || state[0] != 1.0) {
        snprintf(msg, FMU_MSG_LEN, "a robot state has 7 numbers, this one %lu", (unsigned long)n);
        return 1;
    }
    for (i = 1; i < 7; ++i) {
        if (!isfinite(state[i])) {
            snprintf(msg, FMU_MSG_LEN, "the robot's state is not finite");
            return 1;
        }
    }
    for (i = 0; i < 5; ++i) p->xi[i] = state[1 + i];
    p->time = state[6];
    p->built = 1;
    return 0;
}

const fmu_class fmu_model_class = {
    FMU_MODEL_IDENTIFIER, FMU_GUID, VARIABLES, sizeof VARIABLES / sizeof VARIABLES[0],
    create, destroy, NULL, invalidate, retune, prepare, refresh, output, advance, state_size, save, restore,
};
