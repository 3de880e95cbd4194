/* search.c — theta, the parameter inside an effect: a grid over its admissible range
 * (log or linear), then Brent (GSL) around the best grid point; the curvature of the
 * objective there gives theta's standard error. */
#include <gsl/gsl_errno.h>
#include <gsl/gsl_min.h>
#include <math.h>
#include <string.h>

#include "internal.h"
#include "kb_error.h"

typedef struct sctx {
    ctx *c;
    spec s;   /* the trial spec; the candidate is its last entry */
    int bad;
    int mode; /* 0: fit-set RSS; 1, 2: held-out squared error of half 0, 1; 3: both */
} sctx;

/* The fit of the trial spec at theta: its fit-set RSS (mode 0), or its held-out sum
 * of squares over half 0, half 1 or both (mode 1, 2, 3; all three are summed, and
 * remembered, whichever is asked for). */
static double search_obj(double th, void *p)
{
    sctx *sc = p;
    ctx *c = sc->c;
    fitres fr;
    double val, ho[3] = {0, 0, 0};
    sc->s.a[sc->s.n - 1].theta = th;
    if (kbd_memo_get(c->memo, c, &sc->s, sc->mode, &val))
        return val;
    if (kbd_fit_spec(c, &sc->s, &fr)) {
        sc->bad = 1;
        return HUGE_VAL;
    }
    if (sc->mode == 0) {
        kbd_memo_put(c->memo, c, &sc->s, fr.rss, NULL);
        return fr.rss;
    }
    if (kbd_predict(c, &sc->s, &fr, 1)) {
        sc->bad = 1;
        return HUGE_VAL;
    }
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role != ROLE_HELDOUT)
            continue;
        double *h = &ho[d->half == 1];
        for (size_t i = 0; i < d->nw; i++)
            if (d->block[i] >= 0) {
                double e2 = d->e_new[i] * d->e_new[i];
                *h += e2;
                ho[2] += e2;
            }
    }
    kbd_memo_put(c->memo, c, &sc->s, fr.rss, ho);
    return ho[sc->mode - 1];
}

static double to_u(const effect_ops *ed, double th) { return ed->search == SEARCH_LOG ? log(th) : th; }
static double from_u(const effect_ops *ed, double u) { return ed->search == SEARCH_LOG ? exp(u) : u; }

static double search_obj_u(double u, void *p)
{
    sctx *sc = p;
    const effect_ops *ed = kbd_effect(sc->s.a[sc->s.n - 1].e);
    return search_obj(from_u(ed, u), p);
}


/* The grid of an effect's search, in u (log theta for SEARCH_LOG): its admissible
 * range, except where the physics narrows it. */
static void search_grid(ctx *c, const effect_ops *ed, const search_win *win, double *lo, double *hi,
                        int *ng)
{
    int windowed = win && win->hi > win->lo && (win->lo > 0 || ed->search == SEARCH_LIN);
    *lo = to_u(ed, ed->lo);
    *hi = to_u(ed, ed->hi);
    *ng = 14;
    if (ed->grid && !windowed)
        ed->grid(c, lo, hi, ng);
    if (windowed)
        *lo = to_u(ed, win->lo), *hi = to_u(ed, win->hi), *ng = 7;
}

double kbd_grid_brent(double (*f)(double, void *), void *p, double lo, double hi, int ng, double tol,
                      double *fmin, int *bi_out)
{
    double gu[64], gf[64], best = HUGE_VAL, bu = lo;
    int bi = 0;
    if (ng > 64)
        ng = 64;
    for (int i = 0; i < ng; i++) {
        gu[i] = lo + (hi - lo) * i / (ng - 1);
        gf[i] = f(gu[i], p);
        if (gf[i] < best)
            best = gf[i], bu = gu[i], bi = i;
    }
    *bi_out = bi;
    if (bi > 0 && bi < ng - 1 && gf[bi] < gf[bi - 1] && gf[bi] < gf[bi + 1]) {
        gsl_min_fminimizer *m = gsl_min_fminimizer_alloc(gsl_min_fminimizer_brent);
        gsl_function F = {f, p};
        if (m && gsl_min_fminimizer_set_with_values(m, &F, bu, gf[bi], gu[bi - 1], gf[bi - 1], gu[bi + 1],
                                                    gf[bi + 1]) == GSL_SUCCESS) {
            for (int it = 0; it < 40; it++) {
                if (gsl_min_fminimizer_iterate(m) != GSL_SUCCESS)
                    break;
                double l = gsl_min_fminimizer_x_lower(m), u = gsl_min_fminimizer_x_upper(m);
                if (gsl_min_test_interval(l, u, tol, 0) == GSL_SUCCESS)
                    break;
            }
            bu = gsl_min_fminimizer_x_minimum(m);
            best = gsl_min_fminimizer_f_minimum(m);
        }
        gsl_min_fminimizer_free(m);
    }
    *fmin = best;
    return bu;
}

search_win kbd_search_around(const effect_ops *ed, double th, double f)
{
    search_win win = {0, 0};
    if (ed->search == SEARCH_LOG)
        win.lo = fmax(th / f, ed->lo), win.hi = fmin(th * f, ed->hi);
    if (ed->around > 0)
        win.lo = th - ed->around, win.hi = th + ed->around;
    return win;
}

int kbd_search(ctx *c, spec *s, int mode, const search_win *win, double *theta, double *rss_out,
               double *curv, int *at_edge)
{
    sctx sc = {c, *s, 0, mode};
    const effect_ops *ed = kbd_effect(sc.s.a[sc.s.n - 1].e);
    double lo, hi, best;
    int ng, bi;
    search_grid(c, ed, win, &lo, &hi, &ng);
    double h = (hi - lo) / (ng - 1);
    double tol = (ed->tol > 0 ? ed->tol : 1e-2) * h;
    double bu = kbd_grid_brent(search_obj_u, &sc, lo, hi, ng, tol, &best, &bi);
    if (sc.bad && !isfinite(best))
        return kb_error(KB_ENUMERIC, "%s: no valid fit over the search range", kb_effect_name(ed->id));
    /* at an end of the admissible range itself (not of a narrowed window) */
    if (at_edge)
        *at_edge = bi == 0 && fabs(lo - to_u(ed, ed->lo)) < 1e-12 * (1 + fabs(lo))         ? -1
                   : bi == ng - 1 && fabs(hi - to_u(ed, ed->hi)) < 1e-12 * (1 + fabs(hi)) ? 1
                                                                                          : 0;
    double th = from_u(ed, bu);
    *theta = th;
    *rss_out = best;
    *curv = NAN;
    if (mode != 0)
        return KB_OK;
    /* curvature in theta (not u) for the standard error (fit-set searches only) */
    double dh = ed->search == SEARCH_LOG ? 0.02 * th : 0.01 * h;
    if (ed->search == SEARCH_LIN && !(ed->around > 0) && dh <= 0)
        dh = 1e-9;
    double fp = search_obj(th + dh, &sc),
           fm = search_obj(th - dh > 0 || ed->search == SEARCH_LIN ? th - dh : th * 0.98, &sc);
    *curv = (fp - 2 * best + fm) / (dh * dh);
    return KB_OK;
}
