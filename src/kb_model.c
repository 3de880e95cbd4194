/* Switch variables and phase models (thesis §4.3 as corrected in SPEC §4). */
#include "kb_model.h"
#include "kb_error.h"

#include <math.h>
#include <string.h>

kb_switch_params kb_switch_default(void)
{
    kb_switch_params sp = {2e-3, 2e-5, 5e-5, 1e4, 1e4};
    return sp;
}

/* "thesis": the constants of thesis §4.3 read literally. The thesis gives x0 = 0.05
 * for both the velocity switch (Eq. 4.4) and the position switch (Eq. 4.16) and
 * x_hy = 0.005 cm. Positions there are evidently in cm (x_hy is quoted in cm, and a
 * 0.05 m zone would be twice the whole stroke), velocities in m/s would make 0.05 a
 * sensible flexion switch scale: so v0 = 0.05 m/s, x0 = 0.05 cm = 5e-4 m,
 * x_hy = 5e-5 m, k = 10000 /s for both latch rates. */
int kb_switch_preset(const char *name, kb_switch_params *out)
{
    if (!strcmp(name, "spec") || !strcmp(name, "default")) {
        *out = kb_switch_default();
        return KB_OK;
    }
    if (!strcmp(name, "thesis")) {
        kb_switch_params sp = {0.05, 5e-4, 5e-5, 1e4, 1e4};
        *out = sp;
        return KB_OK;
    }
    return kb_error(KB_EINVAL, "unknown switch preset '%s' (known: spec, thesis)", name);
}

int kb_switch_check(const kb_switch_params *sp)
{
    if (!(sp->v0 > 0) || !(sp->x0 > 0) || !isfinite(sp->x_hy) || !(sp->k_set >= 0) ||
        !(sp->k_reset >= 0) || !isfinite(sp->v0 + sp->x0 + sp->k_set + sp->k_reset))
        return kb_error(KB_ERANGE,
                        "switch constants: v0 and x0 must be positive, latch rates non-negative "
                        "(v0 = %g, x0 = %g, x_hy = %g, k_set = %g, k_reset = %g)",
                        sp->v0, sp->x0, sp->x_hy, sp->k_set, sp->k_reset);
    return KB_OK;
}

int kb_model_parse(const char *name, kb_model_kind *kind)
{
    if (!strcmp(name, "linear")) *kind = KB_MODEL_LINEAR;
    else if (!strcmp(name, "2phase")) *kind = KB_MODEL_2PHASE;
    else if (!strcmp(name, "4phase")) *kind = KB_MODEL_4PHASE;
    else return kb_error(KB_EINVAL, "unknown model '%s' (known: linear, 2phase, 4phase)", name);
    return KB_OK;
}

const char *kb_model_name(kb_model_kind kind)
{
    switch (kind) {
    case KB_MODEL_LINEAR: return "linear";
    case KB_MODEL_2PHASE: return "2phase";
    case KB_MODEL_4PHASE: return "4phase";
    }
    return "unknown";
}

int kb_model_nphases(kb_model_kind kind) { return (int)kind; }
int kb_model_ncoef(kb_model_kind kind) { return KB_COEF_PER_PHASE * (int)kind; }

const char *kb_model_phase_name(kb_model_kind kind, int phase)
{
    static const char *const two[] = {"low_force", "high_force"};
    static const char *const four[] = {"stance_flexion", "swing_flexion", "extension", "hyperextension"};
    if (phase < 0 || phase >= kb_model_nphases(kind))
        return "none";
    switch (kind) {
    case KB_MODEL_LINEAR: return "all";
    case KB_MODEL_2PHASE: return two[phase];
    case KB_MODEL_4PHASE: return four[phase];
    }
    return "none";
}

double kb_switch_s1(const kb_switch_params *sp, double v) { return 0.5 * (1.0 + tanh(v / sp->v0)); }
double kb_switch_h(const kb_switch_params *sp, double x) { return 0.5 * (1.0 - tanh((x - sp->x_hy) / sp->x0)); }

/* Reset gate R: open only clearly outside the hyperextension zone (x_r = x_hy + 4 x0),
 * so the reset cannot leak inside the zone and a slow latch can still set (SPEC §4). */
static double kb_switch_r(const kb_switch_params *sp, double x)
{
    return 0.5 * (1.0 + tanh((x - (sp->x_hy + 4.0 * sp->x0)) / sp->x0));
}

/* Bounded latch replacing thesis Eq. 4.5–4.6 (erratum: 4.6 has an unbounded
 * equilibrium). With inputs held over dt the ODE dL/dt = a(1-L) - bL is linear, so
 * it is integrated exactly: L -> L_inf + (L - L_inf) exp(-(a+b) dt). Exact
 * integration keeps L in [0, 1] however stiff k_set and k_reset are. h, r, s1: the
 * switches H(x), R(x), S1(v) at the sample. */
static double latch_step_sw(const kb_switch_params *sp, double L, double h, double r, double s1, double dt)
{
    double a = sp->k_set * h;
    double b = sp->k_reset * r * (1.0 - s1);
    double s = a + b;
    if (s <= 0.0)
        return L;
    double Linf = a / s;
    return Linf + (L - Linf) * exp(-s * dt);
}

double kb_latch_step(const kb_switch_params *sp, double L, double x, double v, double dt)
{
    return latch_step_sw(sp, L, kb_switch_h(sp, x), kb_switch_r(sp, x), kb_switch_s1(sp, v), dt);
}

