/* The FMI 3.0 layer (co-simulation and model exchange) over the same model as the FMI 2.0 layer.
 *
 * What FMI 3.0 asks beyond FMI 2.0 is mapped onto the shared instance (src/instance.c): the types are
 * Float64 (the table's Real) and Boolean; the independent variable `time` has the value reference
 * N_VARIABLES; fmi3EnterInitializationMode carries the experiment; co-simulation has no event mode and
 * never returns early (the model has no events and no clocks: hasEventMode = false); everything the
 * FMU does not offer (other types, clocks, intervals, configuration mode, dependencies at run time,
 * directional and adjoint derivatives, output derivatives, scheduled execution) is refused with
 * fmi3Error and a line naming it, changing nothing. C99, no global state.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "instance.h"

#define VR_TIME N_VARIABLES /* the independent variable */

/* FMI 3.0's logMessage callback takes the text as it is. */
static void sink(ModelInstance *comp, Status status, const char *category, const char *text) {
    fmi3LogMessageCallback logger = (fmi3LogMessageCallback)comp->hostLogger;
    if (logger) logger(comp->environment, (fmi3Status)status, category, text);
}

static fmi3Instance instantiate(fmi3String instanceName, fmi3String instantiationToken, fmi3Boolean loggingOn,
                                fmi3InstanceEnvironment environment, fmi3LogMessageCallback logMessage,
                                InterfaceType type) {
    ModelInstance probe; /* only to log through the host's logger before there is an instance */
    memset(&probe, 0, sizeof probe);
    probe.instanceName = (char *)(instanceName ? instanceName : "");
    probe.sink = sink;
    probe.hostLogger = (void *)logMessage;
    probe.environment = environment;
    probe.fmiVersion = 3;
    if (!instanceName || !instanceName[0]) {
        logError(&probe, "fmi3Instantiate: `instanceName` is empty: give the instance a name");
        return NULL;
    }
    if (!instantiationToken || strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0) {
        logError(&probe, "fmi3Instantiate: `instantiationToken` = \"%s\": this binary is \"%s\" (the "
                 "modelDescription.xml and the binary come from different builds)",
                 instantiationToken ? instantiationToken : "(null)", INSTANTIATION_TOKEN);
        return NULL;
    }
    ModelInstance *comp = calloc(1, sizeof(ModelInstance));
    char *name = malloc(strlen(instanceName) + 1);
    if (!comp || !name) {
        free(comp);
        free(name);
        logError(&probe, "fmi3Instantiate: out of memory");
        return NULL;
    }
    *comp = probe;
    comp->instanceName = strcpy(name, instanceName);
    comp->logEvents = loggingOn != fmi3False;
    comp->type = type;
    resetToStart(comp);
    return comp;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath, (void)visible;
    return instantiate(instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage, ModelExchange);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath, (void)visible, (void)earlyReturnAllowed, (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables, (void)intermediateUpdate;
    if (eventModeUsed) { /* hasEventMode = false: the model has no events */
        ModelInstance probe;
        memset(&probe, 0, sizeof probe);
        probe.instanceName = (char *)(instanceName ? instanceName : "");
        probe.sink = sink;
        probe.hostLogger = (void *)logMessage;
        probe.environment = instanceEnvironment;
        logError(&probe, "fmi3InstantiateCoSimulation: `eventModeUsed` = true: this FMU has no event mode "
                 "(hasEventMode = false; it has no events)");
        return NULL;
    }
    return instantiate(instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage, CoSimulation);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    ModelInstance probe;
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    memset(&probe, 0, sizeof probe);
    probe.instanceName = (char *)(instanceName ? instanceName : "");
    probe.sink = sink;
    probe.hostLogger = (void *)logMessage;
    probe.environment = instanceEnvironment;
    logError(&probe, "fmi3InstantiateScheduledExecution: not offered (Co-Simulation and Model Exchange only)");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!comp) return;
    free(comp->instanceName);
    free(comp);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    static const char *const known_categories[] = {"logEvents", "logStatusWarning", "logStatusDiscard",
                                                   "logStatusError", "logStatusFatal", "logAll"};
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3SetDebugLogging", ALL_STATES & ~FatalState)) return fmi3Error;
    if (nCategories == 0) {
        comp->logEvents = loggingOn != fmi3False;
        return fmi3OK;
    }
    for (size_t i = 0; i < nCategories; i++) {
        bool found = false;
        for (size_t k = 0; k < sizeof known_categories / sizeof known_categories[0]; k++)
            found = found || (categories[i] && strcmp(categories[i], known_categories[k]) == 0);
        if (!found) {
            logError(comp, "fmi3SetDebugLogging: category \"%s\" unknown; allowed logEvents, logStatusWarning, "
                     "logStatusDiscard, logStatusError, logStatusFatal, logAll", categories[i] ? categories[i] : "(null)");
            return (fmi3Status)fail(comp);
        }
        if (strcmp(categories[i], "logEvents") == 0 || strcmp(categories[i], "logAll") == 0)
            comp->logEvents = loggingOn != fmi3False;
    }
    return fmi3OK;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    ModelInstance *comp = (ModelInstance *)instance;
    char text[32];
    (void)toleranceDefined, (void)tolerance;
    if (!allowed(comp, "fmi3EnterInitializationMode", Instantiated)) return fmi3Error;
    if (!isfinite(startTime)) {
        logError(comp, "fmi3EnterInitializationMode: `startTime` = %s: must be finite (s)", formatDouble(text, startTime));
        return (fmi3Status)fail(comp);
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        logError(comp, "fmi3EnterInitializationMode: `stopTime` = %s: must be >= startTime (s)", formatDouble(text, stopTime));
        return (fmi3Status)fail(comp);
    }
    comp->startTime = startTime;
    comp->time = startTime;
    comp->state = InitializationMode;
    comp->outputsValid = false;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3ExitInitializationMode", InitializationMode)) return fmi3Error;
    Status status = initialize(comp);
    if (status <= Warning) comp->state = comp->type == CoSimulation ? StepComplete : EventMode;
    comp->outputsValid = false;
    return (fmi3Status)settle(comp, status);
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3EnterEventMode", EventMode | ContinuousTimeMode)) return fmi3Error;
    comp->state = EventMode;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3Terminate", RUNNING)) return fmi3Error;
    comp->state = Terminated;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3Reset", ALL_STATES & ~FatalState)) return fmi3Error;
    resetToStart(comp);
    return fmi3OK;
}

