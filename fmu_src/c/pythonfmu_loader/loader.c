/* The controller FMU's linux64 binary: finds a CPython, loads it, and hands every FMI call to pythonfmu.
 *
 * pythonfmu's own library (binaries/linux64/pythonfmu/libpythonfmu-export.so beside this one) does not
 * link libpython: in a Python host the interpreter's symbols are already there, anywhere else it fails
 * to load ("undefined symbol: _Py_NoneStruct") unless the host was started with LD_PRELOAD, PYTHONHOME
 * and PYTHONPATH. This loader does that work at fmi2Instantiate, once per process:
 *
 *   1. a Python host (Py_IsInitialized already in the process): nothing to find;
 *   2. else the CPython shared library named by ACROBAT_LIBPYTHON, then the one of the `python3` on
 *      PATH (asked with sysconfig), then the usual places (/usr/lib/x86_64-linux-gnu, /usr/lib64,
 *      /usr/lib, /usr/local/lib; 3.13 down to 3.10), loaded RTLD_GLOBAL, with the interpreter's home
 *      set (Py_SetPythonHome) to the installation it belongs to unless the host set PYTHONHOME;
 *   3. pythonfmu's library, whose fmi2* functions each call below forwards to.
 *
 * Where no CPython 3.10+ is found, fmi2Instantiate logs one line through the host's logger (what is
 * missing, what to install or which variable to set) and returns NULL: the FMU never crashes the host.
 * Each instance keeps its own table of pythonfmu's functions: no mutable global state here (the
 * interpreter itself is process-wide by nature; dlopen counts its references).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

#include "fmi2Functions.h"

#define MAGIC 0x41435246u /* "ACRF" */
#define MESSAGE_SIZE 1400
#define MIN_MINOR 10
#define MAX_MINOR 13

typedef struct {
#define FUNCTION(name) name##TYPE *name;
#include "loader_functions.h"
#undef FUNCTION
} Runtime;

typedef struct {
    uint32_t magic;
    Runtime runtime;
    fmi2Component inner;
} Loader;

/* One line through the host's logger, which formats its message like printf: a '%' is doubled. */
static void report(const fmi2CallbackFunctions *functions, fmi2String instanceName, const char *message) {
    char escaped[2 * MESSAGE_SIZE];
    size_t j = 0;
    for (size_t i = 0; message[i] && j + 2 < sizeof escaped; i++) {
        if (message[i] == '%') escaped[j++] = '%';
        escaped[j++] = message[i];
    }
    escaped[j] = '\0';
    if (functions && functions->logger)
        functions->logger(functions->componentEnvironment, instanceName ? instanceName : "", fmi2Error,
                          "logStatusError", escaped);
    else
        fprintf(stderr, "[fmi2Error] %s\n", message);
}

