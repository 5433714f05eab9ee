/*
 * Types3: a hand-written FMI 3.0 co-simulation FMU with an output of every
 * FMI 3.0 type fmpy records or leaves out, for the engine's tests. After the
 * n-th step (n = 0 after initialisation), with time t:
 *   f32   (Float32, vr 5)       = (float)(f32_in + n / 3)
 *   i8 .. u64 (vr 6..13)        = -n, 200 + n % 50, -1000 n, 60000 + n, -100000 n,
 *                                 4000000000 + n, -2^40 - n, 2^40 + n
 *   b     (Boolean, vr 14)      = n odd
 *   e     (Enumeration, vr 15)  = n % 3 + 1   (Int64 calls)
 *   vec   (Float64[3], vr 3)    = {u2[1] + n, 2 u2[2] gains[2], t}
 *   s_out (String, vr 1)        = "<s_in>", n=<n>   (a quote and a comma, for CSV quoting)
 *   bin   (Binary, vr 2)        = {n & 255, 0, 171}
 * Inputs: s_in (String, vr 20), u2 (Float64[2], vr 21), f32_in (Float32, vr 22); i_in (Int32,
 * vr 23), b_in (Boolean, vr 24) and e_in (Enumeration, vr 25) only take values, for connections.
 * Parameters gains (Float64[2], vr 26, start {1, 1}) and stop_n (Int32, vr 30): the step that makes n = stop_n sets
 * terminateSimulation (with fmi3OK: the step is made).
 * Every other function of the FMI 3.0 API is in the stubs build.py generates.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <stdio.h>
#include "fmi3Functions.h"

#define NVR 32
typedef struct {
    double time, num[NVR], vec[3], u2[2], gains[2];
    int n;
    char s_in[128], s_out[256];
    fmi3Byte bin[3];
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} M;

/* the type of each numeric value reference (Enumeration is read as Int64) */
static const char *TYPE[NVR] = {
    [3] = "Float64", [5] = "Float32", [6] = "Int8", [7] = "UInt8", [8] = "Int16", [9] = "UInt16",
    [10] = "Int32", [11] = "UInt32", [12] = "Int64", [13] = "UInt64", [14] = "Boolean",
    [15] = "Int64", [21] = "Float64", [22] = "Float32", [23] = "Int32", [24] = "Boolean",
    [25] = "Int64", [26] = "Float64", [30] = "Int32"};

static fmi3Status bad(M *m, fmi3ValueReference vr) {
    if (m->log) {
        char b[64]; snprintf(b, sizeof b, "bad value reference %u", (unsigned)vr);
        m->log(m->env, fmi3Error, "types3", b);
    }
    return fmi3Error;
}

static void outputs(M *m) {
    int n = m->n;
    double *x = m->num;
    x[5] = (float)(x[22] + n / 3.0);
    x[6] = -n; x[7] = 200 + n % 50; x[8] = -1000.0 * n; x[9] = 60000 + n;
    x[10] = -100000.0 * n; x[11] = 4000000000.0 + n; x[12] = -1099511627776.0 - n;
    x[13] = 1099511627776.0 + n; x[14] = n % 2; x[15] = n % 3 + 1;
    m->vec[0] = m->u2[0] + n; m->vec[1] = 2 * m->u2[1] * m->gains[1]; m->vec[2] = m->time;
    snprintf(m->s_out, sizeof m->s_out, "\"%.100s\", n=%d", m->s_in, n);
    m->bin[0] = (fmi3Byte)(n & 255); m->bin[1] = 0; m->bin[2] = 171;
}

/* where value reference vr of type t lives, and how many values it has */
static double *slot(M *m, fmi3ValueReference vr, const char *t, size_t *len) {
    if (vr >= NVR || !TYPE[vr] || strcmp(TYPE[vr], t)) return NULL;
    *len = vr == 3 ? 3 : vr == 21 || vr == 26 ? 2 : 1;
    return vr == 3 ? m->vec : vr == 21 ? m->u2 : vr == 26 ? m->gains : &m->num[vr];
}

