/* The checks of diagnose (SPEC §8, Honest answers; src/diagnose/checks.c) on records
 * whose truth is known: strokes back and forth (raised-cosine speed ramps, a dwell at
 * each end) at chosen speeds, the force F = c v + k x + f + (Fc + b s) tanh(v / vc)
 * of the piston, s its travel since the last reversal (a friction that builds over the
 * stroke), behind a backlash of the table, with seeded sensor noise, diagnosed with the
 * linear model, the last run held out. One row per case:
 *  - two speeds (one per direction): c, f and the Coulomb level not identifiable, the
 *    two force levels determined (within 2 % of c v + Fc + f at each speed);
 *  - many speeds: the same law, c identifiable and within 10 % of the truth;
 *  - a negative spring in the data of a passive damper: k physical false, and why;
 *  - a declared spring: a positive k physical;
 *  - pure friction, one speed per run, friction not in the vocabulary: c differs run
 *    by run, invariant false, falls as 1/speed;
 *  - a friction that builds over the stroke behind a backlash (outside the vocabulary):
 *    some base coefficient invariant false; three speeds over the fit runs, the slowest
 *    run filling most of the time: c identifiable (and not the same run by run);
 *  - a fit run too short to cut in three pieces: invariant null, and it says so;
 *  - two speeds per direction, the slow strokes filling 75-85 % of the time (speeds,
 *    c and Fc drawn from the seed): c identifiable and within 10 % of the truth (two
 *    distinct speeds separate damping from a friction level, whatever the time at each);
 *  - one speed per direction (drawn) with long acceleration ramps and a stroke-to-stroke
 *    scatter of the speed: still one speed, c not identifiable, the levels determined. */
#include <gsl/gsl_randist.h>
#include <gsl/gsl_rng.h>
#include <stdlib.h>
#include <string.h>

#include "kb_diagnose.h"
#include "kb_error.h"
#include "kb_file.h"
#include "kb_test.h"

#define MAXR 4

/* What a check must say: ANY (not checked), YES, NO, NUL (invariant null). */
enum { ANY = 0, YES, NO, NUL };

/* One case: the law, the strokes, what the checks must say. */
typedef struct row {
    const char *legend;
    int nruns;
    double scale[MAXR];          /* each run's speeds: the lists times this */
    double ascale[MAXR];         /* each run's stroke: amp times this (0: 1) */
    double up[4], down[4];       /* stroke speeds [m/s], cycled; 0 ends a list */
    int strokes;                 /* per run */
    int short_fit;               /* strokes of the fit run (0: strokes) */
    double amp, x0;              /* stroke [m], where it starts [m] */
    double c, k, f, Fc, vc, build, backlash; /* the law (SI; vc 0: 1 mm/s) */
    double spring;               /* spring_n_per_m declared (0: none) */
    kb_effect_mask effects;      /* 0: the default vocabulary */
    int c_ident, f_ident, k_ident, k_phys, c_inv; /* expected (ANY YES NO NUL) */
    int any_inv_false;           /* YES: some base coefficient invariant false */
    double c_want;               /* > 0: c after within 10 % of it */
    const char *why;             /* a substring of some check's why (NULL: none) */
    int draw;                    /* DRAW_TWO, DRAW_ONE: speeds, c, Fc drawn (0: as given) */
    double ramp;                 /* speed ramp at each end of a stroke [s] (0: 0.05) */
    double jitter;               /* relative sd of a stroke's speed, stroke to stroke */
} row;

/* Rows whose speeds and law come from the seed (draw_row). */
enum { DRAW_TWO = 1, DRAW_ONE };
#define MAXS 64                  /* strokes a run at most */