/* ---- get and set: Float64 and Boolean; every other type has no variable here ------------------ */
fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    ModelInstance *comp = (ModelInstance *)instance;
    char value_text[32], time_text[32];
    if (!allowed(comp, "fmi3GetFloat64", MASK_GET)) return fmi3Error;
    if (nValues != nValueReferences || (nValueReferences > 0 && (!valueReferences || !values))) {
        logError(comp, "fmi3GetFloat64: `nValues` = %zu for %zu value references: every variable is a scalar", nValues,
                 nValueReferences);
        return (fmi3Status)fail(comp);
    }
    for (size_t i = 0; i < nValueReferences; i++) {
        fmi3ValueReference vr = valueReferences[i];
        if (vr == VR_TIME) {
            values[i] = comp->time;
            continue;
        }
        if (!known(comp, "fmi3GetFloat64", vr, TypeReal)) return (fmi3Status)fail(comp);
        bool output = VARIABLES[vr].causality == CausalityOutput;
        if (output && comp->state == ErrorState) { /* nothing is valid after an error: NaN, not stale values */
            values[i] = NAN;
            continue;
        }
        if (output) {
            Status status = ensureValues(comp);
            if (status > Warning) {
                for (size_t k = i; k < nValueReferences; k++) values[k] = NAN;
                return (fmi3Status)settle(comp, status);
            }
        }
        values[i] = comp->data.real[vr];
        if (output && !isfinite(values[i])) {
            logError(comp, "fmi3GetFloat64: output `%s` = %s at t = %s s is not finite (an input or parameter is out "
                     "of the model's range)", VARIABLES[vr].name, formatDouble(value_text, values[i]),
                     formatDouble(time_text, comp->time));
            for (size_t k = i; k < nValueReferences; k++) values[k] = NAN;
            return (fmi3Status)settle(comp, Error);
        }
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3SetFloat64", MASK_SET)) return fmi3Error;
    if (nValues != nValueReferences || (nValueReferences > 0 && (!valueReferences || !values))) {
        logError(comp, "fmi3SetFloat64: `nValues` = %zu for %zu value references: every variable is a scalar", nValues,
                 nValueReferences);
        return (fmi3Status)fail(comp);
    }
    for (size_t i = 0; i < nValueReferences; i++) {
        fmi3ValueReference vr = valueReferences[i];
        if (vr == VR_TIME) {
            logError(comp, "fmi3SetFloat64: `time` is the independent variable and cannot be set");
            return (fmi3Status)fail(comp);
        }
        if (!known(comp, "fmi3SetFloat64", vr, TypeReal)) return (fmi3Status)fail(comp);
        double old = comp->data.real[vr];
        bool same = old == values[i] || (isnan(old) && isnan(values[i]));
        if (!settable(comp, "fmi3SetFloat64", vr, !same)) return (fmi3Status)fail(comp);
        comp->data.real[vr] = values[i];
        comp->outputsValid = false;
    }
    return fmi3OK;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Boolean values[], size_t nValues) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3GetBoolean", MASK_GET)) return fmi3Error;
    if (nValues != nValueReferences) {
        logError(comp, "fmi3GetBoolean: `nValues` = %zu for %zu value references", nValues, nValueReferences);
        return (fmi3Status)fail(comp);
    }
    for (size_t i = 0; i < nValueReferences; i++) {
        if (!known(comp, "fmi3GetBoolean", valueReferences[i], TypeBoolean)) return (fmi3Status)fail(comp);
        /* after an error no output holds: a Boolean output reads false */
        bool stale = VARIABLES[valueReferences[i]].causality == CausalityOutput && comp->state == ErrorState;
        values[i] = comp->data.boolean[valueReferences[i]] && !stale ? fmi3True : fmi3False;
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Boolean values[], size_t nValues) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3SetBoolean", MASK_SET)) return fmi3Error;
    if (nValues != nValueReferences) {
        logError(comp, "fmi3SetBoolean: `nValues` = %zu for %zu value references", nValues, nValueReferences);
        return (fmi3Status)fail(comp);
    }
    for (size_t i = 0; i < nValueReferences; i++) {
        fmi3ValueReference vr = valueReferences[i];
        if (!known(comp, "fmi3SetBoolean", vr, TypeBoolean)) return (fmi3Status)fail(comp);
        bool next = values[i] != fmi3False;
        if (!settable(comp, "fmi3SetBoolean", vr, next != comp->data.boolean[vr])) return (fmi3Status)fail(comp);
        comp->data.boolean[vr] = next;
        comp->outputsValid = false;
    }
    return fmi3OK;
}

