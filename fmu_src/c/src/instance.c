/* What the FMI layers of every version share (src/fmi2Functions.c, src/fmi3Functions.c): the instance's
 * logging, its state machine's checks, get/set checks against the variable table, and its saved state.
 * It knows nothing of the model (model.c) and nothing of an FMI version's types. C99, no global state.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "instance.h"

#define MESSAGE_SIZE 1024

/* ---- logging ------------------------------------------------------------------------------------ */
static void logMessage(ModelInstance *comp, Status status, const char *category, const char *format, va_list args) {
    char text[MESSAGE_SIZE];
    if (!comp || !comp->sink) return;
    vsnprintf(text, sizeof text, format, args);
    comp->sink(comp, status, category, text); /* the FMI version's layer hands it to the host's logger */
}

void logEvent(ModelInstance *comp, const char *format, ...) {
    va_list args;
    if (!comp->logEvents) return;
    va_start(args, format);
    logMessage(comp, OK, "logEvents", format, args);
    va_end(args);
}

void logWarning(ModelInstance *comp, const char *format, ...) {
    va_list args;
    va_start(args, format);
    logMessage(comp, Warning, "logStatusWarning", format, args);
    va_end(args);
}

void logError(ModelInstance *comp, const char *format, ...) {
    va_list args;
    va_start(args, format);
    logMessage(comp, Error, "logStatusError", format, args);
    va_end(args);
    if (comp && !comp->reason[0]) { /* kept for the refusals that follow: each says why */
        va_start(args, format);
        vsnprintf(comp->reason, sizeof comp->reason, format, args);
        va_end(args);
    }
}

/* An error of the call's own (not of the host's order of calls): the instance cannot go on. */
Status fail(ModelInstance *comp) {
    comp->state = ErrorState;
    return Error;
}

const char *formatDouble(char buffer[32], double value) {
    int digits = 1;
    if (isnan(value)) return strcpy(buffer, "nan");
    if (isinf(value)) return strcpy(buffer, value > 0 ? "inf" : "-inf");
    for (; digits < 17; digits++) { /* the shortest digits that read back to the same double */
        snprintf(buffer, 32, "%.*e", digits - 1, value);
        if (strtod(buffer, NULL) == value) break;
    }
    snprintf(buffer, 32, "%.*e", digits - 1, value);
    int exponent = atoi(strchr(buffer, 'e') + 1);
    if (exponent >= -4 && exponent < 16) { /* positional, as Python's repr: 30.0, 0.0001, 1.5707963267948966 */
        int decimals = digits - 1 - exponent;
        snprintf(buffer, 32, "%.*f", decimals > 0 ? decimals : 0, value);
        if (!strchr(buffer, '.')) strcat(buffer, ".0");
    }
    return buffer;
}


static const char *stateName(ModelState state) {
    switch (state) {
        case Instantiated: return "instantiated";
        case InitializationMode: return "initialization mode";
        case StepComplete: return "step complete";
        case EventMode: return "event mode";
        case ContinuousTimeMode: return "continuous-time mode";
        case Terminated: return "terminated";
        case ErrorState: return "error";
        default: return "fatal";
    }
}

/* The call is allowed in the instance's state: else an error naming the call and the state. */
bool allowed(ModelInstance *comp, const char *function, int mask) {
    char reason[sizeof comp->reason];
    if (!comp) return false;
    if (comp->state & mask) return true;
    if (comp->state == ErrorState) { /* say why: the error that stopped the instance */
        strcpy(reason, comp->reason);
        logError(comp, "%s: not allowed in state error (only Reset, SetFMUstate, FreeInstance and the getters) "
                 "after: %s", function, reason);
    } else {
        logError(comp, "%s: not allowed in state %s", function, stateName(comp->state));
    }
    return false;
}

/* A model function's status becomes the instance's: after Error only reset, restore or free. */
Status settle(ModelInstance *comp, Status status) {
    if (status == Error) comp->state = ErrorState;
    if (status <= Warning && !(comp->state & (ErrorState | FatalState))) comp->reason[0] = '\0';
    if (status == Fatal) comp->state = FatalState;
    return status;
}