#define MM 1e-3
#define MANY {5 * MM, 10 * MM, 20 * MM, 40 * MM}
static const row rows[] = {
    {.legend = "two speeds, damping and friction", .nruns = 2, .scale = {1, 1}, .up = {5 * MM}, .down = {11 * MM},
     .strokes = 8, .amp = 0.03, .c = 300, .f = 1, .Fc = 3, .c_ident = NO, .f_ident = NO, .k_ident = YES,
     .why = "one speed per direction"},
    {.legend = "many speeds, damping and friction", .nruns = 2, .scale = {1, 1}, .up = {10 * MM, 20 * MM},
     .down = {20 * MM, 10 * MM}, .strokes = 16, .amp = 0.03, .c = 300, .f = 1, .Fc = 3, .c_ident = YES,
     .f_ident = YES, .k_ident = YES, .c_inv = YES, .c_want = 300},
    {.legend = "positions far from zero", .nruns = 2, .scale = {1, 1}, .up = {10 * MM, 20 * MM},
     .down = {20 * MM, 10 * MM}, .strokes = 16, .amp = 0.03, .x0 = 0.5, .c = 300, .f = 1, .Fc = 3, .c_ident = YES,
     .k_ident = YES, .f_ident = NO, .c_want = 300, .why = "collinear"},
    {.legend = "a negative spring in a passive damper", .nruns = 2, .scale = {1, 1}, .up = MANY, .down = MANY,
     .strokes = 8, .amp = 0.03, .c = 300, .k = -800, .f = 1, .c_ident = YES, .k_phys = NO, .why = "negative spring"},
    {.legend = "a declared spring", .nruns = 2, .scale = {1, 1}, .up = MANY, .down = MANY, .strokes = 8, .amp = 0.03,
     .c = 300, .k = 800, .f = 1, .spring = 800, .c_ident = YES, .k_ident = YES, .k_phys = YES},
    {.legend = "friction read as damping, one speed per run", .nruns = 4, .scale = {0.5, 1, 2, 4}, .up = {10 * MM},
     .down = {10 * MM}, .strokes = 6, .amp = 0.03, .c = 20, .Fc = 10, .effects = KB_EFFECT_BIT(KB_EFFECT_INERTIA),
     .c_inv = NO, .any_inv_false = YES, .why = "1/speed"},
    {.legend = "friction building over the stroke, backlash", .nruns = 4, .scale = {0.5, 1, 2, 4},
     .ascale = {1, 0.5, 0.25, 0.75}, .up = {10 * MM}, .down = {10 * MM}, .strokes = 6, .amp = 0.03, .c = 20, .Fc = 5,
     .build = 400, .backlash = 1e-3, .c_ident = YES, .any_inv_false = YES, .why = "piece by piece"},
    {.legend = "a fit run too short to cut in pieces", .nruns = 2, .scale = {1, 1}, .up = {40 * MM, 20 * MM},
     .down = {40 * MM, 10 * MM}, .strokes = 8, .short_fit = 2, .amp = 0.015, .c = 300, .f = 1,
     .effects = KB_EFFECT_BIT(KB_EFFECT_INERTIA), .c_inv = NUL, .why = "invariance not tested"},
    {.legend = "two speeds a direction, the slow one 75-85 % of the time", .draw = DRAW_TWO, .nruns = 2,
     .scale = {1, 1}, .strokes = 16, .amp = 0.03, .f = 1, .c_ident = YES, .k_ident = YES},
    {.legend = "two speeds a direction, slow most of the time, again", .draw = DRAW_TWO, .nruns = 2,
     .scale = {1, 1}, .strokes = 12, .amp = 0.03, .f = -0.5, .c_ident = YES},
    {.legend = "one speed a direction, long ramps, speed scatter", .draw = DRAW_ONE, .nruns = 2, .scale = {1, 1},
     .strokes = 12, .amp = 0.03, .f = 1, .ramp = 0.4, .jitter = 0.06, .c_ident = NO, .f_ident = NO,
     .why = "one speed per direction"},
};

/* The drawn rows' speeds and law: two speeds a direction, the fast one 3.2-5.5 times
 * the slow (the slow strokes then hold 76-85 % of the steady time), or one a
 * direction; c and Fc drawn too, and c is what c after must be within 10 % of. */
static void draw_row(row *w, gsl_rng *rng)
{
    w->c = gsl_ran_flat(rng, 150, 400), w->Fc = gsl_ran_flat(rng, 2, 5);
    for (int d = 0; d < 2; d++) {
        double *l = d ? w->down : w->up, slow = gsl_ran_flat(rng, 4 * MM, 8 * MM);
        memset(l, 0, 4 * sizeof *l);
        l[0] = slow;
        if (w->draw == DRAW_TWO)
            l[1] = slow * gsl_ran_flat(rng, 3.2, 5.5);
    }
    if (w->draw == DRAW_TWO)
        w->c_want = w->c;
    printf("%s: drawn c %.4g Fc %.4g, up %.3g %.3g, down %.3g %.3g mm/s\n", w->legend, w->c, w->Fc, w->up[0] / MM,
           w->up[1] / MM, w->down[0] / MM, w->down[1] / MM);
}

