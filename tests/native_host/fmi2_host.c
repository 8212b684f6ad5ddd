/*
 * fmi2_host: a minimal FMI 2.0 co-simulation host in plain C (no Python in the host).
 *
 * It loads an *extracted* FMU: dlopen(<dir>/binaries/linux64/<modelIdentifier>.so), resolves the
 * FMI 2.0 functions by name, instantiates the slave with a logger that prints to stderr, sets
 * parameters and constant inputs by value reference, and steps it on the grid t_k = t0 + k h
 * (an integer counter, never a running sum), printing one CSV row per communication point.
 *
 * The host knows nothing of the model: value references come from the command line (the caller
 * reads them from modelDescription.xml).
 *
 * Usage:
 *   fmi2_host DIR MODEL_IDENTIFIER GUID STEP N_STEPS [-s VR=VALUE]... [-i VR=VALUE]... [-o NAME=VR]...
 *     -s VR=VALUE  set a Real before fmi2EnterInitializationMode (parameters, start values)
 *     -i VR=VALUE  set a Real input in initialization mode and again before every fmi2DoStep
 *     -o NAME=VR   a Real to read with fmi2GetReal and print in the CSV column NAME
 * Output (stdout): "time,NAME,..." then N_STEPS + 1 rows (t = 0 after initialization, then after
 * each step), every number with 17 significant digits. stderr: FMU log messages, errors, and a
 * final line "fmi2_host: N steps in S s (R steps/s)".
 * Exit status: 0 on success; 1 for bad arguments or a missing library/symbol; 2 when an FMI call
 * returns fmi2Error or fmi2Fatal (or fmi2Discard from fmi2DoStep).
 *
 * Build: gcc -O2 -std=c99 -Wall -Wextra -o fmi2_host fmi2_host.c -ldl
 * For Windows (binaries/win64/<id>.dll; run under wine here):
 *   python -m ziglang cc -target x86_64-windows-gnu -O2 -o fmi2_host.exe fmi2_host.c
 * A pythonfmu FMU's binary does not link libpython: run with LD_PRELOAD=<libpython3.x.so.1.0>,
 * PYTHONHOME=<the interpreter's base prefix> and PYTHONPATH=<site-packages holding its imports>.
 */
#define _POSIX_C_SOURCE 200809L
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#ifdef _WIN32
#include <windows.h>
#define PLATFORM "win64"
#define SUFFIX ".dll"
static void *open_library(const char *path) { return (void *)LoadLibraryA(path); }
static void *find_symbol(void *lib, const char *name) { return (void *)GetProcAddress((HMODULE)lib, name); }
static const char *library_error(void) { return "LoadLibrary/GetProcAddress failed"; }
static double seconds_now(void) {
    LARGE_INTEGER count, frequency;
    QueryPerformanceCounter(&count);
    QueryPerformanceFrequency(&frequency);
    return (double)count.QuadPart / (double)frequency.QuadPart;
}
#else
#include <dlfcn.h>
#define PLATFORM "linux64"
#define SUFFIX ".so"
static void *open_library(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *find_symbol(void *lib, const char *name) { return dlsym(lib, name); }
static const char *library_error(void) { return dlerror(); }
static double seconds_now(void) {
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    return (double)now.tv_sec + 1e-9 * (double)now.tv_nsec;
}
#endif

/* The FMI 2.0 types the host needs (FMI 2.0.x standard, fmi2TypesPlatform.h / fmi2FunctionTypes.h). */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);

typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*fmi2InstantiateTYPE)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                             const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*fmi2SetupExperimentTYPE)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
typedef fmi2Status (*fmi2EnterInitializationModeTYPE)(fmi2Component);
typedef fmi2Status (*fmi2ExitInitializationModeTYPE)(fmi2Component);
typedef fmi2Status (*fmi2SetRealTYPE)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]);
typedef fmi2Status (*fmi2GetRealTYPE)(fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]);
typedef fmi2Status (*fmi2DoStepTYPE)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef fmi2Status (*fmi2TerminateTYPE)(fmi2Component);
typedef void (*fmi2FreeInstanceTYPE)(fmi2Component);

