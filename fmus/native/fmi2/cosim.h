/* The shared co-simulation layer of the native FMUs: what fmus/guard.py (GuardedSlave) is to
 * the pythonfmu FMUs, in C.
 *
 * cosim.c implements every FMI 2.0 entry point of fmi2_api.h once: the instance record, the
 * logger, the state machine of FMI 2.0 co-simulation (calls out of order are refused with
 * fmi2Error and a logged message), setting and getting variables by value reference with their
 * checks, and the FMU state (get/set/free/serialise) as one byte string. A model (the robot,
 * the controller) is a plain fmu_class: a table of its variables, generated from the pythonfmu
 * twin's modelDescription.xml by fmus/native/build.py into fmu_variables.h, and a few hooks.
 *
 * Behaviour shared with GuardedSlave:
 *  - a value refused (NaN or infinite input, parameter out of range, fixed parameter after
 *    initialisation) is not taken; the call returns fmi2Error and logs why, naming the variable;
 *    from then on every fmi2DoStep returns fmi2Discard, saying why, until fmi2Reset or
 *    fmi2SetFMUstate (the "fault");
 *  - outputs are brought up to date (the model's refresh hook) at every get while there is no
 *    fault, and before every step (direct feedthrough);
 *  - a step whose start differs from the instance's own time by more than round-off
 *    (FMU_TIME_TOL of plant_models/timing.py) moves the instance's time to it;
 *  - the FMU state holds everything: phase, times, fault, every variable's value and the model's
 *    own state.
 * No global mutable state: every datum belongs to an instance.
 */
#ifndef WMR_COSIM_H
#define WMR_COSIM_H

#include <stddef.h>

#include "fmi2_api.h"

#define FMU_MSG_LEN 512

typedef enum { FMU_REAL, FMU_INTEGER, FMU_BOOLEAN, FMU_STRING } fmu_type;
typedef enum { FMU_PARAMETER, FMU_CALCULATED_PARAMETER, FMU_INPUT, FMU_OUTPUT, FMU_LOCAL, FMU_INDEPENDENT } fmu_causality;
typedef enum { FMU_CONSTANT, FMU_FIXED, FMU_TUNABLE, FMU_DISCRETE, FMU_CONTINUOUS } fmu_variability;

/* The check a value must pass before it is taken (as the pythonfmu twin's checks, probed from
 * its class by build.py): none, finite, positive and finite, non-negative and finite, an
 * integer of at least `minimum`. */
typedef enum { FMU_CHECK_NONE, FMU_CHECK_FINITE, FMU_CHECK_POSITIVE, FMU_CHECK_NON_NEGATIVE, FMU_CHECK_MIN_INT } fmu_check;

typedef struct {
    const char *name;
    fmi2ValueReference vr;       /* equals the variable's index in the table */
    fmu_type type;
    fmu_causality causality;
    fmu_variability variability;
    double start;                /* Real and Integer start value (0 where none is declared) */
    const char *start_text;      /* String start value, else NULL */
    fmu_check check;
    int minimum;                 /* for FMU_CHECK_MIN_INT */
} fmu_variable;

typedef enum { FMU_INSTANTIATED, FMU_INITIALIZATION, FMU_STEPPING, FMU_TERMINATED } fmu_phase;

/* Results of a model's advance hook. */
enum { FMU_STEP_DONE = 0, FMU_STEP_DISCARD = 1, FMU_STEP_FAILED = 2 };

typedef struct fmu_instance fmu_instance;

/* A model: its variables and hooks. Hooks that can fail return 0 on success, else write a
 * one-line reason into msg (FMU_MSG_LEN bytes) and return non-zero. */
