/* swing.c — the exported knee (kneebench export --target c --name knee) in a swing-phase
 * simulation: shank and foot as one pendulum hanging from the knee, the thigh's motion
 * prescribed, integrated with GSL's implicit BDF solver (msbdf), which is given the
 * exported analytic Jacobian. Worked example of the README; tests/export_swing.sh runs it.
 *
 *   swing [--latch L0] [--method bdf|rk8pd] > trajectory.csv   (summary on stderr)
 *
 * Anthropometry (Winter, Biomechanics and Motor Control of Human Movement, table 4.1)
 * for a 75 kg, 1.75 m subject: thigh length 0.245 H; shank 0.0465 M, length 0.246 H,
 * centre of mass 0.433 L from the knee, radius of gyration 0.302 L about it; foot
 * 0.0145 M, centre of mass taken on the shank axis 0.03 m below the ankle, radius of
 * gyration 0.475 of its length 0.152 H. Combined about the knee: m = 4.58 kg,
 * d = 0.251 m, I = 0.428 kg m^2 (computed below).
 *
 * Thigh (hip fixed, or moving at constant speed): its angle from the vertical phi(t),
 * positive forward, cubic Hermite pieces: -10 deg flexing at 100 deg/s at toe-off,
 * 10 deg at 230 deg/s at 0.12 s, 25 deg at rest at 0.30 s, easing to 22 deg at heel
 * strike, 0.456 s (40 % of Winter's 1.14 s natural cycle). Knee at toe-off: 38 deg flexion, flexing at 250 deg/s.
 *
 * Shank angle psi from the vertical, knee flexion theta = phi - psi. About the moving
 * knee K: I psi'' = -m g d sin psi - m d (K''x cos psi + K''y sin psi) - M(theta, theta', L)
 * (the knee moment M acts on theta, so on psi with the opposite sign), and dL/dt from the
 * model. The S-N-S has an extension stop: below theta = 0 a stiff bumper (K_STOP, C_STOP)
 * stands in for it. */
#include <gsl/gsl_errno.h>
#include <gsl/gsl_matrix.h>
#include <gsl/gsl_odeiv2.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "knee.h"

#define DEG (3.14159265358979323846 / 180)

typedef struct body {
    double m, d, I, lt, g;
} body;

static body winter(double M, double H)
{
    double ms = 0.0465 * M, Ls = 0.246 * H, ds = 0.433 * Ls, rs = 0.302 * Ls;
    double mf = 0.0145 * M, df = Ls + 0.03, rf = 0.475 * 0.152 * H;
    body b = {ms + mf, (ms * ds + mf * df) / (ms + mf), ms * (rs * rs + ds * ds) + mf * (rf * rf + df * df), 0.245 * H,
              9.81};
    return b;
}

/* Cubic Hermite between (t0, p0, v0) and (t1, p1, v1): angle, rate, acceleration. */
static void hermite(double t, double t0, double p0, double v0, double t1, double p1, double v1, double *p, double *v,
                    double *a)
{
    double h = t1 - t0, s = (t - t0) / h, s2 = s * s, s3 = s2 * s;
    *p = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * h * v0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * h * v1;
    *v = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * h * v0 + (-6 * s2 + 6 * s) * p1 + (3 * s2 - 2 * s) * h * v1) / h;
    *a = ((12 * s - 6) * p0 + (6 * s - 4) * h * v0 + (-12 * s + 6) * p1 + (6 * s - 2) * h * v1) / (h * h);
}

#define T_SWING 0.456

static void thigh(double t, double *p, double *v, double *a)
{
    if (t < 0.12)
        hermite(t, 0, -10 * DEG, 100 * DEG, 0.12, 10 * DEG, 230 * DEG, p, v, a);
    else if (t < 0.30)
        hermite(t, 0.12, 10 * DEG, 230 * DEG, 0.30, 25 * DEG, 0, p, v, a);
    else
        hermite(fmin(t, T_SWING), 0.30, 25 * DEG, 0, T_SWING, 22 * DEG, 0, p, v, a);
}

/* The extension stop, and its derivatives in theta and theta'. It must dominate the
 * model's hyperextension phase, which is fitted on a zone a tenth of a degree wide and
 * comes out with negative stiffness and damping (outside the valid range the sidecar
 * states: there is no data there). */
#define K_STOP 2e4 /* N m/rad */
#define C_STOP 150 /* N m s/rad: damping ratio ~0.8 against the shank's inertia */
static double bumper(double th, double thd, double *dth, double *dthd)
{
    *dth = *dthd = 0;
    if (th >= 0)
        return 0;
    *dth = -K_STOP;
    *dthd = -C_STOP;
    return -K_STOP * th - C_STOP * thd;
}

typedef struct sim {
    body b;
    double knee_moment, stop_moment; /* last evaluation, for output */
} sim;

/* y = [psi, psi', L] */
static int rhs(double t, const double y[], double f[], void *par)
{
    sim *s = par;
    const body *b = &s->b;
    double p, v, a, u[KNEE_NIN], out[KNEE_NOUT], db, dbd;
    thigh(t, &p, &v, &a);
    u[KNEE_IN_Q] = p - y[0];
    u[KNEE_IN_QD] = v - y[1];
    u[KNEE_IN_QDD] = 0; /* unused by the 2- and 4-phase models */
    u[KNEE_IN_L] = y[2];
    knee_eval(u, out, NULL);
    double Ms = bumper(u[KNEE_IN_Q], u[KNEE_IN_QD], &db, &dbd), Mk = out[KNEE_OUT_M] + Ms;
    double ax = b->lt * (a * cos(p) - v * v * sin(p)), ay = b->lt * (a * sin(p) + v * v * cos(p));
    f[0] = y[1];
    f[1] = (-b->m * b->g * b->d * sin(y[0]) - b->m * b->d * (ax * cos(y[0]) + ay * sin(y[0])) - Mk) / b->I;
    f[2] = out[KNEE_OUT_LDOT];
    s->knee_moment = out[KNEE_OUT_M];
    s->stop_moment = Ms;
    return GSL_SUCCESS;
}

