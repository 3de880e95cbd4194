/* test_effect_recipe.c — every effect of the one list (kb_effects.h) has every part
 * the recipe (HACKING.md, "Add an effect to diagnose") asks for; a part left out fails
 * here, the message naming the file and what to add:
 * - its rows in kneebench-diagnose(1) (EFFECTS), kneebench-frame(1) (WORLD FILE) when
 *   the world can hide it, kneebench-file(5) when the extended model keeps parameters;
 * - its world part (kb_world_fx.h) with keys, and a trajectory case (tests/test_world.c)
 *   and a case hidden in the emulator's world (tests/diagnose_hidden.py);
 * - its extended part (kb_ext_fx.h): the operation of its stage, and a golden row
 *   below, worked out by hand from SPEC §7's form (not from the table), so a wrong
 *   formula in the table fails too; the export term of a knee effect, its state's
 *   ports and step. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_ext_fx.h"
#include "kb_test.h"
#include "kb_world_fx.h"

#define X_ID(id, name, w) #id,
static const char *const ids[KB_EFFECT_COUNT] = {KB_EFFECT_LIST(X_ID)};
#undef X_ID

static char *slurp(const char *rel)
{
    const char *src = getenv("KB_SRCDIR");
    char path[1024];
    snprintf(path, sizeof path, "%s/%s", src ? src : "..", rel);
    FILE *f = fopen(path, "rb");
    char *t = NULL;
    long n;
    if (!f || fseek(f, 0, SEEK_END) || (n = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) || !(t = calloc(1, (size_t)n + 1)) ||
        fread(t, 1, (size_t)n, f) != (size_t)n) {
        KB_CHECK(0, "cannot read %s", path);
        free(t);
        t = NULL;
    }
    if (f)
        fclose(f);
    return t;
}

static int has(const char *text, const char *a, const char *b)
{
    char needle[160];
    snprintf(needle, sizeof needle, "%s%s", a, b);
    return text && strstr(text, needle) != NULL;
}

/* Golden values of each effect's extended-model operation, by hand from SPEC §7. */
static const struct golden {
    kb_effect e;
    kb_ext_effects fx;
    double x, v, a, t, z; /* state (z: its own internal state) */
    double W[KB_MODEL_MAX_PHASES];
    double y, u0, u1, dt; /* LAG: previous output, input from u0 to u1 over dt */
    double want;
    const char *form;
} golden[] = {
    {KB_EFFECT_COULOMB, {.Fc = 20, .vc = 1e-3}, 0, 2e-3, 0, 0, 0, {0}, 0, 0, 0, 0, 19.280551601516336, "Fc tanh(v/vc)"},
    {KB_EFFECT_ASYMMETRIC, {.Fc_plus = 30, .Fc_minus = 10, .vc_asym = 2e-3}, 0, -1e-3, 0, 0, 0, {0}, 0, 0, 0, 0,
     -4.6211715726000975, "Fc- tanh(v/vc) in extension"},
    {KB_EFFECT_QUADRATIC, {.q = {1e5, 2e5, 3e4, 7}}, 0, 0.05, 0, 0, 0, {0.1, 0.6, 0.3, 0}, 0, 0, 0, 0, 347.5,
     "sum W_p q_p v|v|"},
    {KB_EFFECT_FORCE_LAG, {.tau_lag = 0.013}, 0, 0, 0, 0, 0, {0}, 0, 50, 50, 1 / 361.4, 9.586029407787972,
     "step: u (1 - e^(-dt/tau))"},
    {KB_EFFECT_INERTIA, {.m = 1.5}, 0, 0.1, -12, 0, 0, {0}, 0, 0, 0, 0, -18.0, "m a"},
    {KB_EFFECT_VISCOSITY, {.beta = -0.08}, 0, 0, 0, 2.0, 0, {0}, 0, 0, 0, 0, 0.84, "factor 1 + beta t"},
    {KB_EFFECT_OFFSET_DRIFT, {.d = 0.5}, 0, 0, 0, 3.0, 0, {0}, 0, 0, 0, 0, 1.5, "d t"},
    {KB_EFFECT_MAINS_HUM, {.A = 4, .f = 60, .phi = 1}, 0, 0, 0, 0.01, 0, {0}, 0, 0, 0, 0, -3.993384216607684,
     "A sin(2 pi f t + phi)"},
    {KB_EFFECT_STIFFNESS2, {.k2 = 1e6}, 0.02, 0, 0, 0, 0, {0}, 0, 0, 0, 0, 400.0, "k2 x^2"},
    {KB_EFFECT_HYSTERESIS, {.Fh = 50, .rho = 4.3e4}, 0, 0.1, 0, 0, 0.3, {0}, 0, 0, 0, 0, 15.0, "Fh w"},
};

