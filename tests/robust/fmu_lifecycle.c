/* Lifecycle stress of one FMI 2 co-simulation binary, for valgrind memcheck and the sanitizers:
 * instantiate, initialise, step, get and set FMU state, serialize and deserialize, reset, free;
 * several instances at once; repeated. Exits non-zero on any unexpected FMI status.
 *
 *     fmu_lifecycle BINARY.so GUID RESOURCE_URI VR_REAL_OUTPUT... */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env, (void)name, (void)category;
    if (status >= fmi2Error) fprintf(stderr, "[FMU] %s\n", message);
}

#define LOAD(sym) sym##TYPE *sym = (sym##TYPE *)dlsym(lib, #sym); if (!sym) { fprintf(stderr, "missing %s\n", #sym); return 2; }
#define CHECK(call) do { if ((call) != fmi2OK) { fprintf(stderr, "%s failed (line %d)\n", #call, __LINE__); return 1; } } while (0)

int main(int argc, char **argv)
{
    if (argc < 4) {
        fprintf(stderr, "usage: %s BINARY GUID RESOURCE_URI [VR...]\n", argv[0]);
        return 2;
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "%s\n", dlerror());
        return 2;
    }
    LOAD(fmi2Instantiate) LOAD(fmi2FreeInstance) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2DoStep) LOAD(fmi2GetReal) LOAD(fmi2GetFMUstate) LOAD(fmi2SetFMUstate)
    LOAD(fmi2FreeFMUstate) LOAD(fmi2SerializedFMUstateSize) LOAD(fmi2SerializeFMUstate) LOAD(fmi2DeSerializeFMUstate)
    LOAD(fmi2Reset) LOAD(fmi2Terminate)
    int n_vr = argc - 4;
    fmi2ValueReference *vr = calloc((size_t)n_vr + 1, sizeof *vr);
    fmi2Real *values = calloc((size_t)n_vr + 1, sizeof *values);
    for (int i = 0; i < n_vr; i++) vr[i] = (fmi2ValueReference)strtoul(argv[4 + i], NULL, 10);
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    for (int round = 0; round < 3; round++) {
        fmi2Component c[3];
        for (int k = 0; k < 3; k++) {
            c[k] = fmi2Instantiate("lifecycle", fmi2CoSimulation, argv[2], argv[3], &callbacks, fmi2False, fmi2False);
            if (!c[k]) {
                fprintf(stderr, "instantiate failed\n");
                return 1;
            }
            CHECK(fmi2SetupExperiment(c[k], fmi2False, 0.0, 0.0, fmi2False, 0.0));
            CHECK(fmi2EnterInitializationMode(c[k]));
            CHECK(fmi2ExitInitializationMode(c[k]));
        }
        double t = 0.0, h = 0.01;
        for (int step = 0; step < 50; step++, t += h)
            for (int k = 0; k < 3; k++) {
                CHECK(fmi2DoStep(c[k], t, h, fmi2True));
                CHECK(fmi2GetReal(c[k], vr, (size_t)n_vr, values));
            }
        fmi2FMUstate state = NULL;
        CHECK(fmi2GetFMUstate(c[0], &state));
        size_t size = 0;
        CHECK(fmi2SerializedFMUstateSize(c[0], state, &size));
        fmi2Byte *bytes = malloc(size);
        CHECK(fmi2SerializeFMUstate(c[0], state, bytes, size));
        fmi2FMUstate restored = NULL;
        CHECK(fmi2DeSerializeFMUstate(c[1], bytes, size, &restored));
        CHECK(fmi2SetFMUstate(c[1], restored));
        CHECK(fmi2DoStep(c[1], t, h, fmi2True));
        CHECK(fmi2FreeFMUstate(c[0], &state));
        CHECK(fmi2FreeFMUstate(c[1], &restored));
        free(bytes);
        CHECK(fmi2Reset(c[2]));
        CHECK(fmi2SetupExperiment(c[2], fmi2False, 0.0, 0.0, fmi2False, 0.0));
        CHECK(fmi2EnterInitializationMode(c[2]));
        CHECK(fmi2ExitInitializationMode(c[2]));
        CHECK(fmi2DoStep(c[2], 0.0, h, fmi2True));
        for (int k = 0; k < 3; k++) {
            CHECK(fmi2Terminate(c[k]));
            fmi2FreeInstance(c[k]);
        }
    }
    free(vr);
    free(values);
    dlclose(lib);
    printf("ok\n");
    return 0;
}
