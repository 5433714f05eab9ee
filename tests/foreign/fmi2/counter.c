/*
 * Counter: counter = 1 + floor(t) (the seconds begun) and x = t after each step;
 * the step that brings counter to limit is made, then fmi2DoStep returns
 * fmi2Discard with fmi2Terminated true and fmi2LastSuccessfulTime the step's
 * end (FMI 2.0 section 4.2.3), as the Modelica Reference FMUs' Stair does:
 * with limit = 10 the run ends at t = 9 s with counter = 10.
 *   Real:    0 x (output, s)
 *   Integer: 0 counter (output), 1 limit (parameter)
 */
#define NR 1
#define NI 2
#define NB 1
#define NS 1

static void outputs(Inst *m, double t) { m->r[0] = t; m->i[0] = 1 + (int)floor(t + 1e-9); }
static void model_defaults(Inst *m) { m->i[1] = 10; }
static void model_init(Inst *m) { outputs(m, m->time); }
static fmi2Status model_step(Inst *m, double h) {
    double end = m->time + h;
    outputs(m, end);
    if (m->i[0] >= m->i[1]) {
        m->time = end; m->steps++; m->terminated = 1;
        LOG(m, fmi2OK, "counter reached %d at t = %g s", m->i[0], end);
        return fmi2Discard;
    }
    return fmi2OK;
}
