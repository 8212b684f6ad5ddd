/* AcrobatPlant: the two-link body's constraint dynamics (3) (Mita, Hyon, Nam 2001), one exact step each call.
 *
 * The physics of plant/ (the reference model in Python) written out in C, formula for formula and in
 * the same order of operations, so that the two agree to rounding (tests/test_plant_c.py):
 *   - (2): M1 = J_L + J_l + mu (L^2 + l^2), A1 = 2 mu l L, M2 = J_l + mu l^2, A2 = mu l L, mu = m M/(m + M);
 *   - (3): psi' = u, theta' = (P0 - (M2 + A2 cos psi) u)/(M1 + A1 cos psi);
 *   - the exact flow for u held constant over h (plant.dynamics.flow_scalar): psi + u h and
 *     theta + P0 int_0^h dt/(M1 + A1 cos(psi + u t)) - (w(psi + u h) - w(psi)), with the primitive F of
 *     (7), (9)-(10) as an atan2 of two points (no cancellation, exact for u = 0 and subnormal u) and
 *     whole turns of the joint split off;
 *   - the announced switches (plant.model.announced_changes / step): each change inside the step starts
 *     a piece flown exactly with its own rate;
 *   - the outputs (plant._outputs.output_values_scalar): rates, (1), (8), (6) with w of (7), the
 *     ballistic CM and the link points.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "model.h"

/* variables.h also carries the reference model's constants, generated from their Python definitions:
 * TWO_PI, PI, FOLD_SLACK, ANGLE_SLACK, NEGLIGIBLE_MOVE, BODY_MIN, BODY_MAX, BODY_DRAW_FACTOR,
 * LEG_DRAW_FACTOR (see build_scripts/plant_fmu.py). */

#define R(name) (comp->data.real[vr_##name])

void setStartValues(ModelInstance *comp) {
    comp->data.psi = R(psi0);
    comp->data.theta = R(theta0);
    comp->data.fold_warned = false;
}

/* ---- parameters -------------------------------------------------------------------------------- */
static const int BODY_PARAMETERS[] = {vr_M, vr_L, vr_J_L, vr_m, vr_l, vr_J_l};

static Status refuse(ModelInstance *comp, int vr, const char *allowed) {
    char text[32];
    logError(comp, "`%s` = %s: %s", VARIABLES[vr].name, formatDouble(text, comp->data.real[vr]), allowed);
    return Error;
}

/* plant.model.check_parameters and controller.body.Body, in the same order and with the same words */
static Status checkParameters(ModelInstance *comp) {
    char allowed[96];
    for (int vr = 0; vr < N_VARIABLES; vr++)
        if (VARIABLES[vr].causality == CausalityParameter && VARIABLES[vr].type == TypeReal &&
            !isfinite(comp->data.real[vr]))
            return refuse(comp, vr, "must be finite");
    for (int vr = 0; vr < N_VARIABLES; vr++) {
        const VariableInfo *v = &VARIABLES[vr];
        double value = comp->data.real[vr], slack = strcmp(v->unit, "rad") == 0 ? ANGLE_SLACK : 0.0;
        bool body = false;
        if (v->causality != CausalityParameter || v->type != TypeReal) continue;
        for (size_t k = 0; k < sizeof BODY_PARAMETERS / sizeof BODY_PARAMETERS[0]; k++) body = body || vr == BODY_PARAMETERS[k];
        if (body && value <= 0.0) {
            snprintf(allowed, sizeof allowed, "must be > 0 (%s)", v->unit);
            return refuse(comp, vr, allowed);
        }
        if (value < VARIABLE_MIN[vr] - slack) {
            snprintf(allowed, sizeof allowed, "must be >= %.17g (%s)", VARIABLE_MIN[vr], v->unit);
            return refuse(comp, vr, allowed);
        }
        if (value > VARIABLE_MAX[vr] + slack) {
            snprintf(allowed, sizeof allowed, "must be <= %.17g (%s)", VARIABLE_MAX[vr], v->unit);
            return refuse(comp, vr, allowed);
        }
    }
    if (R(P0) == 0.0) return refuse(comp, vr_P0, "must be != 0 (with zero angular momentum (1) is integrable)");
    for (size_t k = 0; k < sizeof BODY_PARAMETERS / sizeof BODY_PARAMETERS[0]; k++) {
        double value = comp->data.real[BODY_PARAMETERS[k]];
        if (!(BODY_MIN <= value && value <= BODY_MAX))
        {
            snprintf(allowed, sizeof allowed, "must lie in [%g, %g] (SI units)", BODY_MIN, BODY_MAX);
            return refuse(comp, BODY_PARAMETERS[k], allowed);
        }
    }
    return OK;
}