typedef struct {
    const char *model_identifier;
    const char *guid;
    const fmu_variable *variables;
    size_t n_variables;
    /* model data: allocate into inst->model (called at fmi2Instantiate) / free it */
    int (*create)(fmu_instance *inst, char *msg);
    void (*destroy)(fmu_instance *inst);
    /* a further check of a value about to be taken (after the variable's own check); NULL: none.
     * For a String, value is unused and text is the new text. */
    int (*check)(fmu_instance *inst, const fmu_variable *var, double value, const char *text, char *msg);
    /* a parameter changed before initialisation ends, or a reset / setupExperiment: forget
     * whatever was built from the parameters */
    void (*invalidate)(fmu_instance *inst);
    /* a tunable parameter changed after initialisation (NULL: none is tunable) */
    int (*retune)(fmu_instance *inst, const fmu_variable *var, char *msg);
    /* the parameters are final (fmi2ExitInitializationMode): build the model */
    int (*prepare)(fmu_instance *inst, char *msg);
    /* bring the outputs up to date with the inputs at inst->time */
    int (*refresh)(fmu_instance *inst, char *msg);
    /* the value of an output (Real or Integer), after refresh */
    double (*output)(fmu_instance *inst, const fmu_variable *var);
    /* advance from t by h [s]: FMU_STEP_DONE, FMU_STEP_DISCARD (msg: why) or FMU_STEP_FAILED */
    int (*advance)(fmu_instance *inst, double t, double h, char *msg);
    /* the model's own state as doubles: how many, write them, read them back (after the
     * variables' values are restored; restore must forget what was built from other values, and
     * on failure leave the model as it was: the layer then puts the old values back) */
    size_t (*state_size)(const fmu_instance *inst);
    void (*save)(const fmu_instance *inst, double *state);
    int (*restore)(fmu_instance *inst, const double *state, size_t n, char *msg);
} fmu_class;

/* The model of this FMU, defined by the model's source file (plant.c, controller_fmu.c). */
extern const fmu_class fmu_model_class;

struct fmu_instance {
    const fmu_class *cls;
    char *name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
    int logging_on;
    unsigned log_categories;     /* bit per status category enabled by fmi2SetDebugLogging */
    fmu_phase phase;
    int initialized;             /* fmi2ExitInitializationMode was called (kept after terminate) */
    double time, start_time;     /* s */
    char *fault;                 /* why steps are discarded; NULL: none */
    double *value;               /* Real and Integer values by value reference */
    char **text;                 /* String values by value reference (NULL for other types) */
    char *resource_location;     /* fmuResourceLocation as given; NULL: none (or empty) */
    char *resources;             /* its local folder, if it is a file URI of one; else NULL */
    char **start_text;           /* String start values configured in the resources (NULL: the
                                  * model's own), by value reference; see FMU_START_VALUES */
    void *model;                 /* the model's data */
};

/* Log a message (printf format) with a status; an error also becomes the fault if there is none. */
void fmu_log(fmu_instance *inst, fmi2Status status, const char *format, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
void fmu_refuse(fmu_instance *inst, const char *format, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;

/* Configured String starts: a String parameter whose file <resources>/start_values/<name>.txt
 * exists starts with that file's text (UTF-8, no NUL, at most FMU_MAX_START_TEXT bytes, 16 MiB), at
 * fmi2Instantiate and at every fmi2Reset, instead of its start in the model's table. The file
 * is checked as fmi2SetString would check the text; a file that cannot be read or is refused
 * fails fmi2Instantiate, logged with the file's path and why. (A host that sets no String, such
 * as OMSimulator from an SSP, still gets the value: cosim/export/fmu_copy.py makes such a copy
 * of an FMU, its modelDescription.xml start changed to match, and its GUID this FMU's followed
 * by "-cfg" and a digest, which fmi2Instantiate accepts.) fmus/guard.py does the same. */
#define FMU_START_VALUES "start_values/"
#define FMU_MAX_START_TEXT ((size_t)16 << 20)

/* Results of fmu_read_resource. */
enum { FMU_RESOURCE_READ = 0, FMU_RESOURCE_ABSENT = 1, FMU_RESOURCE_FAILED = 2, FMU_RESOURCE_TOO_LONG = 3 };

/* The file <resources>/<relative> whole, NUL-terminated, into *text (its length *size; the
 * caller frees it), reading at most max + 1 bytes of it: FMU_RESOURCE_READ;
 * FMU_RESOURCE_ABSENT where the instance has no resource folder or the file does not exist;
 * FMU_RESOURCE_FAILED (msg: the path and why) or FMU_RESOURCE_TOO_LONG (longer than max bytes;
 * msg says so). *path, if path is not NULL, gets the file's path (the caller frees it), or NULL
 * where the instance has no resource folder or there was no memory for it. */
int fmu_read_resource(const fmu_instance *inst, const char *relative, size_t max, char **text, size_t *size,
                      char **path, char *msg);

/* Whether times a and b [s] are the same instant (plant_models/timing.py same_instant). */
int fmu_same_instant(double a, double b);

/* The variable of this model named name, or NULL. */
const fmu_variable *fmu_find(const fmu_class *cls, const char *name);

#endif