static int is_file(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

/* The installation's prefix from its library's folder: PREFIX/lib, PREFIX/lib64, PREFIX/lib/<triple>. */
static void prefix_of(const char *library, char *prefix, size_t size) {
    snprintf(prefix, size, "%s", library);
    for (int k = 0; k < 2; k++) {
        char *slash = strrchr(prefix, '/');
        if (slash) *slash = '\0';
        size_t n = strlen(prefix);
        if ((n >= 4 && strcmp(prefix + n - 4, "/lib") == 0) || (n >= 6 && strcmp(prefix + n - 6, "/lib64") == 0)) {
            *strrchr(prefix, '/') = '\0';
            return;
        }
    }
}

/* The python3 on PATH, asked for its shared library and its home. */
static int from_path_python(char *library, size_t lsize, char *home, size_t hsize, char *seen, size_t ssize) {
    FILE *pipe = popen("python3 -c \"import sys, sysconfig as s; v = sys.version_info; "
                       "print(s.get_config_var('LIBDIR') or ''); print(s.get_config_var('INSTSONAME') or ''); "
                       "print(sys.base_prefix); print(v[0] * 100 + v[1])\" 2>/dev/null", "r");
    char libdir[1024] = "", soname[256] = "", prefix[1024] = "", version[16] = "";
    if (!pipe) return 0;
    int ok = fgets(libdir, sizeof libdir, pipe) && fgets(soname, sizeof soname, pipe) &&
             fgets(prefix, sizeof prefix, pipe) && fgets(version, sizeof version, pipe);
    pclose(pipe);
    if (!ok) {
        snprintf(seen, ssize, "no python3 on PATH");
        return 0;
    }
    libdir[strcspn(libdir, "\n")] = soname[strcspn(soname, "\n")] = prefix[strcspn(prefix, "\n")] = '\0';
    int v = atoi(version);
    snprintf(library, lsize, "%s/%s", libdir, soname);
    if (v < 300 + MIN_MINOR) {
        snprintf(seen, ssize, "python3 on PATH is %d.%d (needs 3.%d or newer)", v / 100, v % 100, MIN_MINOR);
        return 0;
    }
    if (!strstr(soname, ".so") || !is_file(library)) {
        snprintf(seen, ssize, "python3 on PATH (%d.%d, %s) has no shared library", v / 100, v % 100, prefix);
        return 0;
    }
    snprintf(home, hsize, "%s", prefix);
    return 1;
}

static int from_usual_places(char *library, size_t lsize, char *home, size_t hsize) {
    static const char *const folders[] = {"/usr/lib/x86_64-linux-gnu", "/usr/lib64", "/usr/lib", "/usr/local/lib"};
    for (int minor = MAX_MINOR; minor >= MIN_MINOR; minor--)
        for (size_t f = 0; f < sizeof folders / sizeof folders[0]; f++) {
            snprintf(library, lsize, "%s/libpython3.%d.so.1.0", folders[f], minor);
            if (is_file(library)) {
                prefix_of(library, home, hsize);
                return 1;
            }
        }
    return 0;
}

/* Load a CPython into the process (RTLD_GLOBAL: pythonfmu's library resolves against it). */
static int load_python(const fmi2CallbackFunctions *functions, fmi2String instanceName) {
    int (*initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (initialized) return 1; /* a Python host, or loaded by an earlier instance */
    char library[1200] = "", home[1100] = "", seen[1400] = "", message[MESSAGE_SIZE];
    const char *named = getenv("ACROBAT_LIBPYTHON");
    int found = 0;
    if (named && named[0]) {
        snprintf(library, sizeof library, "%s", named);
        prefix_of(library, home, sizeof home);
        found = is_file(library);
        if (!found) snprintf(seen, sizeof seen, "ACROBAT_LIBPYTHON = %s: no such file", named);
    }
    if (!found && !named) found = from_path_python(library, sizeof library, home, sizeof home, seen, sizeof seen);
    if (!found && !named) found = from_usual_places(library, sizeof library, home, sizeof home);
    if (!found) {
        snprintf(message, sizeof message,
                 "AcrobatController needs a CPython 3.%d or newer shared library (libpython3.X.so.1.0) and found none (%s; "
                 "nothing in /usr/lib/x86_64-linux-gnu, /usr/lib64, /usr/lib, /usr/local/lib): install one (Debian, "
                 "Ubuntu: apt-get install libpython3.11; or any CPython built with --enable-shared) or set "
                 "ACROBAT_LIBPYTHON to its path",
                 MIN_MINOR, seen[0] ? seen : "no python3 on PATH");
        report(functions, instanceName, message);
        return 0;
    }
    void *python = dlopen(library, RTLD_NOW | RTLD_GLOBAL);
    if (!python) {
        snprintf(message, sizeof message, "AcrobatController: cannot load the CPython library %s: %s (set "
                 "ACROBAT_LIBPYTHON to a CPython 3.%d+ shared library)", library, dlerror(), MIN_MINOR);
        report(functions, instanceName, message);
        return 0;
    }
    int (*already)(void) = (int (*)(void))dlsym(python, "Py_IsInitialized");
    void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(python, "Py_SetPythonHome");
    wchar_t *(*decode)(const char *, size_t *) = (wchar_t * (*)(const char *, size_t *)) dlsym(python, "Py_DecodeLocale");
    if (already && !already() && !getenv("PYTHONHOME") && home[0] && set_home && decode) {
        wchar_t *whome = decode(home, NULL); /* owned by the interpreter from now on: it keeps the pointer */
        if (whome) set_home(whome);
    }
    return 1;
}

/* pythonfmu's library beside this one, and its fmi2* functions. */
static int load_runtime(Runtime *runtime, const fmi2CallbackFunctions *functions, fmi2String instanceName) {
    Dl_info self;
    char path[2048], message[MESSAGE_SIZE];
    if (!dladdr((void *)&fmi2Instantiate, &self) || !self.dli_fname) {
        report(functions, instanceName, "AcrobatController: cannot tell where its own binary is (dladdr failed)");
        return 0;
    }
    snprintf(path, sizeof path, "%s", self.dli_fname);
    char *slash = strrchr(path, '/');
    snprintf(slash ? slash + 1 : path, sizeof path - (size_t)(slash ? slash + 1 - path : 0),
             "pythonfmu/libpythonfmu-export.so");
    void *library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!library) {
        snprintf(message, sizeof message, "AcrobatController: cannot load pythonfmu's runtime %s: %s", path, dlerror());
        report(functions, instanceName, message);
        return 0;
    }
#define FUNCTION(name)                                                                                         \
    runtime->name = (name##TYPE *)dlsym(library, #name);                                                       \
    if (!runtime->name) {                                                                                      \
        snprintf(message, sizeof message, "AcrobatController: pythonfmu's runtime %s has no " #name, path);    \
        report(functions, instanceName, message);                                                              \
        return 0;                                                                                              \
    }
#include "loader_functions.h"
#undef FUNCTION
    return 1;
}

static Loader *unwrap(fmi2Component c) {
    Loader *loader = (Loader *)c;
    return loader && loader->magic == MAGIC ? loader : NULL;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Loader *loader = calloc(1, sizeof(Loader));
    if (!loader) {
        report(functions, instanceName, "AcrobatController: out of memory");
        return NULL;
    }
    if (!load_python(functions, instanceName) || !load_runtime(&loader->runtime, functions, instanceName)) {
        free(loader);
        return NULL;
    }
    loader->inner = loader->runtime.fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions,
                                                     visible, loggingOn);
    if (!loader->inner) {
        free(loader);
        return NULL;
    }
    loader->magic = MAGIC;
    return loader;
}

void fmi2FreeInstance(fmi2Component c) {
    Loader *loader = unwrap(c);
    if (!loader) return;
    loader->runtime.fmi2FreeInstance(loader->inner);
    loader->magic = 0;
    free(loader); /* pythonfmu's library stays loaded: unloading an embedded interpreter is not safe */
}

/* every other call: unwrap and forward (arguments as they came) */
#define FORWARD(name, params, args)                                                                            \
    fmi2Status name params {                                                                                   \
        Loader *loader = unwrap(c);                                                                            \
        return loader ? loader->runtime.name args : fmi2Error;                                                 \
    }

FORWARD(fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]),
        (loader->inner, on, n, categories))
