/* The FMI 2.0 layer (co-simulation and model exchange): FMI 2.0's signatures over src/instance.c.
 *
 * Everything with a rule lives in instance.c, shared with the FMI 3.0 layer: the state machine (each
 * call checks the states it is allowed in and says which it met), the logging (categories, errors
 * always reported), get/set by value reference against the generated variable table (types and
 * causalities checked, every non-OK status with a log line naming the variable), the FMU state, one
 * step. This file maps FMI 2.0's types and names onto it; it knows nothing of the model. C99, no
 * global state.
 *
 * Error policy (FMI 2.0, 2.1.3: after fmi2Error the simulation cannot go on with the instance): an
 * fmi2Error of the instance's own (a bad parameter, input, step, value reference, an output that is
 * not finite) puts it in the error state, where only fmi2Reset, fmi2SetFMUstate, fmi2FreeInstance and
 * the getters are allowed (outputs read NaN) and every refused call repeats the first error's reason.
 * A call out of order, a function this FMU does not offer, or a foreign FMU state is refused with
 * fmi2Error and changes nothing.
 */
#include <stdbool.h>
#include <stddef.h>

#include "fmi2Functions.h"
#include "instance.h"

#define S(call) ((fmi2Status)(call))
#define COMP ((ModelInstance *)c)
#define NO_TIME_VARIABLE (-1)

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
    void *logger = functions ? (void *)functions->logger : NULL;
    void *environment = functions ? functions->componentEnvironment : NULL;
    (void)fmuResourceLocation, (void)visible;
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        refuseInstantiation(instanceName, sink, logger, environment,
                            "fmi2Instantiate: `fmuType` = %d: allowed fmi2ModelExchange = 0, fmi2CoSimulation = 1",
                            (int)fmuType);
        return NULL;
    }
    return newInstance("fmi2Instantiate", instanceName, fmuGUID, sink, logger, environment, loggingOn != fmi2False,
                       fmuType == fmi2ModelExchange ? ModelExchange : CoSimulation, 2);
}

void fmi2FreeInstance(fmi2Component c) { freeInstance(COMP); }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    return S(setLogging(COMP, "fmi2SetDebugLogging", loggingOn != fmi2False, nCategories, categories));
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined, (void)tolerance; /* exact flows: no tolerance to use */
    return S(setExperiment(COMP, "fmi2SetupExperiment", startTime, stopTimeDefined != fmi2False, stopTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return S(toState(COMP, "fmi2EnterInitializationMode", Instantiated, InitializationMode));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return S(exitInitialization(COMP, "fmi2ExitInitializationMode")); }

fmi2Status fmi2Terminate(fmi2Component c) { return S(toState(COMP, "fmi2Terminate", RUNNING, Terminated)); }

fmi2Status fmi2Reset(fmi2Component c) { return S(resetInstance(COMP, "fmi2Reset")); }

/* ---- get and set -------------------------------------------------------------------------------- */
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return S(getReals(COMP, "fmi2GetReal", vr, nvr, value, NO_TIME_VARIABLE));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return S(setReals(COMP, "fmi2SetReal", vr, nvr, value, NO_TIME_VARIABLE));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    if (!allowed(COMP, "fmi2GetBoolean", MASK_GET)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        bool b;
        Status status = getBooleanValue(COMP, "fmi2GetBoolean", vr[i], &b);
        if (status != OK) return S(status);
        value[i] = b ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    if (!allowed(COMP, "fmi2SetBoolean", MASK_SET)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        Status status = setBooleanValue(COMP, "fmi2SetBoolean", vr[i], value[i] != fmi2False);
        if (status != OK) return S(status);
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    (void)value;
    return S(noVariablesOfType(COMP, "fmi2GetInteger", "Integer", MASK_GET, vr, nvr));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    (void)value;
    return S(noVariablesOfType(COMP, "fmi2SetInteger", "Integer", MASK_SET, vr, nvr));
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)value;
    return S(noVariablesOfType(COMP, "fmi2GetString", "String", MASK_GET, vr, nvr));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)value;
    return S(noVariablesOfType(COMP, "fmi2SetString", "String", MASK_SET, vr, nvr));
}

