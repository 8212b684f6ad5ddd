/* The FMI layers' shared part (src/instance.c): see there. Internal to the FMU (not exported). */
#ifndef INSTANCE_H
#define INSTANCE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "model.h"

/* the states each kind of call may meet (FMI 2.0 4.2.4 / 3.2.1, FMI 3.0 4.1) */
#define RUNNING (StepComplete | EventMode | ContinuousTimeMode) /* after initialization, CS or ME */
#define ALL_STATES (Instantiated | InitializationMode | RUNNING | Terminated | ErrorState | FatalState)
#define MASK_GET (InitializationMode | RUNNING | Terminated | ErrorState)
#define MASK_SET (Instantiated | InitializationMode | RUNNING)
#define MASK_FMU_STATE (Instantiated | InitializationMode | RUNNING | Terminated | ErrorState)

/* A saved FMU state: the instance's state part, behind a header that says whose it is. */
typedef struct {
    char magic[8];
    uint32_t size;
    char token[64];
    ModelState state;
    char reason[sizeof(((ModelInstance *)0)->reason)];
    double time;
    double startTime;
    bool outputsValid;
    ModelData data;
} SavedState;

/* An error of the call's own (not of the host's order of calls): the instance cannot go on. */
Status fail(ModelInstance *comp);
/* The call is allowed in the instance's state: else an error naming the call and the state (and, in the
 * error state, the first error's reason). */
bool allowed(ModelInstance *comp, const char *function, int mask);
/* A model function's status becomes the instance's: after Error only reset, restore or free. */
Status settle(ModelInstance *comp, Status status);
/* Every variable at its table start value, outputs NaN until computed, state Instantiated. */
void resetToStart(ModelInstance *comp);
/* The value reference names a variable of this type: else an error saying what it is. */
bool known(ModelInstance *comp, const char *function, unsigned int vr, VariableType type);
/* The variable may be set now: outputs never, fixed parameters only before exitInitializationMode. */
bool settable(ModelInstance *comp, const char *function, unsigned int vr, bool changes);
/* The outputs follow the parameters, the inputs and the state: computed once per change. */
Status ensureValues(ModelInstance *comp);
void saveState(const ModelInstance *comp, SavedState *saved);
bool validState(ModelInstance *comp, const char *function, const SavedState *saved);
void restoreState(ModelInstance *comp, const SavedState *saved);

/* A new instance in state Instantiated, or NULL after one line through the host's logger (no name, a
 * token of another build, no memory). */
ModelInstance *newInstance(const char *fn, const char *instanceName, const char *token, MessageSink sink,
                           void *hostLogger, void *environment, bool loggingOn, InterfaceType type, int fmiVersion);
void freeInstance(ModelInstance *comp);
/* One line through the host's logger when instantiation is refused before there is an instance. */
void refuseInstantiation(const char *instanceName, MessageSink sink, void *hostLogger, void *environment,
                         const char *format, ...);

/* The calls both FMI versions make: `fn` is the version's function name (for the messages). A returned
 * Error with no change of state is a call out of order or not offered; any other Error is the instance's. */
Status setLogging(ModelInstance *comp, const char *fn, bool loggingOn, size_t n, const char *const categories[]);
Status setExperiment(ModelInstance *comp, const char *fn, double startTime, bool stopTimeDefined, double stopTime);
Status exitInitialization(ModelInstance *comp, const char *fn);
Status toState(ModelInstance *comp, const char *fn, int from, ModelState to);
Status resetInstance(ModelInstance *comp, const char *fn);
/* Real (Float64) values; `timeVr` >= 0 is the value reference of FMI 3.0's independent variable */
Status getReals(ModelInstance *comp, const char *fn, const unsigned int vr[], size_t n, double value[], long timeVr);
Status setReals(ModelInstance *comp, const char *fn, const unsigned int vr[], size_t n, const double value[], long timeVr);
Status getBooleanValue(ModelInstance *comp, const char *fn, unsigned int vr, bool *value);
Status setBooleanValue(ModelInstance *comp, const char *fn, unsigned int vr, bool value);
Status noVariablesOfType(ModelInstance *comp, const char *fn, const char *type, int mask, const unsigned int vr[], size_t n);
Status notOffered(ModelInstance *comp, const char *what);
Status getState(ModelInstance *comp, const char *fn, void **state);
Status setState(ModelInstance *comp, const char *fn, const void *state);
Status freeState(ModelInstance *comp, const char *fn, void **state);
Status stateSize(ModelInstance *comp, const char *fn, const void *state, size_t *size);
Status serializeState(ModelInstance *comp, const char *fn, const void *state, unsigned char buffer[], size_t size);
Status deserializeState(ModelInstance *comp, const char *fn, const unsigned char buffer[], size_t size, void **state);
Status stepInstance(ModelInstance *comp, const char *fn, double t, double h);
Status setTimeInstance(ModelInstance *comp, const char *fn, double time);
Status setStates(ModelInstance *comp, const char *fn, const double x[], size_t n);
Status getStateDerivatives(ModelInstance *comp, const char *fn, double dx[], size_t n);
Status getStates(ModelInstance *comp, const char *fn, double x[], size_t n);
Status getNominals(ModelInstance *comp, const char *fn, double x[], size_t n);
Status noEventIndicators(ModelInstance *comp, const char *fn, size_t n);

#endif /* INSTANCE_H */
