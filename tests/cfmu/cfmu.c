/*
 * Minimal hand-written FMI 2.0 co-simulation FMUs for the engine tests
 * (written against the FMI 2.0 headers fmpy ships; no code generator).
 *
 * One source, one model per build, chosen with -DMODEL_<NAME>:
 *
 *   DECAY  x' = -a x + b u, exact integration over a step with u held (ZOH):
 *          x(t+h) = x e^{-a h} + b u (1 - e^{-a h}) / a.
 *          Real:    0 x (output, no feed-through), 1 u (input), 2 a, 3 x0, 4 b,
 *                   5 fail_time (doStep returns fmi2Error once t >= fail_time >= 0)
 *          Integer: 0 steps (output: doStep calls), 1 offset_steps (parameter)
 *          Boolean: 0 frozen (parameter: x held constant)
 *          String:  0 label (parameter, echoed by fmi2GetString)
 *   GAIN   y = k u + c (direct feed-through).
 *          Real: 0 u (input), 1 y (output, depends on u), 2 k, 3 c
 *   FORCE  constant force source with its own port energy:
 *          Real: 0 F (output), 1 v (input), 2 E (output, E += F v h, v held), 3 F0
 *   MASS   m v' = F, exact for F held over the step; E = int F v dt exact:
 *          Real: 0 F (input), 1 x, 2 v, 3 E (outputs), 4 m, 5 x0, 6 v0
 *
 * All models can get and set their FMU state (a copy of the instance).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <stdio.h>
#include "fmi2Functions.h"

#define NR 8
#define NI 2
#define NB 1

typedef struct {
    double r[NR];
    int i[NI];
    int b[NB];
    char label[64];
    double time;
    fmi2CallbackFunctions cb;
    char name[64];
} Inst;

#define LOG(m, status, ...) do { if ((m)->cb.logger) (m)->cb.logger((m)->cb.componentEnvironment, \
    (m)->name, status, "cfmu", __VA_ARGS__); } while (0)

static void defaults(Inst *m) {
    memset(m->r, 0, sizeof m->r);
    memset(m->i, 0, sizeof m->i);
    memset(m->b, 0, sizeof m->b);
    strcpy(m->label, "none");
#if defined(MODEL_DECAY)
    m->r[2] = 1.0; m->r[3] = 1.0; m->r[4] = 1.0; m->r[5] = -1.0;
#elif defined(MODEL_GAIN)
    m->r[2] = 1.0;
#elif defined(MODEL_FORCE)
    m->r[3] = 1.0;
#elif defined(MODEL_MASS)
    m->r[4] = 1.0;
#endif
}

/* outputs that follow the inputs / parameters at once */
static void update(Inst *m) {
#if defined(MODEL_GAIN)
    m->r[1] = m->r[2] * m->r[0] + m->r[3];
#elif defined(MODEL_FORCE)
    m->r[0] = m->r[3];
#endif
}

static void initialize(Inst *m) {
#if defined(MODEL_DECAY)
    m->r[0] = m->r[3];
    m->i[0] = m->i[1];
#elif defined(MODEL_MASS)
    m->r[1] = m->r[5]; m->r[2] = m->r[6]; m->r[3] = 0.0;
#elif defined(MODEL_FORCE)
    m->r[2] = 0.0;
#endif
    update(m);
}

static fmi2Status step(Inst *m, double t, double h) {
#if defined(MODEL_DECAY)
    if (m->r[5] >= 0.0 && t >= m->r[5]) {
        LOG(m, fmi2Error, "decay: failing on purpose at t = %g (fail_time = %g)", t, m->r[5]);
        return fmi2Error;
    }
    if (!m->b[0]) {
        double a = m->r[2], e = exp(-a * h);
        m->r[0] = m->r[0] * e + m->r[4] * m->r[1] * (a != 0.0 ? (1.0 - e) / a : h);
    }
    m->i[0] += 1;
#elif defined(MODEL_FORCE)
    m->r[2] += m->r[0] * m->r[1] * h;
#elif defined(MODEL_MASS)
    double F = m->r[0], mass = m->r[4], x = m->r[1], v = m->r[2];
    double xn = x + v * h + 0.5 * F / mass * h * h;
    m->r[3] += F * (xn - x);
    m->r[1] = xn;
    m->r[2] = v + F / mass * h;
#endif
    update(m);
    return fmi2OK;
}

/* ------------------------------------------------------------------ FMI API */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    if (type != fmi2CoSimulation) return NULL;
    Inst *m = (Inst *)calloc(1, sizeof(Inst));
    if (!m) return NULL;
    m->cb = *cb;
    strncpy(m->name, name ? name : "cfmu", sizeof m->name - 1);
    defaults(m);
    return m;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real start,
                               fmi2Boolean sd, fmi2Real stop) {
    ((Inst *)c)->time = start;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { initialize((Inst *)c); return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { update((Inst *)c); return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { defaults((Inst *)c); return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Inst *m = (Inst *)c;
    for (size_t k = 0; k < n; k++) { if (vr[k] >= NR) return fmi2Error; v[k] = m->r[vr[k]]; }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Inst *m = (Inst *)c;
    for (size_t k = 0; k < n; k++) { if (vr[k] >= NI) return fmi2Error; v[k] = m->i[vr[k]]; }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    Inst *m = (Inst *)c;
    for (size_t k = 0; k < n; k++) { if (vr[k] >= NB) return fmi2Error; v[k] = m->b[vr[k]]; }
    return fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    Inst *m = (Inst *)c;
    for (size_t k = 0; k < n; k++) { if (vr[k] != 0) return fmi2Error; v[k] = m->label; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Inst *m = (Inst *)c;
    for (size_t k = 0; k < n; k++) { if (vr[k] >= NR) return fmi2Error; m->r[vr[k]] = v[k]; }
    update(m);
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    Inst *m = (Inst *)c;
    for (size_t k = 0; k < n; k++) { if (vr[k] >= NI) return fmi2Error; m->i[vr[k]] = v[k]; }
    return fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    Inst *m = (Inst *)c;
    for (size_t k = 0; k < n; k++) { if (vr[k] >= NB) return fmi2Error; m->b[vr[k]] = v[k]; }
    return fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    Inst *m = (Inst *)c;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 0) return fmi2Error;
        strncpy(m->label, v[k], sizeof m->label - 1);
    }
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    if (*s == NULL) *s = malloc(sizeof(Inst));
    if (*s == NULL) return fmi2Error;
    memcpy(*s, c, sizeof(Inst));
    return fmi2OK;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { memcpy(c, s, sizeof(Inst)); return fmi2OK; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { free(*s); *s = NULL; return fmi2OK; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) { *size = sizeof(Inst); return fmi2OK; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size) { memcpy(b, s, sizeof(Inst)); return fmi2OK; }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s) {
    if (*s == NULL) *s = malloc(sizeof(Inst));
    memcpy(*s, b, sizeof(Inst));
    return fmi2OK;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dz[], fmi2Real du[]) { return fmi2Error; }

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Inst *m = (Inst *)c;
    fmi2Status st = step(m, t, h);
    if (st == fmi2OK) m->time = t + h;
    return st;
}
fmi2Status fmi2CancelStep(fmi2Component c) { return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) { return fmi2Discard; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    if (s == fmi2LastSuccessfulTime) { *v = ((Inst *)c)->time; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) { return fmi2Discard; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) { return fmi2Discard; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) { return fmi2Discard; }
