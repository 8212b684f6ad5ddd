/* The interface between an event test model (config.h + model.c) and the FMI 3.0 layer (src/fmi3Functions.c).
 *
 * In the manner of the Modelica Reference-FMUs: a model is its config.h (identifier, the data it keeps),
 * the generated variables.h (its variable table, written by the Python builder from the same table as the
 * modelDescription.xml) and its model.c. The models integrate in closed form and compute their events
 * exactly: nextEvent() is the time of the next time or state event with the inputs held, so the layer
 * can stop a communication step there (early return) or hand the event to event mode. No global state.
 */
#ifndef MODEL_H
#define MODEL_H

#include <stdbool.h>
#include <stddef.h>

#define STRINGIFY_(x) #x
#define STRINGIFY(x) STRINGIFY_(x)


typedef enum { TypeFloat64, TypeInt32 } VariableType;
typedef enum { CausalityIndependent, CausalityParameter, CausalityInput, CausalityOutput } Causality;

/* One row of the generated table (variables.h); the value reference is the row's index, row 0 is `time`. */
typedef struct {
    const char *name;
    VariableType type;
    Causality causality;
    double start; /* parameters and inputs; outputs are computed */
    double min, max;
} VariableInfo;

#include "config.h" /* MODEL_IDENTIFIER, variables.h (INSTANTIATION_TOKEN, N_VARIABLES, vr_*, VARIABLES), ModelData */

/* The states of an FMI 3.0 co-simulation instance, as bits so that a call can allow several. */
typedef enum {
    Instantiated = 1 << 0,
    InitializationMode = 1 << 1,
    EventMode = 1 << 2,
    StepMode = 1 << 3,
    Terminated = 1 << 4,
    ErrorState = 1 << 5
} ModelState;

/* What fmi3GetFMUState saves: the whole state of the simulation, no pointers (serialized as bytes). */
typedef struct {
    ModelState state;
    double time;          /* the current time, s */
    bool eventPending;    /* an event at `time` waits for fmi3UpdateDiscreteStates (event mode) */
    double value[N_VARIABLES]; /* every variable by value reference (Int32 ones hold whole numbers) */
    ModelData data;
} Snapshot;

typedef struct {
    /* the host's: not part of the FMU state */
    char *instanceName;
    void *hostLogger;  /* the host's fmi3LogMessageCallback */
    void *environment; /* the host's instanceEnvironment */
    bool logEvents;
    bool eventModeUsed, earlyReturnAllowed; /* as the host asked at fmi3InstantiateCoSimulation */
    Snapshot s;
} ModelInstance;

/* ---- provided by the FMI layer ---------------------------------------------------------------- */
/* Messages name the instance and go to the host's logger: errors always, events when enabled. */
void logEvent(ModelInstance *comp, const char *format, ...);
void logError(ModelInstance *comp, const char *format, ...);

/* ---- provided by the model (model.c) ------------------------------------------------------------ */
/* The initial state from the parameters (called at fmi3ExitInitializationMode, values in their ranges). */
void initialize(ModelInstance *comp);
/* Every output in s.value[] from the state at s.time. */
void calculateValues(ModelInstance *comp);
/* The earliest event at or after s.time with the inputs held (INFINITY: none). An event at s.time is
 * one that has been reached and not yet handled. */
double nextEvent(const ModelInstance *comp);
/* The next time event (announced as nextEventTime), INFINITY if there is none. */
double nextTimeEvent(const ModelInstance *comp);
/* The continuous flow from s.time to t <= nextEvent(); `atEvent`: t is that event (the model puts the
 * state exactly on its switching surface). Sets s.time = t. */
void advance(ModelInstance *comp, double t, bool atEvent);
/* The discrete change of the event at s.time (nothing if no event is due there). */
void eventUpdate(ModelInstance *comp);

#endif /* MODEL_H */
