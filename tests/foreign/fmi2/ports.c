/*
 * Ports: one input and one output of every FMI 2.0 type. Each step reads the
 * inputs held over the step and sets (n = steps made, after the step)
 *   r_out = 2 r_in + n            (Real, vr 1; r_in vr 0)
 *   i_out = 3 i_in + n            (Integer, vr 1; i_in vr 0)
 *   b_out = not b_in              (Boolean, vr 1; b_in vr 0)
 *   e_out = e_in mod 3 + 1        (Enumeration Mode 1..3, vr 3; e_in vr 2)
 *   s_out = "<s_in>", n=<n>       (String, vr 1; s_in vr 0: a quote and a comma, for CSV quoting)
 * exitInitializationMode sets the outputs the same way with n = 0. No
 * output depends on an input at the same communication point.
 */
#define NR 2
#define NI 4
#define NB 2
#define NS 2

static void model_defaults(Inst *m) {
    m->r[0] = 0.5; m->i[0] = 2; m->b[0] = 0; m->i[2] = 1; strcpy(m->s[0], "hello");
}
static void outputs(Inst *m, int n) {
    m->r[1] = 2.0 * m->r[0] + n;
    m->i[1] = 3 * m->i[0] + n;
    m->b[1] = !m->b[0];
    m->i[3] = m->i[2] % 3 + 1;
    snprintf(m->s[1], SLEN, "\"%.200s\", n=%d", m->s[0], n);
}
static void model_init(Inst *m) { outputs(m, 0); }
static fmi2Status model_step(Inst *m, double h) { (void)h; outputs(m, m->steps + 1); return fmi2OK; }
