/* checks.c — honest answers (SPEC §8, "Honest answers"; kneebench-diagnose(1),
 * CHECKS): for every base coefficient (each dial setting, each phase, before and after
 * the extension) and every cause parameter of the final model, whether the data
 * determine it, whether it is the same run by run, and whether physics allows it.
 *
 * Identifiable. Four things can leave an estimate to the model rather than the data:
 *  - excitation: damping c v, a friction level Fc sign(v) and an offset f are told
 *    apart only by how the force changes with speed within one direction. With one
 *    speed per direction (direction(): the speeds of each direction within a factor
 *    1.5 both within the strokes and from stroke to stroke, each stroke counting once
 *    however long it lasts) the data hold one force level per direction, and any c fits with
 *    a friction level and the offset adjusting: c, f and every cause whose force is a
 *    speed law on these data (speed_law: judged from its columns) are not determined,
 *    the levels are (reported, with their speeds). A phase barely visited determines
 *    nothing, one only at rest no damping, one spanning almost no position no k;
 *  - collinearity: the variance inflation of the coefficient's column on every other
 *    column of the final design of its dial setting (base and effects) above VIF_MAX:
 *    a part of a percent of model error moves it by its own size;
 *  - a searched parameter (a time constant, a friction velocity) whose standard error
 *    is more than half its value;
 *  - a rival (rivals): one cause replaced by another candidate that predicts the
 *    held-out data as well with physical parameters moves it by more than half.
 * Invariant. The final model (its thetas fixed) refitted on each fit run alone, or,
 * with fewer than three fit runs in a dial setting, on each gait cycle or each quarter
 * of a record (null when even that gives fewer than three pieces that determine it):
 * the estimates agree when their spread is within 30 % of their mean or three of their
 * typical standard errors. When they do not, the estimates are regressed (log-log) on
 * the pieces' speed and amplitude, then on time, and the clearest pattern named ("c
 * falls as 1/speed: a friction level read as damping").
 * Physical. On the final model, after every extension: damping c > 0 in every phase;
 * k >= 0 unless the specimen declares a spring (then k > 0); every cause's own sign
 * rule (the effect table's admissible) again with its final parameters.
 * Cost: one refit of the linear part per piece and per rival, no searches.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"
#include "kb_error.h"

#define SPEED_VARIED 1.5   /* speed ratio within or between the strokes of a direction: two speeds */
#define STROKE_Q 0.1       /* the strokes' speeds compared between their q10 and q90 */
#define MIN_STROKE_ROWS 10 /* moving rows of a stroke for its speed to count */
#define MIN_DIR_ROWS 20    /* rows of a direction within a phase for it to count as visited */
#define MIN_PHASE_ROWS 30  /* rows where a phase dominates, below: barely visited */
#define VIF_MAX 1e3        /* variance inflation above which a coefficient is collinear */
#define X_SPREAD_MIN 0.05  /* share of the position range a phase must span for k */
#define MAX_UNITS 64       /* pieces of the invariance test */
#define PATTERN_R2 0.6     /* share of the pieces' spread a pattern must explain */

/* What one phase of one dial setting's fit rows excite. */
typedef struct phase_exc {
    size_t n;              /* rows where the phase dominates (weight >= 0.5) */
    int ndir;              /* directions visited */
    int varied;            /* some direction with two speeds or more */
    double ratio[2];       /* the larger of the within- and between-stroke speed ratios,
                              + and - (0: not visited) */
    double xspread;        /* q90 - q10 of the position over its rows [m] */
    kb_diag_level lev[2];  /* force level per direction while moving steadily */
} phase_exc;

typedef struct chk_st {
    double *v, *x, *f, *buf; /* scratch, one dial setting's fit rows each */
    double *sv;              /* scratch: the strokes' speeds */
    unsigned char *brk;      /* row i is not the sample after row i - 1 of the same run */
    double *z;               /* its effect columns (speed_law), KZ_MAX a row */
    phase_exc ex[KB_MODEL_MAX_PHASES];
    double xrange;           /* position range over the dial setting's fit rows */
    double infl;             /* standard-error inflation for the fit residual's lag-1
                                correlation, sqrt((1 + rho) / (1 - rho)), as the causes' */
} chk_st;

