/*
 * fail_host.c -- a plain C FMI 2.0 master that drives one FMU through a script of calls, from
 * one or several threads, and prints every status; for the failure tests (no Python anywhere).
 *
 * Usage: fail_host FMU_DIR MODEL_ID GUID SCRIPT
 *
 * SCRIPT: one call per line, run in order on the current instance (slot 0 .. 3):
 *   use K                          make slot K current
 *   instantiate NAME               fmi2Instantiate into the current slot (loggingOn false)
 *   setup | enter | exit | terminate | reset | free
 *   set VR VALUE [VR VALUE ...]    fmi2SetReal (values in strtod form: nan, inf, 1e308 ...)
 *   get VR [VR ...]                fmi2GetReal (printed as %.17g)
 *   step T H                       fmi2DoStep(T, H, true)
 *   getstate | setstate            fmi2GetFMUstate into / fmi2SetFMUstate from the slot's state
 *   badstate                       fmi2DeSerializeFMUstate of bytes no FMU wrote
 *   repeat N LINE                  LINE N times; prints the call once with the worst status
 *   thread LINE                    LINE in a new thread (joined before the next line)
 *   parallel N H VR VALUE          every instantiated slot in its own thread at once: N times
 *                                  fmi2SetReal(VR, VALUE) and fmi2DoStep(k*H, H); prints the
 *                                  worst status of each slot
 * Output: one line per script line, "<line> -> status S [values]"; the FMU's messages go to
 * stderr, one line each ("[instance] status S: text").
 *
 * Exit status: 0 the script ran (whatever the statuses), 1 usage, 2 dlopen/dlsym failed.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef int fmi2Status;
typedef struct {
    void (*logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

#define SLOTS 4
#define MAXV 32

static void *lib;
static char model[256], guid[256], uri[4200];
static fmi2Component slot[SLOTS];
static void *state[SLOTS];
static int current;
static pthread_mutex_t log_lock = PTHREAD_MUTEX_INITIALIZER;

static void logger(void *env, const char *instance, fmi2Status status, const char *category,
                   const char *message, ...) {
    char text[16384];
    va_list ap;
    (void)env;
    (void)category;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message, ap);
    va_end(ap);
    pthread_mutex_lock(&log_lock);
    fprintf(stderr, "[%s] status %d: %s\n", instance, status, text);
    pthread_mutex_unlock(&log_lock);
}

static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};

static void *need(const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "dlsym %s: %s\n", name, dlerror());
        exit(2);
    }
    return f;
}

typedef fmi2Component (*Instantiate)(const char *, int, const char *, const char *,
                                     const fmi2CallbackFunctions *, int, int);
typedef fmi2Status (*Setup)(fmi2Component, int, double, double, int, double);
typedef fmi2Status (*Plain)(fmi2Component);
typedef fmi2Status (*Reals)(fmi2Component, const fmi2ValueReference *, size_t, double *);
typedef fmi2Status (*DoStep)(fmi2Component, double, double, int);
typedef fmi2Status (*GetState)(fmi2Component, void **);
typedef fmi2Status (*SetState)(fmi2Component, void *);
typedef fmi2Status (*Deserialize)(fmi2Component, const char *, size_t, void **);
typedef void (*Free)(fmi2Component);

/* Run one call on slot k; its status (values of a get into out). */
static fmi2Status call(int k, char *line, char *out, size_t n) {
    char verb[32] = "";
    int used = 0;
    fmi2Component c = slot[k];
    out[0] = '\0';
    sscanf(line, "%31s %n", verb, &used);
    line += used;
    if (!strcmp(verb, "instantiate")) {
        char name[128] = "x";
        sscanf(line, "%127s", name);
        slot[k] = ((Instantiate)need("fmi2Instantiate"))(name, 1, guid, uri, &cb, 0, 0);
        return slot[k] ? 0 : -1;
    }
    if (!strcmp(verb, "setup")) return ((Setup)need("fmi2SetupExperiment"))(c, 0, 0.0, 0.0, 0, 0.0);
    if (!strcmp(verb, "enter")) return ((Plain)need("fmi2EnterInitializationMode"))(c);
    if (!strcmp(verb, "exit")) return ((Plain)need("fmi2ExitInitializationMode"))(c);
    if (!strcmp(verb, "terminate")) return ((Plain)need("fmi2Terminate"))(c);
    if (!strcmp(verb, "reset")) return ((Plain)need("fmi2Reset"))(c);
    if (!strcmp(verb, "free")) {
        ((Free)need("fmi2FreeInstance"))(c);
        slot[k] = NULL;
        return 0;
    }
    if (!strcmp(verb, "getstate")) return ((GetState)need("fmi2GetFMUstate"))(c, &state[k]);
    if (!strcmp(verb, "setstate")) return ((SetState)need("fmi2SetFMUstate"))(c, state[k]);
    if (!strcmp(verb, "badstate")) {
        void *s = NULL;
        return ((Deserialize)need("fmi2DeSerializeFMUstate"))(c, "not a state", 11, &s);
    }
    if (!strcmp(verb, "step")) {
        double t = 0, h = 0;
        sscanf(line, "%lf %lf", &t, &h);
        return ((DoStep)need("fmi2DoStep"))(c, t, h, 1);
    }
    if (!strcmp(verb, "set") || !strcmp(verb, "get")) {
        fmi2ValueReference vr[MAXV];
        double v[MAXV];
        int m = 0, i;
        char *p = line, *end;
        fmi2Status s;
        while (m < MAXV) {
            unsigned long r = strtoul(p, &end, 10);
            if (end == p) break;
            vr[m] = (fmi2ValueReference)r;
            p = end;
            if (!strcmp(verb, "set")) {
                v[m] = strtod(p, &end);
                p = end;
            }
            m++;
        }
        if (!strcmp(verb, "set")) return ((Reals)need("fmi2SetReal"))(c, vr, (size_t)m, v);
        for (i = 0; i < m; i++) v[i] = -12345.0;
        s = ((Reals)need("fmi2GetReal"))(c, vr, (size_t)m, v);
        for (i = 0; i < m; i++) {
            size_t len = strlen(out);
            snprintf(out + len, n - len, " %.17g", v[i]);
        }
        return s;
    }
    fprintf(stderr, "unknown call: %s\n", verb);
    exit(1);
}

