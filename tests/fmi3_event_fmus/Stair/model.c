/* Stair: y(t) = height * (1 + k) for k * period <= t < (k + 1) * period.
 *
 * The k-th time event is at t_k = k * period (k = 1, 2, ...: a product, never a running sum), announced
 * as nextEventTime by fmi3UpdateDiscreteStates; at t_k the output jumps by `height`.
 */
#include <math.h>

#include "model.h"

#define V(name) (comp->s.value[vr_##name])

void initialize(ModelInstance *comp) {
    /* the time events before the start time (a start time past t_1) have happened already */
    comp->s.data.jumps = fmax(0.0, floor(comp->s.time / V(period)));
    while (comp->s.data.jumps * V(period) > comp->s.time) comp->s.data.jumps -= 1.0;
    while ((comp->s.data.jumps + 1.0) * V(period) <= comp->s.time) comp->s.data.jumps += 1.0;
}

void calculateValues(ModelInstance *comp) { V(y) = V(height) * (1.0 + comp->s.data.jumps); }

double nextTimeEvent(const ModelInstance *comp) { return (comp->s.data.jumps + 1.0) * comp->s.value[vr_period]; }

double nextEvent(const ModelInstance *comp) { return nextTimeEvent(comp); }

void advance(ModelInstance *comp, double t, bool atEvent) {
    (void)atEvent; /* y is constant between the events */
    comp->s.time = t;
}

void eventUpdate(ModelInstance *comp) {
    if (nextTimeEvent(comp) > comp->s.time) return;
    comp->s.data.jumps += 1.0;
    logEvent(comp, "Stair: jump %.0f at t = %.17g", comp->s.data.jumps, comp->s.time);
}