/* A type with no variables in this FMU: any value reference is an error naming the type. */
static fmi3Status noVariables(fmi3Instance instance, const char *function, const char *type, int mask,
                              const fmi3ValueReference valueReferences[], size_t nValueReferences) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, function, mask)) return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    logError(comp, "%s: `valueReference` = %u: this FMU has no %s variables (only Float64 and Boolean)", function,
             valueReferences ? valueReferences[0] : 0u, type);
    return (fmi3Status)fail(comp);
}

#define NO_GETTER(T)                                                                                          \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                          fmi3##T values[], size_t nValues) {                                                 \
        (void)values, (void)nValues;                                                                          \
        return noVariables(instance, "fmi3Get" #T, #T, MASK_GET, valueReferences, nValueReferences);          \
    }
#define NO_SETTER(T)                                                                                          \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                          const fmi3##T values[], size_t nValues) {                                           \
        (void)values, (void)nValues;                                                                          \
        return noVariables(instance, "fmi3Set" #T, #T, MASK_SET, valueReferences, nValueReferences);          \
    }
NO_GETTER(Float32) NO_GETTER(Int8) NO_GETTER(UInt8) NO_GETTER(Int16) NO_GETTER(UInt16) NO_GETTER(Int32)
NO_GETTER(UInt32) NO_GETTER(Int64) NO_GETTER(UInt64) NO_GETTER(String)
NO_SETTER(Float32) NO_SETTER(Int8) NO_SETTER(UInt8) NO_SETTER(Int16) NO_SETTER(UInt16) NO_SETTER(Int32)
NO_SETTER(UInt32) NO_SETTER(Int64) NO_SETTER(UInt64) NO_SETTER(String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueSizes, (void)values, (void)nValues;
    return noVariables(instance, "fmi3GetBinary", "Binary", MASK_GET, valueReferences, nValueReferences);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueSizes, (void)values, (void)nValues;
    return noVariables(instance, "fmi3SetBinary", "Binary", MASK_SET, valueReferences, nValueReferences);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[]) {
    (void)values;
    return noVariables(instance, "fmi3GetClock", "Clock", MASK_GET, valueReferences, nValueReferences);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[]) {
    (void)values;
    return noVariables(instance, "fmi3SetClock", "Clock", MASK_SET, valueReferences, nValueReferences);
}

