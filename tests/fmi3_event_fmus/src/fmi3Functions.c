/* The FMI 3.0 Co-Simulation layer of the event test FMUs: event mode, early return, FMU state.
 *
 * fmi3DoStep(t, h) walks the model's events inside (t, t + h] (model.h: nextEvent). At an event inside
 * the step the instance stops there when the host allowed early return (earlyReturn = true,
 * lastSuccessfulTime = the event time), else it goes on to t + h. With event mode (eventModeUsed) the
 * discrete change of an event where the step ends (early or not) is left to fmi3UpdateDiscreteStates,
 * and fmi3DoStep says eventHandlingNeeded = true. The FMU makes the change itself, at the event time,
 * without event mode, for an event inside a step that may not stop, and for an event the host was told
 * of but stepped on from without event mode: an importer that uses neither option gets the same
 * results on its grid (as the Reference-FMUs' cosimulation.c does). Model Exchange, scheduled
 * execution, clocks and the other types are refused by name. C99, no global state. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model.h"

#define COMP ((ModelInstance *)instance)
#define UNUSED(x) (void)(x)
#define ALL_STATES (Instantiated | InitializationMode | EventMode | StepMode | Terminated | ErrorState)
#define RUNNING (EventMode | StepMode)
static const char MAGIC[8] = "EVTFMU3";

/* ---- logging ------------------------------------------------------------------------------------ */
static void emit(ModelInstance *comp, fmi3Status status, const char *category, const char *format, va_list args) {
    char text[512];
    vsnprintf(text, sizeof text, format, args);
    fmi3LogMessageCallback logger = (fmi3LogMessageCallback)comp->hostLogger;
    if (logger) logger(comp->environment, status, category, text);
}

#define LOG_FUNCTION(name, enabled, status, category)                                                 \
    void name(ModelInstance *comp, const char *format, ...) {                                             \
        va_list args;                                                                                     \
        if (!(enabled)) return;                                                                           \
        va_start(args, format);                                                                           \
        emit(comp, status, category, format, args);                                                       \
        va_end(args);                                                                                     \
    }
LOG_FUNCTION(logEvent, comp->logEvents, fmi3OK, "logEvents")
LOG_FUNCTION(logError, true, fmi3Error, "logStatusError") /* errors even with logging off */

static const char *stateName(ModelState state) {
    switch (state) {
    case Instantiated: return "Instantiated";
    case InitializationMode: return "Initialization Mode";
    case EventMode: return "Event Mode";
    case StepMode: return "Step Mode";
    case Terminated: return "Terminated";
    default: return "the error state";
    }
}

/* The call is allowed in the instance's state: else an error naming the call and the state. */
static bool allowed(ModelInstance *comp, const char *fn, int mask) {
    if (!comp) return false;
    if (comp->s.state & mask) return true;
    logError(comp, "%s: not allowed in %s", fn, stateName(comp->s.state));
    return false;
}

static fmi3Status fail(ModelInstance *comp) {
    comp->s.state = ErrorState;
    return fmi3Error;
}

