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
#include <stdbool.h>
#include <stddef.h>

#include "fmi3Functions.h"
#include "instance.h"

#define VR_TIME N_VARIABLES /* the independent variable */
#define S(call) ((fmi3Status)(call))
#define COMP ((ModelInstance *)instance)
/* FMI 3.0's logMessage callback takes the text as it is. */
static void sink(ModelInstance *comp, Status status, const char *category, const char *text) {
    fmi3LogMessageCallback logger = (fmi3LogMessageCallback)comp->hostLogger;
    if (logger) logger(comp->environment, (fmi3Status)status, category, text);
}


fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath, (void)visible;
    return newInstance("fmi3InstantiateModelExchange", instanceName, instantiationToken, sink, (void *)logMessage,
                       instanceEnvironment, loggingOn != fmi3False, ModelExchange, 3);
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
        refuseInstantiation(instanceName, sink, (void *)logMessage, instanceEnvironment,
                            "fmi3InstantiateCoSimulation: `eventModeUsed` = true: this FMU has no event mode "
                            "(hasEventMode = false; it has no events)");
        return NULL;
    }
    return newInstance("fmi3InstantiateCoSimulation", instanceName, instantiationToken, sink, (void *)logMessage,
                       instanceEnvironment, loggingOn != fmi3False, CoSimulation, 3);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    refuseInstantiation(instanceName, sink, (void *)logMessage, instanceEnvironment,
                        "fmi3InstantiateScheduledExecution: not offered (Co-Simulation and Model Exchange only)");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { freeInstance(COMP); }

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    return S(setLogging(COMP, "fmi3SetDebugLogging", loggingOn != fmi3False, nCategories, categories));
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined, (void)tolerance; /* exact flows: no tolerance to use */
    Status status = setExperiment(COMP, "fmi3EnterInitializationMode", startTime, stopTimeDefined != fmi3False, stopTime);
    return S(status == OK ? toState(COMP, "fmi3EnterInitializationMode", Instantiated, InitializationMode) : status);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    return S(exitInitialization(COMP, "fmi3ExitInitializationMode"));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    return S(toState(COMP, "fmi3EnterEventMode", EventMode | ContinuousTimeMode, EventMode));
}

fmi3Status fmi3Terminate(fmi3Instance instance) { return S(toState(COMP, "fmi3Terminate", RUNNING, Terminated)); }

fmi3Status fmi3Reset(fmi3Instance instance) { return S(resetInstance(COMP, "fmi3Reset")); }

