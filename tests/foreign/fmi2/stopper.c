/*
 * Stopper: x' = -a x, integrated exactly over each step (x(t+h) = x e^{-a h}),
 * that asks to end the run once it has reached t_stop: the step that starts
 * at t >= t_stop (to 1e-9 s) returns fmi2Discard with fmi2Terminated true and
 * fmi2LastSuccessfulTime = t (FMI 2.0 section 4.2.3).
 *   Real:    0 x (output), 1 a (parameter, 1/s), 2 x0 (parameter), 3 t_stop (parameter, s)
 *   Integer: 0 steps (output: steps made)
 *   Boolean: 0 as_error (parameter: log the stop at fmi2Error, i.e. refuse because of a fault)
 */
#define NR 4
#define NI 1
#define NB 1
#define NS 1

static void model_defaults(Inst *m) { m->r[1] = 1.0; m->r[2] = 1.0; m->r[3] = 0.37; }
static void model_init(Inst *m) { m->r[0] = m->r[2]; m->i[0] = 0; }
static fmi2Status model_step(Inst *m, double h) {
    if (m->time >= m->r[3] - 1e-9) {
        m->terminated = 1;
        LOG(m, m->b[0] ? fmi2Error : fmi2OK, "stop requested at t = %g s", m->time);
        return fmi2Discard;
    }
    m->r[0] *= exp(-m->r[1] * h);
    m->i[0] = m->steps + 1;
    return fmi2OK;
}
