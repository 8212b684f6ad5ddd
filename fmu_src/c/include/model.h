/* The interface between a model (config.h + model.c) and the generic FMI layer (src/fmi2Functions.c).
 *
 * In the manner of the Modelica Reference-FMUs: a model is its config.h (identifier, token, the data it
 * keeps), the generated variables.h (its variable table, made from the Python model's table by the
 * build) and its model.c (start values, parameter checks, outputs, one communication step). The FMI
 * layer owns the state machine, logging, get/set by value reference and the FMU state; it knows
 * nothing of the model's physics. No global state: everything lives in the ModelInstance.
 */
#ifndef MODEL_H
#define MODEL_H

#include <stdbool.h>
#include <stddef.h>

#define STRINGIFY_(x) #x
#define STRINGIFY(x) STRINGIFY_(x)

typedef enum { OK, Warning, Discard, Error, Fatal } Status;

typedef enum { TypeReal, TypeInteger, TypeBoolean } VariableType;
typedef enum { CausalityParameter, CausalityInput, CausalityOutput, CausalityLocal } Causality;

/* One row of the generated variable table (variables.h); the value reference is the row's index. */
typedef struct {
    const char *name;
    VariableType type;
    Causality causality;
    bool fixed;   /* variability "fixed": settable only before exitInitializationMode */
    double start; /* Boolean: 0 or 1; outputs: unused */
    const char *unit;
} VariableInfo;

#include "config.h" /* the model's: MODEL_IDENTIFIER, INSTANTIATION_TOKEN, variables.h, ModelData */

/* States of an FMI 2.0 co-simulation instance, as bits so that a call can allow several. */
typedef enum {
    Instantiated = 1 << 0,
    InitializationMode = 1 << 1,
    StepComplete = 1 << 2,       /* co-simulation: between steps */
    Terminated = 1 << 3,
    ErrorState = 1 << 4,
    FatalState = 1 << 5,
    EventMode = 1 << 6,          /* model exchange */
    ContinuousTimeMode = 1 << 7  /* model exchange */
} ModelState;

typedef enum { ModelExchange, CoSimulation } InterfaceType;

typedef struct ModelInstance ModelInstance;

/* The FMI version's layer hands a message to the host's logger (FMI 2.0 and 3.0 loggers differ). */
typedef void (*MessageSink)(ModelInstance *comp, Status status, const char *category, const char *text);

struct ModelInstance {
    /* the host's: not part of the FMU state */
    char *instanceName;
    MessageSink sink;
    void *hostLogger;  /* the host's logger function, as the FMI version passes it */
    void *environment; /* the host's componentEnvironment / instanceEnvironment */
    bool logEvents;   /* category logEvents (or logAll) switched on by the host */
    InterfaceType type;
    int fmiVersion;   /* 2 or 3: the names of the types in messages (Real or Float64) */
    /* the FMU state: saved, restored and serialized whole */
    ModelState state;
    char reason[256]; /* why the instance is in the error state: the first error's message */
    double time;      /* the current communication point, s */
    double startTime; /* fmi2SetupExperiment's startTime, s */
    bool outputsValid;
    ModelData data;
};

/* ---- provided by the FMI layer ---------------------------------------------------------------- */
/* Messages name the instance and go to the host's logger; errors and warnings always, events only when
 * the host enabled them (logEvents). printf-style. */
void logEvent(ModelInstance *comp, const char *format, ...);
void logWarning(ModelInstance *comp, const char *format, ...);
void logError(ModelInstance *comp, const char *format, ...);
/* A double as Python's repr writes it (shortest text that reads back to the same bits): "30.0", "nan". */
const char *formatDouble(char buffer[32], double value);

/* ---- provided by the model (model.c) ------------------------------------------------------------ */
/* Every variable at its start value (the layer has set real[] and boolean[] from the table already). */
void setStartValues(ModelInstance *comp);
/* Check the parameters; on a bad one logError naming it (`name` = value: what is allowed), return Error.
 * On OK also prepare what the steps need (derived constants, the initial state). */
Status initialize(ModelInstance *comp);
/* Fill every output in data.real[] from the parameters, inputs and state at comp->time. */
Status calculateValues(ModelInstance *comp);
/* Advance the state over [t, t + h] (h >= 0, both finite); on a refusal logError and return Error with
 * the state unchanged. */
Status doStep(ModelInstance *comp, double t, double h);

/* Model exchange (config.h: N_CONTINUOUS_STATES): the continuous states, their nominal values and the
 * derivatives at comp->time from the states and inputs (Error with a log line when not finite). */
void getContinuousStates(ModelInstance *comp, double x[]);
void setContinuousStates(ModelInstance *comp, const double x[]);
void getNominalsOfContinuousStates(ModelInstance *comp, double nominals[]);
Status getDerivatives(ModelInstance *comp, double dx[]);

#endif /* MODEL_H */