Status initialize(ModelInstance *comp) {
    ModelData *d = &comp->data;
    Status status = checkParameters(comp);
    if (status != OK) return status;
    double mu = R(m) * R(M) / (R(m) + R(M)); /* reduced mass */
    d->A2 = mu * R(l) * R(L);
    d->M1 = R(J_L) + R(J_l) + mu * (pow(R(L), 2.0) + pow(R(l), 2.0));
    d->M2 = R(J_l) + mu * pow(R(l), 2.0);
    d->A1 = 2.0 * d->A2; /* (2) */
    d->root = sqrt((d->M1 - d->A1) * (d->M1 + d->A1));
    d->ratio = sqrt((d->M1 - d->A1) / (d->M1 + d->A1));
    if (d->A1 == 0.0) {
        d->w_period = TWO_PI * d->M2 / d->M1;
    } else {
        double k = d->A2 / d->A1;
        d->w_period = TWO_PI * (k + (d->M2 - d->M1 * k) / d->root); /* w(psi + 2 pi) - w(psi), (7) */
    }
    d->psi = R(psi0);
    d->theta = R(theta0);
    d->fold_warned = false;
    return OK;
}

/* ---- the exact flow ---------------------------------------------------------------------------- */
/* F(phi) = int_0^phi dp/(M1 + A1 cos p), continuous on the real line ((7), (9)-(10)) */
static double primitiveF(const ModelData *d, double phi) {
    double half = 0.5 * phi;
    double angle = atan2(d->ratio * sin(half), cos(half)) + TWO_PI * nearbyint(half / TWO_PI);
    return (2.0 / d->root) * angle;
}

/* w(psi) = int_0^psi (M2 + A2 cos p)/(M1 + A1 cos p) dp (7) */
static double w(const ModelData *d, double psi) {
    if (d->A1 == 0.0) return (d->M2 / d->M1) * psi;
    double k = d->A2 / d->A1;
    return k * psi + (d->M2 - d->M1 * k) * primitiveF(d, psi);
}

/* plant.dynamics.flow_scalar: (psi, theta) after h with u constant */
static void flow(const ModelData *d, double P0, double u, double h, double *psi_io, double *theta_io) {
    double psi = *psi_io, theta = *theta_io;
    double delta = u * h;
    double turns = nearbyint(delta / TWO_PI); /* round half to even, as Python's round */
    double rest = delta, h_rest = h;
    if (turns != 0.0) {
        rest = delta - turns * TWO_PI;
        h_rest = rest / u; /* |u h| > pi, so u != 0 */
    }
    double r = d->ratio, scale = 2.0 / d->root;
    double half_a = 0.5 * psi;
    double half_b = half_a + 0.5 * rest;
    double dot = cos(half_a) * cos(half_b) + r * r * sin(half_a) * sin(half_b);
    double angle = atan2(r * sin(0.5 * rest), dot); /* (F(psi + rest) - F(psi)) / scale */
    double time_integral;
    if (fabs(rest) < NEGLIGIBLE_MOVE) {
        time_integral = h_rest / (d->M1 + d->A1 * cos(psi));
    } else { /* (F(psi + rest) - F(psi)) * h_rest/rest, cancellation-free for tiny rest */
        double x = 0.5 * rest;
        double cross = r * sin(x);
        time_integral = scale * (angle / cross) * (r * 0.5 * h_rest * (sin(x) / x));
    }
    if (turns != 0.0) time_integral += turns * (TWO_PI / d->root) / u;
    double w_change;
    if (d->A1 == 0.0) {
        w_change = (d->M2 / d->M1) * rest;
    } else {
        double k = d->A2 / d->A1;
        w_change = k * rest + (d->M2 - d->M1 * k) * scale * angle;
    }
    w_change += turns * d->w_period;
    *psi_io = psi + delta;
    *theta_io = theta + P0 * time_integral - w_change;
}

