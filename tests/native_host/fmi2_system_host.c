/*
 * fmi2_system_host: several FMI 2.0 co-simulation FMUs coupled by a fixed-step Jacobi master, in plain C.
 *
 * The host a C/C++ simulation tool is: no Python in the process, no environment prepared for any FMU.
 * Each FMU is an *extracted* folder (binaries/linux64/<id>.so is dlopen'ed). Per communication step
 * (t_k = t0 + k h from an integer counter) every connection copies an output read at t_k into an input,
 * then every FMU steps [t_k, t_k + h] (libcosim's and ecos's scheme). Booleans and Reals can be set as
 * start values; connections and printed outputs are Reals.
 *
 * Usage:
 *   fmi2_system_host STEP N_STEPS --fmu NAME DIR MODEL_IDENTIFIER GUID [--fmu ...]
 *                    [-r NAME:VR=VALUE]... [-b NAME:VR=0|1]... [-c FROM:VR=TO:VR]... [-o LABEL=NAME:VR]...
 * Output (stdout): "time,LABEL,..." then N_STEPS + 1 rows (t0 after initialization, then after each
 * step), 17 significant digits. stderr: the FMUs' log messages. Exit 0 on success, 1 for bad arguments
 * or a library that does not load, 2 when an FMI call fails (fmi2Instantiate NULL, Error, Fatal, Discard).
 *
 * Build: gcc -O2 -std=c99 -Wall -Wextra -o fmi2_system_host fmi2_system_host.c -ldl
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef struct {
    void (*logger)(void *, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

#define MAX_FMUS 8
#define MAX_ENTRIES 64

typedef struct {
    const char *name;
    void *lib;
    fmi2Component c;
    fmi2Component (*instantiate)(fmi2String, int, fmi2String, fmi2String, const fmi2CallbackFunctions *, fmi2Boolean,
                                 fmi2Boolean);
    fmi2Status (*setup)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
    fmi2Status (*enter_init)(fmi2Component);
    fmi2Status (*exit_init)(fmi2Component);
    fmi2Status (*set_real)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]);
    fmi2Status (*get_real)(fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]);
    fmi2Status (*set_boolean)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Boolean[]);
    fmi2Status (*do_step)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
    fmi2Status (*terminate)(fmi2Component);
    void (*free_instance)(fmi2Component);
} Unit;

typedef struct {
    int unit, to_unit;
    fmi2ValueReference vr, to_vr;
    double value;
    const char *label;
} Entry;

static void logger(void *env, fmi2String instance, fmi2Status status, fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    fprintf(stderr, "[%s] status %d [%s]: ", instance ? instance : "?", (int)status, category ? category : "");
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}

static Unit units[MAX_FMUS];
static int n_units;

static int unit_named(const char *name, size_t length) {
    for (int k = 0; k < n_units; k++)
        if (strlen(units[k].name) == length && strncmp(units[k].name, name, length) == 0) return k;
    return -1;
}

/* "NAME:VR" -> unit index and value reference; returns the rest after the VR */
static const char *parse_ref(const char *text, int *unit, fmi2ValueReference *vr) {
    const char *colon = strchr(text, ':');
    char *end;
    if (!colon) return NULL;
    *unit = unit_named(text, (size_t)(colon - text));
    if (*unit < 0) return NULL;
    *vr = (fmi2ValueReference)strtoul(colon + 1, &end, 10);
    return end == colon + 1 ? NULL : end;
}

static void check(fmi2Status s, const char *call, const char *unit, double t) {
    if (s == fmi2OK || s == fmi2Warning) return;
    fprintf(stderr, "fmi2_system_host: %s of `%s` returned status %d at t = %.17g\n", call, unit, (int)s, t);
    exit(2);
}

static void *resolve(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "fmi2_system_host: symbol `%s` not found: %s\n", name, dlerror());
        exit(1);
    }
    return f;
}