#define NUMERIC(T, CT) \
fmi3Status fmi3Get##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, CT v[], size_t nv) { \
    M *m = c; size_t j = 0, len; \
    for (size_t i = 0; i < nvr; i++) { \
        double *a = slot(m, vr[i], #T, &len); \
        if (!a || j + len > nv) return bad(m, vr[i]); \
        for (size_t k = 0; k < len; k++) v[j++] = (CT)a[k]; \
    } \
    return fmi3OK; \
} \
fmi3Status fmi3Set##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const CT v[], size_t nv) { \
    M *m = c; size_t j = 0, len; \
    for (size_t i = 0; i < nvr; i++) { \
        double *a = slot(m, vr[i], #T, &len); \
        if (!a || j + len > nv) return bad(m, vr[i]); \
        for (size_t k = 0; k < len; k++) a[k] = (double)v[j++]; \
    } \
    return fmi3OK; \
}
NUMERIC(Float64, fmi3Float64)
NUMERIC(Float32, fmi3Float32)
NUMERIC(Int8, fmi3Int8)
NUMERIC(UInt8, fmi3UInt8)
NUMERIC(Int16, fmi3Int16)
NUMERIC(UInt16, fmi3UInt16)
NUMERIC(Int32, fmi3Int32)
NUMERIC(UInt32, fmi3UInt32)
NUMERIC(Int64, fmi3Int64)
NUMERIC(UInt64, fmi3UInt64)
NUMERIC(Boolean, fmi3Boolean)

fmi3Status fmi3GetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        fmi3String v[], size_t nv) {
    M *m = c;
    for (size_t i = 0; i < nvr; i++) {
        if (i >= nv || (vr[i] != 1 && vr[i] != 20)) return bad(m, vr[i]);
        v[i] = vr[i] == 1 ? m->s_out : m->s_in;
    }
    return fmi3OK;
}

fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        const fmi3String v[], size_t nv) {
    M *m = c;
    for (size_t i = 0; i < nvr; i++) {
        if (i >= nv || vr[i] != 20) return bad(m, vr[i]);
        snprintf(m->s_in, sizeof m->s_in, "%s", v[i] ? v[i] : "");
    }
    return fmi3OK;
}

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        size_t sizes[], fmi3Binary v[], size_t nv) {
    M *m = c;
    for (size_t i = 0; i < nvr; i++) {
        if (i >= nv || vr[i] != 2) return bad(m, vr[i]);
        sizes[i] = sizeof m->bin; v[i] = m->bin;
    }
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String res,
        fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
        const fmi3ValueReference req[], size_t nreq, fmi3InstanceEnvironment env,
        fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback upd) {
    (void)name; (void)token; (void)res; (void)visible; (void)loggingOn; (void)req; (void)nreq;
    (void)upd; (void)earlyReturnAllowed;
    if (eventModeUsed) return NULL;
    M *m = calloc(1, sizeof *m);
    if (!m) return NULL;
    m->env = env; m->log = logMessage;
    strcpy(m->s_in, "hi"); m->u2[0] = 1; m->u2[1] = 2; m->gains[0] = m->gains[1] = 1; m->num[22] = (float)0.1; m->num[30] = -1;
    outputs(m);
    return m;
}

void fmi3FreeInstance(fmi3Instance c) { free(c); }
const char *fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) {
    (void)c; (void)on; (void)n; (void)cat; return fmi3OK;
}
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol,
        fmi3Float64 start, fmi3Boolean stopDef, fmi3Float64 stop) {
    M *m = c; (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    m->time = start; return fmi3OK;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { outputs(c); return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance c) { (void)c; return fmi3OK; }

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet,
        fmi3Boolean *eventNeeded, fmi3Boolean *terminate, fmi3Boolean *early, fmi3Float64 *last) {
    M *m = c; (void)noSet;
    m->n++;
    m->time = t + h;
    outputs(m);
    *eventNeeded = fmi3False; *early = fmi3False; *last = m->time;
    *terminate = m->num[30] >= 0 && m->n >= m->num[30];
    return fmi3OK;
}
