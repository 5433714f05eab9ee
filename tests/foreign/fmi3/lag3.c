/*
 * Lag3: a hand-written FMI 3.0 co-simulation FMU for the engine's tests
 * (written against the FMI 3.0 headers fmpy ships; no code generator).
 *
 * A first-order lag  T x' = k (u + bias) - x,  integrated exactly over a step
 * with its inputs held (zero-order hold):
 *     a = exp(-h / T),  x(t + h) = a x(t) + (1 - a) k (u + bias).
 * hold = true freezes x. Outputs: x, y32 = (float) x, steps (fmi3DoStep calls),
 * total = offset + steps, above = (x > threshold), vec = {x, -x} (an array).
 *
 * Value references (unique across types, as FMI 3.0 requires):
 *   Float64  0 time (independent), 1 u (input), 2 x (output), 3 T, 4 k, 5 x0,
 *            11 threshold, 12 stop_time, 13 fail_time (parameters), 17 vec[2] (output)
 *   Float32  6 y32 (output)      Int32 7 steps (output), 15 bias (input)
 *   Int64    8 offset (parameter), 9 total (output)
 *   Boolean  10 above (output), 16 hold (input), 18 stop_discard (parameter)
 *   String   14 label (parameter)
 *
 * stop_time >= 0: the step that reaches t >= stop_time sets terminateSimulation
 * (with fmi3OK; with fmi3Discard and the step not made if stop_discard).
 * fail_time >= 0: fmi3DoStep from t >= fail_time logs an error and returns fmi3Error.
 * The FMU can get and set its state (a copy of the instance).
 *
 * Every other function of the FMI 3.0 API is in the stubs build.py generates.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <stdio.h>
#include "fmi3Functions.h"

typedef struct {
    double time, u, x, T, k, x0, threshold, stop_time, fail_time;
    int steps, bias, above, hold, stop_discard;
    long long offset;
    char label[64];
    char name[64];
    int initialized;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Lag;

#define LOG(m, st, ...) do { if ((m)->log) { char b_[256]; snprintf(b_, sizeof b_, __VA_ARGS__); \
    (m)->log((m)->env, st, "lag3", b_); } } while (0)

static void outputs(Lag *m) { m->above = m->x > m->threshold; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String token, fmi3String res,
        fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
        const fmi3ValueReference req[], size_t nreq, fmi3InstanceEnvironment env,
        fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback upd) {
    (void)token; (void)res; (void)visible; (void)loggingOn; (void)req; (void)nreq; (void)upd;
    (void)earlyReturnAllowed;
    Lag *m = calloc(1, sizeof *m);
    if (!m) return NULL;
    m->env = env; m->log = logMessage;
    snprintf(m->name, sizeof m->name, "%s", instanceName ? instanceName : "");
    if (eventModeUsed) { LOG(m, fmi3Error, "event mode is not supported"); free(m); return NULL; }
    m->T = 0.5; m->k = 2.0; m->threshold = 0.5; m->stop_time = -1; m->fail_time = -1;
    outputs(m);
    strcpy(m->label, "lag");
    return m;
}

void fmi3FreeInstance(fmi3Instance c) { free(c); }
const char *fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) {
    (void)c; (void)on; (void)n; (void)cat; return fmi3OK;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol,
        fmi3Float64 start, fmi3Boolean stopDef, fmi3Float64 stop) {
    Lag *m = c; (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    m->time = start;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Lag *m = c;
    if (!(m->T > 0)) { LOG(m, fmi3Error, "T = %g must be > 0", m->T); return fmi3Error; }
    m->initialized = 1;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance c) { (void)c; return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) { (void)c; return fmi3Error; }

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet,
        fmi3Boolean *eventNeeded, fmi3Boolean *terminate, fmi3Boolean *early, fmi3Float64 *last) {
    Lag *m = c; (void)noSet;
    *eventNeeded = fmi3False; *terminate = fmi3False; *early = fmi3False; *last = t;
    if (m->fail_time >= 0 && t >= m->fail_time) {
        LOG(m, fmi3Error, "fail_time = %g reached at t = %g", m->fail_time, t);
        return fmi3Error;
    }
    int stop = m->stop_time >= 0 && t + h >= m->stop_time - 1e-12;
    if (stop && m->stop_discard) {
        LOG(m, fmi3Warning, "stop_time = %g reached: the step from t = %g is not made", m->stop_time, t);
        *terminate = fmi3True;
        return fmi3Discard;
    }
    if (!m->hold) {
        double a = exp(-h / m->T);
        m->x = a * m->x + (1 - a) * m->k * (m->u + m->bias);
    }
    m->steps++;
    m->time = t + h;
    *last = m->time;
    outputs(m);
    if (stop) {
        LOG(m, fmi3OK, "stop_time = %g reached at t = %g", m->stop_time, m->time);
        *terminate = fmi3True;
    }
    return fmi3OK;
}

static double *f64(Lag *m, fmi3ValueReference vr) {
    switch (vr) {
    case 0: return &m->time; case 1: return &m->u; case 2: return &m->x; case 3: return &m->T;
    case 4: return &m->k; case 5: return &m->x0; case 11: return &m->threshold;
    case 12: return &m->stop_time; case 13: return &m->fail_time;
    default: return NULL;
    }
}

#define BAD(vr) do { LOG(m, fmi3Error, "bad value reference %u", (unsigned)(vr)); return fmi3Error; } while (0)

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        fmi3Float64 v[], size_t nv) {
    Lag *m = c; size_t j = 0;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == 17) {
            if (j + 2 > nv) BAD(vr[i]);
            v[j++] = m->x; v[j++] = -m->x; continue;
        }
        double *p = f64(m, vr[i]);
        if (!p || j >= nv) BAD(vr[i]);
        v[j++] = *p;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        const fmi3Float64 v[], size_t nv) {
    Lag *m = c;
    for (size_t i = 0; i < nvr; i++) {
        double *p = f64(m, vr[i]);
        if (!p || vr[i] == 0 || vr[i] == 2 || i >= nv) BAD(vr[i]);
        *p = v[i];
        if (vr[i] == 5 && !m->initialized) { m->x = m->x0; outputs(m); }  /* x = x0 until the first step */
    }
    return fmi3OK;
}

