/* Shared FMI glue: lifecycle, state machine checks, variable access and FMU state,
 * independent of the FMI version. See fmu_glue.h. */
#include "fmi/fmu_glue.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *state_name(FmuState state)
{
    switch (state) {
    case STATE_INSTANTIATED: return "Instantiated";
    case STATE_INITIALIZATION: return "InitializationMode";
    case STATE_STEP: return "StepMode";
    case STATE_TERMINATED: return "Terminated";
    case STATE_ERROR: return "Error";
    case STATE_FATAL: return "Fatal";
    }
    return "unknown";
}

static const char *const LOG_CATEGORY[N_LOG_CATEGORIES] = LOG_CATEGORY_NAMES;
#define ALL_LOG_CATEGORIES ((1u << N_LOG_CATEGORIES) - 1u)

void fmu_log(const Instance *inst, FmuStatus status, int category, const char *fmt, ...)
{
    if (!inst || !inst->log_sink || category < 0 || category >= N_LOG_CATEGORIES) return;
    bool enabled = (inst->log_categories >> category) & 1u;
    if (status < FMU_ERROR && !enabled) return;
    if (status == FMU_OK && !inst->logging_on) return;
    char message[1024];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    inst->log_sink(inst, status, LOG_CATEGORY[category], message);
}

FmuStatus fmu_set_debug_logging(Instance *inst, const char *fn, bool logging_on, size_t n,
                                const char *const categories[])
{
    if (n > 0 && !categories) {
        fmu_error(inst, "%s: categories is NULL.", fn);
        return FMU_ERROR;
    }
    unsigned chosen = n == 0 ? ALL_LOG_CATEGORIES : 0u;
    for (size_t i = 0; i < n; i++) {
        int found = -1;
        for (int c = 0; c < N_LOG_CATEGORIES && found < 0; c++)
            if (categories[i] && strcmp(categories[i], LOG_CATEGORY[c]) == 0) found = c;
        if (found < 0) {
            char known[256] = "";
            for (int c = 0; c < N_LOG_CATEGORIES; c++)
                snprintf(known + strlen(known), sizeof known - strlen(known), "%s%s", c ? ", " : "", LOG_CATEGORY[c]);
            fmu_error(inst, "%s: unknown log category '%s' (this FMU has %s).", fn,
                      categories[i] ? categories[i] : "NULL", known);
            return FMU_ERROR;
        }
        chosen |= 1u << found;
    }
    inst->logging_on = logging_on;
    inst->log_categories = chosen;
    return FMU_OK;
}

bool fmu_not_allowed(Instance *inst, const char *fn)
{
    fmu_error(inst, "%s must not be called in state %s.", fn, state_name(inst->state));
    return false;
}

static void set_start(Instance *inst)
{
    memset(&inst->d, 0, sizeof inst->d);
    variables_set_start(&inst->d.v);
}

Instance *fmu_instantiate(const char *name, const char *token, const char *resource_dir, bool logging_on,
                          LogSink sink, ImporterLogger logger, void *environment, const char *fn)
{
    Instance *inst = calloc(1, sizeof *inst);
    if (!inst) return NULL;
    snprintf(inst->name, sizeof inst->name, "%s", name ? name : "");
    inst->logging_on = logging_on;
    inst->log_categories = ALL_LOG_CATEGORIES;
    inst->log_sink = sink;
    inst->logger = logger;
    inst->environment = environment;
    inst->state = STATE_INSTANTIATED;
    if (!name || !name[0]) {
        fmu_error(inst, "%s: instanceName must be a non-empty string.", fn);
        free(inst);
        return NULL;
    }
    if (!token || strcmp(token, INSTANTIATION_TOKEN) != 0) {
        fmu_error(inst, "%s: token %s does not match this FMU's %s (modelDescription.xml and binary disagree).",
                  fn, token ? token : "NULL", INSTANTIATION_TOKEN);
        free(inst);
        return NULL;
    }
    if (resource_dir) snprintf(inst->resource_dir, sizeof inst->resource_dir, "%s", resource_dir);
    set_start(inst);
    return inst;
}

void fmu_free(Instance *inst)
{
    free(inst);
}

FmuStatus fmu_enter_initialization(Instance *inst, const char *fn, double start_time)
{
    if (!fmu_allowed(inst, fn, STATE_INSTANTIATED)) return FMU_ERROR;
    if (!isfinite(start_time)) {
        fmu_error(inst, "%s: start time %g is not finite.", fn, start_time);
        return FMU_ERROR;
    }
    inst->d.time = start_time;
    inst->state = STATE_INITIALIZATION;
    return FMU_OK;
}

