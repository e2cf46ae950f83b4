/* FMI 2.0 co-simulation API on the shared glue. Every FMI 2 function is exported;
 * model-exchange functions return fmi2Error with a logged message. */
#include <math.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi/fmu_glue.h"

#define INSTANCE(fn, states)                                                                                       \
    Instance *inst = (Instance *)c;                                                                                \
    if (!inst) return fmi2Error;                                                                                   \
    if (!fmu_allowed(inst, fn, states)) return fmi2Error

/* The lifecycle calls: the shared function checks the state (once) and logs a call out of order. */
#define LIFECYCLE_INSTANCE(fn)                                                                                     \
    Instance *inst = (Instance *)(c);                                                                              \
    if (!inst) return fmi2Error

#define CHECK_ARRAY(fn, array, n)                                                                                  \
    if ((n) > 0 && !(array)) {                                                                                     \
        fmu_error(inst, "%s: " #array " is NULL.", fn);                                                            \
        return fmi2Error;                                                                                          \
    }

static void log_sink(const Instance *inst, FmuStatus status, const char *category, const char *message)
{
    fmi2CallbackLogger logger = (fmi2CallbackLogger)inst->logger;
    if (!logger) return;
    /* The FMI 2 logger takes a printf format: double any '%' so the message reads as written. */
    char escaped[2048];
    size_t n = 0;
    for (const char *p = message; *p && n + 2 < sizeof escaped; p++) {
        if (*p == '%') escaped[n++] = '%';
        escaped[n++] = *p;
    }
    escaped[n] = '\0';
    logger(inst->environment, inst->name, (fmi2Status)status, category, escaped);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    INSTANCE("fmi2SetDebugLogging", STATES_ANY);
    return (fmi2Status)fmu_set_debug_logging(inst, "fmi2SetDebugLogging", loggingOn != fmi2False, nCategories,
                                             categories);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    (void)visible;
    if (!functions || !functions->logger) return NULL; /* required by FMI 2.0, and nowhere to say why */
    char resource_dir[FMU_STRING_MAX] = "";
    if (fmuResourceLocation && fmuResourceLocation[0] &&
        !fmu_uri_to_path(fmuResourceLocation, resource_dir, sizeof resource_dir)) {
        functions->logger(functions->componentEnvironment, instanceName ? instanceName : "", fmi2Error,
                          "logStatusError", "fmi2Instantiate: fmuResourceLocation is not a file URI.");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        functions->logger(functions->componentEnvironment, instanceName ? instanceName : "", fmi2Error,
                          "logStatusError", "fmi2Instantiate: this FMU supports co-simulation only.");
        return NULL;
    }
    return fmu_instantiate(instanceName, fmuGUID, resource_dir, loggingOn != fmi2False, log_sink,
                           (ImporterLogger)functions->logger, functions->componentEnvironment, "fmi2Instantiate");
}

void fmi2FreeInstance(fmi2Component c)
{
    fmu_free((Instance *)c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    INSTANCE("fmi2SetupExperiment", STATE_INSTANTIATED);
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!isfinite(startTime)) {
        fmu_error(inst, "fmi2SetupExperiment: startTime is not finite.");
        return fmi2Error;
    }
    inst->d.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    LIFECYCLE_INSTANCE("fmi2EnterInitializationMode");
    return (fmi2Status)fmu_enter_initialization(inst, "fmi2EnterInitializationMode", inst->d.time);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    LIFECYCLE_INSTANCE("fmi2ExitInitializationMode");
    return (fmi2Status)fmu_exit_initialization(inst, "fmi2ExitInitializationMode");
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    LIFECYCLE_INSTANCE("fmi2Terminate");
    return (fmi2Status)fmu_terminate(inst, "fmi2Terminate");
}

fmi2Status fmi2Reset(fmi2Component c)
{
    LIFECYCLE_INSTANCE("fmi2Reset");
    return (fmi2Status)fmu_reset(inst, "fmi2Reset");
}

/* FMI 2 lets getters run from Instantiated on (start values before initialization). */
#define STATES_GET2 (STATE_INSTANTIATED | STATES_GET)

/* The typed getters and setters, one definition each: ELEMENT reads the variable at v into the FMI type,
 * STORE sets one value (status FMU_OK or an error it has logged). */
#define GET_SCALARS(Name, CType, VAR_TYPE, FmiType, ELEMENT)                                                       \
    fmi2Status fmi2Get##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, FmiType value[])         \
    {                                                                                                              \
        INSTANCE("fmi2Get" #Name, STATES_GET2);                                                                    \
        CHECK_ARRAY("fmi2Get" #Name, vr, nvr);                                                                     \
        CHECK_ARRAY("fmi2Get" #Name, value, nvr);                                                                  \
        for (size_t i = 0; i < nvr; i++) {                                                                         \
            const CType *v = fmu_variable(inst, "fmi2Get" #Name, vr[i], VAR_TYPE, false);                          \
            if (!v) return fmi2Error;                                                                              \
            value[i] = ELEMENT;                                                                                    \
        }                                                                                                          \
        return fmi2OK;                                                                                             \
    }

#define SET_SCALARS(Name, FmiType, STORE)                                                                          \
    fmi2Status fmi2Set##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const FmiType value[])   \
    {                                                                                                              \
        INSTANCE("fmi2Set" #Name, STATES_SET);                                                                     \
        CHECK_ARRAY("fmi2Set" #Name, vr, nvr);                                                                     \
        CHECK_ARRAY("fmi2Set" #Name, value, nvr);                                                                  \
        for (size_t i = 0; i < nvr; i++)                                                                           \
            if (STORE(inst, "fmi2Set" #Name, vr[i], value[i]) != FMU_OK) return fmi2Error;                         \
        return fmi2OK;                                                                                             \
    }

static FmuStatus set_boolean(Instance *inst, const char *fn, fmi2ValueReference vr, fmi2Boolean value)
{
    bool *v = fmu_variable(inst, fn, vr, TYPE_BOOLEAN, true);
    if (!v) return FMU_ERROR;
    *v = value != fmi2False;
    return FMU_OK;
}

GET_SCALARS(Real, double, TYPE_FLOAT64, fmi2Real, *v)
GET_SCALARS(Integer, int32_t, TYPE_INT32, fmi2Integer, *v)
GET_SCALARS(Boolean, bool, TYPE_BOOLEAN, fmi2Boolean, *v ? fmi2True : fmi2False)
GET_SCALARS(String, char, TYPE_STRING, fmi2String, v)
SET_SCALARS(Real, fmi2Real, fmu_set_float64)
SET_SCALARS(Integer, fmi2Integer, fmu_set_int32)
SET_SCALARS(Boolean, fmi2Boolean, set_boolean)
SET_SCALARS(String, fmi2String, fmu_set_string)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    INSTANCE("fmi2GetFMUstate", STATES_FMU_STATE);
    CHECK_ARRAY("fmi2GetFMUstate", FMUstate, 1);
    if (!*FMUstate) *FMUstate = fmu_state_new(inst, "fmi2GetFMUstate");
    if (!*FMUstate) return fmi2Error;
    return (fmi2Status)fmu_state_copy_to(inst, "fmi2GetFMUstate", *FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    INSTANCE("fmi2SetFMUstate", STATES_FMU_STATE);
    return (fmi2Status)fmu_state_restore(inst, "fmi2SetFMUstate", FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    INSTANCE("fmi2FreeFMUstate", STATES_FMU_STATE);
    CHECK_ARRAY("fmi2FreeFMUstate", FMUstate, 1);
    fmu_state_free(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    INSTANCE("fmi2SerializedFMUstateSize", STATES_FMU_STATE);
    (void)FMUstate;
    CHECK_ARRAY("fmi2SerializedFMUstateSize", size, 1);
    *size = fmu_state_serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    INSTANCE("fmi2SerializeFMUstate", STATES_FMU_STATE);
    return (fmi2Status)fmu_state_serialize(inst, "fmi2SerializeFMUstate", FMUstate, (uint8_t *)serializedState,
                                           size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    INSTANCE("fmi2DeSerializeFMUstate", STATES_FMU_STATE);
    CHECK_ARRAY("fmi2DeSerializeFMUstate", FMUstate, 1);
    void *snap = fmu_state_deserialize(inst, "fmi2DeSerializeFMUstate", (const uint8_t *)serializedState, size);
    if (!snap) return fmi2Error;
    fmu_state_free(*FMUstate);
    *FMUstate = snap;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    INSTANCE("fmi2GetDirectionalDerivative", STATES_ANY);
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return (fmi2Status)fmu_not_supported(inst, "fmi2GetDirectionalDerivative");
}

/* ---- co-simulation ------------------------------------------------------------------------ */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    INSTANCE("fmi2SetRealInputDerivatives", STATES_ANY);
    (void)vr, (void)nvr, (void)order, (void)value;
    return (fmi2Status)fmu_not_supported(inst, "fmi2SetRealInputDerivatives (canInterpolateInputs is false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    INSTANCE("fmi2GetRealOutputDerivatives", STATES_ANY);
    (void)vr, (void)nvr, (void)order, (void)value;
    return (fmi2Status)fmu_not_supported(inst, "fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder is 0)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    LIFECYCLE_INSTANCE("fmi2DoStep");
    (void)noSetFMUStatePriorToCurrentPoint;
    return (fmi2Status)fmu_do_step(inst, "fmi2DoStep", currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    INSTANCE("fmi2CancelStep", STATES_ANY);
    return (fmi2Status)fmu_not_supported(inst, "fmi2CancelStep (doStep never returns fmi2Pending)");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    INSTANCE("fmi2GetStatus", STATES_ANY);
    (void)s, (void)value;
    return (fmi2Status)fmu_not_supported(inst, "fmi2GetStatus (doStep never returns fmi2Pending)");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    INSTANCE("fmi2GetRealStatus", STATES_ANY);
    CHECK_ARRAY("fmi2GetRealStatus", value, 1);
    if (s != fmi2LastSuccessfulTime) return (fmi2Status)fmu_not_supported(inst, "fmi2GetRealStatus of this kind");
    *value = inst->d.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    INSTANCE("fmi2GetIntegerStatus", STATES_ANY);
    (void)s, (void)value;
    return (fmi2Status)fmu_not_supported(inst, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    INSTANCE("fmi2GetBooleanStatus", STATES_ANY);
    CHECK_ARRAY("fmi2GetBooleanStatus", value, 1);
    if (s != fmi2Terminated) return (fmi2Status)fmu_not_supported(inst, "fmi2GetBooleanStatus of this kind");
    *value = fmi2False; /* the FMU never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    INSTANCE("fmi2GetStringStatus", STATES_ANY);
    (void)s, (void)value;
    return (fmi2Status)fmu_not_supported(inst, "fmi2GetStringStatus");
}

/* ---- model exchange: not provided ------------------------------------------------------- */

#define ME_ONLY(fn)                                                                                                \
    INSTANCE(fn, STATES_ANY);                                                                                      \
    return (fmi2Status)fmu_not_supported(inst, fn " (model exchange)")

fmi2Status fmi2EnterEventMode(fmi2Component c) { ME_ONLY("fmi2EnterEventMode"); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *fmi2eventInfo)
{
    (void)fmi2eventInfo;
    ME_ONLY("fmi2NewDiscreteStates");
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { ME_ONLY("fmi2EnterContinuousTimeMode"); }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    ME_ONLY("fmi2CompletedIntegratorStep");
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    (void)time;
    ME_ONLY("fmi2SetTime");
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    (void)x, (void)nx;
    ME_ONLY("fmi2SetContinuousStates");
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    (void)derivatives, (void)nx;
    ME_ONLY("fmi2GetDerivatives");
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    (void)eventIndicators, (void)ni;
    ME_ONLY("fmi2GetEventIndicators");
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    (void)x, (void)nx;
    ME_ONLY("fmi2GetContinuousStates");
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    (void)x_nominal, (void)nx;
    ME_ONLY("fmi2GetNominalsOfContinuousStates");
}