/* Run r of row w: table motion x (strokes between 0 and amp), the piston behind the
 * backlash, its force, at 100 Hz, integrated at 1 kHz. */
static kb_run *make_run(const row *w, int r, gsl_rng *rng)
{
    const double dt = 1e-4, ts = 0.01, ta = w->ramp > 0 ? w->ramp : 0.05, dwell = 0.15;
    int strokes = r == 0 && w->short_fit ? w->short_fit : w->strokes;
    double amp = w->amp * (w->ascale[r] > 0 ? w->ascale[r] : 1), tot = 0.5, spd[MAXS];
    if (strokes > MAXS)
        return NULL;
    for (int s = 0; s < strokes; s++) { /* each stroke's speed, its scatter drawn */
        const double *l = s % 2 ? w->down : w->up;
        int nl = 0;
        while (nl < 4 && l[nl] > 0)
            nl++;
        spd[s] = l[(s / 2) % nl] * w->scale[r] * (w->jitter > 0 ? 1 + gsl_ran_gaussian(rng, w->jitter) : 1);
        tot += amp / spd[s] + ta + dwell;
    }
    tot += 0.5;
    size_t n = (size_t)(tot / ts), k = 0;
    kb_run *run = kb_run_new(n, 0);
    if (!run)
        return NULL;
    snprintf(run->info.id, sizeof run->info.id, "r%d", r + 1);
    snprintf(run->info.cadence, sizeof run->info.cadence, "normal");
    snprintf(run->info.status, sizeof run->info.status, "complete");
    snprintf(run->info.started, sizeof run->info.started, "2026-12-22T00:00:00Z");
    run->info.rate_hz = 1 / ts, run->info.cycles = 1, run->info.cycle_period_s = tot;
    double x = w->x0, p = w->x0, dist = 0, t = 0, pv = 0, vlast = 0, vc = w->vc > 0 ? w->vc : 1e-3;
    int s = 0, dir = 1;
    double t0 = 0.5, dur = 0, sp = 0;
    for (long it = 0; k < n; it++, t = it * dt) {
        if (t >= t0 && s < strokes && dur == 0) { /* the next stroke */
            sp = spd[s];
            dur = amp / sp; /* a ramp each end: sp ta / 2 less, a ramp's time more */
            dir = s % 2 ? -1 : 1;
        }
        double v = 0;
        if (dur > 0 && t >= t0) {
            double u = t - t0;
            v = u < ta ? 0.5 * (1 - cos(M_PI * u / ta)) : u > dur ? 0.5 * (1 - cos(M_PI * (dur + ta - u) / ta)) : 1;
            v *= dir * sp;
            if (u >= dur + ta)
                v = 0, t0 = t + dwell, dur = 0, s++;
        }
        x += v * dt;
        double pn = p; /* the piston: dragged once the table takes up the backlash */
        if (x - pn > w->backlash / 2)
            pn = x - w->backlash / 2;
        if (pn - x > w->backlash / 2)
            pn = x + w->backlash / 2;
        pv = (pn - p) / dt;
        if (pv * vlast < 0)
            dist = 0;
        if (pv != 0)
            vlast = pv;
        dist += fabs(pn - p);
        p = pn;
        if (it % (long)(ts / dt + 0.5) == 0) {
            double F = w->c * pv + w->k * x + w->f + (w->Fc + w->build * dist) * tanh(pv / vc);
            run->time[k] = (double)k * ts;
            run->position[k] = x + gsl_ran_gaussian(rng, 2e-6);
            run->position_cmd[k] = x;
            run->force[k] = F + gsl_ran_gaussian(rng, 0.05);
            run->cycle[k] = 0;
            run->phase[k] = run->time[k] / tot;
            run->flags[k] = 0;
            k++;
        }
    }
    return run;
}

/* A check's verdict (1, 0; invariant: -1 null) against what the row wants. */
static void expect(const char *legend, const char *what, int want, int got)
{
    if (want == ANY)
        return;
    int w = want == YES ? 1 : want == NO ? 0 : -1;
    KB_CHECK(got == w, "%s: %s %d, want %d", legend, what, got, w);
}

/* Does some check of the report carry this substring in its why? */
static int some_why(const kb_diag_report *rep, const char *sub)
{
    for (size_t g = 0; g < rep->ngroups; g++)
        for (int j = 0; j < rep->groups[g].ncoef; j++)
            if (strstr(rep->groups[g].check_after[j].why, sub))
                return 1;
    for (size_t i = 0; i < rep->ncauses; i++)
        for (int q = 0; q < rep->causes[i].nparam; q++)
            if (strstr(rep->causes[i].check[q].why, sub))
                return 1;
    return 0;
}

