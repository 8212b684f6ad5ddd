/* The FMI 2.0 co-simulation function layer, shared by every model built from this tree.
 *
 * It owns the state machine (each call checks the states it is allowed in and says which it met), the
 * logging (categories, errors always reported), get/set by value reference against the generated
 * variable table (types and causalities checked, every non-OK status with a log line naming the
 * variable), and the FMU state (the ModelInstance's state part copied whole: get, set, serialize). It
 * knows nothing of the model: physics is in model.c behind include/model.h. C99, no global state.
 *
 * Error policy (FMI 2.0, 2.1.3: after fmi2Error the simulation cannot go on with the instance): an
 * fmi2Error of the instance's own (a bad parameter, input, step, value reference, an output that is
 * not finite) puts it in the error state, where only fmi2Reset, fmi2SetFMUstate, fmi2FreeInstance and
 * the getters are allowed (outputs read NaN) and every refused call repeats the first error's reason.
 * A call out of order, a function this FMU does not offer, or a foreign FMU state is refused with
 * fmi2Error and changes nothing.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "instance.h"

/* FMI 2.0's logger is printf-like: the text goes as its format, with '%' doubled. */
static void sink(ModelInstance *comp, Status status, const char *category, const char *text) {
    char escaped[2048];
    size_t j = 0;
    fmi2CallbackLogger logger = (fmi2CallbackLogger)comp->hostLogger;
    if (!logger) return;
    for (size_t i = 0; text[i] && j + 2 < sizeof escaped; i++) {
        if (text[i] == '%') escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    logger(comp->environment, comp->instanceName, (fmi2Status)status, category, escaped);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    ModelInstance probe; /* only to log through the host's logger before there is an instance */
    (void)fmuResourceLocation;
    (void)visible;
    memset(&probe, 0, sizeof probe);
    probe.instanceName = (char *)(instanceName ? instanceName : "");
    probe.sink = sink;
    probe.hostLogger = functions ? (void *)functions->logger : NULL;
    probe.environment = functions ? functions->componentEnvironment : NULL;
    if (!instanceName || !instanceName[0]) {
        logError(&probe, "fmi2Instantiate: `instanceName` is empty: give the instance a name");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        logError(&probe, "fmi2Instantiate: `fmuType` = %d: allowed fmi2ModelExchange = 0, fmi2CoSimulation = 1",
                 (int)fmuType);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, INSTANTIATION_TOKEN) != 0) {
        logError(&probe, "fmi2Instantiate: `fmuGUID` = \"%s\": this binary is \"%s\" (the modelDescription.xml "
                 "and the binary come from different builds)", fmuGUID ? fmuGUID : "(null)", INSTANTIATION_TOKEN);
        return NULL;
    }
    ModelInstance *comp = calloc(1, sizeof(ModelInstance));
    char *name = malloc(strlen(instanceName) + 1);
    if (!comp || !name) {
        free(comp);
        free(name);
        logError(&probe, "fmi2Instantiate: out of memory");
        return NULL;
    }
    comp->instanceName = strcpy(name, instanceName);
    comp->sink = sink;
    comp->hostLogger = probe.hostLogger;
    comp->environment = probe.environment;
    comp->logEvents = loggingOn != fmi2False;
    comp->type = fmuType == fmi2ModelExchange ? ModelExchange : CoSimulation;
    comp->fmiVersion = 2;
    resetToStart(comp);
    return comp;
}

void fmi2FreeInstance(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!comp) return;
    free(comp->instanceName);
    free(comp);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

