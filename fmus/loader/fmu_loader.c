/*
 * fmu_loader.c -- the self-starting binary of a PythonFMU-made FMI 2.0 co-simulation FMU (Linux).
 *
 * `cosim build` compiles this file with the system C compiler and installs it as the FMU's
 * binaries/linux64/<id>.so; pythonfmu's own library moves to binaries/linux64/<id>.pythonfmu.so.
 * pythonfmu's library expects the host process to have loaded and started Python already (it has
 * no libpython dependency), so on its own it loads only into a Python process. This loader makes
 * the FMU load into any FMI 2.0 host (a C program, libcosim's C API, ...):
 *
 *   on the first fmi2Instantiate (nothing happens at library load time)
 *   1. if the process already has Python started (Py_IsInitialized found with
 *      dlsym(RTLD_DEFAULT) and true: a Python host such as fmpy), it uses that one and loads
 *      nothing more;
 *   2. else it finds a CPython 3.10+ shared library, in this order:
 *        COSIM_FMU_PYTHON (a python3 executable or a libpython3.X.so; when set, nothing else
 *          is tried), the Python recorded at build time in resources/cosim_python.json,
 *        python3, python3.13 .. python3.10 on PATH (asked for their library), standard
 *        locations (/usr/lib/<arch>, /usr/lib64, /usr/lib, /usr/local/lib);
 *      checks each (loads with RTLD_LOCAL, Py_GetVersion >= 3.10, not free-threaded, its standard
 *      library found), makes the first good one global (RTLD_GLOBAL) and starts it:
 *      Py_SetPythonHome, no site-packages, no PYTHON* environment variables, no bytecode written,
 *      no signal handlers (Py_InitializeEx(0)); then releases the GIL (PyEval_SaveThread).
 *      The interpreter runs until the process exits and is never finalised. Two of our FMUs
 *      (two copies of this loader) starting at once from two threads are serialised by an
 *      advisory lock on the library file;
 *   3. loads pythonfmu's library (RTLD_LOCAL; it resolves Python from the global scope) and
 *      forwards every fmi2* call to it through the loader's own component (see "instances"
 *      below: the FMI 2.0 state machine after a failure), and finalizePythonInterpreter.
 *      The loader never takes or releases the GIL around forwarded calls (pythonfmu does), so
 *      calls may come from any thread. fmi2GetVersion and fmi2GetTypesPlatform are answered
 *      here ("2.0", "default"); the resource location is passed on as a plain file:// path
 *      (any file: URI form accepted, <root>/resources next to this binary when it names no
 *      folder).
 *
 * Failures (no Python, too old, broken bundle) make fmi2Instantiate return NULL after a message
 * to the host's logger naming what is missing and COSIM_FMU_PYTHON; never an abort. pythonfmu
 * 0.7 logs only with debug logging on, even its reason for failing, so it is always
 * instantiated with logging on and the loader filters what reaches the host. Set
 * COSIM_FMU_DEBUG=1 to also print every candidate tried to stderr.
 *
 * Exit: pythonfmu 0.7 releases its static std::shared_ptr<PyState> twice at process exit (the
 * C++ static destructor, then its destructor function calls finalizePythonInterpreter on the
 * destroyed pointer): a use after free that sometimes aborts the process. After loading
 * pythonfmu's library the loader registers an exit handler (atexit, so it runs before that
 * library's static destructors, which were registered earlier; and at dlclose of the loader)
 * that calls finalizePythonInterpreter once (both later releases then find an empty pointer) and
 * unloads pythonfmu's library.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <pthread.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include <wchar.h>

#define EXPORT __attribute__((visibility("default")))
#define MIN_MINOR 10      /* oldest CPython 3.x accepted */
#define NEWEST_MINOR 13   /* newest CPython 3.x tried in standard locations and on PATH */
#define OVERRIDE_VAR "COSIM_FMU_PYTHON"
#define DEBUG_VAR "COSIM_FMU_DEBUG"

extern char **environ;

/* ------------------------------------------------------------------ FMI 2.0 types */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* What a function may do to an instance, for the FMI 2.0 state machine (section 4.2.4). */
typedef enum {
    K_GET,        /* fmi2Get{Real,Integer,Boolean,String}: allowed after an error (values for debugging) */
    K_STATUS,     /* fmi2Get*Status: no Python code runs; always forwarded */
    K_STATE_READ, /* fmi2GetFMUstate, fmi2FreeFMUstate, (de)serialisation: allowed after a failed step */
    K_SET_STATE,  /* fmi2SetFMUstate: allowed after an error; restores a good state */
    K_TERMINATE,  /* fmi2Terminate: allowed after a failed step */
    K_STEP,       /* fmi2DoStep: fmi2Discard means the step failed */
    K_OTHER       /* set-up, initialisation, fmi2Set*, ...: only in a good state */
} Kind;

/* Every forwarded function returning fmi2Status, except fmi2SetDebugLogging and fmi2Reset:
 * (name, parameters, arguments, kind). */
