/* export_harness.c — compiled by the export tests together with the generated knee.c
 * (kneebench export --name knee) and, for "jac", its complex-step twin knee_cs.c.
 * Strict C99 like the code under test: it must build with -std=c99 -pedantic.
 *
 *   export_harness ref REF.csv SIGN OFFSET_RAD   replay kneebench's own prediction
 *       (kneebench export --reference) through the exported functions, the states
 *       stepped exactly as kneebench steps them (knee_step); report and check the
 *       largest normwise relative error of force, moment and states per run
 *       (tolerance 1e-12). An extended model's reference (its header has dahl_w) adds
 *       the acceleration, the Dahl state and the lagged force; compile with -DEXT_LAG
 *       and/or -DEXT_DAHL when the model has those states.
 *   export_harness jac REF.csv SIGN OFFSET_RAD   Jacobians on a grid of knee states and on
 *       samples of the runs: against complex-step derivatives of the twin (1e-10) and
 *       central differences (1e-6), element by element, relative to |J_ij| floored
 *       at 1e-5 of that entry's largest magnitude over the points (see jac_judge).
 *   export_harness eval SIGN OFFSET_RAD          read "q qd L" lines, print the moment.
 *   export_harness grid DIR                      write a grid of joint inputs with the
 *       outputs and Jacobians (DIR/joint.txt), the same at the piston (DIR/piston.txt)
 *       and the latch steps (DIR/step.txt), for the MEX and MuJoCo comparisons.
 */
#include <complex.h>
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "knee.h"

#ifndef STATELESS
void knee_cs_eval(const double complex u[KNEE_NIN], double complex y[KNEE_NOUT]);
void knee_cs_force(const double complex p[KNEE_NP], double complex y[KNEE_NPO]);
#endif

static double g_sign = 1, g_off = 0;

#ifndef STATELESS
static double q_of(double theta) { return (theta - g_off) / g_sign; }

typedef struct sample {
    char run[64];
    double t, x, v, a, th, thd, L, w, y, F, M;
} sample;

#ifdef EXT_LAG
#define HAS_LAG 1
#else
#define HAS_LAG 0
#endif
#ifdef EXT_DAHL
#define HAS_DAHL 1
#else
#define HAS_DAHL 0
#endif
#ifdef EXT_ABS
#define HAS_ABS 1
#else
#define HAS_ABS 0
#endif

static sample *read_ref(const char *path, size_t *n)
{
    FILE *fp = fopen(path, "r");
    char line[1024];
    size_t cap = 0;
    sample *s = NULL;
    int ext = 0;
    *n = 0;
    if (!fp) {
        perror(path);
        exit(2);
    }
    while (fgets(line, sizeof line, fp)) {
        sample r;
        char *c;
        if (line[0] == '#')
            continue;
        if (!strncmp(line, "run,", 4)) {
            ext = strstr(line, "dahl_w") != NULL;
            continue;
        }
        c = strchr(line, ',');
        if (!c || (size_t)(c - line) >= sizeof r.run)
            exit(2);
        memcpy(r.run, line, (size_t)(c - line));
        r.run[c - line] = 0;
        r.a = r.w = r.y = 0;
        if (ext ? sscanf(c, ",%*d,%lf,%lf,%lf,%lf,%lf,%lf,%lf,%lf,%lf,%lf,%lf", &r.t, &r.x, &r.v, &r.a, &r.th, &r.thd,
                         &r.L, &r.w, &r.y, &r.F, &r.M) != 11
                : sscanf(c, ",%*d,%lf,%lf,%lf,%lf,%lf,%lf,%lf,%lf", &r.t, &r.x, &r.v, &r.th, &r.thd, &r.L, &r.F, &r.M) != 8)
            exit(2);
        if (*n == cap) {
            cap = cap ? 2 * cap : 4096;
            s = realloc(s, cap * sizeof *s);
            if (!s)
                exit(2);
        }
        s[(*n)++] = r;
    }
    fclose(fp);
    return s;
}

/* The states of sample i as kneebench has them (the reference's columns). */
static void ref_states(const sample *r, double *st)
{
    int k = 0;
    st[k++] = r->L;
    if (HAS_LAG)
        st[k++] = r->y;
    if (HAS_DAHL)
        st[k++] = r->w;
}