/* The ODE's Jacobian from the exported one: theta = phi - psi, so d/dpsi = -d/dq. The
 * explicit time derivative goes through the thigh only; a central difference is
 * enough there (BDF uses it only to converge its Newton iteration). */
static int jac(double t, const double y[], double *dfdy, double dfdt[], void *par)
{
    sim *s = par;
    const body *b = &s->b;
    double p, v, a, u[KNEE_NIN], out[KNEE_NOUT], J[KNEE_NOUT * KNEE_NIN], db, dbd, fp[3], fm[3], h = 1e-6;
    thigh(t, &p, &v, &a);
    u[KNEE_IN_Q] = p - y[0];
    u[KNEE_IN_QD] = v - y[1];
    u[KNEE_IN_QDD] = 0;
    u[KNEE_IN_L] = y[2];
    knee_eval(u, out, J);
    bumper(u[KNEE_IN_Q], u[KNEE_IN_QD], &db, &dbd);
    double ax = b->lt * (a * cos(p) - v * v * sin(p)), ay = b->lt * (a * sin(p) + v * v * cos(p));
    gsl_matrix_view m = gsl_matrix_view_array(dfdy, 3, 3);
    gsl_matrix_set(&m.matrix, 0, 0, 0);
    gsl_matrix_set(&m.matrix, 0, 1, 1);
    gsl_matrix_set(&m.matrix, 0, 2, 0);
    gsl_matrix_set(&m.matrix, 1, 0,
                   (-b->m * b->g * b->d * cos(y[0]) - b->m * b->d * (-ax * sin(y[0]) + ay * cos(y[0])) +
                    J[KNEE_OUT_M * KNEE_NIN + KNEE_IN_Q] + db) / b->I);
    gsl_matrix_set(&m.matrix, 1, 1, (J[KNEE_OUT_M * KNEE_NIN + KNEE_IN_QD] + dbd) / b->I);
    gsl_matrix_set(&m.matrix, 1, 2, -J[KNEE_OUT_M * KNEE_NIN + KNEE_IN_L] / b->I);
    gsl_matrix_set(&m.matrix, 2, 0, -J[KNEE_OUT_LDOT * KNEE_NIN + KNEE_IN_Q]);
    gsl_matrix_set(&m.matrix, 2, 1, -J[KNEE_OUT_LDOT * KNEE_NIN + KNEE_IN_QD]);
    gsl_matrix_set(&m.matrix, 2, 2, J[KNEE_OUT_LDOT * KNEE_NIN + KNEE_IN_L]);
    rhs(t + h, y, fp, par);
    rhs(t - h, y, fm, par);
    for (int i = 0; i < 3; i++)
        dfdt[i] = (fp[i] - fm[i]) / (2 * h);
    return GSL_SUCCESS;
}

int main(int argc, char **argv)
{
    double L0 = 1, t = 0, peak = -1e9, t_peak = 0, p, v, a;
    const gsl_odeiv2_step_type *method = gsl_odeiv2_step_msbdf;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--latch"))
            L0 = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--method"))
            method = !strcmp(argv[i + 1], "rk8pd") ? gsl_odeiv2_step_rk8pd : gsl_odeiv2_step_msbdf;
    }
    sim s = {winter(75, 1.75), 0};
    gsl_odeiv2_system sys = {rhs, jac, 3, &s};
    gsl_odeiv2_driver *drv = gsl_odeiv2_driver_alloc_y_new(&sys, method, 1e-6, 1e-9, 1e-9);
    thigh(0, &p, &v, &a);
    double y[3] = {p - 38 * DEG, v - 250 * DEG, L0};
    printf("time_s,thigh_deg,knee_deg,knee_rate_deg_per_s,latch,knee_moment_Nm,stop_moment_Nm\n");
    for (int k = 0; k <= 456; k++) {
        double ti = k * 1e-3, f[3];
        if (k > 0 && gsl_odeiv2_driver_apply(drv, &t, ti, y) != GSL_SUCCESS) {
            fprintf(stderr, "swing: the solver failed at t = %g s\n", t);
            return 1;
        }
        rhs(ti, y, f, &s);
        thigh(ti, &p, &v, &a);
        double th = (p - y[0]) / DEG;
        printf("%.3f,%.4f,%.4f,%.3f,%.6f,%.4f,%.4f\n", ti, p / DEG, th, (v - y[1]) / DEG, y[2], s.knee_moment,
               s.stop_moment);
        if (th > peak) {
            peak = th;
            t_peak = ti;
        }
    }
    thigh(T_SWING, &p, &v, &a);
    fprintf(stderr, "peak swing flexion %.2f deg at %.3f s; at heel strike %.2f deg; latch %.3f\n", peak, t_peak,
            (p - y[0]) / DEG, y[2]);
    fprintf(stderr, "body: m %.3f kg, d %.4f m, I %.4f kg m^2, thigh %.4f m\n", s.b.m, s.b.d, s.b.I, s.b.lt);
    gsl_odeiv2_driver_free(drv);
    return 0;
}
