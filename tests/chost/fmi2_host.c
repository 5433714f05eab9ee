/*
 * fmi2_host.c -- a minimal FMI 2.0 co-simulation master in plain C (no Python anywhere).
 *
 * Usage: fmi2_host FMU_DIR SPEC [--no-free] [--state K]
 *
 * FMU_DIR is an extracted FMU; SPEC a text file of lines
 *   model <modelIdentifier>        guid <guid>
 *   step <h>                       steps <N>
 *   param <vr> <value>             (Real start values, set before initialisation)
 *   inputs <vr> ...                outputs <vr> ...
 *   row <u_1> ... <u_m>            (N rows: the inputs set before step k, k = 0 .. N-1)
 * (numbers in any strtod form; the tests write hexadecimal floats, exact).
 *
 * The calls: dlopen(binaries/linux64/<id>.so), fmi2Instantiate, fmi2SetupExperiment(0, no stop),
 * fmi2SetReal(params), fmi2EnterInitializationMode, fmi2ExitInitializationMode, fmi2GetReal
 * (printed as row 0), then for k = 0 .. N-1: fmi2SetReal(inputs row k), fmi2DoStep(k*h, h, true),
 * fmi2GetReal (printed as row k+1); fmi2Terminate, fmi2FreeInstance (unless --no-free).
 * It never calls finalizePythonInterpreter. Output: one line per row, "k v_1 ... v_n" in %a.
 * --state K: before step K, fmi2GetFMUstate and fmi2SerializeFMUstate it (then fmi2FreeFMUstate);
 * after the last step, fmi2DeSerializeFMUstate, fmi2SetFMUstate, and steps K .. N-1 again,
 * printed as "replay k ..." rows (equal to rows k when the state round trip is exact).
 * An FMU that ends the run (fmi2Discard with fmi2Terminated true) stops the loop: "terminated k".
 *
 * Exit status: 0 done, 1 usage/spec error, 2 dlopen/dlsym failed, 3 fmi2Instantiate returned
 * NULL, 4 an FMI call failed.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef int fmi2Status; /* fmi2OK 0, fmi2Warning 1, fmi2Discard 2, fmi2Error 3, fmi2Fatal 4 */
typedef struct {
    void (*logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*Instantiate)(const char *, int, const char *, const char *,
                                     const fmi2CallbackFunctions *, int, int);
typedef fmi2Status (*Setup)(fmi2Component, int, double, double, int, double);
typedef fmi2Status (*Plain)(fmi2Component);
typedef fmi2Status (*Reals)(fmi2Component, const fmi2ValueReference *, size_t, double *);
typedef fmi2Status (*DoStep)(fmi2Component, double, double, int);
typedef fmi2Status (*BoolStatus)(fmi2Component, int, int *);
typedef void (*Free)(fmi2Component);
typedef fmi2Status (*GetState)(fmi2Component, void **);
typedef fmi2Status (*SetState)(fmi2Component, void *);
typedef fmi2Status (*StateSize)(fmi2Component, void *, size_t *);
typedef fmi2Status (*Serialize)(fmi2Component, void *, char *, size_t);
typedef fmi2Status (*Deserialize)(fmi2Component, const char *, size_t, void **);

#define MAXV 64

static void logger(void *env, const char *instance, fmi2Status status, const char *category,
                   const char *message, ...) {
    char text[16384];
    va_list ap;
    (void)env;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message, ap);
    va_end(ap);
    fprintf(stderr, "[%s] status %d %s: %s\n", instance, status, category, text);
}

static void *need(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "dlsym %s: %s\n", name, dlerror());
        exit(2);
    }
    return f;
}

static int read_vrs(char *rest, fmi2ValueReference *vr) {
    int n = 0;
    char *tok;
    for (tok = strtok(rest, " \t\n"); tok && n < MAXV; tok = strtok(NULL, " \t\n"))
        vr[n++] = (fmi2ValueReference)strtoul(tok, NULL, 10);
    return n;
}

static void print_row(const char *tag, long k, const double *y, int n) {
    int i;
    printf("%s%ld", tag, k);
    for (i = 0; i < n; i++) printf(" %a", y[i]);
    printf("\n");
}