FORWARD(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real start, fmi2Boolean sd, fmi2Real stop),
        (loader->inner, td, tol, start, sd, stop))
FORWARD(fmi2EnterInitializationMode, (fmi2Component c), (loader->inner))
FORWARD(fmi2ExitInitializationMode, (fmi2Component c), (loader->inner))
FORWARD(fmi2Terminate, (fmi2Component c), (loader->inner))
FORWARD(fmi2Reset, (fmi2Component c), (loader->inner))
FORWARD(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (loader->inner, vr, n, v))
FORWARD(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (loader->inner, vr, n, v))
FORWARD(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (loader->inner, vr, n, v))
FORWARD(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (loader->inner, vr, n, v))
FORWARD(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (loader->inner, vr, n, v))
FORWARD(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]), (loader->inner, vr, n, v))
FORWARD(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]), (loader->inner, vr, n, v))
FORWARD(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]), (loader->inner, vr, n, v))
FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (loader->inner, s))
FORWARD(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (loader->inner, s))
FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (loader->inner, s))
FORWARD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size), (loader->inner, s, size))
FORWARD(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size), (loader->inner, s, b, size))
FORWARD(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s), (loader->inner, b, size, s))
FORWARD(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference k[],
        size_t nk, const fmi2Real dk[], fmi2Real du[]), (loader->inner, u, nu, k, nk, dk, du))
FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
        const fmi2Real v[]), (loader->inner, vr, n, o, v))
FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
        fmi2Real v[]), (loader->inner, vr, n, o, v))
FORWARD(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior), (loader->inner, t, h, no_prior))
FORWARD(fmi2CancelStep, (fmi2Component c), (loader->inner))
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Status *v), (loader->inner, s, v))
FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Real *v), (loader->inner, s, v))
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Integer *v), (loader->inner, s, v))
FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v), (loader->inner, s, v))
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind s, fmi2String *v), (loader->inner, s, v))