static double ext_eval(const kb_ext_fx *x, const struct golden *g)
{
    double z[KB_EFFECT_COUNT] = {0};
    z[g->e] = g->z;
    kb_ext_at s = {g->t, g->x, g->v, g->a, fabs(g->v), 0, g->W, KB_MODEL_MAX_PHASES, z};
    switch (x->stage) {
    case KB_EXT_CYLINDER:
    case KB_EXT_SENSOR: return x->add ? x->add(&g->fx, &s, 0) : NAN;
    case KB_EXT_DAMPING: return x->factor ? x->factor(&g->fx, g->t) : NAN;
    case KB_EXT_LAG: return x->filter ? x->filter(&g->fx, g->y, g->u0, g->u1, g->dt) : NAN;
    default: return NAN;
    }
}

static void test_ext(kb_effect e, const char *name)
{
    const kb_ext_fx *x = kb_effect_ext(e);
    int rows = 0;
    KB_CHECK(x != NULL, "%s: no extended part: add .ext to its entry in src/diagnose/effects.c", name);
    if (!x)
        return;
    for (size_t i = 0; i < sizeof golden / sizeof golden[0]; i++)
        if (golden[i].e == e) {
            char what[160];
            snprintf(what, sizeof what, "%s: extended model, %s", name, golden[i].form);
            KB_CHECK_CLOSE(ext_eval(x, &golden[i]), golden[i].want, 1e-12 * fmax(1, fabs(golden[i].want)), what);
            rows++;
        }
    int has_op = x->stage == KB_EXT_SWITCH || (x->stage == KB_EXT_LAG ? x->filter != NULL
                                               : x->stage == KB_EXT_DAMPING ? x->factor != NULL
                                                                            : x->add != NULL);
    KB_CHECK(has_op, "%s: .ext has no operation for its stage (add, factor or filter)", name);
    KB_CHECK(x->stage == KB_EXT_SWITCH || rows > 0,
             "%s: no golden row of its extended force: add one to golden[] in tests/test_effect_recipe.c", name);
    KB_CHECK(x->sw_only || kb_ext_nparams(x) > 0, "%s: .ext lists no parameters (.param) nor says sw_only", name);
    KB_CHECK(x->in_knee || x->why_not, "%s: left out of the knee without a why_not", name);
    if (x->in_knee && (x->stage == KB_EXT_CYLINDER || x->stage == KB_EXT_LAG))
        KB_CHECK(x->xterm != NULL, "%s: no export term (.ext.xterm)", name);
    if (x->stage == KB_EXT_LAG || x->advance)
        KB_CHECK(x->c_step && x->state_cname && x->state_text && x->state_in.id && x->state_out.id,
                 "%s: a state without its export step, C name, text or ports (.ext.c_step, state_*)", name);
}

int main(void)
{
    char *diag = slurp("man/kneebench-diagnose.1"), *frame = slurp("man/kneebench-frame.1"),
         *file = slurp("man/kneebench-file.5"), *world = slurp("tests/test_world.c"),
         *hidden = slurp("tests/diagnose_hidden.py");
    for (int e = 0; e < KB_EFFECT_COUNT; e++) {
        const char *name = kb_effect_name((kb_effect)e);
        const kb_ext_fx *x = kb_effect_ext((kb_effect)e);
        const kb_fx_world *w = kb_effect_world((kb_effect)e);
        KB_CHECK(has(diag, ".B ", name) || has(diag, ".BR ", name) || has(diag, "\" ", name),
                 "%s: no row in man/kneebench-diagnose.1, EFFECTS (.B %s and its SPEC §7 form)", name, name);
        if (x && !x->sw_only)
            KB_CHECK(has(file, name, ""), "%s: not in man/kneebench-file.5 (its extended-model attributes)", name);
        if (!kb_effect_in_world((kb_effect)e))
            KB_CHECK(w == NULL, "%s: in_world 0 in kb_effects.h but the table has a .world part", name);
        else {
            KB_CHECK(w && kb_fx_nkeys(w) > 0, "%s: in_world 1 but no .world part with keys in its table entry", name);
            KB_CHECK(has(frame, name, " = {"), "%s: no group in man/kneebench-frame.1, WORLD FILE (%s = { ... };)", name,
                     name);
            for (int k = 0; w && k < kb_fx_nkeys(w); k++)
                KB_CHECK(has(frame, w->key[k].name, " ="), "%s: world key %s not in man/kneebench-frame.1", name,
                         w->key[k].name);
            KB_CHECK(has(world, "KB_EFFECT_", ids[e]),
                     "%s: no row or trajectory case in tests/test_world.c (KB_EFFECT_%s in test_fx_table_keys, "
                     "test_fx_table_forces, test_effects)", name, ids[e]);
            KB_CHECK(has(hidden, "\"", name),
                     "%s: no case hidden in the emulator's world in tests/diagnose_hidden.py", name);
        }
        test_ext((kb_effect)e, name);
    }
    free(diag), free(frame), free(file), free(world), free(hidden);
    return kb_test_done("test_effect_recipe");
}