/* Phase weights (SPEC §4). 2-phase: S_high = S1 (1 - L) is stance flexion (thesis
 * Eq. 4.3 with S3 = 1 - S_high). 4-phase by name (erratum: Eq. 4.13–4.14 swap S5/S6):
 * stance flexion S1 (1-L) S8, swing flexion S1 L S8, extension (1-S1) S8,
 * hyperextension 1 - S8 with S8 = 1 - H (Eq. 4.16). */
static void phase_weights_sw(kb_model_kind kind, double s1, double h, double L, double *w)
{
    switch (kind) {
    case KB_MODEL_LINEAR:
        w[0] = 1.0;
        break;
    case KB_MODEL_2PHASE:
        w[1] = s1 * (1.0 - L);
        w[0] = 1.0 - w[1];
        break;
    case KB_MODEL_4PHASE: {
        double s8 = 1.0 - h;
        w[0] = s1 * (1.0 - L) * s8;
        w[1] = s1 * L * s8;
        w[2] = (1.0 - s1) * s8;
        w[3] = 1.0 - s8;
        break;
    }
    }
}

void kb_model_phase_weights(kb_model_kind kind, const kb_switch_params *sp, double x, double v,
                            double L, double *w)
{
    phase_weights_sw(kind, kb_switch_s1(sp, v), kind == KB_MODEL_4PHASE ? kb_switch_h(sp, x) : 0.0, L, w);
}

/* One sample's row of kb_model_switches: S1(v), H(x), R(x). */
static void switch_row(const kb_switch_params *sp, double x, double v, double *s)
{
    s[0] = kb_switch_s1(sp, v);
    s[1] = kb_switch_h(sp, x);
    s[2] = kb_switch_r(sp, x);
}

int kb_model_switches(const kb_switch_params *sp, size_t n, const double *x, const double *v, double *S)
{
    int rc = kb_switch_check(sp);
    if (rc)
        return rc;
    for (size_t i = 0; i < n; i++) {
        if (!isfinite(x[i]) || !isfinite(v[i]))
            return kb_error(KB_ENUMERIC, "model switches: non-finite input at sample %zu", i);
        switch_row(sp, x[i], v[i], S + 3 * i);
    }
    return KB_OK;
}

/* The latch at sample i uses the inputs of sample i held over the interval that ends
 * there (t[i] - t[i-1]), so L[0] = 0 at the run start. The switches come from S
 * (kb_model_switches) or, S NULL, from x and v. */
static int weights_loop(kb_model_kind kind, const kb_switch_params *sp, size_t n, const double *t,
                        const double *x, const double *v, const double *S, double *W, double *L_out)
{
    int np = kb_model_nphases(kind);
    int rc = kb_switch_check(sp);
    double L = 0.0;
    if (rc)
        return rc;
    for (size_t i = 0; i < n; i++) {
        double own[3];
        const double *sw = S ? S + 3 * i : own; /* S1, H, R */
        if ((!S && (!isfinite(x[i]) || !isfinite(v[i]))) || !isfinite(t[i]))
            return kb_error(KB_ENUMERIC, "model weights: non-finite input at sample %zu", i);
        if (!S)
            switch_row(sp, x[i], v[i], own);
        if (i > 0) {
            double dt = t[i] - t[i - 1];
            if (!(dt > 0))
                return kb_error(KB_EFORMAT, "model weights: time not increasing at sample %zu", i);
            L = latch_step_sw(sp, L, sw[1], sw[2], sw[0], dt);
        }
        if (L_out)
            L_out[i] = L;
        phase_weights_sw(kind, sw[0], sw[1], L, W + i * (size_t)np);
    }
    return KB_OK;
}

int kb_model_weights(kb_model_kind kind, const kb_switch_params *sp, size_t n, const double *t,
                     const double *x, const double *v, double *W, double *L_out)
{
    return weights_loop(kind, sp, n, t, x, v, NULL, W, L_out);
}

int kb_model_weights_sw(kb_model_kind kind, const kb_switch_params *sp, size_t n, const double *t,
                        const double *S, double *W, double *L_out)
{
    return weights_loop(kind, sp, n, t, NULL, NULL, S, W, L_out);
}

void kb_model_design(kb_model_kind kind, size_t n, const double *W, const double *x,
                     const double *v, double *A)
{
    int np = kb_model_nphases(kind), nc = kb_model_ncoef(kind);
    for (size_t i = 0; i < n; i++) {
        double *row = A + i * (size_t)nc;
        const double *w = W + i * (size_t)np;
        for (int p = 0; p < np; p++) {
            row[KB_COEF_PER_PHASE * p + KB_COEF_C] = w[p] * v[i];
            row[KB_COEF_PER_PHASE * p + KB_COEF_K] = w[p] * x[i];
            row[KB_COEF_PER_PHASE * p + KB_COEF_F] = w[p];
        }
    }
}

void kb_model_force(kb_model_kind kind, size_t n, const double *W, const double *x,
                    const double *v, const double *coef, double *F)
{
    int np = kb_model_nphases(kind);
    for (size_t i = 0; i < n; i++) {
        const double *w = W + i * (size_t)np;
        double f = 0.0;
        for (int p = 0; p < np; p++) {
            const double *c = coef + KB_COEF_PER_PHASE * p;
            f += w[p] * (c[KB_COEF_C] * v[i] + c[KB_COEF_K] * x[i] + c[KB_COEF_F]);
        }
        F[i] = f;
    }
}