/* Joint inputs that give the reference's piston state: q and qd from theta, thetadot;
 * qdd solved from the (linear in qdd) piston acceleration of the kinematics. */
static void joint_inputs(const sample *r, double *u)
{
    double p0[KNEE_NP], p1[KNEE_NP];
    u[KNEE_IN_Q] = q_of(r->th);
    u[KNEE_IN_QD] = r->thd / g_sign;
    u[KNEE_IN_QDD] = 0;
    knee_kinematics(u, p0);
    u[KNEE_IN_QDD] = 1;
    knee_kinematics(u, p1);
    u[KNEE_IN_QDD] = (r->a - p0[KNEE_P_XDD]) / (p1[KNEE_P_XDD] - p0[KNEE_P_XDD]);
}

/* One run [i0, i1): the piston-level functions on kneebench's x, xd, xdd, and the
 * joint-level ones on the knee angle, each with its own states stepped over the sample
 * intervals (knee_step, knee_step_q) from the run's start (latch and Dahl state 0,
 * the lag settled on the first force). */
static int check_run(const sample *s, size_t i0, size_t i1, double tol)
{
    double pp[KNEE_NP], up[KNEE_NIN], dF = 0, dM = 0, dS = 0, Fmax = 0, Mmax = 0;
    for (size_t i = i0; i < i1; i++) {
        double p[KNEE_NP] = {0}, u[KNEE_NIN], y[KNEE_NPO], yq[KNEE_NOUT], sp[KNEE_NSTATE], sq[KNEE_NSTATE],
               ref[KNEE_NSTATE];
        p[KNEE_P_X] = s[i].x;
        p[KNEE_P_XD] = s[i].v;
        p[KNEE_P_XDD] = s[i].a;
        joint_inputs(&s[i], u);
        ref_states(&s[i], ref);
        if (i == i0) {
            for (int k = 0; k < KNEE_NSTATE; k++)
                sp[k] = sq[k] = k == 1 && HAS_LAG ? s[i].F : 0; /* settled lag, L = w = 0 */
        } else {
            knee_step(pp, p, s[i].t - s[i - 1].t, sp);
            knee_step_q(up, u, s[i].t - s[i - 1].t, sq);
        }
        for (int k = 0; k < KNEE_NSTATE; k++) {
            p[3 + k] = sp[k];
            u[3 + k] = sq[k];
            /* L and w are O(1); y is a force, judged relative to the run's largest */
            dS = fmax(dS, fmax(fabs(sp[k] - ref[k]), fabs(sq[k] - ref[k])) / (k == 1 && HAS_LAG ? fmax(Fmax, 1) : 1));
        }
        knee_force(p, y, NULL);
        knee_eval(u, yq, NULL);
        /* the moment from the piston force through the same Eq. 5.6 as kneebench */
        dF = fmax(dF, fabs(y[KNEE_PO_F] - s[i].F));
        dM = fmax(dM, fabs(g_sign * yq[KNEE_OUT_M] - s[i].M));
        Fmax = fmax(Fmax, fabs(s[i].F));
        Mmax = fmax(Mmax, fabs(s[i].M));
        memcpy(pp, p, sizeof pp);
        memcpy(up, u, sizeof up);
    }
    printf("%-18s %6zu samples: force %.2e, moment %.2e (relative to the run's largest), states %.2e\n", s[i0].run,
           i1 - i0, dF / Fmax, dM / Mmax, dS);
    return dF / Fmax <= tol && dM / Mmax <= tol && dS <= tol;
}

static int mode_ref(const char *path)
{
    size_t n, i0 = 0, runs = 0;
    int ok = 1;
    sample *s = read_ref(path, &n);
    for (size_t i = 1; i <= n; i++)
        if (i == n || strcmp(s[i].run, s[i0].run)) {
            ok &= check_run(s, i0, i, 1e-12);
            runs++;
            i0 = i;
        }
    free(s);
    printf("%zu runs: %s (tolerance 1e-12)\n", runs, ok ? "ok" : "FAIL");
    return ok && runs > 0 ? 0 : 1;
}