typedef struct {
    int k;
    char line[512];
    char out[1024];
    fmi2Status status;
    long n;
    double h, value;
    fmi2ValueReference vr;
} Job;

static void *run_job(void *arg) {
    Job *j = arg;
    j->status = call(j->k, j->line, j->out, sizeof j->out);
    return NULL;
}

static void *run_parallel(void *arg) {   /* one slot: n times set + step */
    Job *j = arg;
    long i;
    j->status = 0;
    for (i = 0; i < j->n; i++) {
        fmi2Status a = ((Reals)need("fmi2SetReal"))(slot[j->k], &j->vr, 1, &j->value);
        fmi2Status b = ((DoStep)need("fmi2DoStep"))(slot[j->k], (double)i * j->h, j->h, 1);
        if (a > j->status) j->status = a;
        if (b > j->status) j->status = b;
    }
    return NULL;
}

int main(int argc, char **argv) {
    char path[4096], line[512], out[1024];
    FILE *script;
    if (argc != 5 || !(script = fopen(argv[4], "r"))) {
        fprintf(stderr, "usage: fail_host FMU_DIR MODEL_ID GUID SCRIPT\n");
        return 1;
    }
    snprintf(model, sizeof model, "%s", argv[2]);
    snprintf(guid, sizeof guid, "%s", argv[3]);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], model);
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
        return 2;
    }
    while (fgets(line, sizeof line, script)) {
        char *body = line;
        fmi2Status s;
        line[strcspn(line, "\n")] = '\0';
        if (!line[0] || line[0] == '#') continue;
        if (!strncmp(line, "use ", 4)) {
            current = atoi(line + 4) % SLOTS;
            printf("%s\n", line);
            continue;
        }
        if (!strncmp(line, "repeat ", 7)) {
            long n = strtol(line + 7, &body, 10), i;
            fmi2Status worst = 0;
            while (*body == ' ') body++;
            for (i = 0; i < n; i++) {
                s = call(current, body, out, sizeof out);
                if (s > worst) worst = s;
            }
            printf("%s -> status %d%s\n", line, worst, out);
        } else if (!strncmp(line, "thread ", 7)) {
            Job j;
            pthread_t t;
            memset(&j, 0, sizeof j);
            j.k = current;
            snprintf(j.line, sizeof j.line, "%s", line + 7);
            pthread_create(&t, NULL, run_job, &j);
            pthread_join(t, NULL);
            printf("%s -> status %d%s\n", line, j.status, j.out);
        } else if (!strncmp(line, "parallel ", 9)) {
            Job jobs[SLOTS];
            pthread_t t[SLOTS];
            long n;
            double h, value;
            unsigned vr;
            int k;
            sscanf(line + 9, "%ld %lf %u %lf", &n, &h, &vr, &value);
            for (k = 0; k < SLOTS; k++) {
                memset(&jobs[k], 0, sizeof jobs[k]);
                jobs[k].k = k;
                jobs[k].n = n;
                jobs[k].h = h;
                jobs[k].vr = vr;
                jobs[k].value = value;
                if (slot[k]) pthread_create(&t[k], NULL, run_parallel, &jobs[k]);
            }
            printf("%s ->", line);
            for (k = 0; k < SLOTS; k++)
                if (slot[k]) {
                    pthread_join(t[k], NULL);
                    printf(" slot %d status %d", k, jobs[k].status);
                }
            printf("\n");
        } else {
            s = call(current, body, out, sizeof out);
            printf("%s -> status %d%s\n", line, s, out);
        }
        fflush(stdout);
    }
    fclose(script);
    return 0;
}