/* ---- FMU state ---------------------------------------------------------------------------------- */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) { return S(getState(COMP, "fmi2GetFMUstate", FMUstate)); }

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) { return S(setState(COMP, "fmi2SetFMUstate", FMUstate)); }

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    return S(freeState(COMP, "fmi2FreeFMUstate", FMUstate));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    return S(stateSize(COMP, "fmi2SerializedFMUstateSize", FMUstate, size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    return S(serializeState(COMP, "fmi2SerializeFMUstate", FMUstate, (unsigned char *)serializedState, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    return S(deserializeState(COMP, "fmi2DeSerializeFMUstate", (const unsigned char *)serializedState, size, FMUstate));
}

/* ---- what this FMU does not offer: refused by name ---------------------------------------------- */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return S(notOffered(COMP, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative = false)"));
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return S(notOffered(COMP, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs = false: inputs are "
                        "held constant over a step)"));
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return S(notOffered(COMP, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder = 0)"));
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return S(notOffered(COMP, "fmi2CancelStep: not supported (fmi2DoStep never returns fmi2Pending)"));
}

/* ---- co-simulation ------------------------------------------------------------------------------ */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    return S(stepInstance(COMP, "fmi2DoStep", currentCommunicationPoint, communicationStepSize));
}

static fmi2Status noStatus(ModelInstance *comp, const char *function, int kind) {
    if (!allowed(comp, function, MASK_GET | Instantiated)) return fmi2Error;
    logError(comp, "%s: status kind %d is not available (fmi2DoStep is synchronous)", function, kind);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    if (s == fmi2DoStepStatus && COMP && value && (COMP->state & (MASK_GET | Instantiated))) {
        *value = COMP->state == ErrorState ? fmi2Error : fmi2OK;
        return fmi2OK;
    }
    return noStatus(COMP, "fmi2GetStatus", (int)s);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (s == fmi2LastSuccessfulTime && COMP && value && (COMP->state & (MASK_GET | Instantiated))) {
        *value = COMP->time;
        return fmi2OK;
    }
    return noStatus(COMP, "fmi2GetRealStatus", (int)s);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)value;
    return noStatus(COMP, "fmi2GetIntegerStatus", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (s == fmi2Terminated && COMP && value && (COMP->state & (MASK_GET | Instantiated))) {
        *value = fmi2False; /* the FMU never asks to end the simulation */
        return fmi2OK;
    }
    return noStatus(COMP, "fmi2GetBooleanStatus", (int)s);
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)value;
    return noStatus(COMP, "fmi2GetStringStatus", (int)s);
}

/* ---- model exchange: the plant has no events, event mode only passes through --------------------- */
fmi2Status fmi2EnterEventMode(fmi2Component c) {
    return S(toState(COMP, "fmi2EnterEventMode", EventMode | ContinuousTimeMode, EventMode));
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    if (!allowed(COMP, "fmi2NewDiscreteStates", EventMode)) return fmi2Error;
    if (!eventInfo) return S(notOffered(COMP, "fmi2NewDiscreteStates: `eventInfo` is NULL"));
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return S(toState(COMP, "fmi2EnterContinuousTimeMode", EventMode, ContinuousTimeMode));
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(COMP, "fmi2CompletedIntegratorStep", ContinuousTimeMode)) return fmi2Error;
    if (enterEventMode) *enterEventMode = fmi2False;
    if (terminateSimulation) *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { return S(setTimeInstance(COMP, "fmi2SetTime", time)); }

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    return S(setStates(COMP, "fmi2SetContinuousStates", x, nx));
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    return S(getStateDerivatives(COMP, "fmi2GetDerivatives", derivatives, nx));
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    return S(noEventIndicators(COMP, "fmi2GetEventIndicators", ni));
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    return S(getStates(COMP, "fmi2GetContinuousStates", x, nx));
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    return S(getNominals(COMP, "fmi2GetNominalsOfContinuousStates", x_nominal, nx));
}
