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