/* ---- instantiation ------------------------------------------------------------------------------ */
static void resetToStart(ModelInstance *comp) {
    memset(&comp->s, 0, sizeof comp->s);
    for (size_t i = 0; i < N_VARIABLES; i++) comp->s.value[i] = VARIABLES[i].start;
    comp->s.state = Instantiated;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    UNUSED(resourcePath), UNUSED(visible), UNUSED(requiredIntermediateVariables);
    UNUSED(nRequiredIntermediateVariables), UNUSED(intermediateUpdate); /* providesIntermediateUpdate = false */
    const char *why = NULL;
    if (!instanceName || !*instanceName) why = "`instanceName` is empty";
    else if (!instantiationToken || strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0)
        why = "`instantiationToken` is not this build's (" INSTANTIATION_TOKEN ")";
    ModelInstance *comp = why ? NULL : calloc(1, sizeof *comp);
    if (comp) comp->instanceName = malloc(strlen(instanceName) + 1);
    if (!why && (!comp || !comp->instanceName)) why = "out of memory";
    if (why) {
        if (comp) free(comp);
        if (logMessage) {
            char text[256];
            snprintf(text, sizeof text, "fmi3InstantiateCoSimulation: %s", why);
            logMessage(instanceEnvironment, fmi3Error, "logStatusError", text);
        }
        return NULL;
    }
    strcpy(comp->instanceName, instanceName);
    comp->hostLogger = (void *)logMessage;
    comp->environment = instanceEnvironment;
    comp->logEvents = loggingOn != fmi3False;
    comp->eventModeUsed = eventModeUsed != fmi3False;
    comp->earlyReturnAllowed = earlyReturnAllowed != fmi3False;
    resetToStart(comp);
    return comp;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    UNUSED(instanceName), UNUSED(instantiationToken), UNUSED(resourcePath), UNUSED(visible), UNUSED(loggingOn);
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateModelExchange: not offered (a Co-Simulation test FMU)");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    UNUSED(instanceName), UNUSED(instantiationToken), UNUSED(resourcePath), UNUSED(visible), UNUSED(loggingOn);
    UNUSED(clockUpdate), UNUSED(lockPreemption), UNUSED(unlockPreemption);
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: not offered (a Co-Simulation test FMU)");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (!instance) return;
    free(COMP->instanceName);
    free(COMP);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    if (!allowed(COMP, "fmi3SetDebugLogging", ALL_STATES)) return fmi3Error;
    bool events = nCategories == 0;
    for (size_t i = 0; i < nCategories; i++)
        events |= strcmp(categories[i], "logEvents") == 0 || strcmp(categories[i], "logAll") == 0;
    if (events) COMP->logEvents = loggingOn != fmi3False;
    return fmi3OK;
}

/* ---- the state machine ---------------------------------------------------------------------------- */
fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    UNUSED(toleranceDefined), UNUSED(tolerance), UNUSED(stopTimeDefined), UNUSED(stopTime); /* closed-form flows */
    if (!allowed(COMP, "fmi3EnterInitializationMode", Instantiated)) return fmi3Error;
    if (!isfinite(startTime)) {
        logError(COMP, "fmi3EnterInitializationMode: `startTime` = %g: must be finite", startTime);
        return fmi3Error;
    }
    COMP->s.time = startTime;
    COMP->s.state = InitializationMode;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    if (!allowed(COMP, "fmi3ExitInitializationMode", InitializationMode)) return fmi3Error;
    for (size_t i = 1; i < N_VARIABLES; i++) {
        const VariableInfo *v = &VARIABLES[i];
        double value = COMP->s.value[i];
        if (v->causality == CausalityOutput) continue;
        if (!isfinite(value) || value < v->min || value > v->max) {
            logError(COMP, "fmi3ExitInitializationMode: `%s` = %g: allowed is [%g, %g]", v->name, value, v->min,
                     v->max);
            return fail(COMP);
        }
    }
    initialize(COMP);
    calculateValues(COMP);
    /* with event mode the instance is in Event Mode after initialization (FMI 3.0 Co-Simulation) */
    COMP->s.state = COMP->eventModeUsed ? EventMode : StepMode;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    if (!allowed(COMP, "fmi3EnterEventMode", StepMode)) return fmi3Error;
    if (!COMP->eventModeUsed) {
        logError(COMP, "fmi3EnterEventMode: event mode was not requested (`eventModeUsed` = false at "
                       "fmi3InstantiateCoSimulation)");
        return fmi3Error;
    }
    COMP->s.state = EventMode;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    if (!allowed(COMP, "fmi3EnterStepMode", EventMode)) return fmi3Error;
    COMP->s.state = StepMode;
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    if (!allowed(COMP, "fmi3UpdateDiscreteStates", EventMode)) return fmi3Error;
    bool due = COMP->s.eventPending || nextEvent(COMP) <= COMP->s.time;
    if (due) {
        eventUpdate(COMP);
        logEvent(COMP, "event handled at t = %.17g (event mode)", COMP->s.time);
    }
    COMP->s.eventPending = false;
    calculateValues(COMP);
    double next = nextTimeEvent(COMP);
    /* one update settles every event of these models: no iteration needed */
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = due ? fmi3True : fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = isfinite(next) ? fmi3True : fmi3False;
    if (nextEventTime) *nextEventTime = isfinite(next) ? next : 0.0;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    if (!allowed(COMP, "fmi3Terminate", RUNNING | InitializationMode)) return fmi3Error;
    COMP->s.state = Terminated;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    if (!allowed(COMP, "fmi3Reset", ALL_STATES)) return fmi3Error;
    resetToStart(COMP);
    return fmi3OK;
}