#define FMI2_STATUS_FUNCTIONS(X)                                                                    \
    X(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,      \
                            fmi2Boolean stopDef, fmi2Real stop), (c, tolDef, tol, start, stopDef, stop), K_OTHER) \
    X(fmi2EnterInitializationMode, (fmi2Component c), (c), K_OTHER)                                 \
    X(fmi2ExitInitializationMode, (fmi2Component c), (c), K_OTHER)                                  \
    X(fmi2Terminate, (fmi2Component c), (c), K_TERMINATE)                                           \
    X(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v), K_GET) \
    X(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (c, vr, n, v), K_GET) \
    X(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (c, vr, n, v), K_GET) \
    X(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (c, vr, n, v), K_GET) \
    X(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (c, vr, n, v), K_OTHER) \
    X(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]), (c, vr, n, v), K_OTHER) \
    X(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]), (c, vr, n, v), K_OTHER) \
    X(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]), (c, vr, n, v), K_OTHER) \
    X(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s), K_STATE_READ)                    \
    X(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s), K_SET_STATE)                      \
    X(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s), K_STATE_READ)                   \
    X(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size), (c, s, size), K_STATE_READ) \
    X(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size), (c, s, b, size), K_STATE_READ) \
    X(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s), (c, b, size, s), K_STATE_READ) \
    X(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,      \
                                     const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], \
                                     fmi2Real dz[]), (c, u, nu, z, nz, dv, dz), K_OTHER)           \
    X(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,       \
                                    const fmi2Integer order[], const fmi2Real v[]), (c, vr, n, order, v), K_OTHER) \
    X(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,      \
                                     const fmi2Integer order[], fmi2Real v[]), (c, vr, n, order, v), K_GET) \
    X(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet), (c, t, h, noSet), K_STEP) \
    X(fmi2CancelStep, (fmi2Component c), (c), K_OTHER)                                              \
    X(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (c, k, v), K_STATUS) \
    X(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v), K_STATUS) \
    X(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (c, k, v), K_STATUS) \
    X(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v), K_STATUS) \
    X(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (c, k, v), K_STATUS)

typedef fmi2Status (*set_debug_logging_t)(fmi2Component, fmi2Boolean, size_t, const fmi2String[]);
typedef fmi2Status (*reset_t)(fmi2Component);
typedef fmi2Component (*instantiate_t)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                       const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef void (*free_instance_t)(fmi2Component);
typedef void (*finalize_t)(void);

/* ------------------------------------------------------------------ state */
#define DECLARE_POINTER(name, params, args, kind) static fmi2Status (*p_##name) params;
FMI2_STATUS_FUNCTIONS(DECLARE_POINTER)
static set_debug_logging_t p_fmi2SetDebugLogging;
static reset_t p_fmi2Reset;
static instantiate_t p_fmi2Instantiate;
static free_instance_t p_fmi2FreeInstance;
static finalize_t p_finalize;

static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static void *g_inner;          /* pythonfmu's library */
static void *g_python;         /* libpython we loaded (NULL: the host's) */
static int g_python_ready;     /* Python is started in this process */
static int g_exit_registered;
static volatile int g_unloaded; /* the exit/unload handler has run */

/* ------------------------------------------------------------------ messages */
typedef struct {
    const fmi2CallbackFunctions *cb;
    const char *instance;
    int logging_on;
    char trace[8192];  /* candidates tried, one line each */
} Ctx;

static int debug_on(void) {
    const char *d = getenv(DEBUG_VAR);
    return d && *d && strcmp(d, "0") != 0;
}

static void say(Ctx *ctx, fmi2Status status, const char *fmt, ...) {
    char msg[12288];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (status == fmi2OK && !ctx->logging_on && !debug_on()) return;
    if (ctx->cb && ctx->cb->logger)
        ctx->cb->logger(ctx->cb->componentEnvironment, ctx->instance ? ctx->instance : "",
                        status, status == fmi2OK ? "logAll" : "logStatusError", "%s", msg);
    if (!(ctx->cb && ctx->cb->logger) || debug_on())
        fprintf(stderr, "[cosim FMU loader] %s: %s\n", status == fmi2OK ? "info" : "error", msg);
}

static void trace(Ctx *ctx, const char *fmt, ...) {
    size_t used = strlen(ctx->trace);
    va_list ap;
    if (used + 2 >= sizeof ctx->trace) return;
    va_start(ap, fmt);
    vsnprintf(ctx->trace + used, sizeof ctx->trace - used - 1, fmt, ap);
    va_end(ap);
    strncat(ctx->trace, "\n", sizeof ctx->trace - strlen(ctx->trace) - 1);
    if (debug_on()) fprintf(stderr, "[cosim FMU loader] tried %s", ctx->trace + used);
}

/* ------------------------------------------------------------------ small helpers */
static int is_file(const char *p) {
    struct stat st;
    return p && *p && stat(p, &st) == 0 && S_ISREG(st.st_mode);
}

static int is_dir(const char *p) {
    struct stat st;
    return p && *p && stat(p, &st) == 0 && S_ISDIR(st.st_mode);
}

static void dirname_inplace(char *p) {
    char *s = strrchr(p, '/');
    if (s == p) p[1] = '\0';
    else if (s) *s = '\0';
    else strcpy(p, ".");
}

/* This library's own path (as the host loaded it). */
static int self_path(char *out, size_t n) {
    Dl_info info;
    if (!dladdr((void *)&self_path, &info) || !info.dli_fname) return 0;
    if (!realpath(info.dli_fname, out)) snprintf(out, n, "%s", info.dli_fname);
    return 1;
}

/* Decode a file: URI (file:///p, file://localhost/p, file:/p) or a plain path into out. */
static int uri_to_path(const char *uri, char *out, size_t n) {
    const char *p = uri;
    size_t k = 0;
    if (!uri || !*uri) return 0;
    if (strncmp(p, "file:", 5) == 0) {
        p += 5;
        if (strncmp(p, "//localhost/", 12) == 0) p += 11;
        else if (strncmp(p, "///", 3) == 0) p += 2;
        else if (strncmp(p, "//", 2) == 0) return 0;   /* a remote host */
    }
    for (; *p && k + 1 < n; p++) {
        if (p[0] == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            char *end;
            long v = strtol(hex, &end, 16);
            if (*end == '\0') { out[k++] = (char)v; p += 2; continue; }
        }
        out[k++] = *p;
    }
    out[k] = '\0';
    while (k > 1 && out[k - 1] == '/') out[--k] = '\0';
    return k > 0;
}

