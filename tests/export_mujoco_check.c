/* export_mujoco_check.c — compiled by tests/export_mujoco.sh with the generated knee.c
 * and knee_mujoco.c: a shank-and-foot pendulum hanging from a knee hinge (MODEL.xml,
 * which includes knee_actuator.xml), driven by the exported actuator.
 *
 * For a grid of knee states (qpos, qvel, latch activation; an extended model's other
 * states on the activations of the force-less actuators after it), after mj_forward
 * the actuator force and the activation derivatives must equal the C target's moment
 * and state derivatives to 1e-12 relative (to max(|value|, 1e-9)); built with
 * KNEE_MJ_EXACT_STEP, the latch's activation derivative must instead be
 * (knee_latch_step_q(dt) - L)/dt. Then a 0.3 s swing from 60 deg of
 * flexion must stay finite with the latch in [0, 1]. Exit 0 when all hold. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include <mujoco/mujoco.h>

#include "knee.h"
#include "knee_mujoco.h"

static double rel(double a, double b) { return fabs(a - b) / fmax(fabs(b), 1e-9); }

int main(int argc, char **argv)
{
    static const double th_deg[] = {-1, 0, 0.08, 0.12, 1, 10, 30, 60};
    static const double rate_deg[] = {-200, -5, -0.1, 0, 0.1, 5, 200};
    static const double Ls[] = {0, 0.3, 1};
    char err[1000];
    mjfAct prev[2];
    double ef = 0, ea = 0;
    int n = 0, ok = 1;
    if (argc != 2) {
        fprintf(stderr, "usage: export_mujoco_check MODEL.xml\n");
        return 2;
    }
    mjModel *m = mj_loadXML(argv[1], NULL, err, sizeof err);
    if (!m) {
        fprintf(stderr, "%s: %s\n", argv[1], err);
        return 1;
    }
    mjData *d = mj_makeData(m);
    int id = mj_name2id(m, mjOBJ_ACTUATOR, "knee");
    if (id < 0 || m->na != KNEE_NSTATE) {
        fprintf(stderr, "the model has no actuator 'knee' with %d activations (na = %d)\n", KNEE_NSTATE, m->na);
        return 1;
    }
    knee_mujoco_install(prev);
    for (size_t a = 0; a < sizeof th_deg / sizeof th_deg[0]; a++)
        for (size_t b = 0; b < sizeof rate_deg / sizeof rate_deg[0]; b++)
            for (size_t c = 0; c < sizeof Ls / sizeof Ls[0]; c++) {
                double u[KNEE_NIN], y[KNEE_NOUT];
                mj_resetData(m, d);
                d->qpos[0] = u[KNEE_IN_Q] = th_deg[a] * M_PI / 180;
                d->qvel[0] = u[KNEE_IN_QD] = rate_deg[b] * M_PI / 180;
                d->act[0] = u[KNEE_IN_L] = Ls[c];
                for (int k = 1; k < KNEE_NSTATE; k++) /* a lagged force [N] or a Dahl state */
                    d->act[k] = u[3 + k] = k == 1 && KNEE_NIN > 5 ? 400 * Ls[c] - 150 : 0.7 - Ls[c];
                u[KNEE_IN_QDD] = d->qacc[0];
                mj_forward(m, d);
                knee_eval(u, y, NULL);
                ef = fmax(ef, rel(d->actuator_force[id], y[KNEE_OUT_M]));
#ifdef KNEE_MJ_EXACT_STEP
                ea = fmax(ea, rel(d->act_dot[0], (knee_latch_step_q(u, m->opt.timestep) - u[KNEE_IN_L]) / m->opt.timestep));
#else
                ea = fmax(ea, rel(d->act_dot[0], y[KNEE_OUT_LDOT]));
#endif
                for (int k = 1; k < KNEE_NSTATE; k++)
                    ea = fmax(ea, rel(d->act_dot[k], y[1 + k]));
                ok &= fabs(d->qfrc_actuator[0] - d->actuator_force[id]) <= 1e-12 * fmax(fabs(y[KNEE_OUT_M]), 1e-9);
                n++;
            }
#ifdef KNEE_MJ_EXACT_STEP
    const char *what = "the exact-step rate";
#else
    const char *what = "dL/dt";
#endif
    printf("%d states after mj_forward: actuator force vs knee_eval moment %.2e, activation derivative vs %s %.2e "
           "(relative, tolerance 1e-12)\n", n, ef, what, ea);
    ok &= ef <= 1e-12 && ea <= 1e-12;

    /* a short swing: released at 60 deg flexion, at rest, latch set (swing) */
    mj_resetData(m, d);
    d->qpos[0] = 60 * M_PI / 180;
    d->act[0] = 1;
    for (int k = 1; k < KNEE_NSTATE; k++)
        d->act[k] = 0;
    double qmin = d->qpos[0], Lmin = 1, Lmax = 0;
    int steps = (int)llround(0.3 / m->opt.timestep);
    for (int k = 0; k < steps; k++) {
        mj_step(m, d);
        qmin = fmin(qmin, d->qpos[0]);
        Lmin = fmin(Lmin, d->act[0]);
        Lmax = fmax(Lmax, d->act[0]);
    }
    int finite = isfinite(d->qpos[0]) && isfinite(d->qvel[0]) && isfinite(d->act[0]);
    printf("swing from 60 deg, %d steps of %g s: knee at %.2f deg (lowest %.2f), latch in [%.4f, %.4f]\n", steps,
           m->opt.timestep, d->qpos[0] * 180 / M_PI, qmin * 180 / M_PI, Lmin, Lmax);
    ok &= finite && Lmin >= -1e-9 && Lmax <= 1 + 1e-9 && d->qpos[0] < 60 * M_PI / 180;
    mj_deleteData(d);
    mj_deleteModel(m);
    return ok ? 0 : 1;
}