static const kb_diag_effect *cause(const kb_diag_report *rep, kb_effect e)
{
    for (size_t i = 0; i < rep->ncauses; i++)
        if (rep->causes[i].effect == e)
            return &rep->causes[i];
    return NULL;
}

static void run_row(const row *given, unsigned long seed)
{
    kb_run *runs[MAXR] = {0};
    gsl_rng *rng = gsl_rng_alloc(gsl_rng_mt19937);
    row drawn = *given;
    const row *w = &drawn;
    gsl_rng_set(rng, seed);
    if (drawn.draw)
        draw_row(&drawn, rng);
    for (int r = 0; r < w->nruns; r++)
        runs[r] = make_run(w, r, rng);
    gsl_rng_free(rng);
    kb_diag_options o;
    kb_diag_options_default(&o);
    o.model = KB_MODEL_LINEAR;
    o.validate_run = runs[w->nruns - 1]->info.id;
    o.folds = -1;
    o.spring_n_per_m = w->spring;
    if (w->effects)
        o.effects = w->effects;
    kb_diag_report *rep = NULL;
    int rc = kb_diagnose(runs, (size_t)w->nruns, &o, &rep);
    KB_CHECK(rc == KB_OK, "%s: diagnose: %s", w->legend, kb_strerror(rc));
    if (rc == KB_OK) {
        const kb_diag_group *G = &rep->groups[0];
        const kb_diag_check *cc = &G->check_after[KB_COEF_C], *kc = &G->check_after[KB_COEF_K],
                            *fc = &G->check_after[KB_COEF_F];
        printf("%s: c %.4g k %.4g f %.4g | c ident %d inv %d phys %d (%s) | k phys %d (%s) | %zu levels, %zu causes\n",
               w->legend, G->coef_after[0], G->coef_after[1], G->coef_after[2], cc->identifiable, cc->invariant,
               cc->physical, cc->why, kc->physical, kc->why, (size_t)G->nlevels, rep->ncauses);
        KB_CHECK(cc->made && kc->made && fc->made, "%s: every base coefficient checked", w->legend);
        expect(w->legend, "c identifiable", w->c_ident, cc->identifiable);
        expect(w->legend, "f identifiable", w->f_ident, fc->identifiable);
        expect(w->legend, "k identifiable", w->k_ident, kc->identifiable);
        expect(w->legend, "k physical", w->k_phys, kc->physical);
        expect(w->legend, "c invariant", w->c_inv, cc->invariant);
        if (w->any_inv_false == YES)
            KB_CHECK(cc->invariant == 0 || kc->invariant == 0 || fc->invariant == 0,
                     "%s: some base coefficient invariant false", w->legend);
        if (w->c_want > 0)
            KB_CHECK_REL(G->coef_after[KB_COEF_C], w->c_want, 0.10, w->legend);
        if (w->why)
            KB_CHECK(some_why(rep, w->why), "%s: some why says '%s'", w->legend, w->why);
        if (w->c_ident == NO) { /* the levels: c v + Fc + f at each speed */
            KB_CHECK(G->nlevels == 2, "%s: two levels, got %d", w->legend, G->nlevels);
            for (int i = 0; i < G->nlevels; i++) {
                const kb_diag_level *L = &G->level[i];
                double want = w->c * L->speed + L->direction * w->Fc + w->f + w->k * (w->x0 + 0.5 * w->amp);
                KB_CHECK_REL(L->force, want, 0.02, "level force");
            }
            const kb_diag_effect *cf = cause(rep, KB_EFFECT_COULOMB);
            if (cf)
                KB_CHECK(!cf->check[0].identifiable && cf->check[0].determined[0], "%s: Fc not identifiable",
                         w->legend);
        }
        /* a final model without a why for an unphysical base (issue 21) never */
        KB_CHECK((G->coef_after[0] > 0 || !cc->physical) && (G->coef_after[1] >= 0 || !kc->physical || w->spring),
                 "%s: an unphysical base coefficient without physical false", w->legend);
    }
    kb_diag_report_free(rep);
    for (int r = 0; r < w->nruns; r++)
        kb_run_free(runs[r]);
}

int main(void)
{
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++)
        run_row(&rows[i], 1000 + i);
    return kb_test_done("test_diag_checks");
}