static const char *status_name(fmi2Status s) {
    static const char *names[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"};
    return (s >= fmi2OK && s <= fmi2Pending) ? names[s] : "unknown status";
}

/* The logger callback (FMI 2.0 section 2.1.5): one line on stderr per message. */
static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    va_list args;
    fprintf(stderr, "[%s] %s [%s]: ", instance ? instance : "?", status_name(status),
            (category && category[0]) ? category : "-");
    va_start(args, message);
    vfprintf(stderr, message ? message : "", args);
    va_end(args);
    fputc('\n', stderr);
}

typedef struct {
    fmi2ValueReference vr;
    double value;
    const char *name;
} Entry;

#define MAX_ENTRIES 64

static int parse_vr_value(const char *arg, Entry *e) {
    char *end;
    const char *eq = strchr(arg, '=');
    if (!eq) return 0;
    e->vr = (fmi2ValueReference)strtoul(arg, &end, 10);
    if (end != eq) return 0;
    e->value = strtod(eq + 1, &end);
    return *end == '\0' && end != eq + 1;
}

static int parse_name_vr(char *arg, Entry *e) {
    char *end;
    char *eq = strrchr(arg, '=');
    if (!eq || eq == arg) return 0;
    *eq = '\0';
    e->name = arg;
    e->vr = (fmi2ValueReference)strtoul(eq + 1, &end, 10);
    return *end == '\0' && end != eq + 1;
}

static void *resolve(void *lib, const char *name) {
    void *f = find_symbol(lib, name);
    if (!f) {
        fprintf(stderr, "fmi2_host: symbol `%s` not found in the FMU binary: %s\n", name, library_error());
        exit(1);
    }
    return f;
}

static void check(fmi2Status s, const char *call, double t) {
    if (s == fmi2OK || s == fmi2Warning) return;
    fprintf(stderr, "fmi2_host: %s returned %s at t = %.17g\n", call, status_name(s), t);
    exit(2);
}