/* The value of "key" in a flat JSON object of strings (our cosim_python.json). */
static int json_string(const char *text, const char *key, char *out, size_t n) {
    char pat[64];
    const char *p;
    size_t k = 0;
    snprintf(pat, sizeof pat, "\"%s\"", key);
    p = strstr(text, pat);
    if (!p) return 0;
    p += strlen(pat);
    while (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r' || *p == ':') p++;
    if (*p++ != '"') return 0;
    for (; *p && *p != '"' && k + 1 < n; p++) {
        if (*p == '\\' && p[1]) {
            p++;
            switch (*p) {
            case 'n': out[k++] = '\n'; break;
            case 't': out[k++] = '\t'; break;
            case 'u': {
                char hex[5] = {0};
                strncpy(hex, p + 1, 4);
                out[k++] = (char)strtol(hex, NULL, 16);   /* ASCII escapes only (ensure_ascii off) */
                p += strlen(hex);
                break;
            }
            default: out[k++] = *p;   /* \" \\ \/ */
            }
        } else {
            out[k++] = *p;
        }
    }
    out[k] = '\0';
    return *p == '"';
}

static char *read_text(const char *path) {
    FILE *f = fopen(path, "rb");
    char *buf;
    long len;
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    len = ftell(f);
    fseek(f, 0, SEEK_SET);
    buf = len >= 0 && len < (1 << 20) ? malloc((size_t)len + 1) : NULL;
    if (buf) buf[fread(buf, 1, (size_t)len, f)] = '\0';
    fclose(f);
    return buf;
}

/* ------------------------------------------------------------------ finding Python */
typedef struct {
    char source[PATH_MAX + 64];  /* where the candidate came from, for messages */
    char library[PATH_MAX];
    char home[2 * PATH_MAX + 2]; /* PYTHONHOME form: prefix[:exec_prefix]; empty = derive */
    char executable[PATH_MAX];
} Candidate;

/* What a python executable says about itself (runs it: python -I -S -c ...). */
static const char QUERY[] =
    "import os,sys,sysconfig as s\n"
    "g=lambda k:s.get_config_var(k) or ''\n"
    "L=''\n"
    "for d in (g('LIBDIR'),os.path.join(g('LIBDIR'),g('MULTIARCH'))):\n"
    " for n in (g('INSTSONAME'),g('LDLIBRARY')):\n"
    "  p=os.path.join(d,n)\n"
    "  if g('Py_ENABLE_SHARED') and n.startswith('libpython') and '.so' in n and os.path.isfile(p) and not L:L=p\n"
    "h=sys.base_prefix if sys.base_prefix==sys.base_exec_prefix else sys.base_prefix+':'+sys.base_exec_prefix\n"
    "print('version=%d.%d'%sys.version_info[:2]);print('library='+L);print('home='+h)\n"
    "print('executable='+(getattr(sys,'_base_executable','') or sys.executable))\n";

static int line_value(const char *text, const char *key, char *out, size_t n) {
    const char *p = text;
    size_t kl = strlen(key);
    while (p && *p) {
        if (strncmp(p, key, kl) == 0 && p[kl] == '=') {
            const char *e = strchr(p + kl + 1, '\n');
            size_t len = e ? (size_t)(e - p - kl - 1) : strlen(p + kl + 1);
            if (len >= n) return 0;
            memcpy(out, p + kl + 1, len);
            out[len] = '\0';
            return 1;
        }
        p = strchr(p, '\n');
        if (p) p++;
    }
    return 0;
}

/* Run `exe -I -S -c QUERY` and fill c (library may stay empty: no shared library). */
static int query_executable(Ctx *ctx, const char *exe, Candidate *c) {
    int fd[2];
    pid_t pid;
    char out[4 * PATH_MAX + 256];
    size_t got = 0;
    ssize_t r;
    char *argv[] = {(char *)exe, "-I", "-S", "-c", (char *)QUERY, NULL};
    posix_spawn_file_actions_t fa;
    if (pipe(fd) != 0) return 0;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_adddup2(&fa, fd[1], 1);
    posix_spawn_file_actions_addclose(&fa, fd[0]);
    if (posix_spawn(&pid, exe, &fa, NULL, argv, environ) != 0) {
        posix_spawn_file_actions_destroy(&fa);
        close(fd[0]);
        close(fd[1]);
        trace(ctx, "%s: cannot run it (%s)", c->source, strerror(errno));
        return 0;
    }
    posix_spawn_file_actions_destroy(&fa);
    close(fd[1]);
    while (got + 1 < sizeof out && (r = read(fd[0], out + got, sizeof out - got - 1)) != 0) {
        if (r < 0) { if (errno == EINTR) continue; break; }
        got += (size_t)r;
    }
    out[got] = '\0';
    close(fd[0]);
    while (waitpid(pid, NULL, 0) < 0 && errno == EINTR) {}
    if (!line_value(out, "home", c->home, sizeof c->home)) {
        trace(ctx, "%s: it did not answer as a CPython 3 interpreter", c->source);
        return 0;
    }
    line_value(out, "library", c->library, sizeof c->library);
    line_value(out, "executable", c->executable, sizeof c->executable);
    if (!c->library[0]) {
        char v[32] = "";
        line_value(out, "version", v, sizeof v);
        trace(ctx, "%s: Python %s without a shared libpython (built without --enable-shared)",
              c->source, v);
        return 0;
    }
    return 1;
}

/* The standard library folder of Python 3.minor under prefix (home's first part), or 0. */
static int stdlib_dir(const char *home, int minor, char *out, size_t n) {
    char prefix[PATH_MAX], probe[PATH_MAX + 64];
    const char *libdirs[] = {"lib", "lib64"};
    size_t i;
    snprintf(prefix, sizeof prefix, "%s", home);
    if (strchr(prefix, ':')) *strchr(prefix, ':') = '\0';
    for (i = 0; i < 2; i++) {
        snprintf(out, n, "%s/%s/python3.%d", prefix, libdirs[i], minor);
        snprintf(probe, sizeof probe, "%s/encodings/__init__.py", out);
        if (is_file(probe)) {
            snprintf(probe, sizeof probe, "%s/os.py", out);
            if (is_file(probe)) return 1;
        }
    }
    return 0;
}

/* home for a libpython found without one: the prefix above its folder holding lib/python3.X. */
static int derive_home(const char *library, int minor, char *home, size_t n) {
    char dir[PATH_MAX], std[PATH_MAX + 32];
    int up;
    if (!realpath(library, dir)) snprintf(dir, sizeof dir, "%s", library);
    dirname_inplace(dir);
    for (up = 0; up < 3; up++) {
        dirname_inplace(dir);
        if (stdlib_dir(dir, minor, std, sizeof std)) {
            snprintf(home, n, "%s", dir);
            return 1;
        }
    }
    return 0;
}

static int python_minor(const char *version, int *major, int *minor) {
    return version && sscanf(version, "%d.%d", major, minor) == 2;
}

static Candidate g_used;   /* the libpython chosen */

/* Load, check and make global one candidate library; 1 on success (g_python, g_used set). */
static int try_library(Ctx *ctx, Candidate *c) {
    void *h;
    const char *(*get_version)(void);
    const char *version;
    int major = 0, minor = 0;
    char std[PATH_MAX + 32];
    if (!is_file(c->library)) {
        trace(ctx, "%s: %s does not exist", c->source, c->library);
        return 0;
    }
    h = dlopen(c->library, RTLD_NOW | RTLD_LOCAL);
    if (!h) {
        trace(ctx, "%s: cannot load %s (%s)", c->source, c->library, dlerror());
        return 0;
    }
    get_version = (const char *(*)(void))dlsym(h, "Py_GetVersion");
    version = get_version ? get_version() : NULL;
    if (!python_minor(version, &major, &minor) || !dlsym(h, "Py_InitializeEx")) {
        trace(ctx, "%s: %s is not a CPython library", c->source, c->library);
        dlclose(h);
        return 0;
    }
    if (major != 3 || minor < MIN_MINOR) {
        trace(ctx, "%s: %s is Python %d.%d, too old (the FMU needs CPython 3.%d or newer)",
              c->source, c->library, major, minor, MIN_MINOR);
        dlclose(h);
        return 0;
    }
    if (strstr(version, "free-threading")) {
        trace(ctx, "%s: %s is a free-threaded build (not supported; use the default build)",
              c->source, c->library);
        dlclose(h);
        return 0;
    }
    if (!c->home[0] && !derive_home(c->library, minor, c->home, sizeof c->home)) {
        trace(ctx, "%s: %s is Python %d.%d but its standard library (lib/python3.%d/os.py above "
              "it) was not found", c->source, c->library, major, minor, minor);
        dlclose(h);
        return 0;
    }
    if (!stdlib_dir(c->home, minor, std, sizeof std)) {
        trace(ctx, "%s: %s is Python %d.%d but its home %s has no lib/python3.%d/os.py",
              c->source, c->library, major, minor, c->home, minor);
        dlclose(h);
        return 0;
    }
    g_python = dlopen(c->library, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD);
    dlclose(h);
    if (!g_python) {
        trace(ctx, "%s: cannot make %s global (%s)", c->source, c->library, dlerror());
        return 0;
    }
    trace(ctx, "%s: %s, Python %d.%d, home %s: used", c->source, c->library, major, minor, c->home);
    g_used = *c;
    return 1;
}

/* Find python3.X on PATH (first match), into out. */
static int on_path(const char *name, char *out, size_t n) {
    const char *path = getenv("PATH");
    while (path && *path) {
        const char *e = strchr(path, ':');
        size_t len = e ? (size_t)(e - path) : strlen(path);
        if (len > 0 && len + strlen(name) + 2 < n) {
            snprintf(out, n, "%.*s/%s", (int)len, path, name);
            if (access(out, X_OK) == 0 && is_file(out)) return 1;
        }
        path = e ? e + 1 : NULL;
    }
    return 0;
}

static int looks_like_library(const char *p) {
    const char *base = strrchr(p, '/');
    base = base ? base + 1 : p;
    return strncmp(base, "libpython", 9) == 0 || strstr(base, ".so") != NULL;
}

static int from_override(Ctx *ctx, const char *value) {
    Candidate c;
    memset(&c, 0, sizeof c);
    snprintf(c.source, sizeof c.source, "%s=%s", OVERRIDE_VAR, value);
    if (looks_like_library(value)) {
        snprintf(c.library, sizeof c.library, "%s", value);
        return try_library(ctx, &c);
    }
    if (!is_file(value) || access(value, X_OK) != 0) {
        trace(ctx, "%s: no such executable file", c.source);
        return 0;
    }
    return query_executable(ctx, value, &c) && try_library(ctx, &c);
}

static int from_record(Ctx *ctx, const char *resources) {
    Candidate c;
    char path[PATH_MAX + 32];
    char *text;
    int ok;
    memset(&c, 0, sizeof c);
    snprintf(path, sizeof path, "%s/cosim_python.json", resources);
    snprintf(c.source, sizeof c.source, "recorded at build (%s)", path);
    text = read_text(path);
    if (!text) {
        trace(ctx, "%s: missing", c.source);
        return 0;
    }
    ok = json_string(text, "library", c.library, sizeof c.library) && c.library[0];
    json_string(text, "home", c.home, sizeof c.home);
    json_string(text, "executable", c.executable, sizeof c.executable);
    free(text);
    if (!ok) {
        trace(ctx, "%s: no shared libpython recorded", c.source);
        return 0;
    }
    return try_library(ctx, &c);
}

static int from_path(Ctx *ctx) {
    char name[32], exe[PATH_MAX];
    int minor;
    for (minor = 0; minor <= NEWEST_MINOR; minor = minor ? minor - 1 : NEWEST_MINOR) {
        Candidate c;
        if (minor && minor < MIN_MINOR) break;
        if (minor) snprintf(name, sizeof name, "python3.%d", minor);
        else snprintf(name, sizeof name, "python3");
        if (!on_path(name, exe, sizeof exe)) {
            if (!minor) trace(ctx, "python3 on PATH: none");
            continue;
        }
        memset(&c, 0, sizeof c);
        snprintf(c.source, sizeof c.source, "%s on PATH (%s)", name, exe);
        if (query_executable(ctx, exe, &c) && try_library(ctx, &c)) return 1;
    }
    return 0;
}

static int from_standard_locations(Ctx *ctx) {
    const char *dirs[] = {"/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib64",
                          "/usr/lib", "/usr/local/lib"};
    const char *names[] = {"libpython3.%d.so.1.0", "libpython3.%d.so"};
    size_t d, k;
    int minor;
    for (minor = NEWEST_MINOR; minor >= MIN_MINOR; minor--)
        for (d = 0; d < sizeof dirs / sizeof *dirs; d++)
            for (k = 0; k < 2; k++) {
                Candidate c;
                char name[64];
                memset(&c, 0, sizeof c);
                snprintf(name, sizeof name, names[k], minor);
                snprintf(c.library, sizeof c.library, "%s/%s", dirs[d], name);
                if (!is_file(c.library)) continue;
                snprintf(c.source, sizeof c.source, "standard location");
                if (try_library(ctx, &c)) return 1;
            }
    trace(ctx, "standard locations (%s, ... /usr/local/lib; 3.%d .. 3.%d): no usable libpython",
          dirs[0], MIN_MINOR, NEWEST_MINOR);
    return 0;
}

/* Start the interpreter of g_python: isolated, no site, no bytecode, no signal handlers. */
static int start_python(Ctx *ctx, const Candidate *c) {
    void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(g_python, "Py_SetPythonHome");
    void (*set_name)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(g_python, "Py_SetProgramName");
    wchar_t *(*decode)(const char *, size_t *) =
        (wchar_t * (*)(const char *, size_t *))dlsym(g_python, "Py_DecodeLocale");
    void (*init)(int) = (void (*)(int))dlsym(g_python, "Py_InitializeEx");
    int (*is_init)(void) = (int (*)(void))dlsym(g_python, "Py_IsInitialized");
    void *(*save)(void) = (void *(*)(void))dlsym(g_python, "PyEval_SaveThread");
    const char *flags[] = {"Py_NoSiteFlag", "Py_IgnoreEnvironmentFlag", "Py_NoUserSiteDirectory",
                           "Py_DontWriteBytecodeFlag"};
    static wchar_t *home_w, *name_w;   /* Python keeps the pointers: never freed */
    size_t i;
    if (!init || !is_init || !save || !decode || !set_home) {
        say(ctx, fmi2Error, "%s lacks the Python C-API functions needed to start it", c->library);
        return 0;
    }
    if (is_init()) return 1;           /* someone started it meanwhile */
    for (i = 0; i < sizeof flags / sizeof *flags; i++) {
        int *flag = (int *)dlsym(g_python, flags[i]);
        if (flag) *flag = 1;
    }
    home_w = decode(c->home, NULL);
    if (!home_w) {
        say(ctx, fmi2Error, "cannot decode the Python home %s", c->home);
        return 0;
    }
    set_home(home_w);
    if (set_name && c->executable[0] && (name_w = decode(c->executable, NULL)) != NULL) set_name(name_w);
    init(0);
    if (!is_init()) {
        say(ctx, fmi2Error, "Py_InitializeEx failed for %s (home %s)", c->library, c->home);
        return 0;
    }
    save();                            /* release the GIL: pythonfmu takes it on every call */
    return 1;
}

/* Make sure Python runs in this process; 1 on success. */
static int ensure_python(Ctx *ctx, const char *resources) {
    int (*is_init)(void);
    const char *override = getenv(OVERRIDE_VAR);
    Dl_info info;
    if (g_python_ready) return 1;
    *(void **)&is_init = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (is_init && is_init()) {        /* a Python host (fmpy, ...): use its interpreter */
        snprintf(g_used.source, sizeof g_used.source, "the Python already running in the host process");
        say(ctx, fmi2OK, "using %s", g_used.source);
        g_python_ready = 1;
        return 1;
    }
    if (is_init && dladdr(*(void **)&is_init, &info) && info.dli_fname) {
        /* a libpython is loaded globally but not started: it is the only one we may use */
        Candidate c;
        memset(&c, 0, sizeof c);
        snprintf(c.source, sizeof c.source, "libpython already loaded in the host process");
        snprintf(c.library, sizeof c.library, "%s", info.dli_fname);
        if (!try_library(ctx, &c)) goto none;
    } else if (override && *override) {
        if (!from_override(ctx, override)) goto none;
    } else if (!from_record(ctx, resources) && !from_path(ctx) && !from_standard_locations(ctx)) {
        goto none;
    }
    {   /* two of our FMUs (two loader copies) may get here at once from two threads: an
         * advisory lock on the library file makes "started yet? else start it" one step */
        int fd = open(g_used.library, O_RDONLY | O_CLOEXEC), ok;
        if (fd >= 0) flock(fd, LOCK_EX);
        ok = start_python(ctx, &g_used);
        if (fd >= 0) {
            flock(fd, LOCK_UN);
            close(fd);
        }
        if (!ok) return 0;
    }
    say(ctx, fmi2OK, "started Python %s (home %s; from %s)", g_used.library, g_used.home, g_used.source);
    g_python_ready = 1;
    return 1;
none:
    if (override && *override)
        say(ctx, fmi2Error,
            "cannot start Python for this FMU: %s is set, so only it was tried, and it is not a "
            "usable CPython 3.%d+ shared library:\n%s"
            "Set %s to a python3 executable (of a CPython 3.%d or newer built with its shared "
            "library) or to a libpython3.X.so file, or unset it to search (see docs/fmus.md).",
            OVERRIDE_VAR, MIN_MINOR, ctx->trace, OVERRIDE_VAR, MIN_MINOR);
    else
        say(ctx, fmi2Error,
            "cannot start Python for this FMU: no usable CPython 3.%d+ shared library "
            "(libpython3.X.so) was found. Tried:\n%s"
            "Install a CPython 3.%d or newer with its shared library (Debian/Ubuntu: apt-get "
            "install libpython3.11) or point the FMU at one: set %s to a python3 executable or to "
            "a libpython3.X.so file (see docs/fmus.md).",
            MIN_MINOR, ctx->trace, MIN_MINOR, OVERRIDE_VAR);
    return 0;
}

/* ------------------------------------------------------------------ pythonfmu's library */
static void clear_pointers(void) {
#define CLEAR_POINTER(name, params, args, kind) p_##name = NULL;
    FMI2_STATUS_FUNCTIONS(CLEAR_POINTER)
    p_fmi2SetDebugLogging = NULL;
    p_fmi2Reset = NULL;
    p_fmi2Instantiate = NULL;
    p_fmi2FreeInstance = NULL;
    p_finalize = NULL;
}

/* At exit (before pythonfmu's static destructors) or when the loader is unloaded. */
static void release_inner(void) {
    void *h = g_inner;
    g_unloaded = 1;
    if (!h) return;
    if (p_finalize) p_finalize();      /* drop pythonfmu's static PyState reference once */
    clear_pointers();
    g_inner = NULL;
    dlclose(h);
}

static int ensure_inner(Ctx *ctx, const char *path) {
    void *h;
    const char *missing = NULL;
    if (g_inner) return 1;
    h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!h) {
        say(ctx, fmi2Error, "cannot load pythonfmu's library %s: %s", path, dlerror());
        return 0;
    }
#define RESOLVE(name, params, args, kind) \
    if (!(*(void **)&p_##name = dlsym(h, #name)) && !missing) missing = #name;
    FMI2_STATUS_FUNCTIONS(RESOLVE)
    RESOLVE(fmi2SetDebugLogging, , , )
    RESOLVE(fmi2Reset, , , )
    RESOLVE(fmi2Instantiate, , , )
    RESOLVE(fmi2FreeInstance, , , )
    *(void **)&p_finalize = dlsym(h, "finalizePythonInterpreter");
    if (missing) {
        say(ctx, fmi2Error, "broken FMU: %s does not export %s", path, missing);
        clear_pointers();
        dlclose(h);
        return 0;
    }
    g_inner = h;
    if (!g_exit_registered) {
        /* registered after pythonfmu's static destructors, so it runs before them */
        atexit(release_inner);
        g_exit_registered = 1;
    }
    return 1;
}

/* ------------------------------------------------------------------ instances */
/* The component the host gets is the loader's own Instance, wrapping pythonfmu's. It keeps the
 * instance's place in FMI 2.0's state machine, so that calls after a failure return the
 * documented status without reaching pythonfmu (and Python) at all:
 *
 *   - pythonfmu's fmi2Fatal means a Python exception escaped into pythonfmu 0.7, which then
 *     released the instance's Python objects (its handle_py_exception) while keeping the
 *     pointers: any further call into that instance, fmi2FreeInstance included, uses freed
 *     memory. The instance becomes BROKEN: never called again (fmi2FreeInstance frees only the
 *     loader's part; fmi2Reset makes a new pythonfmu instance); the host gets fmi2Error, since
 *     the other instances are unharmed (fmi2Fatal is for "all instances corrupted");
 *   - fmi2Error, or a message of status fmi2Error or worse logged by the FMU's Python code during
 *     a call that pythonfmu answered fmi2OK (the FMU's way to fail a call without raising): the
 *     instance is in ERROR; only fmi2Get*, fmi2Get*Status, the FMU-state functions, fmi2Reset,
 *     fmi2SetDebugLogging and fmi2FreeInstance are forwarded, the rest return fmi2Error;
 *   - fmi2Discard from fmi2DoStep: STEP_FAILED; fmi2Terminate is allowed as well; fmi2DoStep or
 *     fmi2Set* return fmi2Error (and the instance is in ERROR);
 *   - fmi2SetFMUstate or fmi2Reset returning fmi2OK bring it back to a good state.
 *
 * pythonfmu is always instantiated with logging on (else it drops even its errors); the relay
 * logger passes its messages to the host's logger, all of them when the host asked for logging
 * (fmi2Instantiate's loggingOn, fmi2SetDebugLogging), else those of status fmi2Warning or worse. */
#define INSTANCE_MAGIC 0x636f736du   /* "cosm" */
#define MAX_REPEATED 10              /* error messages relayed after a failure (a host may go on
                                      * reading outputs every step) */
typedef enum { P_GOOD, P_STEP_FAILED, P_ERROR, P_BROKEN } Phase;

typedef struct {
    unsigned magic;
    fmi2Component inner;          /* pythonfmu's component */
    Phase phase;
    fmi2CallbackFunctions host;   /* the host's callbacks */
    fmi2CallbackFunctions relay;  /* the ones pythonfmu gets: relay_logger, this instance */
    int host_logging;             /* the host wants every message */
    fmi2Status logged;            /* worst status logged during the current call */
    unsigned refused;             /* calls refused since the failure (the first is logged) */
    unsigned repeated;            /* error messages relayed since the failure */
    char failure[160];            /* which call failed, for messages */
    char *name, *guid, *uri;      /* for fmi2Reset of a BROKEN instance */
    fmi2Boolean visible;
} Instance;

static void relay_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                         fmi2String category, fmi2String message, ...) {
    Instance *I = (Instance *)env;
    char text[8192];
    va_list ap;
    if (!message) return;
    if (status > I->logged && status <= fmi2Fatal) I->logged = status;
    if (!I->host_logging && status < fmi2Warning) return;
    if (I->phase != P_GOOD && status >= fmi2Error && ++I->repeated > MAX_REPEATED) {
        if (I->repeated == MAX_REPEATED + 1)
            I->host.logger(I->host.componentEnvironment, instance ? instance : "", status,
                           "logStatusError", "further errors of this instance are not logged "
                           "until fmi2Reset or fmi2SetFMUstate");
        return;
    }
    va_start(ap, message);
    vsnprintf(text, sizeof text, message, ap);
    va_end(ap);
    I->host.logger(I->host.componentEnvironment, instance ? instance : "", status,
                   category && *category ? category : "logAll", "%s", text);
}

