/* A minimal FMI 2.0 co-simulation host in C, for docs/import_guide.md.
 *
 *   fmi2_host UNZIPPED_FMU_DIR MODEL_IDENTIFIER GUID STEP N NAME=VALUE ...
 *
 * loads UNZIPPED_FMU_DIR/binaries/linux64/MODEL_IDENTIFIER.so (on Windows
 * binaries/win64/MODEL_IDENTIFIER.dll), instantiates it as a co-simulation slave with the
 * resource location file://UNZIPPED_FMU_DIR/resources (DIR absolute; or $FMI2_HOST_RESOURCES,
 * a file URI), sets every NAME=VALUE (a Real, by value reference: NAME is the
 * number) before initialisation ends, then does N steps of STEP seconds from t = 0 and prints
 * one CSV row per communication point: the time and the Real outputs whose value
 * references are given after "--", e.g.
 *
 *   fmi2_host /tmp/MHHinfController MHHinfController {guid} 0.2 5 7=0 8=-1 ... -- 12 13
 *
 * At each point it reads the outputs after the inputs are set (the order the project's
 * FMUs expect, see the guide) and then calls fmi2DoStep. The declarations below are the
 * few of the FMI 2.0 headers this host uses; a real host includes fmi2Functions.h.
 *
 * Build: cc -O2 -o fmi2_host fmi2_host.c -ldl
 *        x86_64-w64-mingw32-gcc -O2 -o fmi2_host.exe fmi2_host.c   (win64)
 * A pythonfmu FMU needs libpython in the process: run with
 *   LD_PRELOAD=<libpython3.11.so.1.0> PYTHONEXECUTABLE=<the venv's python> ./fmi2_host ...
 * (or link the host with -lpython3.11 instead of the LD_PRELOAD).
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#if defined(_WIN32)
#include <windows.h>
#define PLATFORM "win64"
#define SUFFIX ".dll"
#define open_library(path) ((void *)LoadLibraryA(path))
#define find_symbol(library, name) ((void *)GetProcAddress((HMODULE)(library), name))
#define load_failed(path) fprintf(stderr, "fmi2_host: cannot load %s: error %lu\n", path, (unsigned long)GetLastError())
#else
#include <dlfcn.h>
#include <unistd.h>
#define PLATFORM "linux64"
#define SUFFIX ".so"
#define open_library(path) dlopen(path, RTLD_NOW | RTLD_LOCAL)
#define find_symbol(library, name) dlsym(library, name)
#define load_failed(path) fprintf(stderr, "fmi2_host: cannot load %s: %s\n", path, dlerror())
#endif

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;

typedef struct {
    void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*Instantiate)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                     const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*SetupExperiment)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
typedef fmi2Status (*Call)(fmi2Component);
typedef fmi2Status (*RealIO)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
typedef fmi2Status (*DoStep)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef void (*FreeInstance)(fmi2Component);

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    if (status >= fmi2Discard) {  /* the project's FMUs format their messages themselves */
        fprintf(stderr, "%s [%s] status %d: %s\n", instance, category, (int)status, message);
    }
}

static void *symbol(void *library, const char *name) {
    void *found = find_symbol(library, name);
    if (found == NULL) {
        fprintf(stderr, "fmi2_host: no %s in the FMU's library\n", name);
        exit(1);
    }
    return found;
}

static int check(const char *call, fmi2Status status) {
    if (status > fmi2Warning) {
        fprintf(stderr, "fmi2_host: %s returned status %d\n", call, (int)status);
        return 1;
    }
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 6) {
        fprintf(stderr, "usage: fmi2_host DIR MODEL GUID STEP N [VR=VALUE ...] [-- VR ...]\n");
        return 2;
    }
    const char *dir = argv[1], *model = argv[2], *guid = argv[3];
    double step = atof(argv[4]);
    int n = atoi(argv[5]);
    char path[4096], resources[4096];
    const char *given = getenv("FMI2_HOST_RESOURCES");
    snprintf(path, sizeof path, "%s/binaries/" PLATFORM "/%s" SUFFIX, dir, model);
    /* file:///C:/dir/resources on Windows, file:///dir/resources elsewhere (DIR absolute), each
     * byte but the unreserved ones and / : percent-encoded, as RFC 3986 wants */
    size_t at = (size_t)snprintf(resources, sizeof resources, "file://%s", dir[0] == '/' ? "" : "/");
    for (const char *c = dir; *c != '\0' && at + 14 < sizeof resources; ++c) {
        unsigned char b = (unsigned char)(*c == '\\' ? '/' : *c);
        if ((b >= 'A' && b <= 'Z') || (b >= 'a' && b <= 'z') || (b >= '0' && b <= '9') || strchr("-._~/:", b)) {
            resources[at++] = (char)b;
        } else {
            at += (size_t)snprintf(resources + at, sizeof resources - at, "%%%02X", b);
        }
    }
    snprintf(resources + at, sizeof resources - at, "/resources");

    void *library = open_library(path);
    if (library == NULL) {
        load_failed(path);
        return 1;
    }
    Instantiate instantiate = (Instantiate)symbol(library, "fmi2Instantiate");
    SetupExperiment setup = (SetupExperiment)symbol(library, "fmi2SetupExperiment");
    Call enter = (Call)symbol(library, "fmi2EnterInitializationMode");
    Call leave = (Call)symbol(library, "fmi2ExitInitializationMode");
    Call terminate = (Call)symbol(library, "fmi2Terminate");
    RealIO set_real = (RealIO)symbol(library, "fmi2SetReal");
    RealIO get_real = (RealIO)symbol(library, "fmi2GetReal");
    DoStep do_step = (DoStep)symbol(library, "fmi2DoStep");
    FreeInstance free_instance = (FreeInstance)symbol(library, "fmi2FreeInstance");

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("instance", fmi2CoSimulation, guid, given ? given : resources, &callbacks, 0, 1);
    if (c == NULL) {
        fprintf(stderr, "fmi2_host: fmi2Instantiate failed\n");
        return 1;
    }
    fmi2ValueReference out[64];
    size_t n_out = 0;
    int failed = check("fmi2SetupExperiment", setup(c, 0, 0.0, 0.0, 0, 0.0));
    failed |= check("fmi2EnterInitializationMode", enter(c));
    int i = 6;
    for (; i < argc && strcmp(argv[i], "--") != 0; ++i) {
        fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
        const char *equals = strchr(argv[i], '=');
        fmi2Real value = equals ? atof(equals + 1) : 0.0;
        failed |= check("fmi2SetReal", set_real(c, &vr, 1, &value));
    }
    for (++i; i < argc && n_out < 64; ++i) {
        out[n_out++] = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
    }
    failed |= check("fmi2ExitInitializationMode", leave(c));
    fmi2Real values[64];
    for (int k = 0; k <= n && !failed; ++k) {
        double t = k * step;  /* the inputs stay as set: this host has no plant */
        failed |= check("fmi2GetReal", get_real(c, out, n_out, values));
        printf("%.17g", t);
        for (size_t j = 0; j < n_out; ++j) {
            printf(",%.17g", values[j]);
        }
        printf("\n");
        if (k < n) {
            failed |= check("fmi2DoStep", do_step(c, t, step, 1));
        }
    }
    terminate(c);
    free_instance(c);
    fflush(stdout);
    _exit(failed);  /* see the guide: pythonfmu's exit-time destructors can crash a host at exit */
}