FmuStatus fmu_exit_initialization(Instance *inst, const char *fn)
{
    if (!fmu_allowed(inst, fn, STATE_INITIALIZATION)) return FMU_ERROR;
    FmuStatus status = model_initialize(inst);
    if (status >= FMU_ERROR) {
        inst->state = STATE_ERROR;
        return status;
    }
    inst->state = STATE_STEP;
    return status;
}

static bool outputs_finite(Instance *inst, const char *fn, double t);

FmuStatus fmu_do_step(Instance *inst, const char *fn, double t, double h)
{
    if (!fmu_allowed(inst, fn, STATE_STEP)) return FMU_ERROR;
    if (!isfinite(t) || !isfinite(h) || h <= 0.0) {
        fmu_error(inst, "%s: communication point %g and step size %g must be finite, the step size positive.", fn,
                  t, h);
        return FMU_ERROR;
    }
    double tolerance = 1e-9 * fmax(1.0, fabs(t));
    if (fabs(t - inst->d.time) > tolerance) {
        fmu_error(inst, "%s: communication point %.17g differs from the FMU's time %.17g.", fn, t, inst->d.time);
        return FMU_ERROR;
    }
    FmuStatus status = model_step(inst, inst->d.time, h);
    if (status < FMU_ERROR && !outputs_finite(inst, fn, t + h)) status = FMU_ERROR;
    if (status >= FMU_ERROR) {
        inst->state = STATE_ERROR;
        return status;
    }
    inst->d.time = t + h;
    return status;
}

/* Every Float64 output finite after a step: an input beyond what the model can take (a 1e30 N m torque) must
 * not come back as NaN or Inf with OK. */
static bool outputs_finite(Instance *inst, const char *fn, double t)
{
    for (uint32_t vr = 0; vr < N_VARIABLES; vr++) {
        const VariableInfo *info = &VARIABLE_INFO[vr];
        if (!info->name || info->type != TYPE_FLOAT64 || info->causality != CAUSALITY_OUTPUT) continue;
        const double *x = (const double *)((const char *)&inst->d.v + info->offset);
        for (int i = 0; i < (info->count > 1 ? info->count : 1); i++) {
            if (!isfinite(x[i])) {
                fmu_error(inst, "%s: %s: output %s is %g at t = %g s: an input or parameter beyond what the "
                          "model can take.", MODEL_IDENTIFIER, fn, info->name, x[i], t);
                return false;
            }
        }
    }
    return true;
}

bool fmu_substeps(Instance *inst, double h, double max_substep, double max_count, int *count)
{
    double n = ceil(h / max_substep - 1e-9);
    if (!(n <= max_count)) { /* also NaN */
        fmu_error(inst, "%s: a step of %g s is %.3g internal steps of %g s, more than the %.0f one doStep takes: "
                  "take shorter communication steps.", MODEL_IDENTIFIER, h, n, max_substep, max_count);
        return false;
    }
    *count = n < 1.0 ? 1 : (int)n;
    return true;
}

bool fmu_samples_bounded(Instance *inst, double start, int64_t next, double period, double t_end, double max_count)
{
    double due = (t_end - start) / period - (double)next + 1.0;
    if (!(due <= max_count)) {
        fmu_error(inst, "%s: a step to t = %g s is %.3g samples of %g s, more than the %.0f one doStep takes: "
                  "take shorter communication steps.", MODEL_IDENTIFIER, t_end, due, period, max_count);
        return false;
    }
    return true;
}

FmuStatus fmu_terminate(Instance *inst, const char *fn)
{
    if (!fmu_allowed(inst, fn, STATE_STEP | STATE_ERROR)) return FMU_ERROR;
    inst->state = STATE_TERMINATED;
    return FMU_OK;
}

FmuStatus fmu_reset(Instance *inst, const char *fn)
{
    if (!fmu_allowed(inst, fn, STATES_ANY)) return FMU_ERROR;
    set_start(inst);
    inst->state = STATE_INSTANTIATED;
    return FMU_OK;
}

static const char *type_name(VarType type)
{
    switch (type) {
    case TYPE_FLOAT64: return "Float64 (fmi2Real)";
    case TYPE_INT32: return "Int32 (fmi2Integer)";
    case TYPE_BOOLEAN: return "Boolean";
    case TYPE_STRING: return "String";
    }
    return "unknown";
}

