/* Run one FMI 2 co-simulation binary in a plain C host, as most importers are: no Python in the process
 * unless the FMU brings it. Instantiate, set the given inputs, initialise, step to the stop time, print the
 * given outputs. Messages the FMU logs at warning level and above go to stderr.
 *
 *     fmu_run BINARY GUID RESOURCE_URI STOP_TIME STEP [rVR=VALUE | bVR=0|1 | oVR]...
 *
 * rVR=VALUE sets a Real, bVR=0|1 a Boolean (before initialisation, kept through the run); oVR prints the
 * Real with that value reference at the end, one "VR=VALUE" line each.
 * Exit: 0 every call ok; 3 fmi2DoStep failed (the time and status on stderr); 1 another call failed;
 * 2 usage or loading. Portable: tests/test_platforms.py builds it for Windows and aarch64 too (Wine, QEMU). */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

#ifdef _WIN32
#include <windows.h>
#define OPEN(path) ((void *)LoadLibraryA(path))
#define SYMBOL(lib, name) ((void *)GetProcAddress((HMODULE)(lib), name))
#define OPEN_ERROR() "LoadLibrary failed"
#define CLOSE(lib) FreeLibrary((HMODULE)(lib))
#else
#include <dlfcn.h>
#define OPEN(path) dlopen(path, RTLD_NOW | RTLD_LOCAL)
#define SYMBOL(lib, name) dlsym(lib, name)
#define OPEN_ERROR() dlerror()
#define CLOSE(lib) dlclose(lib)
#endif

#define MAX_VARIABLES 64

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env, (void)name;
    if (status < fmi2Warning) return;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s] ", category ? category : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

#define LOAD(sym) sym##TYPE *sym = (sym##TYPE *)SYMBOL(lib, #sym); if (!sym) { fprintf(stderr, "missing %s\n", #sym); return 2; }
#define CHECK(call) do { if ((call) != fmi2OK) { fprintf(stderr, "%s failed\n", #call); return 1; } } while (0)

int main(int argc, char **argv)
{
    if (argc < 6) {
        fprintf(stderr, "usage: %s BINARY GUID RESOURCE_URI STOP_TIME STEP [rVR=VALUE | bVR=0|1 | oVR]...\n", argv[0]);
        return 2;
    }
    const double stop = strtod(argv[4], NULL), h = strtod(argv[5], NULL);
    if (!(stop > 0.0) || !(h > 0.0)) {
        fprintf(stderr, "STOP_TIME and STEP must be positive\n");
        return 2;
    }
    fmi2ValueReference real_vr[MAX_VARIABLES], bool_vr[MAX_VARIABLES], out_vr[MAX_VARIABLES];
    fmi2Real reals[MAX_VARIABLES], outs[MAX_VARIABLES];
    fmi2Boolean bools[MAX_VARIABLES];
    size_t n_real = 0, n_bool = 0, n_out = 0;
    for (int i = 6; i < argc; i++) {
        char kind = argv[i][0], *end = NULL;
        unsigned long vr = strtoul(argv[i] + 1, &end, 10);
        if (n_real == MAX_VARIABLES || n_bool == MAX_VARIABLES || n_out == MAX_VARIABLES) {
            fprintf(stderr, "at most %d variables of a kind\n", MAX_VARIABLES);
            return 2;
        }
        if (kind == 'o' && *end == '\0') {
            out_vr[n_out++] = (fmi2ValueReference)vr;
        } else if (kind == 'r' && *end == '=') {
            real_vr[n_real] = (fmi2ValueReference)vr;
            reals[n_real++] = strtod(end + 1, NULL);
        } else if (kind == 'b' && *end == '=') {
            bool_vr[n_bool] = (fmi2ValueReference)vr;
            bools[n_bool++] = atoi(end + 1) != 0;
        } else {
            fprintf(stderr, "%s: expected rVR=VALUE, bVR=0|1 or oVR\n", argv[i]);
            return 2;
        }
    }
    void *lib = OPEN(argv[1]);
    if (!lib) {
        fprintf(stderr, "%s: %s\n", argv[1], OPEN_ERROR());
        return 2;
    }
    LOAD(fmi2Instantiate) LOAD(fmi2FreeInstance) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2DoStep) LOAD(fmi2GetReal) LOAD(fmi2SetReal) LOAD(fmi2SetBoolean)
    LOAD(fmi2Terminate)
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    /* logging on: some FMUs (pythonfmu's) log nothing otherwise; the logger passes warnings and errors */
    fmi2Component c = fmi2Instantiate("fmu_run", fmi2CoSimulation, argv[2], argv[3], &callbacks, fmi2False, fmi2True);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate failed\n");
        return 1;
    }
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, stop));
    if (n_real) CHECK(fmi2SetReal(c, real_vr, n_real, reals));
    if (n_bool) CHECK(fmi2SetBoolean(c, bool_vr, n_bool, bools));
    CHECK(fmi2EnterInitializationMode(c));
    CHECK(fmi2ExitInitializationMode(c));
    const long steps = (long)(stop / h + 0.5);
    for (long k = 0; k < steps; k++) {
        double t = (double)k * h;
        fmi2Status status = fmi2DoStep(c, t, h, fmi2True);
        if (status != fmi2OK) {
            fprintf(stderr, "fmi2DoStep failed at t = %g s (status %d)\n", t, (int)status);
            fmi2FreeInstance(c);
            return 3;
        }
    }
    if (n_out) CHECK(fmi2GetReal(c, out_vr, n_out, outs));
    for (size_t i = 0; i < n_out; i++) printf("%u=%.17g\n", (unsigned)out_vr[i], outs[i]);
    CHECK(fmi2Terminate(c));
    fmi2FreeInstance(c);
    CLOSE(lib);
    return 0;
}
