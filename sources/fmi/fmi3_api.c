/* FMI 3.0 co-simulation API on the shared glue. Every FMI 3 function is exported;
 * those co-simulation without event mode does not use return fmi3Error with a logged message. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmi/fmu_glue.h"

#define INSTANCE(fn, states)                                                                                       \
    Instance *inst = (Instance *)instance;                                                                         \
    if (!inst) return fmi3Error;                                                                                   \
    if (!fmu_allowed(inst, fn, states)) return fmi3Error

/* The lifecycle calls: the shared function checks the state (once) and logs a call out of order. */
#define LIFECYCLE_INSTANCE(fn)                                                                                     \
    Instance *inst = (Instance *)(instance);                                                                       \
    if (!inst) return fmi3Error

#define CHECK_ARRAY(fn, array, n)                                                                                  \
    if ((n) > 0 && !(array)) {                                                                                     \
        fmu_error(inst, "%s: " #array " is NULL.", fn);                                                            \
        return fmi3Error;                                                                                          \
    }

/* Every variable is a scalar, so nValues must equal nValueReferences. */
#define CHECK_SCALARS(fn)                                                                                          \
    CHECK_ARRAY(fn, valueReferences, nValueReferences);                                                            \
    CHECK_ARRAY(fn, values, nValues);                                                                              \
    if (nValues != nValueReferences) {                                                                             \
        fmu_error(inst, "%s: nValues %zu differs from nValueReferences %zu (all variables are scalars).", fn,      \
                  nValues, nValueReferences);                                                                      \
        return fmi3Error;                                                                                          \
    }

static void log_sink(const Instance *inst, FmuStatus status, const char *category, const char *message)
{
    fmi3LogMessageCallback log_message = (fmi3LogMessageCallback)inst->logger;
    if (log_message) log_message(inst->environment, (fmi3Status)status, category, message);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    INSTANCE("fmi3SetDebugLogging", STATES_ANY);
    return (fmi3Status)fmu_set_debug_logging(inst, "fmi3SetDebugLogging", loggingOn, nCategories, categories);
}

static void log_before_instance(fmi3InstanceEnvironment env, fmi3LogMessageCallback log, const char *message)
{
    if (log) log(env, fmi3Error, "logStatusError", message);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    log_before_instance(instanceEnvironment, logMessage,
                        "fmi3InstantiateModelExchange: this FMU supports co-simulation only.");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    log_before_instance(instanceEnvironment, logMessage,
                        "fmi3InstantiateScheduledExecution: this FMU supports co-simulation only.");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)visible, (void)earlyReturnAllowed, (void)requiredIntermediateVariables, (void)intermediateUpdate;
    if (eventModeUsed) {
        log_before_instance(instanceEnvironment, logMessage,
                            "fmi3InstantiateCoSimulation: eventModeUsed is requested, but hasEventMode is false.");
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        log_before_instance(instanceEnvironment, logMessage,
                            "fmi3InstantiateCoSimulation: intermediate update is not provided.");
        return NULL;
    }
    /* fmu_instantiate logs why it fails (empty name, wrong token) through the importer's logger. */
    Instance *inst = fmu_instantiate(instanceName, instantiationToken, resourcePath, loggingOn, log_sink,
                                     (ImporterLogger)logMessage, instanceEnvironment, "fmi3InstantiateCoSimulation");
    if (!inst) return NULL;
    /* The resource path is native with a trailing separator; make sure of the separator. */
    size_t n = strlen(inst->resource_dir);
    if (n > 0 && n + 1 < sizeof inst->resource_dir && inst->resource_dir[n - 1] != '/') {
        inst->resource_dir[n] = '/';
        inst->resource_dir[n + 1] = '\0';
    }
    return inst;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    fmu_free((Instance *)instance);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    LIFECYCLE_INSTANCE("fmi3EnterInitializationMode");
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    return (fmi3Status)fmu_enter_initialization(inst, "fmi3EnterInitializationMode", startTime);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    LIFECYCLE_INSTANCE("fmi3ExitInitializationMode");
    return (fmi3Status)fmu_exit_initialization(inst, "fmi3ExitInitializationMode");
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    LIFECYCLE_INSTANCE("fmi3Terminate");
    return (fmi3Status)fmu_terminate(inst, "fmi3Terminate");
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    LIFECYCLE_INSTANCE("fmi3Reset");
    return (fmi3Status)fmu_reset(inst, "fmi3Reset");
}