static void tell(Instance *I, fmi2Status status, const char *fmt, ...) {
    char text[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    I->host.logger(I->host.componentEnvironment, I->name ? I->name : "", status, "logStatusError",
                   "%s", text);
}

static Instance *as_instance(fmi2Component c) {
    Instance *I = (Instance *)c;
    return I && I->magic == INSTANCE_MAGIC ? I : NULL;
}

static const char *phase_text(Phase p) {
    return p == P_BROKEN ? "its Python code raised an exception (fmi2Fatal from pythonfmu)"
         : p == P_STEP_FAILED ? "the step failed (fmi2Discard)" : "it returned fmi2Error";
}

/* May `name` (of `kind`) be forwarded in the instance's phase? Else log (once) and refuse. */
static int allowed(Instance *I, Kind kind, const char *name) {
    int ok;
    switch (I->phase) {
    case P_GOOD: return 1;
    case P_STEP_FAILED:
        ok = kind == K_GET || kind == K_STATUS || kind == K_STATE_READ || kind == K_SET_STATE ||
             kind == K_TERMINATE;
        break;
    case P_ERROR:
        ok = kind == K_GET || kind == K_STATUS || kind == K_STATE_READ || kind == K_SET_STATE;
        break;
    default: ok = kind == K_STATUS; break;
    }
    if (ok) return 1;
    if (I->refused++ == 0)
        tell(I, fmi2Error, "%s refused (fmi2Error): after %s, %s; FMI 2.0 allows only fmi2Get*, "
             "fmi2SetFMUstate, fmi2Reset and fmi2FreeInstance now (further refused calls are not "
             "logged)", name, I->failure, phase_text(I->phase));
    if (I->phase == P_STEP_FAILED) I->phase = P_ERROR;
    return 0;
}

static void fail(Instance *I, Phase phase, const char *name) {
    I->phase = phase;
    I->refused = 0;
    I->repeated = 0;
    snprintf(I->failure, sizeof I->failure, "%s", name);
}

/* The status the host gets for pythonfmu's `s`, and the instance's next phase. */
static fmi2Status settle(Instance *I, Kind kind, const char *name, fmi2Status s) {
    if (s == fmi2Fatal) {
        fail(I, P_BROKEN, name);
        tell(I, fmi2Error, "%s failed: the FMU's Python code raised an exception (the message "
             "before this one); this instance is not called again (fmi2Reset makes a new one)", name);
        return fmi2Error;
    }
    if (s == fmi2Error || (s <= fmi2Warning && I->logged >= fmi2Error && kind != K_STATUS)) {
        if (I->phase == P_GOOD || I->phase == P_STEP_FAILED) fail(I, P_ERROR, name);
        return fmi2Error;
    }
    if (kind == K_STEP && s == fmi2Discard) {
        fail(I, P_STEP_FAILED, name);
        return s;
    }
    if (kind == K_SET_STATE && s <= fmi2Warning) I->phase = P_GOOD;
    return s;
}

static char *copy_text(const char *s) { return strdup(s ? s : ""); }

static fmi2Component make_inner(Instance *I) {
    I->logged = fmi2OK;
    return p_fmi2Instantiate(I->name, fmi2CoSimulation, I->guid, I->uri, &I->relay, I->visible, 1);
}

static void free_instance(Instance *I) {
    I->magic = 0;
    free(I->name);
    free(I->guid);
    free(I->uri);
    free(I);
}

/* ------------------------------------------------------------------ exported FMI functions */
EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                                     fmi2String resourceLocation,
                                     const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                     fmi2Boolean loggingOn) {
    static Ctx ctx;                    /* large; used under g_lock only */
    char self[PATH_MAX], dir[PATH_MAX], id[PATH_MAX], inner[2 * PATH_MAX + 32];
    char resources[PATH_MAX], given[PATH_MAX], probe[PATH_MAX + 32], uri[PATH_MAX + 8];
    const char *base;
    char *dot;
    int ok;
    Instance *I;
    Ctx early;
    memset(&early, 0, sizeof early);
    early.cb = functions;
    early.instance = instanceName;
    early.logging_on = loggingOn;
    if (!functions || !functions->logger) {
        fprintf(stderr, "[cosim FMU loader] error: fmi2Instantiate needs callback functions with "
                "a logger (FMI 2.0, section 2.1.5)\n");
        return NULL;
    }
    if (g_unloaded) {
        say(&early, fmi2Error, "fmi2Instantiate called while the FMU library is being unloaded");
        return NULL;
    }
    if (!self_path(self, sizeof self)) {
        say(&early, fmi2Error, "the FMU library cannot find its own file (dladdr failed)");
        return NULL;
    }
    base = strrchr(self, '/') ? strrchr(self, '/') + 1 : self;
    snprintf(id, sizeof id, "%s", base);
    if ((dot = strstr(id, ".so")) != NULL) *dot = '\0';
    snprintf(dir, sizeof dir, "%s", self);
    dirname_inplace(dir);
    snprintf(inner, sizeof inner, "%s/%s.pythonfmu.so", dir, id);
    if (uri_to_path(resourceLocation, given, sizeof given) && is_dir(given)) {
        snprintf(resources, sizeof resources, "%s", given);
    } else {                           /* <root>/binaries/linux64/<id>.so -> <root>/resources */
        snprintf(resources, sizeof resources, "%s", dir);
        dirname_inplace(resources);
        dirname_inplace(resources);
        strncat(resources, "/resources", sizeof resources - strlen(resources) - 1);
    }
    if (!is_file(inner)) {
        say(&early, fmi2Error, "broken FMU: pythonfmu's library %s is missing (rebuild the FMU: "
            "cosim build --force)", inner);
        return NULL;
    }
    snprintf(probe, sizeof probe, "%s/slavemodule.txt", resources);
    if (!is_file(probe)) {
        say(&early, fmi2Error, "broken FMU: %s is missing (fmuResourceLocation %s); the FMU's "
            "resources folder must hold the Python sources", probe,
            resourceLocation ? resourceLocation : "(null)");
        return NULL;
    }
    pthread_mutex_lock(&g_lock);
    memset(&ctx, 0, sizeof ctx);
    ctx.cb = functions;
    ctx.instance = instanceName;
    ctx.logging_on = loggingOn;
    ok = ensure_python(&ctx, resources) && ensure_inner(&ctx, inner);
    pthread_mutex_unlock(&g_lock);
    if (!ok) return NULL;
    if (fmuType != fmi2CoSimulation) {
        say(&early, fmi2Error, "this FMU is for co-simulation only (fmi2Instantiate asked for "
            "model exchange)");
        return NULL;
    }
    snprintf(uri, sizeof uri, "file://%s", resources);
    I = calloc(1, sizeof *I);
    if (!I || !(I->name = copy_text(instanceName)) || !(I->guid = copy_text(guid)) ||
        !(I->uri = copy_text(uri))) {
        if (I) free_instance(I);
        say(&early, fmi2Error, "out of memory in fmi2Instantiate");
        return NULL;
    }
    I->magic = INSTANCE_MAGIC;
    I->host = *functions;
    I->relay = *functions;
    I->relay.logger = relay_logger;
    I->relay.componentEnvironment = I;
    I->relay.stepFinished = NULL;
    I->host_logging = loggingOn;
    I->visible = visible;
    I->inner = make_inner(I);
    if (!I->inner) {
        say(&early, fmi2Error, "pythonfmu could not create the instance from %s%s", uri,
            I->logged >= fmi2Warning ? " (its reason is in the message before this one)"
                                     : " (it gave no reason)");
        free_instance(I);
        return NULL;
    }
    return I;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Instance *I = as_instance(c);
    free_instance_t f = p_fmi2FreeInstance;
    if (!I) return;
    if (f && I->phase != P_BROKEN) f(I->inner);   /* a BROKEN one is left alone (see above) */
    free_instance(I);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    Instance *I = as_instance(c);
    (void)n;
    (void)cat;
    if (!I) return fmi2Error;
    I->host_logging = on;       /* pythonfmu keeps logging everything; the relay filters */
    return fmi2OK;
}

EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    Instance *I = as_instance(c);
    fmi2Status s;
    if (!I || !p_fmi2Reset) return fmi2Error;
    if (I->phase == P_BROKEN) {  /* the old pythonfmu instance is abandoned, not freed */
        fmi2Component fresh = make_inner(I);
        if (!fresh) {
            tell(I, fmi2Error, "fmi2Reset: pythonfmu could not create a new instance");
            return fmi2Error;
        }
        I->inner = fresh;
        I->phase = P_GOOD;
        return fmi2OK;
    }
    I->logged = fmi2OK;
    s = p_fmi2Reset(I->inner);
    if (s == fmi2Fatal) return settle(I, K_OTHER, "fmi2Reset", s);
    if (s <= fmi2Warning) I->phase = P_GOOD;
    return s;
}

#define DEFINE_FORWARD(name, params, args, kind)                       \
    EXPORT fmi2Status name params {                                     \
        Instance *I = as_instance(c);                                   \
        if (!I || !p_##name) return fmi2Error;                          \
        if (!allowed(I, kind, #name)) return fmi2Error;                 \
        c = I->inner;                                                   \
        I->logged = fmi2OK;                                             \
        return settle(I, kind, #name, p_##name args);                   \
    }
FMI2_STATUS_FUNCTIONS(DEFINE_FORWARD)

/* pythonfmu's extra export: drop its static PyState reference (cosim's engine calls it). */
EXPORT void finalizePythonInterpreter(void) {
    finalize_t f = p_finalize;
    if (f) f();
}

/* Diagnostics: which Python this FMU runs on ("" before the first successful fmi2Instantiate). */
EXPORT const char *cosimFmuLoaderPython(void) {
    static char text[sizeof g_used.source + sizeof g_used.library + sizeof g_used.home + 32];
    if (!g_python_ready) return "";
    if (!g_used.library[0]) return g_used.source;
    snprintf(text, sizeof text, "%s (home %s; from %s)", g_used.library, g_used.home, g_used.source);
    return text;
}
