/* Shared FMI glue: what every C FMU of the project has in common.
 *
 * A model folder provides
 *   model/variables.h, model/variables.c  generated from interface.toml (the Variables struct,
 *                                         value references, the VARIABLE_INFO table)
 *   model/model.h                         the ModelState struct: plain data, no pointers, so an
 *                                         FMU state is a byte copy of it
 *   model/model.c                         model_initialize, model_step
 * and fmi2_api.c / fmi3_api.c turn it into an FMI 2.0 / 3.0 co-simulation FMU.
 *
 * Only the FMI functions are exported: everything declared here is hidden.
 */
#ifndef FMU_GLUE_H
#define FMU_GLUE_H

#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "fmi/fmu_defs.h"

typedef enum { FMU_OK = 0, FMU_WARNING, FMU_DISCARD, FMU_ERROR, FMU_FATAL } FmuStatus;

typedef enum { TYPE_FLOAT64, TYPE_INT32, TYPE_BOOLEAN, TYPE_STRING } VarType;

typedef enum {
    CAUSALITY_INDEPENDENT,
    CAUSALITY_PARAMETER,
    CAUSALITY_CALCULATED_PARAMETER,
    CAUSALITY_INPUT,
    CAUSALITY_OUTPUT,
    CAUSALITY_LOCAL
} Causality;

typedef struct {
    const char *name;
    VarType type;
    Causality causality;
    bool tunable;
    size_t offset; /* into Variables */
    int count;     /* elements behind the value reference (FMI 3 arrays); 0: not used in this FMI version */
    bool has_min;
    double min;
    bool has_max;
    double max;
} VariableInfo;

#include "model/variables.h"
#include "model/model.h"

/* The FMI state machine, common to FMI 2 and 3 co-simulation (bit masks). */
typedef enum {
    STATE_INSTANTIATED = 1 << 0,
    STATE_INITIALIZATION = 1 << 1,
    STATE_STEP = 1 << 2,
    STATE_TERMINATED = 1 << 3,
    STATE_ERROR = 1 << 4,
    STATE_FATAL = 1 << 5
} FmuState;

#define STATES_ANY (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP | STATE_TERMINATED | STATE_ERROR)
#define STATES_GET (STATE_INITIALIZATION | STATE_STEP | STATE_TERMINATED | STATE_ERROR)
#define STATES_SET (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP)
#define STATES_FMU_STATE (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP | STATE_TERMINATED | STATE_ERROR)

/* Everything that an FMU state snapshot holds: restore it and the model continues bit-identically. */
typedef struct {
    double time; /* [s] */
    Variables v;
    ModelState s;
} InstanceData;

/* The importer's logger, as a generic function pointer: each FMI version's API file casts it back. */
typedef void (*ImporterLogger)(void);

struct Instance;
typedef void (*LogSink)(const struct Instance *inst, FmuStatus status, const char *category, const char *message);

typedef struct Instance {
    char name[256];
    char resource_dir[FMU_STRING_MAX]; /* native path ending in '/', or "" when the importer gave none */
    FmuState state;
    bool logging_on;
    unsigned log_categories; /* bit i: category i (LOG_CATEGORY_NAMES) is logged */
    LogSink log_sink;        /* set by fmi2_api.c / fmi3_api.c */
    ImporterLogger logger;   /* a copy of the importer's logger: its struct need not outlive fmi2Instantiate */
    void *environment;
    InstanceData d;
} Instance;

/* Generated (model/variables.c). */
FMU_INTERNAL extern const VariableInfo VARIABLE_INFO[N_VARIABLES];
FMU_INTERNAL void variables_set_start(Variables *v);

/* Implemented by each model (model/model.c). At instantiation and reset the ModelState is all zeros and
 * the variables hold their start values. */
FMU_INTERNAL FmuStatus model_initialize(Instance *inst); /* exit initialization: check parameters, load
                                                            resources, compute the outputs at start time */
FMU_INTERNAL FmuStatus model_step(Instance *inst, double t, double h); /* advance from t [s] by h [s] */

/* Logging. Errors always reach the importer (a call that fails says why); warnings unless the importer
 * left their category out of fmi2SetDebugLogging/fmi3SetDebugLogging; events only with logging on and
 * their category enabled. category: a LOG_* enumerator of the generated variables.h. */
FMU_INTERNAL void fmu_log(const Instance *inst, FmuStatus status, int category, const char *fmt, ...)
    FMU_PRINTF(4, 5);
#define fmu_error(inst, ...) fmu_log((inst), FMU_ERROR, LOG_STATUS_ERROR, __VA_ARGS__)
#define fmu_warning(inst, ...) fmu_log((inst), FMU_WARNING, LOG_STATUS_WARNING, __VA_ARGS__)
#define fmu_event(inst, ...) fmu_log((inst), FMU_OK, LOG_EVENTS, __VA_ARGS__)
/* SetDebugLogging of either FMI version: no categories means all of them; an unknown one is an error. */
FMU_INTERNAL FmuStatus fmu_set_debug_logging(Instance *inst, const char *fn, bool logging_on, size_t n,
                                             const char *const categories[]);

/* Lifecycle, shared by both FMI versions. fn is the FMI function name, for the log. */
FMU_INTERNAL Instance *fmu_instantiate(const char *name, const char *token, const char *resource_dir,
                                       bool logging_on, LogSink sink, ImporterLogger logger, void *environment,
                                       const char *fn);