/* ---- instance life cycle ------------------------------------------------------------------------ */
void resetToStart(ModelInstance *comp) {
    for (int vr = 0; vr < N_VARIABLES; vr++) {
        comp->data.real[vr] = VARIABLES[vr].type == TypeReal ? VARIABLES[vr].start : 0.0;
        comp->data.boolean[vr] = VARIABLES[vr].type == TypeBoolean && VARIABLES[vr].start != 0.0;
    }
    for (int vr = 0; vr < N_VARIABLES; vr++) /* outputs are computed, never read as their table start */
        if (VARIABLES[vr].causality == CausalityOutput) comp->data.real[vr] = NAN;
    comp->time = 0.0;
    comp->startTime = 0.0;
    comp->outputsValid = false;
    comp->reason[0] = '\0';
    setStartValues(comp);
    comp->state = Instantiated;
}


static const char *typeName(const ModelInstance *comp, VariableType type) {
    if (type == TypeReal) return comp->fmiVersion == 3 ? "Float64" : "Real";
    return type == TypeInteger ? "Integer" : "Boolean";
}

bool known(ModelInstance *comp, const char *function, unsigned int vr, VariableType type) {
    if (vr >= N_VARIABLES) {
        logError(comp, "%s: `valueReference` = %u: no such variable (this FMU has 0 to %d)", function, vr,
                 N_VARIABLES - 1);
        return false;
    }
    if (VARIABLES[vr].type != type) {
        logError(comp, "%s: `valueReference` = %u is `%s`, a%s %s, not a%s %s", function, vr, VARIABLES[vr].name,
                 VARIABLES[vr].type == TypeInteger ? "n" : "", typeName(comp, VARIABLES[vr].type),
                 type == TypeInteger ? "n" : "", typeName(comp, type));
        return false;
    }
    return true;
}

/* The outputs follow the parameters, the inputs and the state: computed once per change. */
Status ensureValues(ModelInstance *comp) {
    if (comp->outputsValid) return OK;
    if (comp->state & (Instantiated | InitializationMode)) {
        /* before exitInitializationMode the outputs are the start's, from the parameters set so far */
        ModelData saved = comp->data;
        Status status = initialize(comp);
        if (status > Warning) {
            comp->data = saved;
            return status;
        }
    }
    Status status = calculateValues(comp);
    comp->outputsValid = status <= Warning;
    return status;
}


/* The variable may be set now: outputs never, fixed parameters only before exitInitializationMode. */
bool settable(ModelInstance *comp, const char *function, unsigned int vr, bool changes) {
    const VariableInfo *v = &VARIABLES[vr];
    if (v->causality == CausalityOutput || v->causality == CausalityLocal) {
        logError(comp, "%s: `%s` is an output and cannot be set", function, v->name);
        return false;
    }
    if (v->fixed && changes && !(comp->state & (Instantiated | InitializationMode))) {
        logError(comp, "%s: `%s` is a fixed parameter: set it before fmi2ExitInitializationMode (or after fmi2Reset)",
                 function, v->name);
        return false;
    }
    return true;
}


/* ---- the FMU state -------------------------------------------------------------------------------- */
/* A saved state: the instance's state part, behind a header that says whose it is. */

static const char MAGIC[8] = {'F', 'M', 'I', 'S', 'T', 'A', 'T', 'E'};

void saveState(const ModelInstance *comp, SavedState *saved) {
    memset(saved, 0, sizeof *saved);
    memcpy(saved->magic, MAGIC, sizeof MAGIC);
    saved->size = (uint32_t)sizeof *saved;
    strncpy(saved->token, INSTANTIATION_TOKEN, sizeof saved->token - 1);
    saved->state = comp->state;
    memcpy(saved->reason, comp->reason, sizeof saved->reason);
    saved->time = comp->time;
    saved->startTime = comp->startTime;
    saved->outputsValid = comp->outputsValid;
    saved->data = comp->data;
}

