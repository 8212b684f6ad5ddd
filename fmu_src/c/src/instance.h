/* The FMI layers' shared part (src/instance.c): see there. Internal to the FMU (not exported). */
#ifndef INSTANCE_H
#define INSTANCE_H

#include <stdbool.h>
#include <stddef.h>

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

#endif /* INSTANCE_H */
