/* Instantiate/free cycles of a native FMU, for the leak and sanitiser tests of
 * tests/test_native_fmus.py (linked with the FMU's sources under AddressSanitizer and UBSan, or
 * with its shipped .so under valgrind).
 *
 *   fmi2_cycles GUID CYCLES EVERY STEP -- PARAM_VR=VALUE ... -- INPUT_VR=VALUE ... -- OUT_VR ... [-- INT_VR ...]
 *
 * Each cycle: fmi2Instantiate, fmi2SetupExperiment, fmi2EnterInitializationMode, the parameters
 * and inputs, fmi2ExitInitializationMode, fmi2Terminate, fmi2FreeInstance. Every EVERY-th cycle
 * also takes two steps of STEP seconds with the inputs moved a little, reading the Real outputs
 * OUT_VR and the Integer outputs INT_VR at each point, and goes through the error paths: a NaN input, a bad parameter, calls out of
 * order, a state got, serialised, deserialised, set and freed, a garbled state refused, a reset
 * and initialisation again. Cycle 0 also tries a wrong GUID. Prints "done N" at the end; exit
 * status 1 if a call that must succeed did not. The resource location given to fmi2Instantiate
 * is $CYCLES_RESOURCES (a file URI; default file:///nowhere); with $CYCLES_LOG set, the FMU's
 * messages go to stderr.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_api.h"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    char text[1024];
    va_list args;
    (void)env; (void)instance; (void)status; (void)category;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args); /* exercises the FMU's escaping of % */
    va_end(args);
    if (getenv("CYCLES_LOG") != NULL) fprintf(stderr, "log: %s\n", text);
}

#define MAX 64

static int failed = 0;

static void must(fmi2Status status, const char *what, int cycle) {
    if (status != fmi2OK) {
        fprintf(stderr, "cycle %d: %s returned %d\n", cycle, what, (int)status);
        failed = 1;
    }
}

static void must_not(fmi2Status status, const char *what, int cycle) {
    if (status == fmi2OK) {
        fprintf(stderr, "cycle %d: %s was accepted\n", cycle, what);
        failed = 1;
    }
}