FMU_INTERNAL void fmu_free(Instance *inst);
FMU_INTERNAL FmuStatus fmu_enter_initialization(Instance *inst, const char *fn, double start_time);
FMU_INTERNAL FmuStatus fmu_exit_initialization(Instance *inst, const char *fn);
FMU_INTERNAL FmuStatus fmu_do_step(Instance *inst, const char *fn, double t, double h);
/* A model's step split into equal substeps no longer than max_substep [s]: their count, or false (logged) when
 * they would be more than max_count, a bound on one doStep's work (it returns within seconds). */
FMU_INTERNAL bool fmu_substeps(Instance *inst, double h, double max_substep, double max_count, int *count);
/* The sample instants start + k period (k >= next) up to t_end [s] no more than max_count, or false (logged). */
FMU_INTERNAL bool fmu_samples_bounded(Instance *inst, double start, int64_t next, double period, double t_end,
                                      double max_count);
FMU_INTERNAL FmuStatus fmu_terminate(Instance *inst, const char *fn);
FMU_INTERNAL FmuStatus fmu_reset(Instance *inst, const char *fn);

/* Whether a call is allowed in the instance's current state (one of states); logs when it is not. Inline, as
 * fmu_variable: every get and set asks, a container's one variable a call. */
FMU_INTERNAL bool fmu_not_allowed(Instance *inst, const char *fn);
static inline bool fmu_allowed(Instance *inst, const char *fn, unsigned states)
{
    return (inst->state & states) || fmu_not_allowed(inst, fn);
}

/* The variable behind a value reference, checked for type and, for set, causality and state.
 * Returns NULL (and logs) when the access is not allowed. Inline the common case (a variable of the type asked
 * for, read, or an input set where inputs can be); every other case, and every error, fmu_variable_checked. */
FMU_INTERNAL void *fmu_variable_checked(Instance *inst, const char *fn, uint32_t vr, VarType type, bool for_set);
static inline void *fmu_variable(Instance *inst, const char *fn, uint32_t vr, VarType type, bool for_set)
{
    if (vr < N_VARIABLES && vr != VR_time) {
        const VariableInfo *info = &VARIABLE_INFO[vr];
        if (info->name && info->type == type &&
            (!for_set || (info->causality == CAUSALITY_INPUT && (inst->state & STATES_SET))))
            return (char *)&inst->d.v + info->offset;
    }
    return fmu_variable_checked(inst, fn, vr, type, for_set);
}

/* Set a Float64: inputs take any value (the model flags NaN, Inf and out-of-range input in its status);
 * parameters are checked (fmu_set_parameter_float64), where the importer can still correct them. */
FMU_INTERNAL FmuStatus fmu_set_parameter_float64(Instance *inst, const char *fn, uint32_t vr, double value,
                                                 double *target);
static inline FmuStatus fmu_set_float64(Instance *inst, const char *fn, uint32_t vr, double value)
{
    double *target = fmu_variable(inst, fn, vr, TYPE_FLOAT64, true);
    if (!target) return FMU_ERROR;
    if (VARIABLE_INFO[vr].causality == CAUSALITY_PARAMETER)
        return fmu_set_parameter_float64(inst, fn, vr, value, target);
    *target = value;
    return FMU_OK;
}
FMU_INTERNAL FmuStatus fmu_set_int32(Instance *inst, const char *fn, uint32_t vr, int32_t value);
FMU_INTERNAL FmuStatus fmu_set_string(Instance *inst, const char *fn, uint32_t vr, const char *value);
FMU_INTERNAL FmuStatus fmu_type_not_declared(Instance *inst, const char *fn, size_t nvr);
FMU_INTERNAL FmuStatus fmu_not_supported(Instance *inst, const char *fn);

/* FMU state snapshots (get/set/free, serialize/deserialize). */
FMU_INTERNAL void *fmu_state_new(Instance *inst, const char *fn);
FMU_INTERNAL FmuStatus fmu_state_copy_to(Instance *inst, const char *fn, void *snapshot);
FMU_INTERNAL FmuStatus fmu_state_restore(Instance *inst, const char *fn, const void *snapshot);
FMU_INTERNAL void fmu_state_free(void *snapshot);
FMU_INTERNAL size_t fmu_state_serialized_size(void);
FMU_INTERNAL FmuStatus fmu_state_serialize(Instance *inst, const char *fn, const void *snapshot, uint8_t *bytes,
                                           size_t size);
FMU_INTERNAL void *fmu_state_deserialize(Instance *inst, const char *fn, const uint8_t *bytes, size_t size);

/* The file a model reads at initialization: `given` (a file-path parameter) when not empty, a bare file name
 * (no '/') being that file in the FMU's resources folder (what a packed FMU names: no host path), else
 * `resource_name` in the resources folder. False (and logged, naming `parameter`) if neither. */
FMU_INTERNAL bool fmu_resource_file(const Instance *inst, const char *given, const char *parameter,
                                    const char *resource_name, char *path, size_t size);

/* Resource location: turn an FMI 2 URI ("file:///a/b%20c/") into a native path with trailing '/'. */
FMU_INTERNAL bool fmu_uri_to_path(const char *uri, char *path, size_t size);

#endif
