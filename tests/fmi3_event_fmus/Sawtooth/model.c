/* Sawtooth: x' = u (the input, held over a communication step); when x reaches `threshold` rising (a
 * state event) x restarts from 0 and `count` goes up by one.
 *
 * With u held at U > 0 from time t with x, the event is at t + (threshold - x) / U; for a constant input
 * U from x = 0 at t = 0 the events are at t_k = k * threshold / U.
 */
#include <math.h>

#include "model.h"

#define V(name) (comp->s.value[vr_##name])
#define D (comp->s.data)

void initialize(ModelInstance *comp) { D.x = 0.0; }

void calculateValues(ModelInstance *comp) { V(x) = D.x; }

double nextTimeEvent(const ModelInstance *comp) {
    (void)comp;
    return INFINITY;
}

double nextEvent(const ModelInstance *comp) {
    double u = comp->s.value[vr_u], threshold = comp->s.value[vr_threshold];
    if (comp->s.data.x >= threshold) return comp->s.time;
    return u > 0.0 ? comp->s.time + (threshold - comp->s.data.x) / u : INFINITY;
}

void advance(ModelInstance *comp, double t, bool atEvent) {
    D.x = atEvent ? V(threshold) : D.x + V(u) * (t - comp->s.time);
    comp->s.time = t;
}

void eventUpdate(ModelInstance *comp) {
    if (D.x < V(threshold)) return;
    D.x = 0.0;
    V(count) += 1.0;
    logEvent(comp, "Sawtooth: crossing %.0f at t = %.17g", V(count), comp->s.time);
}