bool validState(ModelInstance *comp, const char *function, const SavedState *saved) {
    if (!saved || memcmp(saved->magic, MAGIC, sizeof MAGIC) != 0 || saved->size != sizeof *saved ||
        strncmp(saved->token, INSTANTIATION_TOKEN, sizeof saved->token) != 0) {
        logError(comp, "%s: not a state of this FMU (" STRINGIFY(MODEL_IDENTIFIER) " %s)", function, INSTANTIATION_TOKEN);
        return false;
    }
    return true;
}


void restoreState(ModelInstance *comp, const SavedState *saved) {
    comp->state = saved->state;
    memcpy(comp->reason, saved->reason, sizeof comp->reason);
    comp->time = saved->time;
    comp->startTime = saved->startTime;
    comp->outputsValid = saved->outputsValid;
    comp->data = saved->data;
}

/* ---- the calls both FMI versions make, with the version's function name for messages -------------- */
static const char *const CATEGORIES[] = {"logEvents", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                         "logStatusFatal", "logAll"};

Status setLogging(ModelInstance *comp, const char *fn, bool loggingOn, size_t n, const char *const categories[]) {
    if (!allowed(comp, fn, ALL_STATES & ~FatalState)) return Error;
    if (n == 0) {
        comp->logEvents = loggingOn;
        return OK;
    }
    for (size_t i = 0; i < n; i++) {
        bool found = false;
        for (size_t k = 0; k < sizeof CATEGORIES / sizeof CATEGORIES[0]; k++)
            found = found || (categories[i] && strcmp(categories[i], CATEGORIES[k]) == 0);
        if (!found) {
            logError(comp, "%s: category \"%s\" unknown; allowed logEvents, logStatusWarning, logStatusDiscard, "
                     "logStatusError, logStatusFatal, logAll", fn, categories[i] ? categories[i] : "(null)");
            return fail(comp);
        }
        /* errors and warnings are reported whatever the setting; events follow logEvents and logAll */
        if (strcmp(categories[i], "logEvents") == 0 || strcmp(categories[i], "logAll") == 0) comp->logEvents = loggingOn;
    }
    return OK;
}

Status setExperiment(ModelInstance *comp, const char *fn, double startTime, bool stopTimeDefined, double stopTime) {
    char text[32];
    if (!allowed(comp, fn, Instantiated)) return Error;
    if (!isfinite(startTime)) {
        logError(comp, "%s: `startTime` = %s: must be finite (s)", fn, formatDouble(text, startTime));
        return fail(comp);
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        logError(comp, "%s: `stopTime` = %s: must be >= startTime (s)", fn, formatDouble(text, stopTime));
        return fail(comp);
    }
    comp->startTime = startTime;
    comp->time = startTime;
    comp->outputsValid = false;
    return OK;
}

Status exitInitialization(ModelInstance *comp, const char *fn) {
    if (!allowed(comp, fn, InitializationMode)) return Error;
    Status status = initialize(comp);
    if (status <= Warning) comp->state = comp->type == CoSimulation ? StepComplete : EventMode;
    comp->outputsValid = false;
    return settle(comp, status);
}

Status toState(ModelInstance *comp, const char *fn, int from, ModelState to) {
    if (!allowed(comp, fn, from)) return Error;
    comp->state = to;
    return OK;
}

Status resetInstance(ModelInstance *comp, const char *fn) {
    if (!allowed(comp, fn, ALL_STATES & ~FatalState)) return Error;
    resetToStart(comp);
    return OK;
}