void *fmu_variable_checked(Instance *inst, const char *fn, uint32_t vr, VarType type, bool for_set)
{
    if (vr >= N_VARIABLES) {
        fmu_error(inst, "%s: unknown value reference %u.", fn, (unsigned)vr);
        return NULL;
    }
    const VariableInfo *info = &VARIABLE_INFO[vr];
    if (!info->name) {
        fmu_error(inst, "%s: unknown value reference %u.", fn, (unsigned)vr);
        return NULL;
    }
    if (info->type != type) {
        fmu_error(inst, "%s: variable %s (vr %u) is %s, not %s.", fn, info->name, (unsigned)vr,
                  type_name(info->type), type_name(type));
        return NULL;
    }
    if (vr == VR_time) {
        if (for_set) {
            fmu_error(inst, "%s: time (vr 0) cannot be set.", fn);
            return NULL;
        }
        return &inst->d.time;
    }
    if (for_set) {
        bool ok = false;
        switch (info->causality) {
        case CAUSALITY_INPUT: ok = (inst->state & STATES_SET) != 0; break;
        case CAUSALITY_PARAMETER:
            ok = (inst->state & (STATE_INSTANTIATED | STATE_INITIALIZATION)) ||
                 (info->tunable && inst->state == STATE_STEP);
            break;
        default: ok = false;
        }
        if (!ok) {
            fmu_error(inst, "%s: variable %s (vr %u) cannot be set in state %s.", fn, info->name, (unsigned)vr,
                      state_name(inst->state));
            return NULL;
        }
    }
    return (char *)&inst->d.v + info->offset;
}

FmuStatus fmu_set_parameter_float64(Instance *inst, const char *fn, uint32_t vr, double value, double *target)
{
    const VariableInfo *info = &VARIABLE_INFO[vr];
    if (!isfinite(value) || (info->has_min && value < info->min) || (info->has_max && value > info->max)) {
        fmu_error(inst, "%s: %s = %g is outside its range [%g, %g].", fn, info->name, value,
                  info->has_min ? info->min : -INFINITY, info->has_max ? info->max : INFINITY);
        return FMU_ERROR;
    }
    *target = value;
    return FMU_OK;
}

FmuStatus fmu_set_int32(Instance *inst, const char *fn, uint32_t vr, int32_t value)
{
    int32_t *target = fmu_variable(inst, fn, vr, TYPE_INT32, true);
    if (!target) return FMU_ERROR;
    const VariableInfo *info = &VARIABLE_INFO[vr];
    if ((info->has_min && value < info->min) || (info->has_max && value > info->max)) {
        fmu_error(inst, "%s: %s = %d is outside its range [%g, %g].", fn, info->name, (int)value,
                  info->has_min ? info->min : -INFINITY, info->has_max ? info->max : INFINITY);
        return FMU_ERROR;
    }
    *target = value;
    return FMU_OK;
}

FmuStatus fmu_set_string(Instance *inst, const char *fn, uint32_t vr, const char *value)
{
    char *target = fmu_variable(inst, fn, vr, TYPE_STRING, true);
    if (!target) return FMU_ERROR;
    if (!value) {
        fmu_error(inst, "%s: %s: value is NULL.", fn, VARIABLE_INFO[vr].name);
        return FMU_ERROR;
    }
    if (strlen(value) >= FMU_STRING_MAX) {
        fmu_error(inst, "%s: %s: string of %zu characters is longer than %d.", fn, VARIABLE_INFO[vr].name,
                  strlen(value), FMU_STRING_MAX - 1);
        return FMU_ERROR;
    }
    strcpy(target, value);
    return FMU_OK;
}

FmuStatus fmu_type_not_declared(Instance *inst, const char *fn, size_t nvr)
{
    if (nvr == 0) return FMU_OK;
    fmu_error(inst, "%s: this FMU declares no variable of that type.", fn);
    return FMU_ERROR;
}

FmuStatus fmu_not_supported(Instance *inst, const char *fn)
{
    fmu_error(inst, "%s is not supported by this co-simulation FMU.", fn);
    return FMU_ERROR;
}

/* ---- FMU state ---------------------------------------------------------------------------- */

#define SNAPSHOT_MAGIC 0x53484f56u /* "SHOV" */

typedef struct {
    uint32_t magic;
    uint32_t size;
    char token[40];
    FmuState state; /* the mode it was captured in: restoring returns there (a pre-initialization
                       state has no initialized model to step) */
    InstanceData data;
} Snapshot;

void *fmu_state_new(Instance *inst, const char *fn)
{
    Snapshot *snap = calloc(1, sizeof *snap);
    if (!snap) {
        fmu_error(inst, "%s: out of memory for an FMU state of %zu bytes.", fn, sizeof *snap);
        return NULL;
    }
    snap->magic = SNAPSHOT_MAGIC;
    snap->size = (uint32_t)sizeof *snap;
    snprintf(snap->token, sizeof snap->token, "%s", INSTANTIATION_TOKEN);
    return snap;
}