int main(int argc, char **argv) {
    if (argc < 6) {
        fprintf(stderr, "usage: %s DIR MODEL_IDENTIFIER GUID STEP N_STEPS [-s VR=VALUE]... [-i VR=VALUE]... "
                        "[-o NAME=VR]...\n", argv[0]);
        return 1;
    }
    const char *dir = argv[1], *model = argv[2], *guid = argv[3];
    char *end;
    double h = strtod(argv[4], &end);
    if (*end != '\0' || !(h > 0.0)) {
        fprintf(stderr, "fmi2_host: `STEP` = %s: must be a number > 0\n", argv[4]);
        return 1;
    }
    long n_steps = strtol(argv[5], &end, 10);
    if (*end != '\0' || n_steps < 0) {
        fprintf(stderr, "fmi2_host: `N_STEPS` = %s: must be an integer >= 0\n", argv[5]);
        return 1;
    }
    Entry sets[MAX_ENTRIES], inputs[MAX_ENTRIES], outputs[MAX_ENTRIES];
    size_t n_sets = 0, n_inputs = 0, n_outputs = 0;
    for (int k = 6; k < argc; k++) {
        const char *flag = argv[k];
        if (k + 1 >= argc || strlen(flag) != 2 || flag[0] != '-') {
            fprintf(stderr, "fmi2_host: argument `%s`: expected -s VR=VALUE, -i VR=VALUE or -o NAME=VR\n", flag);
            return 1;
        }
        char *arg = argv[++k];
        int ok = 0;
        if (flag[1] == 's' && n_sets < MAX_ENTRIES) ok = parse_vr_value(arg, &sets[n_sets++]);
        else if (flag[1] == 'i' && n_inputs < MAX_ENTRIES) ok = parse_vr_value(arg, &inputs[n_inputs++]);
        else if (flag[1] == 'o' && n_outputs < MAX_ENTRIES) ok = parse_name_vr(arg, &outputs[n_outputs++]);
        if (!ok) {
            fprintf(stderr, "fmi2_host: `%s %s`: expected VR=VALUE for -s/-i, NAME=VR for -o (at most %d each)\n",
                    flag, arg, MAX_ENTRIES);
            return 1;
        }
    }

    char path[4096];
    snprintf(path, sizeof path, "%s/binaries/" PLATFORM "/%s" SUFFIX, dir, model);
    void *lib = open_library(path);
    if (!lib) {
        fprintf(stderr, "fmi2_host: cannot load `%s`: %s\n", path, library_error());
        return 1;
    }
    fmi2InstantiateTYPE instantiate = (fmi2InstantiateTYPE)resolve(lib, "fmi2Instantiate");
    fmi2SetupExperimentTYPE setup = (fmi2SetupExperimentTYPE)resolve(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE enter_init = (fmi2EnterInitializationModeTYPE)resolve(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE exit_init = (fmi2ExitInitializationModeTYPE)resolve(lib, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE set_real = (fmi2SetRealTYPE)resolve(lib, "fmi2SetReal");
    fmi2GetRealTYPE get_real = (fmi2GetRealTYPE)resolve(lib, "fmi2GetReal");
    fmi2DoStepTYPE do_step = (fmi2DoStepTYPE)resolve(lib, "fmi2DoStep");
    fmi2TerminateTYPE terminate = (fmi2TerminateTYPE)resolve(lib, "fmi2Terminate");
    fmi2FreeInstanceTYPE free_instance = (fmi2FreeInstanceTYPE)resolve(lib, "fmi2FreeInstance");

    char resources[4200];
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("native_host", fmi2CoSimulation, guid, resources, &callbacks, 0, 1);
    if (!c) {
        fprintf(stderr, "fmi2_host: fmi2Instantiate returned NULL for `%s` (see the FMU log above)\n", path);
        return 2;
    }

    const double t0 = 0.0, t_end = t0 + (double)n_steps * h;
    for (size_t k = 0; k < n_sets; k++) check(set_real(c, &sets[k].vr, 1, &sets[k].value), "fmi2SetReal (-s)", t0);
    check(setup(c, 0, 0.0, t0, 1, t_end), "fmi2SetupExperiment", t0);
    check(enter_init(c), "fmi2EnterInitializationMode", t0);
    for (size_t k = 0; k < n_inputs; k++) check(set_real(c, &inputs[k].vr, 1, &inputs[k].value), "fmi2SetReal (-i)", t0);
    check(exit_init(c), "fmi2ExitInitializationMode", t0);

    fmi2ValueReference out_vrs[MAX_ENTRIES];
    fmi2Real out_values[MAX_ENTRIES];
    printf("time");
    for (size_t k = 0; k < n_outputs; k++) {
        out_vrs[k] = outputs[k].vr;
        printf(",%s", outputs[k].name);
    }
    printf("\n");

    double start = seconds_now();
    for (long step = 0; step <= n_steps; step++) {
        double t = t0 + (double)step * h; /* communication point from the integer counter */
        if (step > 0) {
            double t_prev = t0 + (double)(step - 1) * h;
            for (size_t k = 0; k < n_inputs; k++)
                check(set_real(c, &inputs[k].vr, 1, &inputs[k].value), "fmi2SetReal (-i)", t_prev);
            check(do_step(c, t_prev, t - t_prev, 1), "fmi2DoStep", t_prev);
        }
        if (n_outputs) check(get_real(c, out_vrs, n_outputs, out_values), "fmi2GetReal", t);
        printf("%.17g", t);
        for (size_t k = 0; k < n_outputs; k++) printf(",%.17g", out_values[k]);
        printf("\n");
    }
    double seconds = seconds_now() - start;

    check(terminate(c), "fmi2Terminate", t_end);
    free_instance(c);
    fflush(stdout);
    fprintf(stderr, "fmi2_host: %ld steps in %.6f s (%.0f steps/s)\n", n_steps, seconds,
            seconds > 0.0 ? (double)n_steps / seconds : 0.0);
    /* The library stays loaded: unloading an embedded interpreter at exit is not safe. */
    return 0;
}
