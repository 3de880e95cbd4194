/* diagnose.c — one diagnosis as an outline (SPEC §7–§8; kneebench-diagnose(1)):
 * set up, fit the base model, select causes on held-out data, refit the extended
 * model, report. The steps are in the other files of src/diagnose/ (internal.h); the
 * public entry, which may split the runs into folds first, is entry.c. */
#include <dlfcn.h>
#include <gsl/gsl_errno.h>
#include <lapacke.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"
#include "kb_error.h"

/* Process-wide settings the engine changes while it runs and gives back after. Every
 * problem here is small (thousands of rows, a dozen columns): BLAS threads only cost
 * (spinning and yielding on a shared machine), and LAPACKE's NaN scan of every input
 * repeats what kb_lsq and build_run already guarantee. GSL must not abort on a
 * failed minimiser step (its status is checked). */
typedef struct lib_state {
    gsl_error_handler_t *gsl_handler;
    int nancheck;
    int threads;              /* OpenBLAS threads before (0: not OpenBLAS) */
    void (*set_threads)(int);
} lib_state;

static void lib_enter(lib_state *s)
{
    int (*get_threads)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "openblas_get_num_threads");
    s->set_threads = (void (*)(int))dlsym(RTLD_DEFAULT, "openblas_set_num_threads");
    s->threads = get_threads && s->set_threads ? get_threads() : 0;
    if (s->threads > 1)
        s->set_threads(1);
    s->gsl_handler = gsl_set_error_handler_off();
    s->nancheck = LAPACKE_get_nancheck();
    LAPACKE_set_nancheck(0);
}

static void lib_leave(const lib_state *s)
{
    LAPACKE_set_nancheck(s->nancheck);
    gsl_set_error_handler(s->gsl_handler);
    if (s->threads > 1)
        s->set_threads(s->threads);
}

static void report_header(const ctx *c, kb_diag_report *rep)
{
    rep->model = c->kind;
    for (size_t r = 0; r < c->nruns; r++)
        if (c->runs[r].role != ROLE_UNUSED && c->runs[r].gait)
            rep->gait = 1;
    snprintf(rep->velocity_method, sizeof rep->velocity_method, "%s", c->vdesc);
    snprintf(rep->time_base, sizeof rep->time_base, "%s", c->abs_time ? "absolute" : "run");
    snprintf(rep->time_why, sizeof rep->time_why, "%s", c->time_why);
    rep->sg_order = c->sg_order, rep->sg_half_window = c->sg_half, rep->sg_order_linear = c->sg_order_linear;
    if (c->opt->validate_run)
        snprintf(rep->heldout_desc, sizeof rep->heldout_desc, "run %s", c->opt->validate_run);
    else
        snprintf(rep->heldout_desc, sizeof rep->heldout_desc, "the other cadences of each dial setting");
}

static int diagnose_steps(ctx *c, kb_run *const *runs, size_t nruns, const kb_diag_options *opt,
                          kb_diag_report *rep, spec *model_out, int memo_shared)
{
    spec model = {0};
    fitres fr;
    int rc;
    if ((rc = kbd_setup(c, runs, nruns, opt)))
        return rc;
    if (kbd_memo_bind(c->memo, c))
        return kb_error(KB_ENOMEM, "diagnose: out of memory");
    report_header(c, rep);
    kbd_progress(c, "fitting the %s base model on %zu samples", kb_model_name(c->kind), c->nfit_total);
    if ((rc = kbd_fit_spec(c, &model, &fr)) || (rc = kbd_predict(c, &model, &fr, 0)) ||
        (rc = kbd_report_base(c, rep)))
        return rc;
    if ((rc = kbd_select_causes(c, rep, &model)) || (rc = kbd_backfit(c, &model)))
        return rc;
    /* (before the report's series: the peak of memory; a single split keeps it for
     * loro.c's stability rule on each test left out) */
    int single = !memo_shared && opt->validate_run;
    if (!single)
        kbd_drop_second_estimate(c);
    if ((rc = kbd_report_final(c, rep, &model)) || (rc = kbd_base_again(c, &model)) ||
        (rc = kbd_report_runs(c, rep)))
        return rc;
    kbd_report_where(c, rep);
    /* a fold (memo shared by the caller) leaves the checks to its representative's
     * series (kbd_report_series): K folds would make them K times */
    if (!memo_shared && (rc = kbd_checks(c, rep, &model)))
        return rc;
    if ((rc = kbd_split_answers(rep)))
        return rc;
    /* one held-out test (not a fold: the folds' votes see that themselves) */
    if (!memo_shared && opt->validate_run &&
        ((rc = kbd_rival_answers(c, rep, &model)) || (rc = kbd_loro_check(c, rep, &model))))
        return rc;
    if (single)
        kbd_drop_second_estimate(c);
    /* a fold's series are not kept (its representative's are made again) */
    if (!memo_shared && (rc = kbd_report_series_end(c, rep, &model)))
        return rc;
    if (model_out)
        *model_out = model;
    return KB_OK;
}

int kbd_diagnose_one(kb_run *const *runs, size_t nruns, const kb_diag_options *opt, kbd_memo *memo,
                     spec *model_out, kb_diag_report **out)
{
    ctx c;
    lib_state ls;
    kbd_memo *own = memo ? NULL : kbd_memo_new();
    kb_diag_report *rep = calloc(1, sizeof *rep);
    *out = NULL;
    if (!rep || (!memo && !own)) {
        free(rep);
        kbd_memo_free(own);
        return kb_error(KB_ENOMEM, "diagnose: out of memory");
    }
    memset(&c, 0, sizeof c);
    c.opt = opt;
    c.memo = memo ? memo : own;
    lib_enter(&ls);
    int rc = diagnose_steps(&c, runs, nruns, opt, rep, model_out, memo != NULL);
    lib_leave(&ls);
    kbd_ctx_free(&c);
    kbd_memo_free(own);
    if (rc) {
        kb_diag_report_free(rep);
        return rc;
    }
    *out = rep;
    return KB_OK;
}

/* The base fit and prediction as kbd_report_base makes them, then the model's as
 * kbd_report_final: the same fits of the same rows, so the same series; the checks,
 * and the series last (the checks' buffers and the series never held together). */
static int series_steps(ctx *c, kb_run *const *runs, size_t nruns, const kb_diag_options *opt,
                        const spec *model, kb_diag_report *rep)
{
    int rc;
    if ((rc = kbd_setup(c, runs, nruns, opt)) || (rc = kbd_base_again(c, model)))
        return rc;
    if ((rc = kbd_checks(c, rep, model))) /* the representative fold's (folds.c) */
        return rc;
    return kbd_report_series_end(c, rep, model);
}

int kbd_report_series(kb_run *const *runs, size_t nruns, const kb_diag_options *opt, const spec *model,
                      kb_diag_report *rep)
{
    ctx c;
    lib_state ls;
    memset(&c, 0, sizeof c);
    c.opt = opt;
    c.one_estimate = 1; /* (no selection here: no stability test) */
    lib_enter(&ls);
    int rc = series_steps(&c, runs, nruns, opt, model, rep);
    lib_leave(&ls);
    kbd_ctx_free(&c);
    return rc;
}

void kb_diag_report_free(kb_diag_report *rep)
{
    if (!rep)
        return;
    if (rep->runs)
        for (size_t r = 0; r < rep->nruns; r++)
            kbd_run_series_free(&rep->runs[r]);
    free(rep->runs);
    free(rep->groups);
    free(rep->causes);
    free(rep->model_causes);
    free(rep->tested);
    free(rep->confounded);
    free(rep->folds);
    free(rep->undecided);
    free(rep);
}