Status getReals(ModelInstance *comp, const char *fn, const unsigned int vr[], size_t n, double value[], long timeVr) {
    char value_text[32], time_text[32];
    if (!allowed(comp, fn, MASK_GET)) return Error;
    if (n > 0 && (!vr || !value)) {
        logError(comp, "%s: the value references or the values are NULL with %zu of them", fn, n);
        return fail(comp);
    }
    for (size_t i = 0; i < n; i++) {
        if (timeVr >= 0 && vr[i] == (unsigned long)timeVr) { /* FMI 3.0's independent variable */
            value[i] = comp->time;
            continue;
        }
        if (!known(comp, fn, vr[i], TypeReal)) return fail(comp);
        bool output = VARIABLES[vr[i]].causality == CausalityOutput;
        if (output && comp->state == ErrorState) { /* nothing is valid after an error: NaN, not stale values */
            value[i] = NAN;
            continue;
        }
        if (output) {
            Status status = ensureValues(comp);
            if (status > Warning) {
                for (size_t k = i; k < n; k++) value[k] = NAN;
                return settle(comp, status);
            }
        }
        value[i] = comp->data.real[vr[i]];
        if (output && !isfinite(value[i])) {
            logError(comp, "%s: output `%s` = %s at t = %s s is not finite (an input or parameter is out of the "
                     "model's range)", fn, VARIABLES[vr[i]].name, formatDouble(value_text, value[i]),
                     formatDouble(time_text, comp->time));
            for (size_t k = i; k < n; k++) value[k] = NAN;
            return settle(comp, Error);
        }
    }
    return OK;
}

Status setReals(ModelInstance *comp, const char *fn, const unsigned int vr[], size_t n, const double value[],
                long timeVr) {
    if (!allowed(comp, fn, MASK_SET)) return Error;
    if (n > 0 && (!vr || !value)) {
        logError(comp, "%s: the value references or the values are NULL with %zu of them", fn, n);
        return fail(comp);
    }
    for (size_t i = 0; i < n; i++) {
        if (timeVr >= 0 && vr[i] == (unsigned long)timeVr) {
            logError(comp, "%s: `time` is the independent variable and cannot be set", fn);
            return fail(comp);
        }
        if (!known(comp, fn, vr[i], TypeReal)) return fail(comp);
        double old = comp->data.real[vr[i]];
        bool same = old == value[i] || (isnan(old) && isnan(value[i]));
        if (!settable(comp, fn, vr[i], !same)) return fail(comp);
        comp->data.real[vr[i]] = value[i];
        comp->outputsValid = false;
    }
    return OK;
}

Status getBooleanValue(ModelInstance *comp, const char *fn, unsigned int vr, bool *value) {
    if (!known(comp, fn, vr, TypeBoolean)) return fail(comp);
    /* after an error no output holds: a Boolean output reads false */
    bool stale = VARIABLES[vr].causality == CausalityOutput && comp->state == ErrorState;
    *value = comp->data.boolean[vr] && !stale;
    return OK;
}

Status setBooleanValue(ModelInstance *comp, const char *fn, unsigned int vr, bool value) {
    if (!known(comp, fn, vr, TypeBoolean)) return fail(comp);
    if (!settable(comp, fn, vr, value != comp->data.boolean[vr])) return fail(comp);
    comp->data.boolean[vr] = value;
    comp->outputsValid = false;
    return OK;
}

Status noVariablesOfType(ModelInstance *comp, const char *fn, const char *type, int mask, const unsigned int vr[],
                         size_t n) {
    if (!allowed(comp, fn, mask)) return Error;
    if (n == 0) return OK;
    logError(comp, "%s: `valueReference` = %u: this FMU has no %s variables", fn, vr ? vr[0] : 0u, type);
    return fail(comp);
}

Status notOffered(ModelInstance *comp, const char *what) {
    if (!comp) return Error;
    logError(comp, "%s", what);
    return Error;
}

Status getState(ModelInstance *comp, const char *fn, void **state) {
    if (!allowed(comp, fn, MASK_FMU_STATE)) return Error;
    if (!state) {
        logError(comp, "%s: the state pointer is NULL", fn);
        return Error;
    }
    SavedState *saved = *state ? (SavedState *)*state : malloc(sizeof(SavedState));
    if (!saved) {
        logError(comp, "%s: out of memory", fn);
        return Error;
    }
    saveState(comp, saved);
    *state = saved;
    return OK;
}