/* ---- what this FMU does not offer: refused by name, nothing changed ------------------------------ */
static fmi3Status notOffered(fmi3Instance instance, const char *what) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!comp) return fmi3Error;
    logError(comp, "%s", what);
    return fmi3Error;
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference, (void)nDependencies;
    return notOffered(instance, "fmi3GetNumberOfVariableDependencies: not provided (the dependencies are in "
                      "modelDescription.xml's ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    return notOffered(instance, "fmi3GetVariableDependencies: not provided (the dependencies are in "
                      "modelDescription.xml's ModelStructure)");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    return notOffered(instance, "fmi3GetDirectionalDerivative: not provided (providesDirectionalDerivatives = false)");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    return notOffered(instance, "fmi3GetAdjointDerivative: not provided (providesAdjointDerivatives = false)");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return notOffered(instance, "fmi3EnterConfigurationMode: this FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return notOffered(instance, "fmi3ExitConfigurationMode: this FMU has no structural parameters");
}

#define NO_CLOCKS "this FMU has no clocks"
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences, (void)nValueReferences, (void)intervals, (void)qualifiers;
    return notOffered(instance, "fmi3GetIntervalDecimal: " NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions, (void)qualifiers;
    return notOffered(instance, "fmi3GetIntervalFraction: " NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    return notOffered(instance, "fmi3GetShiftDecimal: " NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return notOffered(instance, "fmi3GetShiftFraction: " NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences, (void)nValueReferences, (void)intervals;
    return notOffered(instance, "fmi3SetIntervalDecimal: " NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return notOffered(instance, "fmi3SetIntervalFraction: " NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    return notOffered(instance, "fmi3SetShiftDecimal: " NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return notOffered(instance, "fmi3SetShiftFraction: " NO_CLOCKS);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference, (void)activationTime;
    return notOffered(instance, "fmi3ActivateModelPartition: scheduled execution is not offered");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)valueReferences, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    return notOffered(instance, "fmi3GetOutputDerivatives: not provided (maxOutputDerivativeOrder = 0)");
}

/* ---- FMU state ---------------------------------------------------------------------------------- */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3GetFMUState", MASK_FMU_STATE)) return fmi3Error;
    if (!FMUState) {
        logError(comp, "fmi3GetFMUState: `FMUState` is NULL");
        return fmi3Error;
    }
    SavedState *saved = *FMUState ? (SavedState *)*FMUState : malloc(sizeof(SavedState));
    if (!saved) {
        logError(comp, "fmi3GetFMUState: out of memory");
        return fmi3Error;
    }
    saveState(comp, saved);
    *FMUState = saved;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3SetFMUState", MASK_FMU_STATE)) return fmi3Error;
    if (!validState(comp, "fmi3SetFMUState", (const SavedState *)FMUState)) return fmi3Error;
    restoreState(comp, (const SavedState *)FMUState);
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3FreeFMUState", MASK_FMU_STATE)) return fmi3Error;
    if (FMUState) {
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3SerializedFMUStateSize", MASK_FMU_STATE)) return fmi3Error;
    if (!validState(comp, "fmi3SerializedFMUStateSize", (const SavedState *)FMUState) || !size) return fmi3Error;
    *size = sizeof(SavedState);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3SerializeFMUState", MASK_FMU_STATE)) return fmi3Error;
    if (!validState(comp, "fmi3SerializeFMUState", (const SavedState *)FMUState)) return fmi3Error;
    if (!serializedState || size < sizeof(SavedState)) {
        logError(comp, "fmi3SerializeFMUState: `size` = %zu: needs %zu bytes", size, sizeof(SavedState));
        return fmi3Error;
    }
    memcpy(serializedState, FMUState, sizeof(SavedState));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    ModelInstance *comp = (ModelInstance *)instance;
    SavedState incoming;
    if (!allowed(comp, "fmi3DeserializeFMUState", MASK_FMU_STATE)) return fmi3Error;
    if (!serializedState || !FMUState || size != sizeof(SavedState)) {
        logError(comp, "fmi3DeserializeFMUState: `size` = %zu: a state of this FMU has %zu bytes", size,
                 sizeof(SavedState));
        return fmi3Error;
    }
    memcpy(&incoming, serializedState, sizeof incoming);
    if (!validState(comp, "fmi3DeserializeFMUState", &incoming)) return fmi3Error;
    SavedState *saved = *FMUState ? (SavedState *)*FMUState : malloc(sizeof(SavedState));
    if (!saved) {
        logError(comp, "fmi3DeserializeFMUState: out of memory");
        return fmi3Error;
    }
    *saved = incoming;
    *FMUState = saved;
    return fmi3OK;
}

/* ---- events: the model has none ------------------------------------------------------------------ */
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3EvaluateDiscreteStates", InitializationMode | EventMode)) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3UpdateDiscreteStates", EventMode)) return fmi3Error;
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return fmi3OK;
}

/* ---- model exchange ----------------------------------------------------------------------------- */
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3EnterContinuousTimeMode", EventMode)) return fmi3Error;
    comp->state = ContinuousTimeMode;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    ModelInstance *comp = (ModelInstance *)instance;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(comp, "fmi3CompletedIntegratorStep", ContinuousTimeMode)) return fmi3Error;
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    ModelInstance *comp = (ModelInstance *)instance;
    char text[32];
    if (!allowed(comp, "fmi3SetTime", EventMode | ContinuousTimeMode)) return fmi3Error;
    if (!isfinite(time)) {
        logError(comp, "fmi3SetTime: `time` = %s: must be finite (s)", formatDouble(text, time));
        return (fmi3Status)fail(comp);
    }
    comp->time = time;
    comp->outputsValid = false;
    return fmi3OK;
}

static bool stateCount(ModelInstance *comp, const char *function, const void *array, size_t n) {
    if (n == N_CONTINUOUS_STATES && array) return true;
    logError(comp, "%s: `nContinuousStates` = %zu: this FMU has %d continuous states (psi, theta)", function, n,
             N_CONTINUOUS_STATES);
    return false;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3SetContinuousStates", ContinuousTimeMode)) return fmi3Error;
    if (!stateCount(comp, "fmi3SetContinuousStates", continuousStates, nContinuousStates)) return (fmi3Status)fail(comp);
    setContinuousStates(comp, continuousStates);
    comp->outputsValid = false;
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3GetContinuousStateDerivatives", InitializationMode | EventMode | ContinuousTimeMode |
                 Terminated)) return fmi3Error;
    if (!stateCount(comp, "fmi3GetContinuousStateDerivatives", derivatives, nContinuousStates))
        return (fmi3Status)fail(comp);
    if (comp->state == InitializationMode) {
        Status status = ensureValues(comp);
        if (status > Warning) return (fmi3Status)settle(comp, status);
    }
    return (fmi3Status)settle(comp, getDerivatives(comp, derivatives));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    ModelInstance *comp = (ModelInstance *)instance;
    (void)eventIndicators;
    if (!allowed(comp, "fmi3GetEventIndicators", MASK_GET)) return fmi3Error;
    if (nEventIndicators != 0) {
        logError(comp, "fmi3GetEventIndicators: `nEventIndicators` = %zu: this FMU has none", nEventIndicators);
        return (fmi3Status)fail(comp);
    }
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3GetContinuousStates", MASK_GET)) return fmi3Error;
    if (!stateCount(comp, "fmi3GetContinuousStates", continuousStates, nContinuousStates)) return (fmi3Status)fail(comp);
    if (comp->state == InitializationMode) {
        Status status = ensureValues(comp);
        if (status > Warning) return (fmi3Status)settle(comp, status);
    }
    getContinuousStates(comp, continuousStates);
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3GetNominalsOfContinuousStates", ALL_STATES & ~FatalState)) return fmi3Error;
    if (!stateCount(comp, "fmi3GetNominalsOfContinuousStates", nominals, nContinuousStates)) return (fmi3Status)fail(comp);
    getNominalsOfContinuousStates(comp, nominals);
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3GetNumberOfEventIndicators", ALL_STATES & ~FatalState) || !nEventIndicators) return fmi3Error;
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    ModelInstance *comp = (ModelInstance *)instance;
    if (!allowed(comp, "fmi3GetNumberOfContinuousStates", ALL_STATES & ~FatalState) || !nContinuousStates)
        return fmi3Error;
    *nContinuousStates = N_CONTINUOUS_STATES;
    return fmi3OK;
}