/* ---- get and set: Float64 and Boolean; every other type has no variable here ------------------ */
/* every variable is a scalar: nValues must equal nValueReferences */
static bool scalars(ModelInstance *comp, const char *fn, size_t nValueReferences, size_t nValues) {
    if (nValues == nValueReferences) return true;
    logError(comp, "%s: `nValues` = %zu for %zu value references: every variable is a scalar", fn, nValues,
             nValueReferences);
    fail(comp);
    return false;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    if (!allowed(COMP, "fmi3GetFloat64", MASK_GET)) return fmi3Error;
    if (!scalars(COMP, "fmi3GetFloat64", nValueReferences, nValues)) return fmi3Error;
    return S(getReals(COMP, "fmi3GetFloat64", valueReferences, nValueReferences, values, VR_TIME));
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    if (!allowed(COMP, "fmi3SetFloat64", MASK_SET)) return fmi3Error;
    if (!scalars(COMP, "fmi3SetFloat64", nValueReferences, nValues)) return fmi3Error;
    return S(setReals(COMP, "fmi3SetFloat64", valueReferences, nValueReferences, values, VR_TIME));
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Boolean values[], size_t nValues) {
    if (!allowed(COMP, "fmi3GetBoolean", MASK_GET)) return fmi3Error;
    if (!scalars(COMP, "fmi3GetBoolean", nValueReferences, nValues)) return fmi3Error;
    for (size_t i = 0; i < nValueReferences; i++) {
        Status status = getBooleanValue(COMP, "fmi3GetBoolean", valueReferences[i], &values[i]);
        if (status != OK) return S(status);
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Boolean values[], size_t nValues) {
    if (!allowed(COMP, "fmi3SetBoolean", MASK_SET)) return fmi3Error;
    if (!scalars(COMP, "fmi3SetBoolean", nValueReferences, nValues)) return fmi3Error;
    for (size_t i = 0; i < nValueReferences; i++) {
        Status status = setBooleanValue(COMP, "fmi3SetBoolean", valueReferences[i], values[i]);
        if (status != OK) return S(status);
    }
    return fmi3OK;
}

/* A type with no variables in this FMU: any value reference is an error naming the type. */
static fmi3Status noVariables(fmi3Instance instance, const char *function, const char *type, int mask,
                              const fmi3ValueReference valueReferences[], size_t nValueReferences) {
    return S(noVariablesOfType(COMP, function, type, mask, valueReferences, nValueReferences));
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
static fmi3Status refuse(fmi3Instance instance, const char *what) { return S(notOffered(COMP, what)); }

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference, (void)nDependencies;
    return refuse(instance, "fmi3GetNumberOfVariableDependencies: not provided (the dependencies are in "
                      "modelDescription.xml's ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    return refuse(instance, "fmi3GetVariableDependencies: not provided (the dependencies are in "
                      "modelDescription.xml's ModelStructure)");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    return refuse(instance, "fmi3GetDirectionalDerivative: not provided (providesDirectionalDerivatives = false)");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    return refuse(instance, "fmi3GetAdjointDerivative: not provided (providesAdjointDerivatives = false)");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return refuse(instance, "fmi3EnterConfigurationMode: this FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return refuse(instance, "fmi3ExitConfigurationMode: this FMU has no structural parameters");
}

#define NO_CLOCKS "this FMU has no clocks"
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences, (void)nValueReferences, (void)intervals, (void)qualifiers;
    return refuse(instance, "fmi3GetIntervalDecimal: " NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions, (void)qualifiers;
    return refuse(instance, "fmi3GetIntervalFraction: " NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    return refuse(instance, "fmi3GetShiftDecimal: " NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return refuse(instance, "fmi3GetShiftFraction: " NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences, (void)nValueReferences, (void)intervals;
    return refuse(instance, "fmi3SetIntervalDecimal: " NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return refuse(instance, "fmi3SetIntervalFraction: " NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    return refuse(instance, "fmi3SetShiftDecimal: " NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return refuse(instance, "fmi3SetShiftFraction: " NO_CLOCKS);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference, (void)activationTime;
    return refuse(instance, "fmi3ActivateModelPartition: scheduled execution is not offered");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)valueReferences, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    return refuse(instance, "fmi3GetOutputDerivatives: not provided (maxOutputDerivativeOrder = 0)");
}

/* ---- FMU state ---------------------------------------------------------------------------------- */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    return S(getState(COMP, "fmi3GetFMUState", FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    return S(setState(COMP, "fmi3SetFMUState", FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    return S(freeState(COMP, "fmi3FreeFMUState", FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    return S(stateSize(COMP, "fmi3SerializedFMUStateSize", FMUState, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    return S(serializeState(COMP, "fmi3SerializeFMUState", FMUState, serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    return S(deserializeState(COMP, "fmi3DeserializeFMUState", serializedState, size, FMUState));
}

/* ---- events: the model has none ------------------------------------------------------------------ */
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return S(allowed(COMP, "fmi3EvaluateDiscreteStates", InitializationMode | EventMode) ? OK : Error);
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    if (!allowed(COMP, "fmi3UpdateDiscreteStates", EventMode)) return fmi3Error;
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
    return S(toState(COMP, "fmi3EnterContinuousTimeMode", EventMode, ContinuousTimeMode));
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(COMP, "fmi3CompletedIntegratorStep", ContinuousTimeMode)) return fmi3Error;
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) { return S(setTimeInstance(COMP, "fmi3SetTime", time)); }


fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    return S(setStates(COMP, "fmi3SetContinuousStates", continuousStates, nContinuousStates));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    return S(getStateDerivatives(COMP, "fmi3GetContinuousStateDerivatives", derivatives, nContinuousStates));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators;
    return S(noEventIndicators(COMP, "fmi3GetEventIndicators", nEventIndicators));
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    return S(getStates(COMP, "fmi3GetContinuousStates", continuousStates, nContinuousStates));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    return S(getNominals(COMP, "fmi3GetNominalsOfContinuousStates", nominals, nContinuousStates));
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    if (!allowed(COMP, "fmi3GetNumberOfEventIndicators", ALL_STATES & ~FatalState) || !nEventIndicators) return fmi3Error;
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    if (!allowed(COMP, "fmi3GetNumberOfContinuousStates", ALL_STATES & ~FatalState) || !nContinuousStates)
        return fmi3Error;
    *nContinuousStates = N_CONTINUOUS_STATES;
    return fmi3OK;
}

/* ---- co-simulation ------------------------------------------------------------------------------ */
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return refuse(instance, "fmi3EnterStepMode: this FMU has no event mode (hasEventMode = false): it is in step "
                      "mode after fmi3ExitInitializationMode");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False; /* no events, never an early return */
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    Status status = stepInstance(COMP, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    if (lastSuccessfulTime && COMP) *lastSuccessfulTime = COMP->time;
    return S(status);
}