int main(int argc, char **argv) {
    const char *guid, *resources = getenv("CYCLES_RESOURCES");
    int cycles, every, i, k, part = 0;
    double step;
    fmi2ValueReference par_vr[MAX], set_vr[MAX], out_vr[MAX], int_vr[MAX];
    double par_value[MAX], set_value[MAX], out[MAX];
    int n_par = 0, n_set = 0, n_out = 0, n_int = 0, ints[MAX];
    fmi2CallbackFunctions callbacks;
    if (argc < 5) {
        fprintf(stderr, "usage: fmi2_cycles GUID CYCLES EVERY STEP -- PARAM_VR=VALUE ... -- INPUT_VR=VALUE ... "
                        "-- OUT_VR ... [-- INT_VR ...]\n");
        return 2;
    }
    guid = argv[1];
    if (resources == NULL) resources = "file:///nowhere";
    cycles = atoi(argv[2]);
    every = atoi(argv[3]);
    step = atof(argv[4]);
    if (every < 1) every = 1;
    for (i = 5; i < argc; ++i) {
        if (strcmp(argv[i], "--") == 0) {
            ++part;
        } else if (part == 1 && n_par < MAX) {
            const char *eq = strchr(argv[i], '=');
            par_vr[n_par] = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
            par_value[n_par++] = eq ? atof(eq + 1) : 0.0;
        } else if (part == 2 && n_set < MAX) {
            const char *eq = strchr(argv[i], '=');
            set_vr[n_set] = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
            set_value[n_set++] = eq ? atof(eq + 1) : 0.0;
        } else if (part == 3 && n_out < MAX) {
            out_vr[n_out++] = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
        } else if (part == 4 && n_int < MAX) {
            int_vr[n_int++] = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
        }
    }
    callbacks.logger = logger;
    callbacks.allocateMemory = calloc;
    callbacks.freeMemory = free;
    callbacks.stepFinished = NULL;
    callbacks.componentEnvironment = NULL;

    for (k = 0; k < cycles; ++k) {
        fmi2Component c;
        double t = 0.0;
        int s;
        if (k == 0 && fmi2Instantiate("wrong", fmi2CoSimulation, "{not-this-one}", "", &callbacks, 0, 1) != NULL) {
            fprintf(stderr, "a wrong GUID was accepted\n");
            failed = 1;
        }
        c = fmi2Instantiate("cycle", fmi2CoSimulation, guid, resources, &callbacks, 0, 1);
        if (c == NULL) {
            fprintf(stderr, "cycle %d: fmi2Instantiate failed\n", k);
            return 1;
        }
        if (k % every == 0) {
            must_not(fmi2DoStep(c, 0.0, step, fmi2True), "a step before initialisation", k);
        }
        must(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment", k);
        must(fmi2EnterInitializationMode(c), "fmi2EnterInitializationMode", k);
        must(fmi2SetReal(c, par_vr, (size_t)n_par, par_value), "fmi2SetReal (parameters)", k);
        must(fmi2SetReal(c, set_vr, (size_t)n_set, set_value), "fmi2SetReal (inputs)", k);
        must(fmi2ExitInitializationMode(c), "fmi2ExitInitializationMode", k);
        for (s = 0; s < 2 && k % every == 0; ++s) {
            double moved[MAX];
            for (i = 0; i < n_set; ++i) moved[i] = set_value[i] * (1.0 + 0.01 * s);
            must(fmi2SetReal(c, set_vr, (size_t)n_set, moved), "fmi2SetReal (inputs)", k);
            must(fmi2GetReal(c, out_vr, (size_t)n_out, out), "fmi2GetReal", k);
            if (n_int > 0) must(fmi2GetInteger(c, int_vr, (size_t)n_int, ints), "fmi2GetInteger", k);
            must(fmi2DoStep(c, t, step, fmi2True), "fmi2DoStep", k);
            t += step;
        }
        if (k % every == 0) {
            fmi2FMUstate state = NULL, copy = NULL;
            size_t size = 0;
            fmi2Byte *bytes;
            double nan_value = NAN, bad = -1.0;
            must(fmi2GetFMUstate(c, &state), "fmi2GetFMUstate", k);
            must(fmi2GetFMUstate(c, &state), "fmi2GetFMUstate again (overwrite)", k);
            must(fmi2SerializedFMUstateSize(c, state, &size), "fmi2SerializedFMUstateSize", k);
            bytes = (fmi2Byte *)malloc(size);
            if (bytes == NULL) return 1;
            must(fmi2SerializeFMUstate(c, state, bytes, size), "fmi2SerializeFMUstate", k);
            must(fmi2DeSerializeFMUstate(c, bytes, size, &copy), "fmi2DeSerializeFMUstate", k);
            must_not(fmi2DeSerializeFMUstate(c, bytes, size / 2, &copy), "a truncated state", k);
            bytes[size - 1] ^= 0x55;
            must_not(fmi2DeSerializeFMUstate(c, bytes, size - 1, &copy), "a garbled state", k);
            free(bytes);
            if (n_set > 0) must_not(fmi2SetReal(c, &set_vr[0], 1, &nan_value), "a NaN", k);
            must_not(fmi2SetReal(c, out_vr, 1, &bad), "setting an output", k);
            must_not(fmi2EnterInitializationMode(c), "fmi2EnterInitializationMode twice", k);
            must_not(fmi2DoStep(c, t, step, fmi2True), "a step with a fault", k);
            must(fmi2SetFMUstate(c, copy), "fmi2SetFMUstate", k);
            must(fmi2GetReal(c, out_vr, (size_t)n_out, out), "fmi2GetReal after fmi2SetFMUstate", k);
            must(fmi2FreeFMUstate(c, &state), "fmi2FreeFMUstate", k);
            must(fmi2FreeFMUstate(c, &copy), "fmi2FreeFMUstate", k);
            must(fmi2Reset(c), "fmi2Reset", k);
            must(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment after reset", k);
            must(fmi2EnterInitializationMode(c), "fmi2EnterInitializationMode after reset", k);
            must(fmi2SetReal(c, par_vr, (size_t)n_par, par_value), "the parameters after reset", k);
            if (n_par > 0) must_not(fmi2SetReal(c, par_vr, 1, &bad), "the first parameter set to -1", k);
            fmi2ExitInitializationMode(c);
            fmi2GetReal(c, out_vr, (size_t)n_out, out);
            if (n_par > 0) {
                must_not(fmi2DoStep(c, 0.0, step, fmi2True), "a step after a refused parameter", k);
            } else {
                must(fmi2DoStep(c, 0.0, step, fmi2True), "a step after reset", k);
            }
        }
        fmi2Terminate(c);
        fmi2FreeInstance(c);
    }
    printf("done %d\n", cycles);
    return failed;
}
