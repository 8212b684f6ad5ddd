/* BouncingBall: h'' = -g in flight; when h reaches 0 falling (a state event) v becomes -e * v, and the
 * ball rests on the floor once the rebound speed is below v_min.
 *
 * In flight the flow is exact: h(t + s) = h + v s - g s^2 / 2, v(t + s) = v - g s, and the impact is the
 * root s = (v + sqrt(v^2 + 2 g h)) / g. Dropped from h0 at rest: t_1 = sqrt(2 h0 / g), impact speed
 * v_1 = sqrt(2 g h0), and t_{n+1} = t_n + 2 e^n v_1 / g while e^n v_1 >= v_min.
 */
#include <math.h>

#include "model.h"

#define V(name) (comp->s.value[vr_##name])
#define D (comp->s.data)

void initialize(ModelInstance *comp) {
    D.h = V(h0);
    D.v = 0.0;
    D.resting = D.h == 0.0;
}

void calculateValues(ModelInstance *comp) {
    V(h) = D.h;
    V(v) = D.v;
}

double nextTimeEvent(const ModelInstance *comp) {
    (void)comp;
    return INFINITY;
}

double nextEvent(const ModelInstance *comp) {
    const ModelData *d = &comp->s.data;
    double g = comp->s.value[vr_g];
    if (d->resting) return INFINITY;
    if (d->h <= 0.0 && d->v < 0.0) return comp->s.time; /* on the floor, falling: the impact is now */
    return comp->s.time + (d->v + sqrt(d->v * d->v + 2.0 * g * d->h)) / g;
}

void advance(ModelInstance *comp, double t, bool atEvent) {
    double s = t - comp->s.time, g = V(g);
    if (!D.resting) {
        if (atEvent) { /* exactly on the floor, with the speed of the energy balance */
            D.v = -sqrt(D.v * D.v + 2.0 * g * D.h);
            D.h = 0.0;
        } else {
            D.h += s * (D.v - 0.5 * g * s);
            D.v -= g * s;
        }
    }
    comp->s.time = t;
}

void eventUpdate(ModelInstance *comp) {
    if (D.resting || !(D.h <= 0.0 && D.v < 0.0)) return;
    D.h = 0.0;
    D.v = -V(e) * D.v;
    V(bounces) += 1.0;
    if (D.v < V(v_min)) {
        D.v = 0.0;
        D.resting = true;
    }
    logEvent(comp, "BouncingBall: impact %.0f at t = %.17g, v = %.17g%s", V(bounces), comp->s.time, D.v,
             D.resting ? " (at rest)" : "");
}