/* All Jacobians of one level over the test points: analytic, complex step, central
 * differences. Judged after the sweep, so each entry's floor (1e-5 of its largest
 * magnitude over the points) is known: an entry that is zero to rounding at one point
 * (a saturated switch, where 0.5 (1 - tanh z) keeps only absolute accuracy) is judged
 * on the scale it has where it matters. Central differences are not asked to beat
 * their own rounding, 10 eps max(|y|, sum_k |dy/du_k u_k|) / h: the gap within it does not count. */
#define MAXPTS 4096
typedef struct jstat {
    size_t n;
#define NENT (KNEE_NOUT * KNEE_NIN)
    double J[MAXPTS][NENT], cs[MAXPTS][NENT], cd[MAXPTS][NENT], noise[MAXPTS][NENT];
    unsigned char kink[MAXPTS]; /* |xd| within the differences' reach of 0 (see jac_collect) */
} jstat;

static void jac_collect(int piston, const double *u0, jstat *st)
{
    const int nin = piston ? KNEE_NP : KNEE_NIN, nout = piston ? KNEE_NPO : KNEE_NOUT;
    /* steps at 1/200 (positions) and 1/700 (rates) of each switch scale (x0 = 20 um, v0 = 2 mm/s, through
     * dx/dtheta ~ 0.03 m/rad at the knee); Richardson's extrapolation of two central
     * differences keeps the truncation at O(h^4); the states: the model is linear in y
     * and w, the latch smooth on its own scale */
    const double hq[6] = {3e-6, 1e-4, 1e-3, 1e-3, HAS_LAG ? 1e-2 : 1e-3, 1e-3},
                 hp[6] = {1e-7, 3e-6, 1e-3, 1e-3, HAS_LAG ? 1e-2 : 1e-3, 1e-3};
    double y[KNEE_NOUT];
    if (st->n == MAXPTS)
        return;
    if (piston)
        knee_force(u0, y, st->J[st->n]);
    else
        knee_eval(u0, y, st->J[st->n]);
    {
        /* An extended model with |xd| (Dahl, quadratic damping, asymmetric friction,
         * -DEXT_ABS) has a kink at xd = 0: a central difference straddling it is no
         * derivative, so there only the complex step judges (the exported sgn(0) = 0 is the
         * subgradient both the twin and a symmetric difference at exactly 0 take). With
         * -DEXT_ABS xd = 0 itself too: xd |xd| is C1 there but not C2, and Richardson's
         * extrapolation of differences across 0 is off by 2 q h / 3. */
        double p[KNEE_NP], xd;
        if (piston)
            xd = u0[KNEE_P_XD];
        else {
            knee_kinematics(u0, p);
            xd = p[KNEE_P_XD];
        }
        st->kink[st->n] = (HAS_DAHL || HAS_ABS) && (xd != 0 || HAS_ABS) && fabs(xd) < 4 * 3e-6;
    }
    for (int j = 0; j < nin; j++) {
        double complex uc[KNEE_NIN], yc[KNEE_NOUT];
        double h = piston ? hp[j] : hq[j], d[2][KNEE_NOUT], big[KNEE_NOUT] = {0};
        for (int k = 0; k < nin; k++)
            uc[k] = u0[k];
        uc[j] += I * 1e-30;
        if (piston)
            knee_cs_force(uc, yc);
        else
            knee_cs_eval(uc, yc);
        for (int r = 0; r < 2; r++) {
            double up[KNEE_NIN], um[KNEE_NIN], yp[KNEE_NOUT], ym[KNEE_NOUT], hr = (r + 1) * h;
            for (int k = 0; k < nin; k++)
                up[k] = um[k] = u0[k];
            up[j] += hr;
            um[j] -= hr;
            if (piston) {
                knee_force(up, yp, NULL);
                knee_force(um, ym, NULL);
            } else {
                knee_eval(up, yp, NULL);
                knee_eval(um, ym, NULL);
            }
            for (int i = 0; i < nout; i++) {
                d[r][i] = (yp[i] - ym[i]) / (2 * hr);
                big[i] = fmax(big[i], fmax(fabs(yp[i]), fabs(ym[i])));
            }
        }
        /* the rounding of y(u) is also that of its terms, which can cancel (the Dahl rate
         * rho (xd - |xd| w) as w -> sgn xd): eps sum_k |dy/du_k u_k| bounds it (the
         * condition of y), with the Jacobian the complex step checks independently */
        for (int i = 0; i < nout; i++)
            for (int k = 0; k < nin; k++)
                big[i] = fmax(big[i], fabs(st->J[st->n][i * nin + k] * u0[k]));
        for (int i = 0; i < nout; i++) {
            st->cs[st->n][i * nin + j] = cimag(yc[i]) / 1e-30;
            st->cd[st->n][i * nin + j] = (4 * d[0][i] - d[1][i]) / 3;
            st->noise[st->n][i * nin + j] = 10 * DBL_EPSILON * big[i] / h;
        }
    }
    st->n++;
}