/* ---- co-simulation ------------------------------------------------------------------------------ */
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return notOffered(instance, "fmi3EnterStepMode: this FMU has no event mode (hasEventMode = false): it is in step "
                      "mode after fmi3ExitInitializationMode");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    ModelInstance *comp = (ModelInstance *)instance;
    char t_text[32], h_text[32];
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(comp, "fmi3DoStep", StepComplete)) return fmi3Error; /* co-simulation's step mode */
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (!isfinite(currentCommunicationPoint) || !isfinite(communicationStepSize) || communicationStepSize < 0.0) {
        logError(comp, "fmi3DoStep(currentCommunicationPoint = %s, communicationStepSize = %s): both must be finite "
                 "and the step >= 0 (s)", formatDouble(t_text, currentCommunicationPoint),
                 formatDouble(h_text, communicationStepSize));
        if (lastSuccessfulTime) *lastSuccessfulTime = comp->time;
        return (fmi3Status)settle(comp, Error);
    }
    Status status = doStep(comp, currentCommunicationPoint, communicationStepSize);
    if (status <= Warning) {
        comp->time = currentCommunicationPoint + communicationStepSize;
        comp->outputsValid = false;
    }
    if (lastSuccessfulTime) *lastSuccessfulTime = comp->time;
    return (fmi3Status)settle(comp, status);
}