Status setState(ModelInstance *comp, const char *fn, const void *state) {
    if (!allowed(comp, fn, MASK_FMU_STATE)) return Error;
    if (!validState(comp, fn, (const SavedState *)state)) return Error;
    restoreState(comp, (const SavedState *)state);
    return OK;
}

Status freeState(ModelInstance *comp, const char *fn, void **state) {
    if (!allowed(comp, fn, MASK_FMU_STATE)) return Error;
    if (state) {
        free(*state);
        *state = NULL;
    }
    return OK;
}

Status stateSize(ModelInstance *comp, const char *fn, const void *state, size_t *size) {
    if (!allowed(comp, fn, MASK_FMU_STATE)) return Error;
    if (!validState(comp, fn, (const SavedState *)state) || !size) return Error;
    *size = sizeof(SavedState);
    return OK;
}

Status serializeState(ModelInstance *comp, const char *fn, const void *state, unsigned char buffer[], size_t size) {
    if (!allowed(comp, fn, MASK_FMU_STATE)) return Error;
    if (!validState(comp, fn, (const SavedState *)state)) return Error;
    if (!buffer || size < sizeof(SavedState)) {
        logError(comp, "%s: `size` = %zu: needs %zu bytes", fn, size, sizeof(SavedState));
        return Error;
    }
    memcpy(buffer, state, sizeof(SavedState));
    return OK;
}

Status deserializeState(ModelInstance *comp, const char *fn, const unsigned char buffer[], size_t size, void **state) {
    SavedState incoming;
    if (!allowed(comp, fn, MASK_FMU_STATE)) return Error;
    if (!buffer || !state || size != sizeof(SavedState)) {
        logError(comp, "%s: `size` = %zu: a state of this FMU has %zu bytes", fn, size, sizeof(SavedState));
        return Error;
    }
    memcpy(&incoming, buffer, sizeof incoming);
    if (!validState(comp, fn, &incoming)) return Error;
    SavedState *saved = *state ? (SavedState *)*state : malloc(sizeof(SavedState));
    if (!saved) {
        logError(comp, "%s: out of memory", fn);
        return Error;
    }
    *saved = incoming;
    *state = saved;
    return OK;
}

Status stepInstance(ModelInstance *comp, const char *fn, double t, double h) {
    char t_text[32], h_text[32];
    if (!allowed(comp, fn, StepComplete)) return Error; /* co-simulation only */
    if (!isfinite(t) || !isfinite(h) || h < 0.0) {
        logError(comp, "%s(currentCommunicationPoint = %s, communicationStepSize = %s): both must be finite and the "
                 "step >= 0 (s)", fn, formatDouble(t_text, t), formatDouble(h_text, h));
        return settle(comp, Error);
    }
    Status status = doStep(comp, t, h);
    if (status <= Warning) {
        comp->time = t + h;
        comp->outputsValid = false;
    }
    return settle(comp, status);
}

/* ---- model exchange ------------------------------------------------------------------------------ */
Status setTimeInstance(ModelInstance *comp, const char *fn, double time) {
    char text[32];
    if (!allowed(comp, fn, EventMode | ContinuousTimeMode)) return Error;
    if (!isfinite(time)) {
        logError(comp, "%s: `time` = %s: must be finite (s)", fn, formatDouble(text, time));
        return fail(comp);
    }
    comp->time = time;
    comp->outputsValid = false;
    return OK;
}

static bool stateCount(ModelInstance *comp, const char *fn, const void *array, size_t n) {
    if (n == N_CONTINUOUS_STATES && array) return true;
    logError(comp, "%s: %zu continuous states given: this FMU has %d", fn, n, N_CONTINUOUS_STATES);
    return false;
}