static void say(char *dst, size_t len, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static void say(char *dst, size_t len, const char *fmt, ...)
{
    size_t used = strlen(dst);
    va_list ap;
    if (used + 3 >= len)
        return;
    if (used)
        used += (size_t)snprintf(dst + used, len - used, "; ");
    va_start(ap, fmt);
    vsnprintf(dst + used, len - used, fmt, ap);
    va_end(ap);
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* q-quantile of n sorted values */
static double quantile(const double *s, size_t n, double q)
{
    double pos = q * (double)(n - 1);
    size_t i = (size_t)pos;
    return i + 1 < n ? s[i] + (pos - (double)i) * (s[i + 1] - s[i]) : s[n - 1];
}

/* The rows of group gi's fit runs (selected samples) into st->v, x, f with the phase
 * weight of phase p >= 0.5 (p < 0: every row). Returns their count. */
static size_t phase_rows(const ctx *c, size_t gi, int p, chk_st *st)
{
    size_t n = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        const drun *d = &c->runs[r];
        if (d->role != ROLE_FIT || (size_t)d->group != gi)
            continue;
        size_t next = (size_t)-1; /* the row that would continue the last one taken */
        for (size_t i = 0; i < d->nw; i++) {
            if (!d->sel[i] || (p >= 0 && d->Wdef[0][i * (size_t)c->np + (size_t)p] < 0.5))
                continue;
            st->brk[n] = i != next, next = i + 1;
            st->v[n] = d->v[0][d->w0 + i];
            st->x[n] = d->xs[0][d->w0 + i];
            st->f[n] = d->r->force[d->w0 + i];
            n++;
        }
    }
    return n;
}

/* The speeds of the strokes of direction s over n rows into st->sv, returning their
 * count. A stroke: consecutive rows (st->brk) between two reversals (a row moving the
 * other way faster than vmove; a pause or a stick within it does not end it); its
 * speed the median over its rows moving its way faster than vmove, when it has
 * MIN_STROKE_ROWS of them (a few rows of noise at a reversal are no stroke). */
static size_t stroke_speeds(chk_st *st, size_t n, int s, double vmove)
{
    size_t ns = 0, m = 0;
    for (size_t i = 0; i <= n; i++) {
        if (i == n || st->brk[i] || s * st->v[i] < -vmove) { /* the stroke so far ends */
            if (m >= MIN_STROKE_ROWS) {
                qsort(st->buf, m, sizeof *st->buf, cmp_double);
                st->sv[ns++] = quantile(st->buf, m, 0.5);
            }
            m = 0;
        }
        if (i < n && s * st->v[i] > vmove)
            st->buf[m++] = s * st->v[i];
    }
    return ns;
}

/* Direction s (+1, -1) of n rows: visited when MIN_DIR_ROWS rows move that way faster
 * than vmove. It has two speeds or more (varied) when its speeds spread by
 * SPEED_VARIED either
 *  - within the strokes: q75/q25 of its steady rows (speed >= 0.3 of the median), as
 *    a sine or a gait stroke does (every speed from rest to its peak), or
 *  - between the strokes: q90/q10 of the strokes' own speeds (stroke_speeds), one
 *    value a stroke. The samples' quartiles alone weigh a speed by the time spent at
 *    it: with the slow strokes filling three quarters of the time both quartiles are
 *    slow and two distinct speeds, which do separate damping from a friction level,
 *    read as one. Per stroke a fast stroke counts as much as a slow one; a speed on
 *    a tenth of the strokes or fewer (an odd stroke) does not count, and ramps and
 *    noise, which every stroke has alike, do not move a stroke's median.
 * The force level: the rows at the typical speed. */
static void direction(chk_st *st, size_t n, int s, double vmove, int p, phase_exc *e)
{
    int k = s > 0 ? 0 : 1;
    size_t m = 0;
    for (size_t i = 0; i < n; i++)
        if (s * st->v[i] > vmove)
            st->buf[m++] = s * st->v[i];
    e->ratio[k] = 0;
    if (m < MIN_DIR_ROWS)
        return;
    qsort(st->buf, m, sizeof *st->buf, cmp_double);
    double med = quantile(st->buf, m, 0.5), lo = 0.3 * med;
    size_t a = 0;
    while (a < m && st->buf[a] < lo)
        a++;
    double within = quantile(st->buf + a, m - a, 0.75) / quantile(st->buf + a, m - a, 0.25);
    e->ndir++;
    /* the level: rows at its typical speed (within x1.33 of the median), so that the
     * force's settling after a reversal, at speeds still growing, is left out */
    kb_diag_level *L = &e->lev[k];
    double sf = 0, sf2 = 0, vlo = fmax(med / 1.33, vmove), vhi = med * 1.33;
    size_t ns = 0;
    for (size_t i = 0; i < n; i++)
        if (s * st->v[i] >= vlo && s * st->v[i] <= vhi)
            sf += st->f[i], sf2 += st->f[i] * st->f[i], ns++;
    L->phase = p, L->direction = s, L->n = ns;
    L->speed = s * quantile(st->buf + a, m - a, 0.5);
    L->force = ns ? sf / (double)ns : NAN;
    L->sd = ns > 1 ? sqrt(fmax(0, (sf2 - sf * sf / (double)ns) / (double)(ns - 1))) : NAN;
    size_t nk = stroke_speeds(st, n, s, vmove); /* (reuses st->buf) */
    qsort(st->sv, nk, sizeof *st->sv, cmp_double);
    double between = nk >= 2 ? quantile(st->sv, nk, 1 - STROKE_Q) / quantile(st->sv, nk, STROKE_Q) : 1;
    e->ratio[k] = fmax(within, between);
    e->varied |= within >= SPEED_VARIED || between >= SPEED_VARIED;
}

/* The excitation of every phase of dial setting gi. */
static void excitation(const ctx *c, size_t gi, chk_st *st)
{
    size_t n = phase_rows(c, gi, -1, st);
    double vmax = 0, xlo = INFINITY, xhi = -INFINITY;
    for (size_t i = 0; i < n; i++) {
        vmax = fmax(vmax, fabs(st->v[i]));
        xlo = fmin(xlo, st->x[i]), xhi = fmax(xhi, st->x[i]);
    }
    st->xrange = n ? xhi - xlo : 0;
    for (int p = 0; p < c->np; p++) {
        phase_exc *e = &st->ex[p];
        memset(e, 0, sizeof *e);
        e->n = phase_rows(c, gi, c->np > 1 ? p : -1, st);
        direction(st, e->n, +1, 0.05 * vmax, p, e);
        direction(st, e->n, -1, 0.05 * vmax, p, e);
        for (size_t i = 0; i < e->n; i++)
            st->buf[i] = st->x[i];
        qsort(st->buf, e->n, sizeof *st->buf, cmp_double);
        e->xspread = e->n > 1 ? quantile(st->buf, e->n, 0.9) - quantile(st->buf, e->n, 0.1) : 0;
    }
}

/* The levels of phase e as text ("+9.05 N at +5.1 mm/s, -4.79 N at -11.4 mm/s"). */
static void levels_text(const phase_exc *e, char *dst, size_t len)
{
    dst[0] = 0;
    say(dst, len, "the force level while moving:");
    for (int k = 0; k < 2; k++)
        if (e->ratio[k] > 0)
            snprintf(dst + strlen(dst), len - strlen(dst), "%s %+.4g N at %+.3g mm/s", k && e->ratio[0] > 0 ? "," : "",
                     e->lev[k].force, 1e3 * e->lev[k].speed);
    snprintf(dst + strlen(dst), len - strlen(dst), " (one per direction)");
}

static void one_speed_why(const phase_exc *e, char *dst, size_t len)
{
    say(dst, len, "one speed per direction (");
    for (int k = 0; k < 2; k++)
        if (e->ratio[k] > 0)
            snprintf(dst + strlen(dst), len - strlen(dst), "%s%+.3g mm/s", k && e->ratio[0] > 0 ? ", " : "",
                     1e3 * e->lev[k].speed);
    snprintf(dst + strlen(dst), len - strlen(dst),
             ", each within x%.2f): damping cannot be told from a friction level and an offset",
             fmax(e->ratio[0], e->ratio[1]));
}

/* Variance inflation of every column of group g's final design [A Z]: RSS of the
 * column on all the others against its sum of squares, from the diagonal of the
 * inverse of the Gram matrix scaled to unit norm (LAPACK Cholesky). The sum of squares
 * is about the column's mean except for the offsets f_p: the constant is in the span
 * of the offsets (the phase weights sum to one), and a position far from zero must not
 * make k look collinear (its estimate depends on how x varies, not on where it is),
 * while an offset far from the data (f at x = 0) is. An empty column: infinite.
 * partner[j]: the column of largest partial correlation with j. */
static void inflation(const ctx *c, size_t gi, int kz, double *vif, int *partner)
{
    const dgroup *g = &c->g[gi];
    int nb = c->nb, n = nb + kz;
    double G[(NB_MAX + KZ_MAX) * (NB_MAX + KZ_MAX)], d[NB_MAX + KZ_MAX], sum[NB_MAX + KZ_MAX];
    kbd_group_gram(c, gi, G, sum); /* (the last fit's: the final design's) */
    for (int j = 0; j < n; j++)
        d[j] = G[j * n + j] > 0 ? sqrt(G[j * n + j]) : 0;
    for (int j = 0; j < n; j++)
        for (int k = 0; k <= j; k++) {
            double s = d[j] > 0 && d[k] > 0 ? G[j * n + k] / (d[j] * d[k]) : (j == k);
            G[j * n + k] = G[k * n + j] = s + (j == k ? 1e-13 : 0);
        }
    int ok = LAPACKE_dpotrf(LAPACK_ROW_MAJOR, 'L', n, G, n) == 0 && LAPACKE_dpotri(LAPACK_ROW_MAJOR, 'L', n, G, n) == 0;
    for (int j = 0; j < n; j++) {
        int offset = j < nb && j % KB_COEF_PER_PHASE == KB_COEF_F;
        double centred = offset || !(d[j] > 0) ? 1 : 1 - sum[j] * sum[j] / ((double)g->nfit * d[j] * d[j]);
        vif[j] = ok && d[j] > 0 ? fmax(1, G[j * n + j] * centred) : INFINITY;
        double best = -1;
        partner[j] = -1;
        for (int k = 0; ok && k < n; k++) {
            double gjk = k <= j ? G[j * n + k] : G[k * n + j];
            double pc = k == j ? 0 : fabs(gjk) / sqrt(G[j * n + j] * G[k * n + k]);
            if (pc > best)
                best = pc, partner[j] = k;
        }
    }
}

/* The name of column j of the design of model s (c_stance_flexion, coulomb_friction). */
static void column_name(const ctx *c, const spec *s, int j, char *dst, size_t len)
{
    static const char *const cn[] = {"c", "k", "f"};
    if (j < c->nb) {
        int p = j / KB_COEF_PER_PHASE;
        if (c->np > 1)
            snprintf(dst, len, "%s_%s", cn[j % KB_COEF_PER_PHASE], kb_model_phase_name(c->kind, p));
        else
            snprintf(dst, len, "%s", cn[j % KB_COEF_PER_PHASE]);
        return;
    }
    int col = c->nb;
    for (int i = 0; i < s->n; i++) {
        int nc = kbd_ncols(c, s->a[i].e);
        if (j < col + nc) {
            snprintf(dst, len, "%s", kb_effect_name(s->a[i].e));
            return;
        }
        col += nc;
    }
    snprintf(dst, len, "?");
}

/* The identifiability and physics of base coefficient j (value v, se) of one dial
 * setting, from the excitation of its phase and its column's inflation. */
static void base_check(const ctx *c, const chk_st *st, const spec *s, int j, double v, double se, double vif,
                       int partner, kb_diag_check *ck)
{
    const phase_exc *e = &st->ex[j / KB_COEF_PER_PHASE];
    int which = j % KB_COEF_PER_PHASE;
    char name[48], pn[48];
    memset(ck, 0, sizeof *ck);
    ck->made = 1, ck->invariant = -1;
    int barely = e->n < MIN_PHASE_ROWS;
    int at_rest = !barely && e->ndir == 0 && which == KB_COEF_C;
    int one_speed = !barely && e->ndir > 0 && !e->varied && which != KB_COEF_K;
    int flat = !barely && which == KB_COEF_K && !(e->xspread >= X_SPREAD_MIN * st->xrange);
    int collinear = !barely && !at_rest && !one_speed && !flat && !(vif <= VIF_MAX);
    int rank = !barely && !isfinite(se);
    ck->identifiable = !barely && !at_rest && !one_speed && !flat && !collinear && !rank;
    ck->unexcited = !ck->identifiable && (barely || at_rest || flat) && !one_speed && !collinear;
    column_name(c, s, j, name, sizeof name);
    if (barely)
        say(ck->why, sizeof ck->why, "the phase is %s visited (%zu samples)", e->n ? "barely" : "never", e->n);
    if (at_rest)
        say(ck->why, sizeof ck->why, "the phase is visited only at rest: no motion to measure damping in");
    if (one_speed) {
        one_speed_why(e, ck->why, sizeof ck->why);
        levels_text(e, ck->determined, sizeof ck->determined);
    }
    if (flat)
        say(ck->why, sizeof ck->why, "the phase spans %.3g mm of position: stiffness cannot be told from its offset",
            1e3 * e->xspread);
    if (collinear) {
        column_name(c, s, partner, pn, sizeof pn);
        say(ck->why, sizeof ck->why, "collinear with the other columns (variance inflation %.3g, most with %s)", vif,
            pn);
    }
    if (rank && !barely)
        say(ck->why, sizeof ck->why, "in the null space of the design (rank deficient)");
    /* physics, on every estimate, determined or not (no c <= 0 or k < 0 goes out
     * without saying so). A significantly negative k where the specimen has no
     * spring is most often a force not in the model that falls with position over a
     * stroke: an inertia (the acceleration of a ramped stroke does: -1.7 N/m per kg
     * on 30 mm strokes at 10-20 mm/s, 0.1 s ramps), or the force sampled ahead of the
     * position: a lead of dt reads as an inertia c dt and makes friction switch early
     * (half a 100 Hz sample at c = 300 N*s/m: k = -5.4 N/m,
     * tests/diagnose_final_checks.py). */
    int moving = !barely && e->ndir > 0;
    int neg_c = which == KB_COEF_C && !(v > 0);
    int spring = c->opt->spring_n_per_m > 0;
    int neg_k = which == KB_COEF_K && (spring ? !(v > 0) : v < 0);
    int sig = isfinite(se) && v + 2 * se * st->infl < 0;
    ck->physical = !neg_c && !neg_k;
    if (neg_c)
        say(ck->why, sizeof ck->why, "c = %.4g N*s/m <= 0: negative damping is not physical (%s)", v,
            moving ? "a stand-in" : "a phase without motion: the number is the fit's, not the specimen's");
    if (neg_k && spring)
        say(ck->why, sizeof ck->why, "k = %.4g N/m but the specimen declares a spring of %.4g N/m", v,
            c->opt->spring_n_per_m);
    else if (neg_k && sig)
        say(ck->why, sizeof ck->why,
            "k = %.4g +- %.2g N/m: a negative spring in a passive damper, a stand-in for missing structure", v,
            se * st->infl);
    else if (neg_k)
        say(ck->why, sizeof ck->why, "k = %.4g +- %.2g N/m below zero, within its uncertainty: no spring (k = 0)",
            v, se * st->infl);
}

/* One piece of the invariance test: run r's window rows [i0, i1). */
typedef struct unit {
    size_t r, i0, i1;
    double speed, amp, t;  /* median speed, position range, mid time of its rows */
    int ok;
    unsigned char varied[KB_MODEL_MAX_PHASES]; /* phases with two speeds in some direction */
    int any_varied;        /* some phase has */
    double beta[NB_MAX], se[NB_MAX];
    double pv[KB_EFFECT_COUNT][KB_DIAG_MAX_PARAMS]; /* the model's effects' parameters on it */
    double pse[KB_EFFECT_COUNT][KB_DIAG_MAX_PARAMS];
} unit;

/* The pieces of dial setting gi: its fit runs when three or more, else each gait
 * cycle or each quarter (half, with two runs) of a record; rows enough for the
 * model's columns. Returns how many (into u from *nu on). */
static void pieces(const ctx *c, size_t gi, int ncols, unit *u, int *nu)
{
    int nfit = 0;
    for (size_t r = 0; r < c->nruns; r++)
        nfit += c->runs[r].role == ROLE_FIT && (size_t)c->runs[r].group == gi;
    for (size_t r = 0; r < c->nruns; r++) {
        const drun *d = &c->runs[r];
        if (d->role != ROLE_FIT || (size_t)d->group != gi)
            continue;
        size_t a = 0, b = d->nw;
        while (a < b && !d->sel[a])
            a++;
        while (b > a && !d->sel[b - 1])
            b--;
        int k = nfit >= 3 ? 1 : d->gait ? d->last_cycle + 1 : (4 + nfit - 1) / nfit;
        for (int q = 0; q < k && *nu < MAX_UNITS; q++) {
            unit *x = &u[*nu];
            memset(x, 0, sizeof *x);
            x->r = r;
            if (d->gait && nfit < 3) { /* cycle q's rows */
                size_t i = a;
                while (i < b && d->r->cycle[d->w0 + i] != q)
                    i++;
                x->i0 = i;
                while (i < b && d->r->cycle[d->w0 + i] == q)
                    i++;
                x->i1 = i;
            } else
                x->i0 = a + (b - a) * (size_t)q / (size_t)k, x->i1 = a + (b - a) * (size_t)(q + 1) / (size_t)k;
            size_t rows = 0;
            for (size_t i = x->i0; i < x->i1; i++)
                rows += d->sel[i];
            if (rows >= 10 * (size_t)ncols)
                (*nu)++;
        }
    }
}

/* The covariates of piece x: median speed of its moving rows, position range, mid time. */
static void covariates(const ctx *c, unit *x, double *buf)
{
    const drun *d = &c->runs[x->r];
    size_t m = 0;
    double xlo = INFINITY, xhi = -INFINITY;
    for (size_t i = x->i0; i < x->i1; i++)
        if (d->sel[i]) {
            buf[m++] = fabs(d->v[0][d->w0 + i]);
            xlo = fmin(xlo, d->xs[0][d->w0 + i]), xhi = fmax(xhi, d->xs[0][d->w0 + i]);
        }
    qsort(buf, m, sizeof *buf, cmp_double);
    x->speed = m ? quantile(buf, m, 0.5) : NAN;
    x->amp = m ? xhi - xlo : NAN;
    x->t = d->t0 + 0.5 * (d->r->time[d->w0 + x->i0] + d->r->time[d->w0 + x->i1 - 1]); /* the drifts' clock */
}

/* Which phases of piece x have two speeds in some direction (direction()). A piece at
 * one speed per direction determines c and a friction level no better than a whole
 * record does: its estimates of them are left out of the comparison when the model has
 * a level (its c and f are the two levels' slope and mean otherwise). */
static void piece_excitation(const ctx *c, unit *x, chk_st *st)
{
    const drun *d = &c->runs[x->r];
    double vmax = 0;
    for (size_t i = x->i0; i < x->i1; i++)
        if (d->sel[i])
            vmax = fmax(vmax, fabs(d->v[0][d->w0 + i]));
    x->any_varied = 0;
    for (int p = 0; p < c->np; p++) {
        size_t n = 0;
        phase_exc e;
        memset(&e, 0, sizeof e);
        size_t next = (size_t)-1;
        for (size_t i = x->i0; i < x->i1; i++)
            if (d->sel[i] && (c->np == 1 || d->Wdef[0][i * (size_t)c->np + (size_t)p] >= 0.5)) {
                st->brk[n] = i != next, next = i + 1;
                st->v[n] = d->v[0][d->w0 + i], st->f[n] = d->r->force[d->w0 + i];
                n++;
            }
        direction(st, n, +1, 0.05 * vmax, p, &e);
        direction(st, n, -1, 0.05 * vmax, p, &e);
        x->varied[p] = (unsigned char)e.varied;
        x->any_varied |= e.varied;
    }
}

/* The final model (its thetas fixed) fitted on piece x alone: the base of its dial
 * setting (the force less the effects, on the base columns) and the effects'
 * parameters. A piece the model cannot be fitted on is left out (x->ok 0). */
static int fit_piece(ctx *c, const spec *s, unit *x, unsigned char *save, chk_st *st)
{
    drun *d = &c->runs[x->r];
    fitres fr;
    x->ok = 0;
    memcpy(save, d->sel, d->nw);
    covariates(c, x, c->tmp);
    piece_excitation(c, x, st);
    for (size_t i = 0; i < d->nw; i++)
        if (i < x->i0 || i >= x->i1)
            d->sel[i] = 0;
    c->only_run = (long)x->r;
    c->cache_valid = 0;
    int rc = kbd_fit_spec(c, s, &fr);
    if (rc == KB_OK) {
        /* base and effects jointly on the piece's rows (their standard errors: a
         * piece that cannot tell c from a friction level says so by its se) */
        int nb = c->nb, kz = fr.kz;
        double coef[NB_MAX + KZ_MAX], se[NB_MAX + KZ_MAX];
        kb_lsq_info info;
        int lrc = kbd_group_lsq(c, (size_t)d->group, coef, se, &info);
        x->ok = lrc == KB_OK || lrc == KB_ERANK;
        memcpy(x->beta, coef, sizeof(double) * (size_t)nb);
        memcpy(x->se, se, sizeof(double) * (size_t)nb);
        memcpy(fr.gamma, coef + nb, sizeof(double) * (size_t)kz);
        memcpy(fr.se, se + nb, sizeof(double) * (size_t)kz);
        double sigma2 = info.sigma * info.sigma;
        for (int i = 0, col = 0; i < s->n && x->ok; i++) {
            cand_eval ce;
            kb_diag_effect e;
            memset(&ce, 0, sizeof ce);
            memset(&e, 0, sizeof e);
            ce.a = s->a[i], ce.fr = fr, ce.col0 = col, ce.ncol = kbd_ncols(c, s->a[i].e), ce.curv = NAN;
            col += ce.ncol;
            e.effect = s->a[i].e;
            kbd_effect_params(c, &ce, sigma2, 1.0, &e);
            for (int q = 0; q < e.nparam && q < KB_DIAG_MAX_PARAMS; q++)
                x->pv[i][q] = e.param[q].value, x->pse[i][q] = e.param[q].se;
        }
    }
    kb_error_clear();
    memcpy(d->sel, save, d->nw);
    return rc == KB_ENOMEM ? rc : KB_OK;
}

/* Least-squares slope and R² of y on x (n points). */
static void regress(const double *x, const double *y, int n, double *slope, double *r2)
{
    double mx = 0, my = 0, sxx = 0, sxy = 0, syy = 0;
    for (int i = 0; i < n; i++)
        mx += x[i] / n, my += y[i] / n;
    for (int i = 0; i < n; i++)
        sxx += (x[i] - mx) * (x[i] - mx), sxy += (x[i] - mx) * (y[i] - my), syy += (y[i] - my) * (y[i] - my);
    *slope = sxx > 0 ? sxy / sxx : NAN;
    *r2 = sxx > 0 && syy > 0 ? sxy * sxy / (sxx * syy) : 0;
}

/* Values val[0..n) (all of one sign) of coefficient `name` over the pieces: the
 * clearest pattern (log-log on speed, then amplitude; linear on time), into why. */
static void pattern(const char *name, int is_c, const double *val, const unit *const *pc, int n, char *why,
                    size_t len)
{
    double ly[MAX_UNITS], lx[MAX_UNITS], b, r2, lo = INFINITY, hi = -INFINITY;
    int same_sign = 1;
    for (int i = 0; i < n; i++) {
        same_sign &= (val[i] > 0) == (val[0] > 0) && val[i] != 0;
        lo = fmin(lo, val[i]), hi = fmax(hi, val[i]);
        ly[i] = log(fabs(val[i]));
    }
    for (int i = 0; i < n && same_sign; i++)
        lx[i] = log(pc[i]->speed > 0 ? pc[i]->speed : 1e-12);
    if (same_sign && (regress(lx, ly, n, &b, &r2), r2 >= PATTERN_R2) && fabs(b) >= 0.5) {
        if (is_c && b < 0)
            say(why, len, "%s falls as 1/speed (log-log slope %.2f on speed): a friction level read as damping", name, b);
        else if (is_c)
            say(why, len, "%s grows with speed (log-log slope %.2f): a quadratic damping read as linear", name, b);
        else
            say(why, len, "%s changes with speed (log-log slope %.2f)", name, b);
        return;
    }
    for (int i = 0; i < n && same_sign; i++)
        lx[i] = log(pc[i]->amp > 0 ? pc[i]->amp : 1e-12);
    if (same_sign && (regress(lx, ly, n, &b, &r2), r2 >= PATTERN_R2) && fabs(b) >= 0.5) {
        say(why, len, "%s %s with amplitude (log-log slope %.2f): a force that depends on the stroke", name,
            b < 0 ? "falls" : "grows", b);
        return;
    }
    for (int i = 0; i < n; i++)
        lx[i] = pc[i]->t, ly[i] = val[i];
    if ((regress(lx, ly, n, &b, &r2), r2 >= PATTERN_R2)) {
        say(why, len, "%s drifts with time (%.3g per s)", name, b);
        return;
    }
    say(why, len, "%s ranges from %.4g to %.4g piece by piece", name, lo, hi);
}

/* Invariance of one estimate over its pieces (value and se each; NaN se: left out):
 * 1 agree, 0 not (a pattern into why), -1 fewer than three. */
static int agree(const char *name, int is_c, const double *val, const double *se, const unit *const *pc, int n,
                 char *why, size_t len)
{
    double v[MAX_UNITS], sum = 0, sum2 = 0, se2 = 0;
    const unit *pk[MAX_UNITS];
    int m = 0;
    for (int i = 0; i < n; i++)
        if (isfinite(val[i]) && isfinite(se[i]))
            v[m] = val[i], pk[m] = pc[i], m++, sum += val[i], sum2 += val[i] * val[i], se2 += se[i] * se[i];
    if (m < 3)
        return -1;
    double mean = sum / m, sd = sqrt(fmax(0, (sum2 - sum * sum / m) / (m - 1))), se_rms = sqrt(se2 / m);
    int ok = sd <= 0.3 * fabs(mean) || sd <= 3 * se_rms;
    if (!ok) {
        say(why, len, "not the same piece by piece: %s = %.4g, sd %.2g over %d pieces", name, mean, sd, m);
        pattern(name, is_c, v, pk, m, why, len);
    }
    return ok;
}

/* Everything the checks of one diagnosis share. */
typedef struct chk_all {
    chk_st st;
    unit *u;
    int nu;
    unsigned char *save;
    int any_varied;          /* some visited phase of some dial setting has two speeds */
    unsigned char vlaw[KB_EFFECT_COUNT]; /* entry i of the final model is a speed law there */
    int model_vlaw;          /* some entry is */
    kb_diag_check one_speed; /* why and what is determined where none has (made 0: some has) */
} chk_all;

/* The base checks of every dial setting for model s (before: the base alone), with the
 * invariance over the pieces fitted with s. */
static int base_checks(ctx *c, kb_diag_report *rep, const spec *s, int after, chk_all *A)
{
    fitres fr;
    double vif[NB_MAX + KZ_MAX];
    int partner[NB_MAX + KZ_MAX], rc = kbd_fit_spec(c, s, &fr);
    double rho, tdec;
    if (rc || (rc = kbd_predict(c, s, &fr, 0)))
        return rc;
    kbd_residual_corr(c, ROLE_FIT, &rho, &tdec);
    rho = fmin(rho, 0.995);
    A->st.infl = rho > 0 ? sqrt((1 + rho) / (1 - rho)) : 1;
    for (size_t gi = 0; gi < c->ngroups && gi < rep->ngroups; gi++) {
        kb_diag_group *G = &rep->groups[gi];
        excitation(c, gi, &A->st);
        inflation(c, gi, fr.kz, vif, partner);
        G->nlevels = 0;
        for (int p = 0; p < c->np; p++) {
            const phase_exc *e = &A->st.ex[p];
            A->any_varied |= e->varied;
            if (e->n < MIN_PHASE_ROWS || e->ndir == 0 || e->varied)
                continue;
            for (int k = 0; k < 2; k++)
                if (e->ratio[k] > 0 && G->nlevels < KB_DIAG_MAX_LEVELS)
                    G->level[G->nlevels++] = e->lev[k];
            if (!A->one_speed.made) {
                A->one_speed.made = 1;
                one_speed_why(e, A->one_speed.why, sizeof A->one_speed.why);
                levels_text(e, A->one_speed.determined, sizeof A->one_speed.determined);
            }
        }
        for (int j = 0; j < c->nb; j++)
            base_check(c, &A->st, s, j, after ? G->coef_after[j] : G->coef_before[j],
                       after ? G->se_after[j] : G->se_before[j], vif[j], partner[j],
                       after ? &G->check_after[j] : &G->check_before[j]);
    }
    for (int k = 0; k < A->nu; k++)
        if ((rc = fit_piece(c, s, &A->u[k], A->save, &A->st)))
            return rc;
    c->only_run = -1;
    c->cache_valid = 0;
    for (size_t gi = 0; gi < c->ngroups && gi < rep->ngroups; gi++) {
        const unit *pc[MAX_UNITS];
        double val[MAX_UNITS], se[MAX_UNITS];
        int n = 0;
        for (int k = 0; k < A->nu; k++)
            if (A->u[k].ok && (size_t)c->runs[A->u[k].r].group == gi)
                pc[n++] = &A->u[k];
        for (int j = 0; j < c->nb; j++) {
            kb_diag_check *ck = after ? &rep->groups[gi].check_after[j] : &rep->groups[gi].check_before[j];
            const unit *pj[MAX_UNITS];
            char name[48];
            int m = 0, speed_law = after && A->model_vlaw && j % KB_COEF_PER_PHASE != KB_COEF_K;
            column_name(c, s, j, name, sizeof name);
            for (int q = 0; q < n; q++)
                if (!speed_law || pc[q]->varied[j / KB_COEF_PER_PHASE])
                    val[m] = pc[q]->beta[j], se[m] = pc[q]->se[j], pj[m++] = pc[q];
            ck->invariant = agree(name, j % KB_COEF_PER_PHASE == KB_COEF_C, val, se, pj, m, ck->why, sizeof ck->why);
            if (ck->invariant < 0)
                say(ck->why, sizeof ck->why, "invariance not tested: fewer than three fit runs or pieces that determine it");
        }
    }
    return KB_OK;
}

/* Is the force of effect columns [col0, col0 + ncol) of the final fit (kz wide)
 * a speed law on these data: over the steady rows of each direction of every dial
 * setting, every column constant (four rows in five within 10 % of its median) or
 * explained by damping and an offset
 * (R² >= 0.95 on 1 and v)? A friction level is (tanh(v/vc), a Dahl state once yielded),
 * and so is a quadratic damping within a narrow band of speeds; an inertia, a drift, a
 * hum or a position law is not. With one speed per direction such an effect's
 * parameters are not determined: it adds an unknown to the force law where the data
 * hold one level per direction. From the data, so that an effect added to the table
 * needs nothing here. */
static int speed_law(ctx *c, chk_st *st, const spec *s_model, int col0, int ncol, int kz)
{
    int tested = 0;
    for (size_t gi = 0; gi < c->ngroups; gi++) {
        const dgroup *g = &c->g[gi];
        size_t n = phase_rows(c, gi, -1, st);
        double vmax = 0;
        if (n != g->nfit)
            return 0; /* (the rows of the columns are these, in this order) */
        if (kbd_group_columns(c, s_model, gi, st->z))
            return 0;
        for (size_t i = 0; i < n; i++)
            vmax = fmax(vmax, fabs(st->v[i]));
        for (int s = -1; s <= 1; s += 2) {
            size_t m = 0;
            for (size_t i = 0; i < n; i++)
                if (s * st->v[i] > 0.05 * vmax)
                    st->buf[m++] = s * st->v[i];
            if (m < MIN_DIR_ROWS)
                continue;
            qsort(st->buf, m, sizeof *st->buf, cmp_double);
            double lo = 0.3 * quantile(st->buf, m, 0.5);
            for (int j = col0; j < col0 + ncol; j++) {
                double sn = 0, sv = 0, sz = 0, svv = 0, szz = 0, svz = 0;
                size_t nz = 0, near = 0;
                for (size_t i = 0; i < n; i++)
                    if (s * st->v[i] >= lo && s * st->v[i] > 0.05 * vmax) {
                        double v = st->v[i], z = st->z[i * (size_t)kz + j];
                        sn++, sv += v, sz += z, svv += v * v, szz += z * z, svz += v * z;
                        st->x[nz++] = z; /* (the positions are not needed here) */
                    }
                qsort(st->x, nz, sizeof *st->x, cmp_double);
                double zm = nz ? quantile(st->x, nz, 0.5) : 0;
                for (size_t i = 0; i < nz; i++)
                    near += fabs(st->x[i] - zm) <= 0.1 * fabs(zm);
                double Svv = svv - sv * sv / sn, Szz = szz - sz * sz / sn, Svz = svz - sv * sz / sn;
                /* constant: four rows in five within 10 % of the median (a lag's settling
                 * after each reversal is the fifth) */
                int constant = zm != 0 && near >= 0.8 * (double)nz;
                int linear = Svv > 0 && Szz > 0 && Svz * Svz / (Svv * Szz) >= 0.95;
                if (!constant && !linear)
                    return 0;
            }
            tested = 1;
        }
    }
    return tested;
}

/* The checks of cause e (entry i of the final model, its columns' largest R² on
 * everything else r2, the pieces' estimates in A). */
static void cause_checks(ctx *c, int i, double r2, const chk_all *A, kb_diag_effect *e)
{
    const effect_ops *op = kbd_effect(e->effect);
    char why[96] = "";
    int phys = !op->admissible || op->admissible(c, e, why, sizeof why);
    if (!phys && !why[0]) /* a why goes with every physical false (SPEC §8) */
        snprintf(why, sizeof why, "its sign rule fails with the final parameters");
    for (int q = 0; q < e->nparam; q++) {
        kb_diag_check *ck = &e->check[q];
        const kb_diag_param *P = &e->param[q];
        int theta = op->theta_name && !strcmp(P->name, op->theta_name);
        int vague = theta && isfinite(P->se) && !(2 * P->se < fabs(P->value));
        int speed = !theta && A->vlaw[i] && !A->any_varied && A->one_speed.made;
        int collinear = !theta && !speed && r2 > 1 - 1 / VIF_MAX;
        memset(ck, 0, sizeof *ck);
        ck->made = 1;
        ck->identifiable = !vague && !speed && !collinear;
        ck->physical = phys;
        if (vague)
            say(ck->why, sizeof ck->why, "not determined: %s = %.3g +- %.2g %s", P->name, P->value, P->se, P->unit);
        if (speed) {
            say(ck->why, sizeof ck->why, "%s", A->one_speed.why);
            snprintf(ck->determined, sizeof ck->determined, "%s", A->one_speed.determined);
        }
        if (collinear)
            say(ck->why, sizeof ck->why, "collinear with the base and the other effects (R2 %.5f on them)", r2);
        if (!phys)
            say(ck->why, sizeof ck->why, "%s", why);
        if (theta) { /* fixed in the pieces: its own invariance test, when made */
            int tested = !strcmp(e->spread_param, P->name) && (e->tested & (1u << KB_DIAG_TEST_INVARIANT));
            ck->invariant = tested ? !(e->failed & (1u << KB_DIAG_TEST_INVARIANT)) : -1;
            continue;
        }
        const unit *pc[MAX_UNITS];
        double val[MAX_UNITS], se[MAX_UNITS];
        int n = 0;
        for (int k = 0; k < A->nu; k++)
            if (A->u[k].ok && (!A->vlaw[i] || A->u[k].any_varied)) {
                pc[n] = &A->u[k];
                val[n] = A->u[k].pv[i][q], se[n] = A->u[k].pse[i][q];
                n++;
            }
        ck->invariant = agree(P->name, 0, val, se, pc, n, ck->why, sizeof ck->why);
    }
}

/* Rivals (the third test of identifiability): the final model with one of its causes
 * replaced by a candidate of the last round (its theta as found there; what it refines
 * taken out), kept when its held-out error is no more than min_gain above the final
 * model's and its parameters are physical: another explanation of the same force that
 * neither the held-out data nor physics reject (one that predicts better was refused
 * by another test of its own: significance, resolution, invariance, stability). An
 * added rival would not do: beside a cause, a near copy of it (Dahl friction beside
 * Coulomb friction) splits the level between them whatever the data say. An estimate that moves by
 * more than half its value and three standard errors between them is the model's,
 * not the data's. */
typedef struct rival_st {
    double ho_final;                       /* held-out sum of squares of the final model */
    double *dev;                           /* ngroups x nb: largest move of each base coefficient */
    int *who;                              /* the rival that moved it most (effect) */
    double cdev[KB_EFFECT_COUNT][KB_DIAG_MAX_PARAMS];
    int cwho[KB_EFFECT_COUNT][KB_DIAG_MAX_PARAMS];
} rival_st;

/* The held-out sum of squares of model s (fitted; the base of every group solved). */
static int heldout_ss(ctx *c, const spec *s, fitres *fr, double *ss)
{
    int rc = kbd_fit_spec(c, s, fr);
    if (rc || (rc = kbd_predict(c, s, fr, 1)))
        return rc;
    *ss = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        const drun *d = &c->runs[r];
        if (d->role == ROLE_HELDOUT) /* its evaluation selection (the blocks are not made
                                        again for a fold's series) */
            for (size_t i = 0; i < d->nw; i++)
                if (d->sel[i])
                    *ss += d->e_new[i] * d->e_new[i];
    }
    return KB_OK;
}