FmuStatus fmu_state_copy_to(Instance *inst, const char *fn, void *snapshot)
{
    Snapshot *snap = snapshot;
    if (!snap || snap->magic != SNAPSHOT_MAGIC) {
        fmu_error(inst, "%s: not an FMU state of this FMU.", fn);
        return FMU_ERROR;
    }
    snap->data = inst->d;
    snap->state = inst->state;
    return FMU_OK;
}

FmuStatus fmu_state_restore(Instance *inst, const char *fn, const void *snapshot)
{
    const Snapshot *snap = snapshot;
    if (!snap || snap->magic != SNAPSHOT_MAGIC || snap->size != sizeof *snap ||
        strcmp(snap->token, INSTANTIATION_TOKEN) != 0) {
        fmu_error(inst, "%s: not an FMU state of this FMU.", fn);
        return FMU_ERROR;
    }
    inst->d = snap->data;
    inst->state = snap->state;
    return FMU_OK;
}

void fmu_state_free(void *snapshot)
{
    free(snapshot);
}

size_t fmu_state_serialized_size(void)
{
    return sizeof(Snapshot);
}

FmuStatus fmu_state_serialize(Instance *inst, const char *fn, const void *snapshot, uint8_t *bytes, size_t size)
{
    const Snapshot *snap = snapshot;
    if (!snap || snap->magic != SNAPSHOT_MAGIC || !bytes) {
        fmu_error(inst, "%s: NULL or foreign FMU state, or NULL buffer.", fn);
        return FMU_ERROR;
    }
    if (size != sizeof *snap) {
        fmu_error(inst, "%s: buffer of %zu bytes, the serialized state needs %zu.", fn, size, sizeof *snap);
        return FMU_ERROR;
    }
    memcpy(bytes, snap, sizeof *snap);
    return FMU_OK;
}

void *fmu_state_deserialize(Instance *inst, const char *fn, const uint8_t *bytes, size_t size)
{
    Snapshot header;
    if (!bytes || size != sizeof header) {
        fmu_error(inst, "%s: %zu bytes is not a serialized state of this FMU (%zu bytes).", fn, size,
                  sizeof header);
        return NULL;
    }
    memcpy(&header, bytes, sizeof header);
    if (header.magic != SNAPSHOT_MAGIC || header.size != sizeof header ||
        strncmp(header.token, INSTANTIATION_TOKEN, sizeof header.token) != 0) {
        fmu_error(inst, "%s: the bytes are not a serialized state of this FMU version.", fn);
        return NULL;
    }
    Snapshot *snap = fmu_state_new(inst, fn);
    if (snap) memcpy(snap, &header, sizeof header);
    return snap;
}

/* ---- resources -------------------------------------------------------------------------- */

bool fmu_resource_file(const Instance *inst, const char *given, const char *parameter, const char *resource_name,
                       char *path, size_t size)
{
    int n;
    if (given[0] && !strchr(given, '/') && inst->resource_dir[0]) {
        n = snprintf(path, size, "%s%s", inst->resource_dir, given); /* a bare name: that file in the resources */
    } else if (given[0]) {
        n = snprintf(path, size, "%s", given);
    } else if (inst->resource_dir[0]) {
        n = snprintf(path, size, "%s%s", inst->resource_dir, resource_name);
    } else {
        fmu_error(inst, "%s: no %s given and the importer passed no resource location for %s.", MODEL_IDENTIFIER,
                  parameter, resource_name);
        return false;
    }
    if (n < 0 || (size_t)n >= size) {
        fmu_error(inst, "%s: the path of %s is too long.", MODEL_IDENTIFIER, resource_name);
        return false;
    }
    return true;
}

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

bool fmu_uri_to_path(const char *uri, char *path, size_t size)
{
    if (!uri || size < 2) return false;
    const char *p = uri;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    } else {
        return false;
    }
#ifdef _WIN32
    /* file:///C:/dir: the path is C:/dir (Windows takes / for \\), not /C:/dir */
    if (p[0] == '/' && ((p[1] >= 'A' && p[1] <= 'Z') || (p[1] >= 'a' && p[1] <= 'z')) && p[2] == ':')
        p++;
#endif
    size_t n = 0;
    while (*p) {
        char c = *p++;
        if (c == '%') {
            int hi = hex_value(p[0]), lo = hi >= 0 ? hex_value(p[1]) : -1;
            if (hi < 0 || lo < 0) return false;
            c = (char)(hi * 16 + lo);
            p += 2;
        }
        if (n + 2 >= size) return false;
        path[n++] = c;
    }
    if (n == 0 || path[n - 1] != '/') path[n++] = '/';
    path[n] = '\0';
    return true;
}