/* ---- one communication step -------------------------------------------------------------------- */
static const int ANNOUNCED[3][2] = {{vr_t_switch, vr_u_after}, {vr_t_switch_2, vr_u_after_2}, {vr_t_switch_3, vr_u_after_3}};

Status doStep(ModelInstance *comp, double t, double h) {
    ModelData *d = &comp->data;
    char a[32], b[32], c[32], e[32], f[32];
    double u = R(u);
    double t_k[3], u_k[3];
    int pieces = 0;
    if (!isfinite(u)) {
        logError(comp, "doStep at t = %s s: `u` = %s: must be a finite joint rate (rad/s)", formatDouble(a, t),
                 formatDouble(b, u));
        return Error;
    }
    if (d->boolean[vr_apply_switch]) { /* plant.model.announced_changes */
        double latest = t;
        int latest_k = -1;
        for (int k = 0; k < 3; k++) {
            double tk = d->real[ANNOUNCED[k][0]], uk = d->real[ANNOUNCED[k][1]];
            if (!(tk > t)) continue; /* passed, held after arrival, left at 0, or NaN */
            if (tk < latest) {
                logError(comp, "doStep at t = %s s: `%s` = %s: must be >= `%s` = %s s (the announced changes come in "
                         "time order)", formatDouble(a, t), VARIABLES[ANNOUNCED[k][0]].name, formatDouble(b, tk),
                         VARIABLES[ANNOUNCED[latest_k][0]].name, formatDouble(c, latest));
                return Error;
            }
            latest = tk;
            latest_k = k;
            if (tk < t + h) {
                if (!isfinite(uk)) {
                    logError(comp, "doStep at t = %s s: `%s` = %s: must be a finite joint rate (rad/s)",
                             formatDouble(a, t), VARIABLES[ANNOUNCED[k][1]].name, formatDouble(b, uk));
                    return Error;
                }
                t_k[pieces] = tk;
                u_k[pieces] = uk;
                pieces++;
            }
        }
    }
    double psi = d->psi, theta = d->theta;
    if (pieces > 0) { /* plant.model.step: the exact flow piece by piece */
        double t_piece = t, u_piece = u;
        for (int k = 0; k < pieces; k++) {
            if (t_k[k] > t_piece) flow(d, R(P0), u_piece, t_k[k] - t_piece, &psi, &theta);
            if (u_k[k] != u_piece)
                logEvent(comp, "t = %s s: announced switch applied inside the step [%s, %s] s, u = %s -> %s rad/s",
                         formatDouble(a, t_k[k]), formatDouble(b, t), formatDouble(c, t + h),
                         formatDouble(e, u_piece), formatDouble(f, u_k[k]));
            t_piece = t_k[k];
            u_piece = u_k[k];
        }
        flow(d, R(P0), u_piece, (t + h) - t_piece, &psi, &theta);
    } else if (h > 0.0) {
        flow(d, R(P0), u, h, &psi, &theta);
    }
    if (!isfinite(psi) || !isfinite(theta)) {
        logError(comp, "doStep at t = %s s: the state after the step is not finite (psi = %s, theta = %s rad) for "
                 "u = %s rad/s over %s s", formatDouble(a, t), formatDouble(b, psi), formatDouble(c, theta),
                 formatDouble(e, u), formatDouble(f, h));
        return Error;
    }
    d->psi = psi;
    d->theta = theta;
    if (fabs(psi) > PI + FOLD_SLACK && !d->fold_warned) {
        d->fold_warned = true;
        logWarning(comp, "`psi` = %s rad at t = %s s: left [-pi, pi], the joint passed the folded posture (the leg "
                   "went through the body); the dynamics go on but the motion is not physical",
                   formatDouble(a, psi), formatDouble(b, t + h));
        return Warning;
    }
    return OK;
}