static const char *const CATEGORIES[] = {"logEvents", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                         "logStatusFatal", "logAll"};

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2SetDebugLogging", ALL_STATES & ~FatalState)) return fmi2Error;
    if (nCategories == 0) {
        comp->logEvents = loggingOn != fmi2False;
        return fmi2OK;
    }
    for (size_t i = 0; i < nCategories; i++) {
        bool known = false;
        for (size_t k = 0; k < sizeof CATEGORIES / sizeof CATEGORIES[0]; k++)
            known = known || (categories[i] && strcmp(categories[i], CATEGORIES[k]) == 0);
        if (!known) {
            logError(comp, "fmi2SetDebugLogging: category \"%s\" unknown; allowed logEvents, logStatusWarning, "
                     "logStatusDiscard, logStatusError, logStatusFatal, logAll", categories[i] ? categories[i] : "(null)");
            return fmi2Error;
        }
        /* errors and warnings are reported whatever the setting; events follow logEvents and logAll */
        if (strcmp(categories[i], "logEvents") == 0 || strcmp(categories[i], "logAll") == 0)
            comp->logEvents = loggingOn != fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ModelInstance *comp = (ModelInstance *)c;
    char text[32];
    (void)toleranceDefined;
    (void)tolerance;
    if (!allowed(comp, "fmi2SetupExperiment", Instantiated)) return fmi2Error;
    if (!isfinite(startTime)) {
        logError(comp, "fmi2SetupExperiment: `startTime` = %s: must be finite (s)", formatDouble(text, startTime));
        return (fmi2Status)fail(comp);
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        logError(comp, "fmi2SetupExperiment: `stopTime` = %s: must be >= startTime (s)", formatDouble(text, stopTime));
        return (fmi2Status)fail(comp);
    }
    comp->startTime = startTime;
    comp->time = startTime;
    comp->outputsValid = false;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2EnterInitializationMode", Instantiated)) return fmi2Error;
    comp->state = InitializationMode;
    comp->outputsValid = false;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2ExitInitializationMode", InitializationMode)) return fmi2Error;
    Status status = initialize(comp);
    if (status <= Warning) comp->state = comp->type == CoSimulation ? StepComplete : EventMode;
    comp->outputsValid = false;
    return (fmi2Status)settle(comp, status);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2Terminate", RUNNING)) return fmi2Error;
    comp->state = Terminated;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2Reset", ALL_STATES & ~FatalState)) return fmi2Error;
    resetToStart(comp);
    return fmi2OK;
}