/* ---- get / set: Float64, Int32, Boolean, String are declared ----------------------------- */

/* Float64 variables may be arrays: each value reference stands for VARIABLE_INFO[vr].count values. */
static bool float64_counts(Instance *inst, const char *fn, const fmi3ValueReference vrs[], size_t n, size_t n_values)
{
    size_t total = 0;
    for (size_t i = 0; i < n; i++) total += vrs[i] < N_VARIABLES ? (size_t)VARIABLE_INFO[vrs[i]].count : 1;
    if (total != n_values) {
        fmu_error(inst, "%s: nValues %zu differs from the %zu values the value references hold.", fn, n_values, total);
        return false;
    }
    return true;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    INSTANCE("fmi3GetFloat64", STATES_GET);
    CHECK_ARRAY("fmi3GetFloat64", valueReferences, nValueReferences);
    CHECK_ARRAY("fmi3GetFloat64", values, nValues);
    if (!float64_counts(inst, "fmi3GetFloat64", valueReferences, nValueReferences, nValues)) return fmi3Error;
    size_t k = 0;
    for (size_t i = 0; i < nValueReferences; i++) {
        const double *v = fmu_variable(inst, "fmi3GetFloat64", valueReferences[i], TYPE_FLOAT64, false);
        if (!v) return fmi3Error;
        int count = VARIABLE_INFO[valueReferences[i]].count;
        for (int e = 0; e < count; e++) values[k++] = v[e];
    }
    return fmi3OK;
}

/* The typed scalar getters and setters, one definition each (Float64 above: its outputs may be arrays):
 * ELEMENT reads the variable at v into the FMI type, STORE sets one value (FMU_OK or a logged error). */