int main(int argc, char **argv) {
    static Entry reals[MAX_ENTRIES], booleans[MAX_ENTRIES], links[MAX_ENTRIES], outputs[MAX_ENTRIES];
    size_t n_reals = 0, n_booleans = 0, n_links = 0, n_outputs = 0;
    static const char *dirs[MAX_FMUS], *ids[MAX_FMUS], *guids[MAX_FMUS];
    if (argc < 3) {
        fprintf(stderr, "usage: %s STEP N_STEPS --fmu NAME DIR MODEL_IDENTIFIER GUID ... [-r|-b|-c|-o ...]\n", argv[0]);
        return 1;
    }
    double h = strtod(argv[1], NULL);
    long n_steps = strtol(argv[2], NULL, 10);
    for (int k = 3; k < argc; k++) {
        if (strcmp(argv[k], "--fmu") == 0 && k + 4 < argc && n_units < MAX_FMUS) {
            units[n_units].name = argv[k + 1];
            dirs[n_units] = argv[k + 2];
            ids[n_units] = argv[k + 3];
            guids[n_units] = argv[k + 4];
            n_units++;
            k += 4;
            continue;
        }
        if (k + 1 >= argc || strlen(argv[k]) != 2 || argv[k][0] != '-') {
            fprintf(stderr, "fmi2_system_host: argument `%s`: expected --fmu, -r, -b, -c or -o\n", argv[k]);
            return 1;
        }
        char flag = argv[k][1];
        const char *arg = argv[++k], *rest;
        Entry e = {0, 0, 0, 0, 0.0, NULL};
        if (flag == 'o') {
            const char *eq = strchr(arg, '=');
            if (!eq) return fprintf(stderr, "fmi2_system_host: -o %s: expected LABEL=NAME:VR\n", arg), 1;
            e.label = strndup(arg, (size_t)(eq - arg));
            rest = parse_ref(eq + 1, &e.unit, &e.vr);
        } else {
            rest = parse_ref(arg, &e.unit, &e.vr);
            if (rest && *rest == '=') {
                if (flag == 'c') rest = parse_ref(rest + 1, &e.to_unit, &e.to_vr);
                else e.value = strtod(rest + 1, (char **)&rest);
            } else {
                rest = NULL;
            }
        }
        if (!rest || *rest != '\0' || n_reals >= MAX_ENTRIES) {
            fprintf(stderr, "fmi2_system_host: `-%c %s`: bad reference (NAME:VR with NAME a --fmu given before)\n", flag, arg);
            return 1;
        }
        if (flag == 'r') reals[n_reals++] = e;
        else if (flag == 'b') booleans[n_booleans++] = e;
        else if (flag == 'c') links[n_links++] = e;
        else if (flag == 'o') outputs[n_outputs++] = e;
        else return fprintf(stderr, "fmi2_system_host: unknown flag -%c\n", flag), 1;
    }

    static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    const double t0 = 0.0, t_end = t0 + (double)n_steps * h;
    for (int u = 0; u < n_units; u++) {
        char path[4096], resources[4200];
        Unit *x = &units[u];
        snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dirs[u], ids[u]);
        x->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (!x->lib) return fprintf(stderr, "fmi2_system_host: cannot load `%s`: %s\n", path, dlerror()), 1;
        x->instantiate = resolve(x->lib, "fmi2Instantiate");
        x->setup = resolve(x->lib, "fmi2SetupExperiment");
        x->enter_init = resolve(x->lib, "fmi2EnterInitializationMode");
        x->exit_init = resolve(x->lib, "fmi2ExitInitializationMode");
        x->set_real = resolve(x->lib, "fmi2SetReal");
        x->get_real = resolve(x->lib, "fmi2GetReal");
        x->set_boolean = resolve(x->lib, "fmi2SetBoolean");
        x->do_step = resolve(x->lib, "fmi2DoStep");
        x->terminate = resolve(x->lib, "fmi2Terminate");
        x->free_instance = resolve(x->lib, "fmi2FreeInstance");
        snprintf(resources, sizeof resources, "file://%s/resources", dirs[u]);
        x->c = x->instantiate(x->name, 1, guids[u], resources, &callbacks, 0, 1);
        if (!x->c) return fprintf(stderr, "fmi2_system_host: fmi2Instantiate of `%s` returned NULL\n", x->name), 2;
    }
    for (size_t k = 0; k < n_reals; k++)
        check(units[reals[k].unit].set_real(units[reals[k].unit].c, &reals[k].vr, 1, &reals[k].value), "fmi2SetReal",
              units[reals[k].unit].name, t0);
    for (size_t k = 0; k < n_booleans; k++) {
        fmi2Boolean b = booleans[k].value != 0.0;
        check(units[booleans[k].unit].set_boolean(units[booleans[k].unit].c, &booleans[k].vr, 1, &b), "fmi2SetBoolean",
              units[booleans[k].unit].name, t0);
    }
    for (int u = 0; u < n_units; u++) {
        check(units[u].setup(units[u].c, 0, 0.0, t0, 1, t_end), "fmi2SetupExperiment", units[u].name, t0);
        check(units[u].enter_init(units[u].c), "fmi2EnterInitializationMode", units[u].name, t0);
    }
    for (int u = 0; u < n_units; u++) check(units[u].exit_init(units[u].c), "fmi2ExitInitializationMode", units[u].name, t0);

    printf("time");
    for (size_t k = 0; k < n_outputs; k++) printf(",%s", outputs[k].label);
    printf("\n");
    for (long step = 0; step <= n_steps; step++) {
        double t = t0 + (double)step * h;
        if (step > 0) {
            double t_prev = t0 + (double)(step - 1) * h;
            for (size_t k = 0; k < n_links; k++) { /* Jacobi: every input from the outputs at the step start */
                fmi2Real v;
                Unit *from = &units[links[k].unit], *to = &units[links[k].to_unit];
                check(from->get_real(from->c, &links[k].vr, 1, &v), "fmi2GetReal", from->name, t_prev);
                links[k].value = v;
                (void)to;
            }
            for (size_t k = 0; k < n_links; k++) {
                Unit *to = &units[links[k].to_unit];
                check(to->set_real(to->c, &links[k].to_vr, 1, &links[k].value), "fmi2SetReal", to->name, t_prev);
            }
            for (int u = 0; u < n_units; u++)
                check(units[u].do_step(units[u].c, t_prev, t - t_prev, 1), "fmi2DoStep", units[u].name, t_prev);
        }
        printf("%.17g", t);
        for (size_t k = 0; k < n_outputs; k++) {
            fmi2Real v;
            check(units[outputs[k].unit].get_real(units[outputs[k].unit].c, &outputs[k].vr, 1, &v), "fmi2GetReal",
                  units[outputs[k].unit].name, t);
            printf(",%.17g", v);
        }
        printf("\n");
    }
    for (int u = 0; u < n_units; u++) {
        check(units[u].terminate(units[u].c), "fmi2Terminate", units[u].name, t_end);
        units[u].free_instance(units[u].c);
    }
    fflush(stdout);
    return 0; /* the libraries stay loaded: unloading an embedded interpreter at exit is not safe */
}