/* ---- get and set -------------------------------------------------------------------------------- */
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    char value_text[32], time_text[32];
    if (!allowed(comp, "fmi2GetReal", MASK_GET)) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) {
        logError(comp, "fmi2GetReal: `vr` or `value` is NULL with nvr = %zu", nvr);
        return (fmi2Status)fail(comp);
    }
    for (size_t i = 0; i < nvr; i++) {
        if (!known(comp, "fmi2GetReal", vr[i], TypeReal)) return (fmi2Status)fail(comp);
        bool output = VARIABLES[vr[i]].causality == CausalityOutput;
        if (output && comp->state == ErrorState) { /* nothing is valid after an error: NaN, not stale values */
            value[i] = NAN;
            continue;
        }
        if (output) {
            Status status = ensureValues(comp);
            if (status > Warning) {
                for (size_t k = i; k < nvr; k++) value[k] = NAN;
                return (fmi2Status)settle(comp, status);
            }
        }
        value[i] = comp->data.real[vr[i]];
        if (VARIABLES[vr[i]].causality == CausalityOutput && !isfinite(value[i]) && comp->state != ErrorState) {
            logError(comp, "fmi2GetReal: output `%s` = %s at t = %s s is not finite (an input or parameter is out of "
                     "the model's range)", VARIABLES[vr[i]].name, formatDouble(value_text, value[i]),
                     formatDouble(time_text, comp->time));
            for (size_t k = i; k < nvr; k++) value[k] = NAN;
            return (fmi2Status)settle(comp, Error);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    (void)value;
    if (!allowed(comp, "fmi2GetInteger", MASK_GET)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        if (!known(comp, "fmi2GetInteger", vr[i], TypeInteger)) return (fmi2Status)fail(comp);
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2GetBoolean", MASK_GET)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        if (!known(comp, "fmi2GetBoolean", vr[i], TypeBoolean)) return (fmi2Status)fail(comp);
        /* after an error no output holds: a Boolean output reads false */
        bool stale = VARIABLES[vr[i]].causality == CausalityOutput && comp->state == ErrorState;
        value[i] = comp->data.boolean[vr[i]] && !stale ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    (void)vr;
    (void)value;
    if (!allowed(comp, "fmi2GetString", MASK_GET)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    logError(comp, "fmi2GetString: `valueReference` = %u: this FMU has no String variables", vr[0]);
    return (fmi2Status)fail(comp);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2SetReal", MASK_SET)) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) {
        logError(comp, "fmi2SetReal: `vr` or `value` is NULL with nvr = %zu", nvr);
        return (fmi2Status)fail(comp);
    }
    for (size_t i = 0; i < nvr; i++) {
        if (!known(comp, "fmi2SetReal", vr[i], TypeReal)) return (fmi2Status)fail(comp);
        double old = comp->data.real[vr[i]];
        bool same = old == value[i] || (isnan(old) && isnan(value[i]));
        if (!settable(comp, "fmi2SetReal", vr[i], !same)) return (fmi2Status)fail(comp);
        comp->data.real[vr[i]] = value[i];
        comp->outputsValid = false;
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    (void)value;
    if (!allowed(comp, "fmi2SetInteger", MASK_SET)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++)
        if (!known(comp, "fmi2SetInteger", vr[i], TypeInteger)) return (fmi2Status)fail(comp);
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2SetBoolean", MASK_SET)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        if (!known(comp, "fmi2SetBoolean", vr[i], TypeBoolean)) return (fmi2Status)fail(comp);
        bool next = value[i] != fmi2False;
        if (!settable(comp, "fmi2SetBoolean", vr[i], next != comp->data.boolean[vr[i]])) return (fmi2Status)fail(comp);
        comp->data.boolean[vr[i]] = next;
        comp->outputsValid = false;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    (void)value;
    if (!allowed(comp, "fmi2SetString", MASK_SET)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    logError(comp, "fmi2SetString: `valueReference` = %u: this FMU has no String variables", vr[0]);
    return (fmi2Status)fail(comp);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2GetFMUstate", MASK_FMU_STATE)) return fmi2Error;
    if (!FMUstate) {
        logError(comp, "fmi2GetFMUstate: `FMUstate` is NULL");
        return fmi2Error;
    }
    SavedState *saved = *FMUstate ? (SavedState *)*FMUstate : malloc(sizeof(SavedState));
    if (!saved) {
        logError(comp, "fmi2GetFMUstate: out of memory");
        return fmi2Error;
    }
    saveState(comp, saved);
    *FMUstate = saved;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ModelInstance *comp = (ModelInstance *)c;
    const SavedState *saved = (const SavedState *)FMUstate;
    if (!allowed(comp, "fmi2SetFMUstate", MASK_FMU_STATE)) return fmi2Error;
    if (!validState(comp, "fmi2SetFMUstate", saved)) return fmi2Error;
    restoreState(comp, saved);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2FreeFMUstate", MASK_FMU_STATE)) return fmi2Error;
    if (FMUstate) {
        free(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2SerializedFMUstateSize", MASK_FMU_STATE)) return fmi2Error;
    if (!validState(comp, "fmi2SerializedFMUstateSize", (const SavedState *)FMUstate) || !size) return fmi2Error;
    *size = sizeof(SavedState);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2SerializeFMUstate", MASK_FMU_STATE)) return fmi2Error;
    if (!validState(comp, "fmi2SerializeFMUstate", (const SavedState *)FMUstate)) return fmi2Error;
    if (!serializedState || size < sizeof(SavedState)) {
        logError(comp, "fmi2SerializeFMUstate: `size` = %zu: needs %zu bytes", size, sizeof(SavedState));
        return fmi2Error;
    }
    memcpy(serializedState, FMUstate, sizeof(SavedState));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    ModelInstance *comp = (ModelInstance *)c;
    SavedState incoming;
    if (!allowed(comp, "fmi2DeSerializeFMUstate", MASK_FMU_STATE)) return fmi2Error;
    if (!serializedState || !FMUstate || size != sizeof(SavedState)) {
        logError(comp, "fmi2DeSerializeFMUstate: `size` = %zu: a state of this FMU has %zu bytes", size,
                 sizeof(SavedState));
        return fmi2Error;
    }
    memcpy(&incoming, serializedState, sizeof incoming);
    if (!validState(comp, "fmi2DeSerializeFMUstate", &incoming)) return fmi2Error;
    SavedState *saved = *FMUstate ? (SavedState *)*FMUstate : malloc(sizeof(SavedState));
    if (!saved) {
        logError(comp, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    *saved = incoming;
    *FMUstate = saved;
    return fmi2OK;
}

/* ---- what this FMU does not offer: refused by name ---------------------------------------------- */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    ModelInstance *comp = (ModelInstance *)c;
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    if (!comp) return fmi2Error;
    logError(comp, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative = false)");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    (void)vr, (void)nvr, (void)order, (void)value;
    if (!comp) return fmi2Error;
    logError(comp, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs = false: inputs are held "
             "constant over a step)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    ModelInstance *comp = (ModelInstance *)c;
    (void)vr, (void)nvr, (void)order, (void)value;
    if (!comp) return fmi2Error;
    logError(comp, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}

/* ---- stepping ----------------------------------------------------------------------------------- */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    ModelInstance *comp = (ModelInstance *)c;
    char t_text[32], h_text[32];
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(comp, "fmi2DoStep", StepComplete)) return fmi2Error; /* co-simulation only */
    if (!isfinite(currentCommunicationPoint) || !isfinite(communicationStepSize) || communicationStepSize < 0.0) {
        logError(comp, "fmi2DoStep(currentCommunicationPoint = %s, communicationStepSize = %s): both must be finite "
                 "and the step >= 0 (s)", formatDouble(t_text, currentCommunicationPoint),
                 formatDouble(h_text, communicationStepSize));
        return (fmi2Status)settle(comp, Error);
    }
    Status status = doStep(comp, currentCommunicationPoint, communicationStepSize);
    if (status <= Warning) {
        comp->time = currentCommunicationPoint + communicationStepSize;
        comp->outputsValid = false;
    }
    return (fmi2Status)settle(comp, status);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!comp) return fmi2Error;
    logError(comp, "fmi2CancelStep: not supported (fmi2DoStep never returns fmi2Pending)");
    return fmi2Error;
}

static fmi2Status noStatus(ModelInstance *comp, const char *function, int kind) {
    if (!allowed(comp, function, MASK_GET | Instantiated)) return fmi2Error;
    logError(comp, "%s: status kind %d is not available (fmi2DoStep is synchronous)", function, kind);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    ModelInstance *comp = (ModelInstance *)c;
    if (s == fmi2DoStepStatus && comp && value && (comp->state & (MASK_GET | Instantiated))) {
        *value = comp->state == ErrorState ? fmi2Error : fmi2OK;
        return fmi2OK;
    }
    return noStatus(comp, "fmi2GetStatus", (int)s);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ModelInstance *comp = (ModelInstance *)c;
    if (s == fmi2LastSuccessfulTime && comp && value && (comp->state & (MASK_GET | Instantiated))) {
        *value = comp->time;
        return fmi2OK;
    }
    return noStatus(comp, "fmi2GetRealStatus", (int)s);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)value;
    return noStatus((ModelInstance *)c, "fmi2GetIntegerStatus", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    ModelInstance *comp = (ModelInstance *)c;
    if (s == fmi2Terminated && comp && value && (comp->state & (MASK_GET | Instantiated))) {
        *value = fmi2False; /* the FMU never asks to end the simulation */
        return fmi2OK;
    }
    return noStatus(comp, "fmi2GetBooleanStatus", (int)s);
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)value;
    return noStatus((ModelInstance *)c, "fmi2GetStringStatus", (int)s);
}

/* ---- model exchange ----------------------------------------------------------------------------- */
/* The plant has no events: event mode only passes through, and the integrator never has to stop. */
fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2EnterEventMode", EventMode | ContinuousTimeMode)) return fmi2Error;
    comp->state = EventMode;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2NewDiscreteStates", EventMode)) return fmi2Error;
    if (!eventInfo) {
        logError(comp, "fmi2NewDiscreteStates: `eventInfo` is NULL");
        return (fmi2Status)fail(comp);
    }
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2EnterContinuousTimeMode", EventMode)) return fmi2Error;
    comp->state = ContinuousTimeMode;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    ModelInstance *comp = (ModelInstance *)c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(comp, "fmi2CompletedIntegratorStep", ContinuousTimeMode)) return fmi2Error;
    if (enterEventMode) *enterEventMode = fmi2False;
    if (terminateSimulation) *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    ModelInstance *comp = (ModelInstance *)c;
    char text[32];
    if (!allowed(comp, "fmi2SetTime", EventMode | ContinuousTimeMode)) return fmi2Error;
    if (!isfinite(time)) {
        logError(comp, "fmi2SetTime: `time` = %s: must be finite (s)", formatDouble(text, time));
        return (fmi2Status)fail(comp);
    }
    comp->time = time;
    comp->outputsValid = false;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2SetContinuousStates", ContinuousTimeMode)) return fmi2Error;
    if (nx != N_CONTINUOUS_STATES || !x) {
        logError(comp, "fmi2SetContinuousStates: `nx` = %zu: this FMU has %d continuous states (psi, theta)", nx,
                 N_CONTINUOUS_STATES);
        return (fmi2Status)fail(comp);
    }
    setContinuousStates(comp, x);
    comp->outputsValid = false;
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2GetDerivatives", InitializationMode | EventMode | ContinuousTimeMode | Terminated))
        return fmi2Error;
    if (nx != N_CONTINUOUS_STATES || !derivatives) {
        logError(comp, "fmi2GetDerivatives: `nx` = %zu: this FMU has %d continuous states (psi, theta)", nx,
                 N_CONTINUOUS_STATES);
        return (fmi2Status)fail(comp);
    }
    if (comp->state == InitializationMode) {
        Status status = ensureValues(comp);
        if (status > Warning) return (fmi2Status)settle(comp, status);
    }
    return (fmi2Status)settle(comp, getDerivatives(comp, derivatives));
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    ModelInstance *comp = (ModelInstance *)c;
    (void)eventIndicators;
    if (!allowed(comp, "fmi2GetEventIndicators", MASK_GET)) return fmi2Error;
    if (ni != 0) {
        logError(comp, "fmi2GetEventIndicators: `ni` = %zu: this FMU has no event indicators", ni);
        return (fmi2Status)fail(comp);
    }
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2GetContinuousStates", MASK_GET)) return fmi2Error;
    if (nx != N_CONTINUOUS_STATES || !x) {
        logError(comp, "fmi2GetContinuousStates: `nx` = %zu: this FMU has %d continuous states (psi, theta)", nx,
                 N_CONTINUOUS_STATES);
        return (fmi2Status)fail(comp);
    }
    if (comp->state == InitializationMode) {
        Status status = ensureValues(comp);
        if (status > Warning) return (fmi2Status)settle(comp, status);
    }
    getContinuousStates(comp, x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    ModelInstance *comp = (ModelInstance *)c;
    if (!allowed(comp, "fmi2GetNominalsOfContinuousStates", ALL_STATES & ~FatalState)) return fmi2Error;
    if (nx != N_CONTINUOUS_STATES || !x_nominal) {
        logError(comp, "fmi2GetNominalsOfContinuousStates: `nx` = %zu: this FMU has %d continuous states", nx,
                 N_CONTINUOUS_STATES);
        return (fmi2Status)fail(comp);
    }
    getNominalsOfContinuousStates(comp, x_nominal);
    return fmi2OK;
}