#define GET_SCALARS(Name, CType, VAR_TYPE, FmiType, ELEMENT)                                                       \
    fmi3Status fmi3Get##Name(fmi3Instance instance, const fmi3ValueReference valueReferences[],                    \
                             size_t nValueReferences, FmiType values[], size_t nValues)                            \
    {                                                                                                              \
        INSTANCE("fmi3Get" #Name, STATES_GET);                                                                     \
        CHECK_SCALARS("fmi3Get" #Name);                                                                            \
        for (size_t i = 0; i < nValueReferences; i++) {                                                            \
            const CType *v = fmu_variable(inst, "fmi3Get" #Name, valueReferences[i], VAR_TYPE, false);             \
            if (!v) return fmi3Error;                                                                              \
            values[i] = ELEMENT;                                                                                   \
        }                                                                                                          \
        return fmi3OK;                                                                                             \
    }

#define SET_SCALARS(Name, FmiType, STORE)                                                                          \
    fmi3Status fmi3Set##Name(fmi3Instance instance, const fmi3ValueReference valueReferences[],                    \
                             size_t nValueReferences, const FmiType values[], size_t nValues)                      \
    {                                                                                                              \
        INSTANCE("fmi3Set" #Name, STATES_SET);                                                                     \
        CHECK_SCALARS("fmi3Set" #Name);                                                                            \
        for (size_t i = 0; i < nValueReferences; i++)                                                              \
            if (STORE(inst, "fmi3Set" #Name, valueReferences[i], values[i]) != FMU_OK) return fmi3Error;           \
        return fmi3OK;                                                                                             \
    }

static FmuStatus set_boolean(Instance *inst, const char *fn, fmi3ValueReference vr, fmi3Boolean value)
{
    bool *v = fmu_variable(inst, fn, vr, TYPE_BOOLEAN, true);
    if (!v) return FMU_ERROR;
    *v = value;
    return FMU_OK;
}

GET_SCALARS(Int32, int32_t, TYPE_INT32, fmi3Int32, *v)
GET_SCALARS(Boolean, bool, TYPE_BOOLEAN, fmi3Boolean, *v)
GET_SCALARS(String, char, TYPE_STRING, fmi3String, v)
/* Arrays are outputs only, so every settable Float64 is a scalar. */
SET_SCALARS(Float64, fmi3Float64, fmu_set_float64)
SET_SCALARS(Int32, fmi3Int32, fmu_set_int32)
SET_SCALARS(Boolean, fmi3Boolean, set_boolean)
SET_SCALARS(String, fmi3String, fmu_set_string)

/* Types this FMU does not declare: any value reference is an error. */
#define UNDECLARED_GET(Name, T)                                                                                    \
    fmi3Status fmi3Get##Name(fmi3Instance instance, const fmi3ValueReference valueReferences[],                    \
                             size_t nValueReferences, T values[], size_t nValues)                                  \
    {                                                                                                              \
        INSTANCE("fmi3Get" #Name, STATES_GET);                                                                     \
        (void)valueReferences, (void)values, (void)nValues;                                                        \
        return (fmi3Status)fmu_type_not_declared(inst, "fmi3Get" #Name, nValueReferences);                         \
    }
#define UNDECLARED_SET(Name, T)                                                                                    \
    fmi3Status fmi3Set##Name(fmi3Instance instance, const fmi3ValueReference valueReferences[],                    \
                             size_t nValueReferences, const T values[], size_t nValues)                            \
    {                                                                                                              \
        INSTANCE("fmi3Set" #Name, STATES_SET);                                                                     \
        (void)valueReferences, (void)values, (void)nValues;                                                        \
        return (fmi3Status)fmu_type_not_declared(inst, "fmi3Set" #Name, nValueReferences);                         \
    }
#define UNDECLARED(Name, T) UNDECLARED_GET(Name, T) UNDECLARED_SET(Name, T)

UNDECLARED(Float32, fmi3Float32)
UNDECLARED(Int8, fmi3Int8)
UNDECLARED(UInt8, fmi3UInt8)
UNDECLARED(Int16, fmi3Int16)
UNDECLARED(UInt16, fmi3UInt16)
UNDECLARED(UInt32, fmi3UInt32)
UNDECLARED(Int64, fmi3Int64)
UNDECLARED(UInt64, fmi3UInt64)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    INSTANCE("fmi3GetBinary", STATES_GET);
    (void)valueReferences, (void)valueSizes, (void)values, (void)nValues;
    return (fmi3Status)fmu_type_not_declared(inst, "fmi3GetBinary", nValueReferences);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues)
{
    INSTANCE("fmi3SetBinary", STATES_SET);
    (void)valueReferences, (void)valueSizes, (void)values, (void)nValues;
    return (fmi3Status)fmu_type_not_declared(inst, "fmi3SetBinary", nValueReferences);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[])
{
    INSTANCE("fmi3GetClock", STATES_GET);
    (void)valueReferences, (void)values;
    return (fmi3Status)fmu_type_not_declared(inst, "fmi3GetClock", nValueReferences);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[])
{
    INSTANCE("fmi3SetClock", STATES_SET);
    (void)valueReferences, (void)values;
    return (fmi3Status)fmu_type_not_declared(inst, "fmi3SetClock", nValueReferences);
}

/* ---- dependencies and derivatives: not provided ----------------------------------------- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    INSTANCE("fmi3GetNumberOfVariableDependencies", STATES_ANY);
    (void)valueReference, (void)nDependencies;
    return (fmi3Status)fmu_not_supported(inst, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    INSTANCE("fmi3GetVariableDependencies", STATES_ANY);
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    return (fmi3Status)fmu_not_supported(inst, "fmi3GetVariableDependencies");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                        size_t nSensitivity)
{
    INSTANCE("fmi3GetDirectionalDerivative", STATES_ANY);
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    return (fmi3Status)fmu_not_supported(inst, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    INSTANCE("fmi3GetAdjointDerivative", STATES_ANY);
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    return (fmi3Status)fmu_not_supported(inst, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{
    INSTANCE("fmi3GetOutputDerivatives", STATES_ANY);
    (void)valueReferences, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    return (fmi3Status)fmu_not_supported(inst, "fmi3GetOutputDerivatives (maxOutputDerivativeOrder is 0)");
}

/* ---- FMU state ------------------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    INSTANCE("fmi3GetFMUState", STATES_FMU_STATE);
    CHECK_ARRAY("fmi3GetFMUState", FMUState, 1);
    if (!*FMUState) *FMUState = fmu_state_new(inst, "fmi3GetFMUState");
    if (!*FMUState) return fmi3Error;
    return (fmi3Status)fmu_state_copy_to(inst, "fmi3GetFMUState", *FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    INSTANCE("fmi3SetFMUState", STATES_FMU_STATE);
    return (fmi3Status)fmu_state_restore(inst, "fmi3SetFMUState", FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    INSTANCE("fmi3FreeFMUState", STATES_FMU_STATE);
    CHECK_ARRAY("fmi3FreeFMUState", FMUState, 1);
    fmu_state_free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    INSTANCE("fmi3SerializedFMUStateSize", STATES_FMU_STATE);
    (void)FMUState;
    CHECK_ARRAY("fmi3SerializedFMUStateSize", size, 1);
    *size = fmu_state_serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size)
{
    INSTANCE("fmi3SerializeFMUState", STATES_FMU_STATE);
    return (fmi3Status)fmu_state_serialize(inst, "fmi3SerializeFMUState", FMUState, serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    INSTANCE("fmi3DeserializeFMUState", STATES_FMU_STATE);
    CHECK_ARRAY("fmi3DeserializeFMUState", FMUState, 1);
    void *snap = fmu_state_deserialize(inst, "fmi3DeserializeFMUState", serializedState, size);
    if (!snap) return fmi3Error;
    fmu_state_free(*FMUState);
    *FMUState = snap;
    return fmi3OK;
}

/* ---- configuration, clocks, events, model exchange: not provided -------------------------- */

#define NOT_PROVIDED(fn)                                                                                           \
    INSTANCE(fn, STATES_ANY);                                                                                      \
    return (fmi3Status)fmu_not_supported(inst, fn)

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) { NOT_PROVIDED("fmi3EnterConfigurationMode"); }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) { NOT_PROVIDED("fmi3ExitConfigurationMode"); }
fmi3Status fmi3EnterEventMode(fmi3Instance instance) { NOT_PROVIDED("fmi3EnterEventMode (hasEventMode is false)"); }
fmi3Status fmi3EnterStepMode(fmi3Instance instance) { NOT_PROVIDED("fmi3EnterStepMode (hasEventMode is false)"); }
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { NOT_PROVIDED("fmi3EvaluateDiscreteStates"); }
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { NOT_PROVIDED("fmi3EnterContinuousTimeMode"); }

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences, (void)nValueReferences, (void)intervals, (void)qualifiers;
    NOT_PROVIDED("fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions, (void)qualifiers;
    NOT_PROVIDED("fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    NOT_PROVIDED("fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    NOT_PROVIDED("fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences, (void)nValueReferences, (void)intervals;
    NOT_PROVIDED("fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    NOT_PROVIDED("fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    NOT_PROVIDED("fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    NOT_PROVIDED("fmi3SetShiftFraction");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate, (void)terminateSimulation, (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged, (void)nextEventTimeDefined, (void)nextEventTime;
    NOT_PROVIDED("fmi3UpdateDiscreteStates");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    NOT_PROVIDED("fmi3CompletedIntegratorStep (model exchange)");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    NOT_PROVIDED("fmi3SetTime (model exchange)");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    NOT_PROVIDED("fmi3SetContinuousStates (model exchange)");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    (void)derivatives, (void)nContinuousStates;
    NOT_PROVIDED("fmi3GetContinuousStateDerivatives (model exchange)");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators)
{
    (void)eventIndicators, (void)nEventIndicators;
    NOT_PROVIDED("fmi3GetEventIndicators (model exchange)");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    NOT_PROVIDED("fmi3GetContinuousStates (model exchange)");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates)
{
    (void)nominals, (void)nContinuousStates;
    NOT_PROVIDED("fmi3GetNominalsOfContinuousStates (model exchange)");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    (void)nEventIndicators;
    NOT_PROVIDED("fmi3GetNumberOfEventIndicators (model exchange)");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    (void)nContinuousStates;
    NOT_PROVIDED("fmi3GetNumberOfContinuousStates (model exchange)");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime)
{
    LIFECYCLE_INSTANCE("fmi3DoStep");
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        fmu_error(inst, "fmi3DoStep: an output argument is NULL.");
        return fmi3Error;
    }
    FmuStatus status = fmu_do_step(inst, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = inst->d.time;
    return (fmi3Status)status;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference, (void)activationTime;
    NOT_PROVIDED("fmi3ActivateModelPartition (scheduled execution)");
}