Status setStates(ModelInstance *comp, const char *fn, const double x[], size_t n) {
    if (!allowed(comp, fn, ContinuousTimeMode)) return Error;
    if (!stateCount(comp, fn, x, n)) return fail(comp);
    setContinuousStates(comp, x);
    comp->outputsValid = false;
    return OK;
}

/* in initialization mode the states and derivatives are the start's, from the parameters set so far */
static Status initialValues(ModelInstance *comp) {
    return comp->state == InitializationMode ? ensureValues(comp) : OK;
}

Status getStateDerivatives(ModelInstance *comp, const char *fn, double dx[], size_t n) {
    if (!allowed(comp, fn, InitializationMode | EventMode | ContinuousTimeMode | Terminated)) return Error;
    if (!stateCount(comp, fn, dx, n)) return fail(comp);
    Status status = initialValues(comp);
    if (status > Warning) return settle(comp, status);
    return settle(comp, getDerivatives(comp, dx));
}

Status getStates(ModelInstance *comp, const char *fn, double x[], size_t n) {
    if (!allowed(comp, fn, MASK_GET)) return Error;
    if (!stateCount(comp, fn, x, n)) return fail(comp);
    Status status = initialValues(comp);
    if (status > Warning) return settle(comp, status);
    getContinuousStates(comp, x);
    return OK;
}

Status getNominals(ModelInstance *comp, const char *fn, double x[], size_t n) {
    if (!allowed(comp, fn, ALL_STATES & ~FatalState)) return Error;
    if (!stateCount(comp, fn, x, n)) return fail(comp);
    getNominalsOfContinuousStates(comp, x);
    return OK;
}

Status noEventIndicators(ModelInstance *comp, const char *fn, size_t n) {
    if (!allowed(comp, fn, MASK_GET)) return Error;
    if (n == 0) return OK;
    logError(comp, "%s: %zu event indicators asked for: this FMU has none", fn, n);
    return fail(comp);
}

/* ---- life cycle ----------------------------------------------------------------------------------- */
void refuseInstantiation(const char *instanceName, MessageSink sink, void *hostLogger, void *environment,
                         const char *format, ...) {
    ModelInstance probe; /* only to log through the host's logger: there is no instance */
    char text[MESSAGE_SIZE];
    va_list args;
    memset(&probe, 0, sizeof probe);
    probe.instanceName = (char *)(instanceName ? instanceName : "");
    probe.sink = sink;
    probe.hostLogger = hostLogger;
    probe.environment = environment;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    logError(&probe, "%s", text);
}

ModelInstance *newInstance(const char *fn, const char *instanceName, const char *token, MessageSink sink,
                           void *hostLogger, void *environment, bool loggingOn, InterfaceType type, int fmiVersion) {
    if (!instanceName || !instanceName[0]) {
        refuseInstantiation(instanceName, sink, hostLogger, environment,
                            "%s: `instanceName` is empty: give the instance a name", fn);
        return NULL;
    }
    if (!token || strcmp(token, INSTANTIATION_TOKEN) != 0) {
        refuseInstantiation(instanceName, sink, hostLogger, environment,
                            "%s: the instantiation token \"%s\" is not this binary's \"%s\" (the modelDescription.xml "
                            "and the binary come from different builds)", fn, token ? token : "(null)",
                            INSTANTIATION_TOKEN);
        return NULL;
    }
    ModelInstance *comp = calloc(1, sizeof(ModelInstance));
    char *name = malloc(strlen(instanceName) + 1);
    if (!comp || !name) {
        free(comp);
        free(name);
        refuseInstantiation(instanceName, sink, hostLogger, environment, "%s: out of memory", fn);
        return NULL;
    }
    comp->instanceName = strcpy(name, instanceName);
    comp->sink = sink;
    comp->hostLogger = hostLogger;
    comp->environment = environment;
    comp->logEvents = loggingOn;
    comp->type = type;
    comp->fmiVersion = fmiVersion;
    resetToStart(comp);
    return comp;
}

void freeInstance(ModelInstance *comp) {
    if (!comp) return;
    free(comp->instanceName);
    free(comp);
}