/* The theta candidate e was found with in the last round (0: none searched; -1: none). */
static double last_theta(const kb_diag_report *rep, kb_effect e)
{
    int last = -1;
    for (size_t i = 0; i < rep->ntested; i++)
        last = rep->tested[i].round > last ? rep->tested[i].round : last;
    const effect_ops *op = kbd_effect(e);
    for (size_t i = 0; i < rep->ntested; i++) {
        const kb_diag_effect *t = &rep->tested[i];
        if (t->round != last || t->effect != e || !strcmp(t->verdict, "confounded"))
            continue;
        if (!op->search)
            return 0;
        for (int q = 0; q < t->nparam; q++)
            if (op->theta_name && !strcmp(t->param[q].name, op->theta_name) && t->param[q].value > 0)
                return t->param[q].value;
    }
    return -1;
}

/* The effects' parameters of a fit of s (entry i's into pv[i]); returns whether entry
 * `judge`'s are what its physics allows (its admissible rule; -1: none judged). */
static int spec_params(ctx *c, const spec *s, const fitres *fr, double pv[][KB_DIAG_MAX_PARAMS], int judge)
{
    int ok = 1;
    for (int i = 0, col = 0; i < s->n; i++) {
        cand_eval ce;
        kb_diag_effect e;
        char why[96];
        memset(&ce, 0, sizeof ce);
        memset(&e, 0, sizeof e);
        ce.a = s->a[i], ce.fr = *fr, ce.col0 = col, ce.ncol = kbd_ncols(c, s->a[i].e), ce.curv = NAN;
        col += ce.ncol;
        e.effect = s->a[i].e;
        kbd_effect_params(c, &ce, 1.0, 1.0, &e);
        for (int q = 0; q < e.nparam && q < KB_DIAG_MAX_PARAMS; q++)
            pv[i][q] = e.param[q].value;
        const effect_ops *op = kbd_effect(e.effect);
        if (i == judge && op->admissible && !op->admissible(c, &e, why, sizeof why))
            ok = 0;
    }
    return ok;
}