fmi3Status fmi3GetFloat32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        fmi3Float32 v[], size_t nv) {
    Lag *m = c; (void)nv;
    for (size_t i = 0; i < nvr; i++) { if (vr[i] != 6) BAD(vr[i]); v[i] = (float)m->x; }
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        fmi3Int32 v[], size_t nv) {
    Lag *m = c; (void)nv;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == 7) v[i] = m->steps; else if (vr[i] == 15) v[i] = m->bias; else BAD(vr[i]);
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        const fmi3Int32 v[], size_t nv) {
    Lag *m = c; (void)nv;
    for (size_t i = 0; i < nvr; i++) { if (vr[i] != 15) BAD(vr[i]); m->bias = v[i]; }
    return fmi3OK;
}

fmi3Status fmi3GetInt64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        fmi3Int64 v[], size_t nv) {
    Lag *m = c; (void)nv;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == 8) v[i] = m->offset; else if (vr[i] == 9) v[i] = m->offset + m->steps; else BAD(vr[i]);
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        const fmi3Int64 v[], size_t nv) {
    Lag *m = c; (void)nv;
    for (size_t i = 0; i < nvr; i++) { if (vr[i] != 8) BAD(vr[i]); m->offset = v[i]; }
    return fmi3OK;
}

fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        fmi3Boolean v[], size_t nv) {
    Lag *m = c; (void)nv;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == 10) v[i] = m->above; else if (vr[i] == 16) v[i] = m->hold;
        else if (vr[i] == 18) v[i] = m->stop_discard; else BAD(vr[i]);
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        const fmi3Boolean v[], size_t nv) {
    Lag *m = c; (void)nv;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == 16) m->hold = v[i]; else if (vr[i] == 18) m->stop_discard = v[i]; else BAD(vr[i]);
    }
    return fmi3OK;
}

fmi3Status fmi3GetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        fmi3String v[], size_t nv) {
    Lag *m = c; (void)nv;
    for (size_t i = 0; i < nvr; i++) { if (vr[i] != 14) BAD(vr[i]); v[i] = m->label; }
    return fmi3OK;
}

fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
        const fmi3String v[], size_t nv) {
    Lag *m = c; (void)nv;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != 14) BAD(vr[i]);
        snprintf(m->label, sizeof m->label, "%s", v[i] ? v[i] : "");
    }
    return fmi3OK;
}

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *s) {
    Lag *copy = *s ? (Lag *)*s : malloc(sizeof(Lag));
    if (!copy) return fmi3Error;
    memcpy(copy, c, sizeof(Lag));
    *s = copy;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState s) {
    if (!s) return fmi3Error;
    memcpy(c, s, sizeof(Lag));
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *s) {
    (void)c; free(*s); *s = NULL; return fmi3OK;
}