/* ---- the communication step ---------------------------------------------------------------------- */
/* The event at s.time, made by the FMU itself (no event mode, or the host cannot stop the step here);
 * false (and the error state) if the model leaves an event due at the same instant (it would never end). */
static bool handleInternally(ModelInstance *comp) {
    eventUpdate(comp);
    comp->s.eventPending = false;
    logEvent(comp, "event handled at t = %.17g (inside fmi3DoStep)", comp->s.time);
    if (nextEvent(comp) > comp->s.time) return true;
    logError(comp, "fmi3DoStep: the event at t = %.17g is still due after its update", comp->s.time);
    fail(comp);
    return false;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    UNUSED(noSetFMUStatePriorToCurrentPoint);
    if (!allowed(COMP, "fmi3DoStep", StepMode)) return fmi3Error;
    ModelInstance *comp = COMP;
    double t = currentCommunicationPoint, h = communicationStepSize;
    if (!(h > 0.0) || !isfinite(h)) {
        logError(comp, "fmi3DoStep: `communicationStepSize` = %g: must be positive and finite", h);
        return fmi3Error;
    }
    if (!(fabs(t - comp->s.time) <= 1e-12 * fmax(1.0, fabs(t)))) {
        logError(comp, "fmi3DoStep: `currentCommunicationPoint` = %.17g: the instance is at t = %.17g", t,
                 comp->s.time);
        return fmi3Error;
    }
    const double end = t + h;
    bool handlingNeeded = false, stopped = false;
    /* an event the host was told of but did not handle in event mode */
    if (comp->s.eventPending && !handleInternally(comp)) return fmi3Error;
    while (comp->s.time < end) {
        double event = nextEvent(comp);
        if (!(event <= end)) {
            advance(comp, end, false);
            break;
        }
        advance(comp, event, true);
        if (comp->eventModeUsed && (comp->earlyReturnAllowed || event == end)) {
            comp->s.eventPending = true; /* for fmi3UpdateDiscreteStates */
            handlingNeeded = true;
        } else if (!handleInternally(comp)) {
            return fmi3Error;
        }
        if (event < end && comp->earlyReturnAllowed) {
            stopped = true;
            logEvent(comp, "early return at t = %.17g (step to %.17g)", event, end);
            break;
        }
        if (handlingNeeded) break; /* the event is at the step's end */
    }
    calculateValues(comp);
    if (eventHandlingNeeded) *eventHandlingNeeded = handlingNeeded ? fmi3True : fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = stopped ? fmi3True : fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = comp->s.time;
    return fmi3OK;
}

/* ---- get and set: Float64 and Int32 ------------------------------------------------------------- */
static bool valueReference(ModelInstance *comp, const char *fn, fmi3ValueReference vr, VariableType type) {
    if (vr < N_VARIABLES && VARIABLES[vr].type == type) return true;
    logError(comp, "%s: value reference %u is not a variable of this type (%s)", fn, (unsigned)vr,
             vr < N_VARIABLES ? VARIABLES[vr].name : "unknown");
    return false;
}

static fmi3Status getValues(ModelInstance *comp, const char *fn, VariableType type,
                            const fmi3ValueReference vrs[], size_t n, double out[]) {
    if (!allowed(comp, fn, InitializationMode | RUNNING | Terminated | ErrorState)) return fmi3Error;
    calculateValues(comp);
    for (size_t i = 0; i < n; i++) {
        if (!valueReference(comp, fn, vrs[i], type)) return fmi3Error;
        out[i] = vrs[i] == 0 ? comp->s.time : comp->s.value[vrs[i]];
    }
    return fmi3OK;
}

