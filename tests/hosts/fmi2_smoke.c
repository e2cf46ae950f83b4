/* A minimal FMI 2.0 co-simulation host, for the FMUs' binaries on other platforms (tests/test_platforms.py builds
 * it with Zig for each and runs it under Wine or QEMU): load the library, instantiate, initialise, step to the
 * stop time with the given Real inputs (VR=VALUE) set before every step, and print the given Real variables (VR) every PRINT_EVERY
 * steps, "%.17g" each.
 *
 *   fmi2_smoke LIBRARY RESOURCES_URI GUID STOP_TIME STEP [VR=VALUE ...] VR [VR ...]
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

#ifdef _WIN32
#include <windows.h>
#define LOAD(path) ((void *)LoadLibraryA(path))
#define SYMBOL(lib, name) ((void *)GetProcAddress((HMODULE)(lib), name))
#define LOAD_ERROR() "LoadLibrary failed"
#else
#include <dlfcn.h>
#define LOAD(path) dlopen(path, RTLD_NOW | RTLD_LOCAL)
#define SYMBOL(lib, name) dlsym(lib, name)
#define LOAD_ERROR() dlerror()
#endif

#define PRINT_EVERY 100
#define MAX_VRS 32

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s %d %s] ", instance, (int)status, category);
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static int fail(const char *what)
{
    fprintf(stderr, "fmi2_smoke: %s\n", what);
    return 1;
}

int main(int argc, char **argv)
{
    if (argc < 7 || argc - 6 > MAX_VRS) return fail("usage: fmi2_smoke LIBRARY RESOURCES_URI GUID STOP STEP VR...");
    void *lib = LOAD(argv[1]);
    if (!lib) return fail(LOAD_ERROR());
    fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)SYMBOL(lib, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)SYMBOL(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)SYMBOL(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *leave = (fmi2ExitInitializationModeTYPE *)SYMBOL(lib, "fmi2ExitInitializationMode");
    fmi2DoStepTYPE *step = (fmi2DoStepTYPE *)SYMBOL(lib, "fmi2DoStep");
    fmi2GetRealTYPE *get_real = (fmi2GetRealTYPE *)SYMBOL(lib, "fmi2GetReal");
    fmi2TerminateTYPE *terminate = (fmi2TerminateTYPE *)SYMBOL(lib, "fmi2Terminate");
    fmi2FreeInstanceTYPE *free_instance = (fmi2FreeInstanceTYPE *)SYMBOL(lib, "fmi2FreeInstance");
    if (!instantiate || !setup || !enter || !leave || !step || !get_real || !terminate || !free_instance)
        return fail("an FMI function is not exported");
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("smoke", fmi2CoSimulation, argv[3], argv[2], &callbacks, fmi2False, fmi2False);
    if (!c) return fail("fmi2Instantiate failed");
    fmi2SetRealTYPE *set_real = (fmi2SetRealTYPE *)SYMBOL(lib, "fmi2SetReal");
    if (!set_real) return fail("fmi2SetReal is not exported");
    double stop = atof(argv[4]), h = atof(argv[5]);
    int n = 0, m = 0;
    fmi2ValueReference vrs[MAX_VRS], inputs[MAX_VRS];
    fmi2Real values[MAX_VRS], held[MAX_VRS];
    for (int k = 6; k < argc; k++) {
        const char *equals = strchr(argv[k], '=');
        if (equals) {
            inputs[m] = (fmi2ValueReference)strtoul(argv[k], NULL, 10);
            held[m++] = atof(equals + 1);
        } else {
            vrs[n++] = (fmi2ValueReference)strtoul(argv[k], NULL, 10);
        }
    }
    if (setup(c, fmi2False, 0.0, 0.0, fmi2True, stop) > fmi2Warning || enter(c) > fmi2Warning || leave(c) > fmi2Warning)
        return fail("initialisation failed");
    long steps = (long)(stop / h + 0.5);
    for (long i = 0; i <= steps; i++) {
        if (i % PRINT_EVERY == 0) {
            if (get_real(c, vrs, (size_t)n, values) > fmi2Warning) return fail("fmi2GetReal failed");
            printf("%.6f", i * h);
            for (int k = 0; k < n; k++) printf(" %.17g", values[k]);
            printf("\n");
        }
        if (i < steps && (set_real(c, inputs, (size_t)m, held) > fmi2Warning || step(c, i * h, h, fmi2True) > fmi2Warning))
            return fail("fmi2SetReal or fmi2DoStep failed");
    }
    terminate(c);
    free_instance(c);
    return 0;
}