/* ---- the outputs ------------------------------------------------------------------------------- */
Status calculateValues(ModelInstance *comp) {
    const ModelData *d = &comp->data;
    double *v = comp->data.real;
    double t = comp->time - comp->startTime; /* time since take-off */
    double psi = d->psi, theta = d->theta, u = R(u);
    double cos_psi = cos(psi);
    double total = d->M1 + d->A1 * cos_psi;
    double coupling = d->M2 + d->A2 * cos_psi;
    double rate = (R(P0) - coupling * u) / total; /* (3) */
    double cm_x = R(x0) + R(vx0) * t;
    double cm_y = R(y0) + R(vy0) * t - 0.5 * R(gravity) * t * t;
    double bx = cos(theta), by = sin(theta);                 /* joint -> body CM */
    double lx = -cos(theta + psi), ly = -sin(theta + psi);   /* joint -> leg CM */
    double mass = R(M) + R(m);
    double joint_x = cm_x - (R(M) * R(L) * bx + R(m) * R(l) * lx) / mass;
    double joint_y = cm_y - (R(M) * R(L) * by + R(m) * R(l) * ly) / mass;
    double body_reach = BODY_DRAW_FACTOR * R(L), leg_reach = LEG_DRAW_FACTOR * R(l);
    v[vr_psi] = psi;
    v[vr_theta] = theta;
    v[vr_psi_dot] = u;
    v[vr_theta_dot] = rate;
    v[vr_angular_momentum] = total * rate + coupling * u; /* (1) */
    v[vr_inertia] = total;                                /* (8) */
    v[vr_x1] = psi - R(psi_r);                            /* (6) */
    v[vr_x2] = theta + w(d, psi) - (R(theta_r) + w(d, R(psi_r)));
    v[vr_cm_x] = cm_x;
    v[vr_cm_y] = cm_y;
    v[vr_joint_x] = joint_x;
    v[vr_joint_y] = joint_y;
    v[vr_body_end_x] = joint_x + body_reach * bx;
    v[vr_body_end_y] = joint_y + body_reach * by;
    v[vr_leg_end_x] = joint_x + leg_reach * lx;
    v[vr_leg_end_y] = joint_y + leg_reach * ly;
    comp->data.boolean[vr_valid] = true; /* psi, theta are the plant's own */
    return OK;
}

/* ---- model exchange: the states psi, theta and (3) -------------------------------------------- */
void getContinuousStates(ModelInstance *comp, double x[]) {
    x[0] = comp->data.psi;
    x[1] = comp->data.theta;
}

void setContinuousStates(ModelInstance *comp, const double x[]) {
    comp->data.psi = x[0];
    comp->data.theta = x[1];
}

void getNominalsOfContinuousStates(ModelInstance *comp, double nominals[]) {
    (void)comp;
    nominals[0] = 1.0; /* rad: psi in [-pi, pi] */
    nominals[1] = 1.0; /* rad: theta turns by a few rad per somersault */
}

Status getDerivatives(ModelInstance *comp, double dx[]) {
    char a[32], b[32], c[32];
    calculateValues(comp); /* the derivatives are the outputs psi_dot = u and theta_dot of (3) */
    dx[0] = comp->data.real[vr_psi_dot];
    dx[1] = comp->data.real[vr_theta_dot];
    if (!isfinite(dx[0]) || !isfinite(dx[1])) {
        logError(comp, "fmi2GetDerivatives: (psi', theta') = (%s, %s) rad/s at psi = %s rad is not finite (the input "
                 "`u` must be a finite joint rate)", formatDouble(a, dx[0]), formatDouble(b, dx[1]),
                 formatDouble(c, comp->data.psi));
        return Error;
    }
    return OK;
}