static fmi3Status setValues(ModelInstance *comp, const char *fn, VariableType type,
                            const fmi3ValueReference vrs[], size_t n, const double in[]) {
    if (!allowed(comp, fn, Instantiated | InitializationMode | RUNNING)) return fmi3Error;
    for (size_t i = 0; i < n; i++) {
        if (!valueReference(comp, fn, vrs[i], type)) return fmi3Error;
        const VariableInfo *v = &VARIABLES[vrs[i]];
        bool settable = v->causality == CausalityInput ||
                        (v->causality == CausalityParameter && (comp->s.state & (Instantiated | InitializationMode)));
        if (!settable) {
            logError(comp, "%s: `%s` cannot be set in %s (%s)", fn, v->name, stateName(comp->s.state),
                     v->causality == CausalityParameter ? "a fixed parameter" : "not a parameter or input");
            return fmi3Error;
        }
        if (comp->s.state & RUNNING && (!isfinite(in[i]) || in[i] < v->min || in[i] > v->max)) {
            logError(comp, "%s: `%s` = %g: allowed is [%g, %g]", fn, v->name, in[i], v->min, v->max);
            return fmi3Error;
        }
        comp->s.value[vrs[i]] = in[i];
    }
    return fmi3OK;
}

static bool scalars(ModelInstance *comp, const char *fn, size_t nValueReferences, size_t nValues) {
    if (nValues == nValueReferences) return true;
    logError(comp, "%s: `nValues` = %zu for %zu value references: every variable is a scalar", fn, nValues,
             nValueReferences);
    return false;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    if (!COMP || !scalars(COMP, "fmi3GetFloat64", nValueReferences, nValues)) return fmi3Error;
    return getValues(COMP, "fmi3GetFloat64", TypeFloat64, valueReferences, nValueReferences, values);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    if (!COMP || !scalars(COMP, "fmi3SetFloat64", nValueReferences, nValues)) return fmi3Error;
    return setValues(COMP, "fmi3SetFloat64", TypeFloat64, valueReferences, nValueReferences, values);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int32 values[], size_t nValues) {
    if (!COMP || !scalars(COMP, "fmi3GetInt32", nValueReferences, nValues)) return fmi3Error;
    for (size_t i = 0; i < nValueReferences; i++) {
        double value;
        fmi3Status status = getValues(COMP, "fmi3GetInt32", TypeInt32, &valueReferences[i], 1, &value);
        if (status != fmi3OK) return status;
        values[i] = (fmi3Int32)value;
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int32 values[], size_t nValues) {
    if (!COMP || !scalars(COMP, "fmi3SetInt32", nValueReferences, nValues)) return fmi3Error;
    for (size_t i = 0; i < nValueReferences; i++) {
        double value = values[i];
        fmi3Status status = setValues(COMP, "fmi3SetInt32", TypeInt32, &valueReferences[i], 1, &value);
        if (status != fmi3OK) return status;
    }
    return fmi3OK;
}

/* A type with no variables here: any value reference is an error naming the type. */
static fmi3Status noneOfType(fmi3Instance instance, const char *fn, size_t nValueReferences) {
    if (!COMP) return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    logError(COMP, "%s: this FMU has no variables of this type", fn);
    return fmi3Error;
}

#define NO_VARIABLES(T)                                                                                          \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                          fmi3##T values[], size_t nValues) {                                                    \
        UNUSED(valueReferences), UNUSED(values), UNUSED(nValues);                                                 \
        return noneOfType(instance, "fmi3Get" #T, nValueReferences);                                             \
    }                                                                                                            \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                          const fmi3##T values[], size_t nValues) {                                              \
        UNUSED(valueReferences), UNUSED(values), UNUSED(nValues);                                                 \
        return noneOfType(instance, "fmi3Set" #T, nValueReferences);                                             \
    }
NO_VARIABLES(Float32) NO_VARIABLES(Int8) NO_VARIABLES(UInt8) NO_VARIABLES(Int16) NO_VARIABLES(UInt16)
NO_VARIABLES(UInt32) NO_VARIABLES(Int64) NO_VARIABLES(UInt64) NO_VARIABLES(Boolean) NO_VARIABLES(String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    UNUSED(valueReferences), UNUSED(valueSizes), UNUSED(values), UNUSED(nValues);
    return noneOfType(instance, "fmi3GetBinary", nValueReferences);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    UNUSED(valueReferences), UNUSED(valueSizes), UNUSED(values), UNUSED(nValues);
    return noneOfType(instance, "fmi3SetBinary", nValueReferences);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[]) {
    UNUSED(valueReferences), UNUSED(values);
    return noneOfType(instance, "fmi3GetClock", nValueReferences);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[]) {
    UNUSED(valueReferences), UNUSED(values);
    return noneOfType(instance, "fmi3SetClock", nValueReferences);
}

/* ---- FMU state: the Snapshot behind a header that says whose it is ------------------------------ */
typedef struct {
    char magic[8];
    char token[48];
    size_t size; /* of the whole SavedState */
} Header;

typedef struct {
    Header header;
    Snapshot s;
} SavedState;

static bool ours(ModelInstance *comp, const char *fn, const Header *header) {
    if (header && memcmp(header->magic, MAGIC, sizeof MAGIC) == 0 &&
        strncmp(header->token, INSTANTIATION_TOKEN, sizeof header->token) == 0 && header->size == sizeof(SavedState))
        return true;
    logError(comp, "%s: not an FMU state of this model (" STRINGIFY(MODEL_IDENTIFIER) ")", fn);
    return false;
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    if (!allowed(COMP, "fmi3GetFMUState", ALL_STATES) || !FMUState) return fmi3Error;
    SavedState *saved = *FMUState ? (SavedState *)*FMUState : calloc(1, sizeof *saved);
    if (!saved) {
        logError(COMP, "fmi3GetFMUState: out of memory");
        return fmi3Error;
    }
    memcpy(saved->header.magic, MAGIC, sizeof MAGIC);
    strncpy(saved->header.token, INSTANTIATION_TOKEN, sizeof saved->header.token);
    saved->header.size = sizeof *saved;
    saved->s = COMP->s;
    *FMUState = saved;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    if (!allowed(COMP, "fmi3SetFMUState", ALL_STATES) || !ours(COMP, "fmi3SetFMUState", FMUState)) return fmi3Error;
    COMP->s = ((const SavedState *)FMUState)->s;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    if (!COMP || !FMUState) return fmi3Error;
    free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    if (!COMP || !size || !ours(COMP, "fmi3SerializedFMUStateSize", FMUState)) return fmi3Error;
    *size = sizeof(SavedState);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    if (!COMP || !ours(COMP, "fmi3SerializeFMUState", FMUState)) return fmi3Error;
    if (size < sizeof(SavedState)) {
        logError(COMP, "fmi3SerializeFMUState: `size` = %zu: needs %zu bytes", size, sizeof(SavedState));
        return fmi3Error;
    }
    memcpy(serializedState, FMUState, sizeof(SavedState));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    if (!COMP || !FMUState) return fmi3Error;
    Header header;
    if (size >= sizeof header) memcpy(&header, serializedState, sizeof header);
    if (!ours(COMP, "fmi3DeserializeFMUState", size >= sizeof header ? &header : NULL)) return fmi3Error;
    SavedState copy;
    if (size != sizeof copy) {
        logError(COMP, "fmi3DeserializeFMUState: `size` = %zu: a state of this model has %zu bytes", size, sizeof copy);
        return fmi3Error;
    }
    memcpy(&copy, serializedState, sizeof copy);
    SavedState *saved = *FMUState ? (SavedState *)*FMUState : malloc(sizeof *saved);
    if (!saved) {
        logError(COMP, "fmi3DeserializeFMUState: out of memory");
        return fmi3Error;
    }
    *saved = copy;
    *FMUState = saved;
    return fmi3OK;
}

/* ---- what this FMU does not offer: refused by name, nothing changed ------------------------------- */
static fmi3Status refuse(fmi3Instance instance, const char *what) {
    if (COMP) logError(COMP, "%s", what);
    return fmi3Error;
}

/* a refused call's arguments are not looked at */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#define REFUSED(name, why, ...) \
    fmi3Status name(fmi3Instance instance, __VA_ARGS__) { return refuse(instance, #name ": " why); }
#define NO_CLOCKS "this FMU has no clocks (its time events are announced through nextEventTime)"
#define NOT_ME "not offered (a Co-Simulation test FMU)"
#define VRS const fmi3ValueReference valueReferences[], size_t nValueReferences

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return refuse(instance, "fmi3EnterConfigurationMode: no structural parameters");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return refuse(instance, "fmi3ExitConfigurationMode: no structural parameters");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return refuse(instance, "fmi3EvaluateDiscreteStates: not provided (providesEvaluateDiscreteStates = false)");
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return refuse(instance, "fmi3EnterContinuousTimeMode: " NOT_ME);
}
REFUSED(fmi3GetNumberOfVariableDependencies, "see modelDescription.xml's ModelStructure",
        fmi3ValueReference valueReference, size_t *nDependencies)
REFUSED(fmi3GetVariableDependencies, "see modelDescription.xml's ModelStructure", fmi3ValueReference dependent,
        size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[],
        fmi3DependencyKind dependencyKinds[], size_t nDependencies)
REFUSED(fmi3GetDirectionalDerivative, "not provided", const fmi3ValueReference unknowns[], size_t nUnknowns,
        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
        fmi3Float64 sensitivity[], size_t nSensitivity)
REFUSED(fmi3GetAdjointDerivative, "not provided", const fmi3ValueReference unknowns[], size_t nUnknowns,
        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
        fmi3Float64 sensitivity[], size_t nSensitivity)
REFUSED(fmi3GetOutputDerivatives, "not provided (maxOutputDerivativeOrder = 0)", VRS, const fmi3Int32 orders[],
        fmi3Float64 values[], size_t nValues)
REFUSED(fmi3GetIntervalDecimal, NO_CLOCKS, VRS, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
REFUSED(fmi3GetIntervalFraction, NO_CLOCKS, VRS, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
        fmi3IntervalQualifier qualifiers[])
REFUSED(fmi3GetShiftDecimal, NO_CLOCKS, VRS, fmi3Float64 shifts[])
REFUSED(fmi3GetShiftFraction, NO_CLOCKS, VRS, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
REFUSED(fmi3SetIntervalDecimal, NO_CLOCKS, VRS, const fmi3Float64 intervals[])
REFUSED(fmi3SetIntervalFraction, NO_CLOCKS, VRS, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
REFUSED(fmi3SetShiftDecimal, NO_CLOCKS, VRS, const fmi3Float64 shifts[])
REFUSED(fmi3SetShiftFraction, NO_CLOCKS, VRS, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
REFUSED(fmi3ActivateModelPartition, "scheduled execution is not offered", fmi3ValueReference clockReference,
        fmi3Float64 activationTime)
REFUSED(fmi3CompletedIntegratorStep, NOT_ME, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
        fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
REFUSED(fmi3SetTime, NOT_ME, fmi3Float64 time)
REFUSED(fmi3SetContinuousStates, NOT_ME, const fmi3Float64 continuousStates[], size_t nContinuousStates)
REFUSED(fmi3GetContinuousStateDerivatives, NOT_ME, fmi3Float64 derivatives[], size_t nContinuousStates)
REFUSED(fmi3GetEventIndicators, NOT_ME, fmi3Float64 eventIndicators[], size_t nEventIndicators)
REFUSED(fmi3GetContinuousStates, NOT_ME, fmi3Float64 continuousStates[], size_t nContinuousStates)
REFUSED(fmi3GetNominalsOfContinuousStates, NOT_ME, fmi3Float64 nominals[], size_t nContinuousStates)
#pragma GCC diagnostic pop

/* the sizes are 0 (Co-Simulation has no event indicators or continuous states to exchange) */
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    if (!allowed(COMP, "fmi3GetNumberOfEventIndicators", ALL_STATES) || !nEventIndicators) return fmi3Error;
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    if (!allowed(COMP, "fmi3GetNumberOfContinuousStates", ALL_STATES) || !nContinuousStates) return fmi3Error;
    *nContinuousStates = 0;
    return fmi3OK;
}