int main(int argc, char **argv) {
    char model[512] = "", guid[512] = "", path[4096], uri[4200], line[1 << 16];
    double h = 0, pval[MAXV], y[MAXV], *rows = NULL;
    fmi2ValueReference pvr[MAXV], in[MAXV], out[MAXV];
    long steps = 0, nrows = 0, k;
    int np = 0, nin = 0, nout = 0, nofree = 0, a;
    long state_at = -1;
    size_t state_size = 0;
    char *state_bytes = NULL;
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    FILE *spec;
    void *lib;
    fmi2Component c;
    if (argc < 3 || !(spec = fopen(argv[2], "r"))) {
        fprintf(stderr, "usage: fmi2_host FMU_DIR SPEC [--no-free] [--state K]\n");
        return 1;
    }
    for (a = 3; a < argc; a++) {
        if (!strcmp(argv[a], "--no-free")) nofree = 1;
        else if (!strcmp(argv[a], "--state") && a + 1 < argc) state_at = strtol(argv[++a], NULL, 10);
    }
    while (fgets(line, sizeof line, spec)) {
        char *rest = line + strcspn(line, " \n");
        if (*rest) *rest++ = '\0';
        if (!strcmp(line, "model")) sscanf(rest, "%511s", model);
        else if (!strcmp(line, "guid")) sscanf(rest, "%511s", guid);
        else if (!strcmp(line, "step")) h = strtod(rest, NULL);
        else if (!strcmp(line, "steps")) {
            steps = strtol(rest, NULL, 10);
            rows = calloc((size_t)(steps > 0 ? steps : 1) * MAXV, sizeof *rows);
        } else if (!strcmp(line, "param") && np < MAXV) {
            char *end;
            pvr[np] = (fmi2ValueReference)strtoul(rest, &end, 10);
            pval[np++] = strtod(end, NULL);
        } else if (!strcmp(line, "inputs")) nin = read_vrs(rest, in);
        else if (!strcmp(line, "outputs")) nout = read_vrs(rest, out);
        else if (!strcmp(line, "row") && rows && nrows < steps) {
            char *p = rest, *end;
            int i;
            for (i = 0; i < nin; i++, p = end) rows[nrows * MAXV + i] = strtod(p, &end);
            nrows++;
        }
    }
    fclose(spec);
    if (!model[0] || h <= 0 || nrows != steps) {
        fprintf(stderr, "spec %s: need model, step > 0 and one row per step\n", argv[2]);
        return 1;
    }
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], model);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
        return 2;
    }
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
    c = ((Instantiate)need(lib, "fmi2Instantiate"))(model, 1, guid, uri, &cb, 0, 0);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate returned NULL\n");
        return 3;
    }
#define CHECK(call, what)                                                        \
    do {                                                                         \
        fmi2Status st_ = (call);                                                 \
        if (st_ > 1) { fprintf(stderr, "%s: status %d\n", what, st_); return 4; } \
    } while (0)
    CHECK(((Setup)need(lib, "fmi2SetupExperiment"))(c, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment");
    if (np) CHECK(((Reals)need(lib, "fmi2SetReal"))(c, pvr, (size_t)np, pval), "fmi2SetReal");
    CHECK(((Plain)need(lib, "fmi2EnterInitializationMode"))(c), "fmi2EnterInitializationMode");
    CHECK(((Plain)need(lib, "fmi2ExitInitializationMode"))(c), "fmi2ExitInitializationMode");
    {
        Reals set = (Reals)need(lib, "fmi2SetReal"), get = (Reals)need(lib, "fmi2GetReal");
        DoStep step = (DoStep)need(lib, "fmi2DoStep");
        CHECK(get(c, out, (size_t)nout, y), "fmi2GetReal");
        print_row("", 0, y, nout);
        for (k = 0; k < steps; k++) {
            fmi2Status st;
            if (k == state_at) {
                void *s = NULL;
                CHECK(((GetState)need(lib, "fmi2GetFMUstate"))(c, &s), "fmi2GetFMUstate");
                CHECK(((StateSize)need(lib, "fmi2SerializedFMUstateSize"))(c, s, &state_size),
                      "fmi2SerializedFMUstateSize");
                state_bytes = malloc(state_size ? state_size : 1);
                CHECK(((Serialize)need(lib, "fmi2SerializeFMUstate"))(c, s, state_bytes, state_size),
                      "fmi2SerializeFMUstate");
                CHECK(((GetState)need(lib, "fmi2FreeFMUstate"))(c, &s), "fmi2FreeFMUstate");
            }
            if (nin) CHECK(set(c, in, (size_t)nin, rows + k * MAXV), "fmi2SetReal");
            st = step(c, (double)k * h, h, 1);
            if (st == 2) {
                int done = 0;
                ((BoolStatus)need(lib, "fmi2GetBooleanStatus"))(c, 3, &done);
                if (done) { printf("terminated %ld\n", k); break; }
            }
            CHECK(st, "fmi2DoStep");
            CHECK(get(c, out, (size_t)nout, y), "fmi2GetReal");
            print_row("", k + 1, y, nout);
        }
        if (state_bytes) {
            void *s = NULL;
            CHECK(((Deserialize)need(lib, "fmi2DeSerializeFMUstate"))(c, state_bytes, state_size, &s),
                  "fmi2DeSerializeFMUstate");
            CHECK(((SetState)need(lib, "fmi2SetFMUstate"))(c, s), "fmi2SetFMUstate");
            CHECK(((GetState)need(lib, "fmi2FreeFMUstate"))(c, &s), "fmi2FreeFMUstate");
            for (k = state_at; k < steps; k++) {
                if (nin) CHECK(set(c, in, (size_t)nin, rows + k * MAXV), "fmi2SetReal");
                CHECK(step(c, (double)k * h, h, 0), "fmi2DoStep");
                CHECK(get(c, out, (size_t)nout, y), "fmi2GetReal");
                print_row("replay ", k + 1, y, nout);
            }
            free(state_bytes);
        }
    }
    CHECK(((Plain)need(lib, "fmi2Terminate"))(c), "fmi2Terminate");
    if (!nofree) ((Free)need(lib, "fmi2FreeInstance"))(c);
    fflush(stdout);
    free(rows);
    return 0;
}
