/* A minimal FMI 2.0 co-simulation host in C, for tests/test_interop.py: it shows that the
 * bridgelift FMUs run in a process that is not Python, and what such a process needs
 * (pythonfmu's binary takes the Python C API from the process: preload libpython).
 *
 * Usage: fmi2_host UNZIPDIR MODEL_IDENTIFIER GUID STEP_NS N_STEPS OUT_VR [VR=VALUE ...]
 *
 * Loads UNZIPDIR/binaries/linux64/MODEL_IDENTIFIER.so, instantiates it, sets each Real
 * VR=VALUE (parameters and inputs, before initialization), initializes at t = 0 and takes
 * N_STEPS steps of STEP_NS nanoseconds, printing "t value" of the Real OUT_VR at every
 * communication point (%.17g: the exact double). Time is kept in integer nanoseconds, as
 * bridgelift's master keeps it, so both pass fmi2DoStep the same t and h.
 * Exit code 0 on success, 1 on a failed FMI call (reported on stderr), 2 on bad usage or a
 * library that does not load.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list args;
    (void)env;
    fprintf(stderr, "[%s %d %s] ", instance ? instance : "?", (int)status, category ? category : "");
    va_start(args, message);
    vfprintf(stderr, message ? message : "", args);
    va_end(args);
    fputc('\n', stderr);
}

static void* symbol(void* lib, const char* name)
{
    void* f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "missing symbol %s: %s\n", name, dlerror());
        exit(2);
    }
    return f;
}

#define CHECK(call, what)                                              \
    do {                                                               \
        fmi2Status s_ = (call);                                        \
        if (s_ != fmi2OK) {                                            \
            fprintf(stderr, "%s returned status %d\n", what, (int)s_); \
            return 1;                                                  \
        }                                                              \
    } while (0)

int main(int argc, char** argv)
{
    char path[4096], resources[4096];
    if (argc < 7) {
        fprintf(stderr, "usage: %s UNZIPDIR MODEL_IDENTIFIER GUID STEP_NS N_STEPS OUT_VR [VR=VALUE ...]\n", argv[0]);
        return 2;
    }
    const char* dir = argv[1];
    long long step_ns = atoll(argv[4]), n_steps = atoll(argv[5]);
    fmi2ValueReference out = (fmi2ValueReference)strtoul(argv[6], NULL, 10);

    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, argv[2]);
    void* lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "cannot load %s: %s\n", path, dlerror());
        return 2;
    }
    fmi2InstantiateTYPE* instantiate = (fmi2InstantiateTYPE*)symbol(lib, "fmi2Instantiate");
    fmi2SetupExperimentTYPE* setup = (fmi2SetupExperimentTYPE*)symbol(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE* enter = (fmi2EnterInitializationModeTYPE*)symbol(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE* leave = (fmi2ExitInitializationModeTYPE*)symbol(lib, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE* set_real = (fmi2SetRealTYPE*)symbol(lib, "fmi2SetReal");
    fmi2GetRealTYPE* get_real = (fmi2GetRealTYPE*)symbol(lib, "fmi2GetReal");
    fmi2DoStepTYPE* do_step = (fmi2DoStepTYPE*)symbol(lib, "fmi2DoStep");
    fmi2TerminateTYPE* terminate = (fmi2TerminateTYPE*)symbol(lib, "fmi2Terminate");
    fmi2FreeInstanceTYPE* free_instance = (fmi2FreeInstanceTYPE*)symbol(lib, "fmi2FreeInstance");

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    fmi2Component c = instantiate("host", fmi2CoSimulation, argv[3], resources, &callbacks, fmi2False, fmi2True);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate failed\n");
        return 1;
    }
    CHECK(setup(c, fmi2False, 0.0, 0.0, fmi2True, (double)(n_steps * step_ns) / 1e9), "fmi2SetupExperiment");
    for (int i = 7; i < argc; i++) {
        char* eq = strchr(argv[i], '=');
        if (!eq) {
            fprintf(stderr, "expected VR=VALUE, got %s\n", argv[i]);
            return 2;
        }
        fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
        fmi2Real value = strtod(eq + 1, NULL);
        CHECK(set_real(c, &vr, 1, &value), "fmi2SetReal");
    }
    CHECK(enter(c), "fmi2EnterInitializationMode");
    CHECK(leave(c), "fmi2ExitInitializationMode");
    fmi2Real y;
    CHECK(get_real(c, &out, 1, &y), "fmi2GetReal");
    printf("%.17g %.17g\n", 0.0, y);
    for (long long n = 0; n < n_steps; n++) {
        double t = (double)(n * step_ns) / 1e9, h = (double)step_ns / 1e9;
        CHECK(do_step(c, t, h, fmi2True), "fmi2DoStep");
        CHECK(get_real(c, &out, 1, &y), "fmi2GetReal");
        printf("%.17g %.17g\n", (double)((n + 1) * step_ns) / 1e9, y);
    }
    CHECK(terminate(c), "fmi2Terminate");
    free_instance(c);
    return 0;
}