static int jac_judge(const char *what, const jstat *st, int nent)
{
    double top[NENT] = {0}, ecs = 0, ecd = 0;
    size_t wcs = 0, wcd = 0, nkink = 0;
    int ecs_j = 0, ecd_j = 0;
    for (size_t k = 0; k < st->n; k++)
        for (int e = 0; e < nent; e++)
            top[e] = fmax(top[e], fabs(st->cs[k][e]));
    for (size_t k = 0; k < st->n; k++)
        for (int e = 0; e < nent; e++) {
            double scale = fmax(fabs(st->cs[k][e]), 1e-5 * top[e]), a, b;
            if (scale == 0)
                scale = 1;
            a = fabs(st->J[k][e] - st->cs[k][e]) / scale;
            /* a difference is not asked to beat its own rounding: the part of the gap within
             * it does not count */
            b = st->kink[k] ? 0 : fmax(0, fabs(st->J[k][e] - st->cd[k][e]) - st->noise[k][e]) / scale;
            nkink += st->kink[k] && e == 0;
            if (!(a <= ecs)) {
                ecs = isnan(a) ? INFINITY : a;
                wcs = k;
                ecs_j = e;
            }
            if (!(b <= ecd)) {
                ecd = isnan(b) ? INFINITY : b;
                wcd = k;
                ecd_j = e;
            }
        }
    printf("%s Jacobian, %zu points: complex step %.2e (tol 1e-10; worst entry %d at point %zu), central "
           "differences %.2e (tol 1e-6; entry %d at point %zu; %zu points at the |xd| kink left to the complex step)\n",
           what, st->n, ecs, ecs_j, wcs, ecd, ecd_j, wcd, nkink);
    return ecs <= 1e-10 && ecd <= 1e-6;
}

/* A test point; states after the latch (y, w) from st (the latch is L). */
static void jac_point(double th, double thd, double L, const double *st, jstat *sq, jstat *sp)
{
    double u[KNEE_NIN], p[KNEE_NP];
    u[KNEE_IN_Q] = q_of(th);
    u[KNEE_IN_QD] = thd / g_sign;
    u[KNEE_IN_QDD] = 0.3;
    u[KNEE_IN_L] = L;
    for (int k = 4; k < KNEE_NIN; k++)
        u[k] = st[k - 4];
    jac_collect(0, u, sq);
    knee_kinematics(u, p);
    jac_collect(1, p, sp);
}

static int mode_jac(const char *path)
{
    static const double th_deg[] = {-2, -0.5, 0, 0.05, 0.08, 0.1, 0.15, 0.25, 0.5, 1, 5, 20, 40, 60};
    static const double rate_deg[] = {-300, -50, -5, -0.5, -0.05, 0, 0.05, 0.5, 5, 50, 300};
    static const double Ls[] = {0, 0.25, 1};
    static jstat sq, sp;
    size_t n;
    int ok;
    sample *s = read_ref(path, &n);
    size_t k = 0;
    for (size_t a = 0; a < sizeof th_deg / sizeof th_deg[0]; a++)
        for (size_t b = 0; b < sizeof rate_deg / sizeof rate_deg[0]; b++)
            for (size_t c = 0; c < sizeof Ls / sizeof Ls[0]; c++, k++) {
                /* the other states spread over their ranges: y a force of +-600 N, w in [-1, 1] */
                double st[2] = {HAS_LAG ? 600 * sin(0.37 * (double)k) : cos(1.3 * (double)k), cos(1.3 * (double)k)};
                jac_point(th_deg[a] * 3.14159265358979323846 / 180, rate_deg[b] * 3.14159265358979323846 / 180, Ls[c],
                          st, &sq, &sp);
            }
    for (size_t i = 0; i < n; i += 11) {
        double st[2] = {HAS_LAG ? s[i].y : s[i].w, s[i].w};
        jac_point(s[i].th, s[i].thd, s[i].L, st, &sq, &sp);
    }
    free(s);
    ok = jac_judge("joint", &sq, KNEE_NOUT * KNEE_NIN);
    ok &= jac_judge("piston", &sp, KNEE_NPO * KNEE_NP);
    return ok ? 0 : 1;
}
#endif

