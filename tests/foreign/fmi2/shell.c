/*
 * The FMI 2.0 co-simulation functions shared by the foreign test FMUs.
 *
 * Compiled once per model: cc -DMODEL_FILE='"stopper.c"' shell.c. The model
 * file defines the value arrays' sizes (NR, NI, NB, NS), its defaults, the
 * outputs of initialisation mode (model_init, after every value set there), one communication step
 * (model_step, which may ask to stop), and includes nothing itself.
 * Enumerations are exchanged as Integers (FMI 2.0 section 2.2.3).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

#define SLEN 256

typedef struct {
    double r[8];
    int i[8];
    int b[8];
    char s[4][SLEN];
    double time;
    int steps;
    int terminated;
    int initializing;
    fmi2CallbackFunctions cb;
    char name[64];
} Inst;

#define LOG(m, status, ...) do { if ((m)->cb.logger) (m)->cb.logger((m)->cb.componentEnvironment, \
    (m)->name, status, "model", __VA_ARGS__); } while (0)

static void model_defaults(Inst *m);
static void model_init(Inst *m);
/* advance from m->time by h; return fmi2Discard (and set m->terminated) to stop */
static fmi2Status model_step(Inst *m, double h);

#include MODEL_FILE

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    (void)guid; (void)res; (void)vis; (void)log;
    if (type != fmi2CoSimulation) return NULL;
    Inst *m = calloc(1, sizeof(Inst));
    if (!m) return NULL;
    if (cb) m->cb = *cb;
    snprintf(m->name, sizeof m->name, "%s", name ? name : "");
    model_defaults(m);
    return m;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat; return fmi2OK;
}
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_on, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stop_on, fmi2Real stop) {
    (void)tol_on; (void)tol; (void)stop_on; (void)stop;
    ((Inst *)c)->time = t0; return fmi2OK;
}
/* in initialisation mode the outputs follow every value set (FMI 2.0 section 4.2.4) */
fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ((Inst *)c)->initializing = 1; model_init((Inst *)c); return fmi2OK;
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ((Inst *)c)->initializing = 0; model_init((Inst *)c); return fmi2OK;
}
#define SET_DONE(m) do { if ((m)->initializing) model_init(m); return fmi2OK; } while (0)
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
    Inst *m = c; double t = m->time; model_defaults(m); m->steps = 0; m->terminated = 0;
    m->time = t; return fmi2OK;
}

#define CHECK(vr, n) do { for (size_t k = 0; k < nvr; k++) if ((vr)[k] >= (n)) return fmi2Error; } while (0)

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real v[]) {
    Inst *m = c; CHECK(vr, NR); for (size_t k = 0; k < nvr; k++) v[k] = m->r[vr[k]]; return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer v[]) {
    Inst *m = c; CHECK(vr, NI); for (size_t k = 0; k < nvr; k++) v[k] = m->i[vr[k]]; return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean v[]) {
    Inst *m = c; CHECK(vr, NB); for (size_t k = 0; k < nvr; k++) v[k] = m->b[vr[k]]; return fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String v[]) {
    Inst *m = c; CHECK(vr, NS); for (size_t k = 0; k < nvr; k++) v[k] = m->s[vr[k]]; return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real v[]) {
    Inst *m = c; CHECK(vr, NR); for (size_t k = 0; k < nvr; k++) m->r[vr[k]] = v[k]; SET_DONE(m);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer v[]) {
    Inst *m = c; CHECK(vr, NI); for (size_t k = 0; k < nvr; k++) m->i[vr[k]] = v[k]; SET_DONE(m);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean v[]) {
    Inst *m = c; CHECK(vr, NB); for (size_t k = 0; k < nvr; k++) m->b[vr[k]] = v[k] != 0; SET_DONE(m);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String v[]) {
    Inst *m = c; CHECK(vr, NS);
    for (size_t k = 0; k < nvr; k++) snprintf(m->s[vr[k]], SLEN, "%s", v[k] ? v[k] : "");
    SET_DONE(m);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    Inst *copy = *s ? *s : malloc(sizeof(Inst));
    if (!copy) return fmi2Error;
    memcpy(copy, c, sizeof(Inst)); *s = copy; return fmi2OK;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { memcpy(c, s, sizeof(Inst)); return fmi2OK; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; free(*s); *s = NULL; return fmi2OK; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s; *n = 0; return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)c; (void)s; (void)b; (void)n; return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)c; (void)b; (void)n; (void)s; return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t na,
                                        const fmi2ValueReference b[], size_t nb,
                                        const fmi2Real dv[], fmi2Real d[]) {
    (void)c; (void)a; (void)na; (void)b; (void)nb; (void)dv; (void)d; return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer o[], const fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer o[], fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noset) {
    Inst *m = c; (void)noset;
    if (m->terminated) return fmi2Error;
    m->time = t;
    fmi2Status st = model_step(m, h);
    if (st == fmi2OK) { m->time = t + h; m->steps++; }
    return st;
}
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (k != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = ((Inst *)c)->time; return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    if (k != fmi2Terminated) return fmi2Discard;
    *v = ((Inst *)c)->terminated; return fmi2OK;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