static int rivals(ctx *c, const kb_diag_report *rep, const spec *model, rival_st *R)
{
    fitres fr;
    double pv0[KB_EFFECT_COUNT][KB_DIAG_MAX_PARAMS] = {{0}}, pv[KB_EFFECT_COUNT][KB_DIAG_MAX_PARAMS];
    int rc = heldout_ss(c, model, &fr, &R->ho_final);
    if (rc)
        return rc;
    spec_params(c, model, &fr, pv0, -1);
    double *b0 = c->beta_cur; /* the final model's base, every group (the selection,
                                 its other user, is over) */
    for (size_t gi = 0; gi < c->ngroups; gi++)
        memcpy(b0 + gi * (size_t)c->nb, c->g[gi].beta, sizeof(double) * (size_t)c->nb);
    for (int i = 0; i < model->n; i++)
        for (int e = 0; e < KB_EFFECT_COUNT; e++) {
            double th = kbd_spec_has(model, (kb_effect)e) ? -1 : last_theta(rep, (kb_effect)e), ss;
            spec sw = *model;
            sw.a[i].e = (kb_effect)e, sw.a[i].theta = th;
            if (kbd_refined((kb_effect)e) >= 0)
                kbd_spec_remove(&sw, (kb_effect)kbd_refined((kb_effect)e));
            if (th < 0 || kbd_spec_kz(c, &sw) > KZ_MAX)
                continue;
            if ((rc = heldout_ss(c, &sw, &fr, &ss)))
                return rc;
            /* a rival the held-out data do not reject, with parameters physics allows */
            int as_good = ss / R->ho_final - 1 <= c->opt->min_gain;
            if (!as_good || !spec_params(c, &sw, &fr, pv, i))
                continue;
            kbd_progress(c, "  rival: %s in place of %s (held-out error %+.2f %%)", kb_effect_name((kb_effect)e),
                         kb_effect_name(model->a[i].e), 100 * (ss / R->ho_final - 1));
            for (size_t gi = 0; gi < c->ngroups; gi++)
                for (int j = 0; j < c->nb; j++) {
                    double d = fabs(c->g[gi].beta[j] - b0[gi * (size_t)c->nb + j]);
                    if (d > R->dev[gi * (size_t)c->nb + j])
                        R->dev[gi * (size_t)c->nb + j] = d, R->who[gi * (size_t)c->nb + j] = e;
                }
            for (int m = 0; m < model->n; m++) /* the entries the rival keeps */
                for (int k = 0; k < sw.n; k++)
                    if (sw.a[k].e == model->a[m].e)
                        for (int q = 0; q < KB_DIAG_MAX_PARAMS; q++)
                            if (fabs(pv[k][q] - pv0[m][q]) > R->cdev[m][q])
                                R->cdev[m][q] = fabs(pv[k][q] - pv0[m][q]), R->cwho[m][q] = e;
        }
    return KB_OK;
}