#ifndef STATELESS
static FILE *open_out(const char *dir, const char *name)
{
    char path[4096];
    FILE *fp;
    snprintf(path, sizeof path, "%s/%s", dir, name);
    if (!(fp = fopen(path, "w"))) {
        perror(path);
        exit(2);
    }
    return fp;
}

static void put_row(FILE *fp, const double *u, int nin, const double *y, int nout, const double *J)
{
    for (int i = 0; i < nin; i++)
        fprintf(fp, "%.17g ", u[i]);
    for (int i = 0; i < nout; i++)
        fprintf(fp, "%.17g ", y[i]);
    for (int i = 0; i < nout * nin; i++)
        fprintf(fp, "%.17g%s", J[i], i + 1 < nout * nin ? " " : "\n");
}

static int mode_grid(const char *dir)
{
    static const double th_deg[] = {-1, 0, 0.08, 0.1, 0.2, 1, 10, 30, 60};
    static const double rate_deg[] = {-200, -5, -0.1, 0, 0.1, 5, 200};
    static const double Ls[] = {0, 0.5, 1};
    FILE *fj = open_out(dir, "joint.txt"), *fp = open_out(dir, "piston.txt"), *fs = open_out(dir, "step.txt");
    for (size_t a = 0; a < sizeof th_deg / sizeof th_deg[0]; a++)
        for (size_t b = 0; b < sizeof rate_deg / sizeof rate_deg[0]; b++)
            for (size_t c = 0; c < sizeof Ls / sizeof Ls[0]; c++) {
                double u[KNEE_NIN], p[KNEE_NP], y[KNEE_NOUT], J[KNEE_NOUT * KNEE_NIN];
                u[KNEE_IN_Q] = th_deg[a] * 3.14159265358979323846 / 180;
                u[KNEE_IN_QD] = rate_deg[b] * 3.14159265358979323846 / 180;
                u[KNEE_IN_QDD] = 0.5;
                u[KNEE_IN_L] = Ls[c];
                for (int k = 4; k < KNEE_NIN; k++)
                    u[k] = k == 4 && HAS_LAG ? 300 * Ls[c] - 100 : 0.5 - Ls[c];
                knee_eval(u, y, J);
                put_row(fj, u, KNEE_NIN, y, KNEE_NOUT, J);
                knee_kinematics(u, p);
                knee_force(p, y, J);
                put_row(fp, p, KNEE_NP, y, KNEE_NPO, J);
                fprintf(fs, "%.17g\n", knee_latch_step_q(u, 1 / 361.4));
            }
    fclose(fj);
    fclose(fp);
    fclose(fs);
    return 0;
}
#endif

static int mode_eval(void)
{
    double q, qd, L;
    while (scanf("%lf %lf %lf", &q, &qd, &L) == 3) {
        double u[KNEE_NIN], y[KNEE_NOUT];
        u[KNEE_IN_Q] = q;
        u[KNEE_IN_QD] = qd;
        u[KNEE_IN_QDD] = 0;
#ifndef STATELESS
        u[KNEE_IN_L] = L;
#endif
        knee_eval(u, y, NULL);
        printf("%.17g\n", y[KNEE_OUT_M]);
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc >= 4 && !strcmp(argv[1], "eval")) {
        g_sign = atof(argv[2]);
        g_off = atof(argv[3]);
        return mode_eval();
    }
#ifndef STATELESS
    if (argc == 3 && !strcmp(argv[1], "grid"))
        return mode_grid(argv[2]);
    if (argc == 5) {
        g_sign = atof(argv[3]);
        g_off = atof(argv[4]);
        if (!strcmp(argv[1], "ref"))
            return mode_ref(argv[2]);
        if (!strcmp(argv[1], "jac"))
            return mode_jac(argv[2]);
    }
#endif
    fprintf(stderr, "usage: export_harness ref|jac REF.csv SIGN OFFSET_RAD | eval SIGN OFFSET_RAD\n");
    return 2;
}
