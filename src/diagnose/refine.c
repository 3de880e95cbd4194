/* refine.c — the searched thetas of the final model, refined and with standard
 * errors from that model (issue 12, item 5: estimates that noise does not shrink).
 *
 * Two things the greedy rounds left behind. (1) A theta re-searched after a later
 * cause joined (select.c) is looked for within a factor 1.5 of its earlier value; when
 * the earlier value was far off (a force lag chosen before the inertia was in holds the
 * inertia's lead: 1.7 ms for a 2.4 ms lag) the minimum lies at the window's end, and the
 * grid search returns that end. The window now follows the minimum. (2) A theta's
 * standard error was the curvature of the fit RSS when it was selected, i.e. of a model
 * without the causes named after it; with a lag selected before the inertia that se was
 * ten times too large, and it was propagated into the mass, so the stated 95 %
 * interval covered the truth every time, however biased the mass. The curvature is
 * taken again on the final model. */
#include <math.h>
#include <string.h>

#include "internal.h"
#include "kb_error.h"

/* Search the last effect of s within a factor 1.5 of *theta (the hum: +-0.02 Hz),
 * moving the window while the minimum is at one of its ends (at most 8 moves, never
 * beyond the admissible range). */
int kbd_search_follow(ctx *c, spec *s, int mode, double *theta)
{
    const effect_ops *ed = kbd_effect(s->a[s->n - 1].e);
    double th = *theta, rr, cv;
    for (int move = 0; move < 8; move++) {
        search_win win = kbd_search_around(ed, th, 1.5);
        int rc = kbd_search(c, s, mode, win.hi > win.lo ? &win : NULL, &th, &rr, &cv, NULL);
        if (rc)
            return rc;
        int at_lo = win.hi > win.lo && win.lo > ed->lo && fabs(th - win.lo) <= 1e-9 * fabs(win.lo);
        int at_hi = win.hi > win.lo && win.hi < ed->hi && fabs(th - win.hi) <= 1e-9 * fabs(win.hi);
        if (ed->search != SEARCH_LOG || !(at_lo || at_hi))
            break;
    }
    *theta = th;
    return KB_OK;
}

/* Entry i's theta searched again (kbd_search_follow, objective `mode`) with every other
 * entry of the model in place: kbd_search_follow searches the last entry, so i is
 * moved last in a copy, the others keeping their order. */
int kbd_research_theta(ctx *c, spec *model, int i, int mode)
{
    spec s2 = *model;
    act mine = s2.a[i];
    memmove(&s2.a[i], &s2.a[i + 1], sizeof s2.a[0] * (size_t)(s2.n - i - 1));
    s2.a[s2.n - 1] = mine;
    double th = mine.theta;
    int rc = kbd_search_follow(c, &s2, mode, &th);
    if (rc)
        return rc;
    model->a[i].theta = th;
    return KB_OK;
}

/* Every searched, not cross-fitted theta of entries [0, n) of s (of family fam, or
 * all: FAM_NONE) found again, each in turn with the others in place (fit-set RSS). */
int kbd_retune(ctx *c, spec *s, int n, int fam)
{
    for (int i = 0; i < n; i++) {
        const effect_ops *ed = kbd_effect(s->a[i].e);
        int rc;
        if (ed->search && !ed->xfit && (fam == FAM_NONE || ed->family == fam) &&
            (rc = kbd_research_theta(c, s, i, 0)))
            return rc;
    }
    return KB_OK;
}

/* Fit RSS of the model with entry i's theta set to th (linear coefficients refitted). */
static int rss_at(ctx *c, const spec *model, int i, double th, double *rss)
{
    spec s = *model;
    fitres fr;
    s.a[i].theta = th;
    int rc = kbd_fit_spec(c, &s, &fr);
    *rss = fr.rss;
    return rc;
}

/* Standard error of each searched (not cross-fitted) theta of the final model from
 * the curvature of its fit RSS there, the other thetas fixed and the linear
 * coefficients refitted (the profile, so the Gauss–Newton variance of the joint fit):
 * se² = 2 sigma² / RSS'' times infl² (the residual's serial correlation, as for the
 * linear coefficients). se[i] is NaN for entries without such a theta. */
int kbd_final_theta_se(ctx *c, const spec *model, double sigma2, double infl, double *se)
{
    double rss0;
    int rc;
    for (int i = 0; i < model->n; i++)
        se[i] = NAN;
    if ((rc = rss_at(c, model, 0, model->a[0].theta, &rss0)))
        return rc;
    for (int i = 0; i < model->n; i++) {
        const effect_ops *ed = kbd_effect(model->a[i].e);
        double th = model->a[i].theta, fp, fm;
        if (!ed->search || ed->xfit)
            continue;
        double h = ed->search == SEARCH_LOG ? 0.02 * th : 1e-3 * (ed->hi - ed->lo);
        if ((rc = rss_at(c, model, i, th + h, &fp)) || (rc = rss_at(c, model, i, th - h, &fm)))
            return rc;
        double curv = (fp - 2 * rss0 + fm) / (h * h);
        se[i] = curv > 0 ? sqrt(2 * sigma2 / curv) * infl : NAN;
    }
    return KB_OK;
}