/* An estimate v (se) that a rival moves by d: not identifiable when d exceeds half of
 * |v| and three standard errors. */
static void rival_verdict(double v, double se, double infl, double d, int who, const char *name,
                          kb_diag_check *ck)
{
    if (!ck->made || !(d > 0.5 * fabs(v)) || !(d > 3 * (isfinite(se) ? se * infl : 0)))
        return;
    if (ck->identifiable)
        ck->identifiable = 0;
    say(ck->why, sizeof ck->why, "%s moves by %.3g (from %.4g) with %s in place of a cause, which predicts the held-out data as well",
        name, d, v, kb_effect_name((kb_effect)who));
}

/* The largest R² of effect i's columns on the rest of the final design. */
static double effect_r2(const ctx *c, const spec *s, const fitres *fr, int i)
{
    int col = 0;
    double r2 = 0;
    for (int k = 0; k < i; k++)
        col += kbd_ncols(c, s->a[k].e);
    for (int j = 0; j < kbd_ncols(c, s->a[i].e); j++)
        r2 = fmax(r2, fr->r2col[col + j]);
    return r2;
}

int kbd_checks(ctx *c, kb_diag_report *rep, const spec *model)
{
    chk_all A;
    spec base = {0};
    fitres fr;
    size_t N = c->maxg + 1; /* (one dial setting's fit rows at a time) */
    memset(&A, 0, sizeof A);
    A.st.v = malloc(sizeof(double) * N), A.st.x = malloc(sizeof(double) * N);
    A.st.f = malloc(sizeof(double) * N), A.st.buf = malloc(sizeof(double) * N);
    A.u = malloc(sizeof *A.u * MAX_UNITS);
    A.save = malloc(c->nmax_run + 1);
    A.st.z = malloc(sizeof(double) * N * KZ_MAX);
    A.st.sv = malloc(sizeof(double) * N), A.st.brk = malloc(N);
    int rc = A.st.v && A.st.x && A.st.f && A.st.buf && A.st.z && A.st.sv && A.st.brk && A.u && A.save
                 ? KB_OK
                 : kb_error(KB_ENOMEM, "diagnose: out of memory");
    kbd_progress(c, "checking what the data determine (identifiable, invariant, physical)");
    for (size_t gi = 0; gi < c->ngroups && !rc; gi++)
        pieces(c, gi, c->nb + kbd_spec_kz(c, model), A.u, &A.nu);
    if (!rc)
        rc = base_checks(c, rep, &base, 0, &A);
    if (!rc && !(rc = kbd_fit_spec(c, model, &fr)))
        for (int i = 0, col = 0; i < model->n; col += kbd_ncols(c, model->a[i].e), i++) {
            int nc = kbd_ncols(c, model->a[i].e);
            A.vlaw[i] = (unsigned char)(nc > 0 && speed_law(c, &A.st, model, col, nc, fr.kz));
            A.model_vlaw |= A.vlaw[i];
        }
    if (!rc)
        rc = base_checks(c, rep, model, 1, &A);
    rival_st R;
    memset(&R, 0, sizeof R);
    R.dev = calloc(c->ngroups * (size_t)c->nb + 1, sizeof *R.dev);
    R.who = calloc(c->ngroups * (size_t)c->nb + 1, sizeof *R.who);
    if (!rc && (!R.dev || !R.who))
        rc = kb_error(KB_ENOMEM, "diagnose: out of memory");
    if (!rc)
        rc = rivals(c, rep, model, &R);
    for (size_t gi = 0; gi < c->ngroups && gi < rep->ngroups && !rc; gi++)
        for (int j = 0; j < c->nb; j++) {
            char name[48];
            column_name(c, model, j, name, sizeof name);
            size_t ix = gi * (size_t)c->nb + (size_t)j;
            rival_verdict(rep->groups[gi].coef_after[j], rep->groups[gi].se_after[j], A.st.infl, R.dev[ix], R.who[ix],
                          name, &rep->groups[gi].check_after[j]);
        }
    if (!rc)
        rc = kbd_fit_spec(c, model, &fr);
    for (int i = 0; i < model->n && !rc; i++) {
        double r2 = effect_r2(c, model, &fr, i);
        kb_diag_effect *mine[2] = {NULL, NULL};
        for (size_t j = 0; j < rep->ncauses; j++)
            if (rep->causes[j].effect == model->a[i].e)
                mine[0] = &rep->causes[j];
        for (size_t j = 0; j < rep->nmodel_causes; j++)
            if (rep->model_causes[j].effect == model->a[i].e)
                mine[1] = &rep->model_causes[j];
        for (int m = 0; m < 2; m++) {
            if (!mine[m])
                continue;
            cause_checks(c, i, r2, &A, mine[m]);
            for (int q = 0; q < mine[m]->nparam && q < KB_DIAG_MAX_PARAMS; q++)
                rival_verdict(mine[m]->param[q].value, mine[m]->param[q].se, 1.0, R.cdev[i][q], R.cwho[i][q],
                              mine[m]->param[q].name, &mine[m]->check[q]);
        }
    }
    free(R.dev);
    free(R.who);
    c->only_run = -1;
    c->cache_valid = 0;
    free(A.st.v), free(A.st.x), free(A.st.f), free(A.st.buf), free(A.u), free(A.save), free(A.st.z);
    free(A.st.sv), free(A.st.brk);
    return rc;
}
