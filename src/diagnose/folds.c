/* folds.c — stable answers: leave-one-run-out selection (kneebench-diagnose(1),
 * FOLDS). With one run held out, what is named can depend on which run it is; a
 * cause of the specimen must come out whichever run is held out. So each of K runs
 * is held out in turn, the whole diagnosis made, and a cause named when a majority of
 * the folds select it; its parameters are the mean over those folds and their spread
 * is reported as the uncertainty.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#ifdef __GLIBC__ /* (defined by the headers above) */
#include <malloc.h>
#endif

#include "internal.h"
#include "kb_error.h"

#define FOLDS_DEFAULT 10

int kbd_folds_wanted(kb_run *const *runs, size_t nruns, const kb_diag_options *opt)
{
    if (opt->folds > 1)
        return opt->folds < (int)nruns ? opt->folds : (int)nruns;
    if (opt->folds < 0 || opt->validate_run || nruns < 3)
        return 0;
    int most = 0;
    for (size_t r = 0; r < nruns; r++) {
        if (strcmp(runs[r]->info.cadence, "normal"))
            return 0; /* a validation cadence: held out as designed */
        int same = 0;
        for (size_t q = 0; q < nruns; q++)
            same += runs[q]->info.dial_flexion == runs[r]->info.dial_flexion &&
                    runs[q]->info.dial_extension == runs[r]->info.dial_extension;
        most = same > most ? same : most;
    }
    if (most < 3)
        return 0;
    return nruns < FOLDS_DEFAULT ? (int)nruns : FOLDS_DEFAULT;
}

static const kb_diag_effect *find_cause(const kb_diag_report *r, kb_effect e)
{
    for (size_t i = 0; i < r->ncauses; i++)
        if (r->causes[i].effect == e)
            return &r->causes[i];
    return NULL;
}

static const kb_diag_run *heldout_run(const kb_diag_report *r)
{
    for (size_t i = 0; i < r->nruns; i++)
        if (!strcmp(r->runs[i].role, "held-out"))
            return &r->runs[i];
    return NULL;
}

/* The consensus cause e: the folds' parameters averaged, their spread as se. */
static void consensus_cause(kb_diag_report *const *fr, int K, kb_effect e, kb_diag_effect *out)
{
    double sum[KB_DIAG_MAX_PARAMS] = {0}, sum2[KB_DIAG_MAX_PARAMS] = {0}, gain = 0, round = 0, rb = 0, ra = 0;
    double glo = INFINITY, ghi = -INFINITY;
    int n = 0;
    for (int f = 0; f < K; f++) {
        const kb_diag_effect *c = find_cause(fr[f], e);
        if (!c)
            continue;
        if (n == 0)
            *out = *c;
        for (int k = 0; k < c->nparam && k < out->nparam; k++)
            sum[k] += c->param[k].value, sum2[k] += c->param[k].value * c->param[k].value;
        gain += c->gain;
        glo = fmin(glo, c->gain), ghi = fmax(ghi, c->gain);
        rb += c->rmse_before, ra += c->rmse_after;
        round += c->round;
        n++;
    }
    for (int k = 0; k < out->nparam; k++) {
        out->param[k].value = sum[k] / n;
        out->param[k].se = n > 1 ? sqrt(fmax(0, (sum2[k] - sum[k] * sum[k] / n) / (n - 1))) : NAN;
    }
    out->gain = gain / n;
    out->gain_lo = glo, out->gain_hi = ghi; /* the range over the folds */
    out->rmse_before = rb / n, out->rmse_after = ra / n;
    out->round = (int)lround(round / n);
    out->selected = 1;
    snprintf(out->detail, sizeof out->detail, "selected in %d of %d folds; +- is the spread over them", n, K);
}

/* Fold summaries, the consensus causes (majority of folds; most often selected
 * first) and the held-out metrics of each fold into the representative report. */
static int merge(kb_diag_report *const *fr, int K, kb_diag_report *rep)
{
    kb_diag_fold *folds = calloc((size_t)K, sizeof *folds);
    kb_diag_effect *causes = calloc(KB_EFFECT_COUNT, sizeof *causes);
    double ssb = 0, ssa = 0, r2b = 0, r2a = 0, meb = 0, mea = 0;
    size_t ntot = 0, nc = 0;
    if (!folds || !causes) {
        free(folds);
        free(causes);
        return kb_error(KB_ENOMEM, "diagnose: out of memory");
    }
    memset(rep->fold_votes, 0, sizeof rep->fold_votes);
    const kb_diag_run *held[K];
    for (int f = 0; f < K; f++) /* before the representative's roles change below */
        held[f] = heldout_run(fr[f]);
    for (int f = 0; f < K; f++) {
        const kb_diag_run *h = held[f];
        snprintf(folds[f].heldout, sizeof folds[f].heldout, "%s", h ? h->id : "");
        folds[f].ncauses = (int)fr[f]->ncauses;
        for (size_t i = 0; i < fr[f]->ncauses; i++) {
            folds[f].causes[i] = fr[f]->causes[i].effect;
            rep->fold_votes[fr[f]->causes[i].effect]++;
        }
        if (h) {
            folds[f].before = h->before, folds[f].after = h->after;
            for (size_t i = 0; i < rep->nruns; i++)
                if (!strcmp(rep->runs[i].id, h->id)) {
                    snprintf(rep->runs[i].role, sizeof rep->runs[i].role, "held-out");
                    rep->runs[i].before = h->before, rep->runs[i].after = h->after;
                }
            size_t n = h->after.n;
            ssb += n * h->before.rmse * h->before.rmse, ssa += n * h->after.rmse * h->after.rmse;
            r2b += n * h->before.r2_pct, r2a += n * h->after.r2_pct;
            meb = fmax(meb, h->before.me), mea = fmax(mea, h->after.me);
            ntot += n;
        }
    }
    for (int votes = K; votes > K / 2; votes--)
        for (int e = 0; e < KB_EFFECT_COUNT; e++)
            if (rep->fold_votes[e] == votes)
                consensus_cause(fr, K, (kb_effect)e, &causes[nc++]);
    rep->model_causes = rep->causes; /* the representative's own: its model */
    rep->nmodel_causes = rep->ncauses;
    rep->causes = causes;
    rep->ncauses = nc;
    rep->folds = folds;
    rep->nfolds = K;
    if (ntot) {
        rep->before.heldout = (kb_metrics){meb, sqrt(ssb / ntot), r2b / ntot, ntot};
        rep->after.heldout = (kb_metrics){mea, sqrt(ssa / ntot), r2a / ntot, ntot};
    }
    snprintf(rep->heldout_desc, sizeof rep->heldout_desc, "each of %d runs in turn (leave-one-run-out)", K);
    return KB_OK;
}

/* The first fold whose causes are the consensus (else the one closest to it) is the
 * report's body. */
static int representative(kb_diag_report *const *fr, int K)
{
    int best = 0, bestd = 1 << 30, votes[KB_EFFECT_COUNT] = {0};
    for (int g = 0; g < K; g++)
        for (size_t i = 0; i < fr[g]->ncauses; i++)
            votes[fr[g]->causes[i].effect]++;
    for (int f = 0; f < K; f++) {
        int d = 0;
        for (int e = 0; e < KB_EFFECT_COUNT; e++)
            d += (votes[e] > K / 2) != (find_cause(fr[f], (kb_effect)e) != NULL);
        if (d < bestd)
            bestd = d, best = f;
    }
    return best;
}

/* A fold's per-run series (five numbers a sample of every run) are needed only for
 * the representative, which is known once every fold is in: each fold's are freed
 * when it is done and the representative's made again at the end (kbd_report_series),
 * so K folds take the memory of one. */
static void drop_series(kb_diag_report *r)
{
    for (size_t i = 0; i < r->nruns; i++)
        kbd_run_series_free(&r->runs[i]);
}

static kb_diag_options fold_options(kb_run *const *runs, size_t nruns, const kb_diag_options *opt, int K, int f)
{
    kb_diag_options o = *opt;
    o.validate_run = runs[(size_t)f * nruns / (size_t)K]->info.id;
    o.folds = -1;
    return o;
}

int kbd_diagnose_folds(kb_run *const *runs, size_t nruns, const kb_diag_options *opt, int K,
                       kb_diag_report **out)
{
    kb_diag_report **fr = calloc((size_t)K, sizeof *fr);
    spec *model = calloc((size_t)K, sizeof *model);
    kbd_memo *memo = kbd_memo_new(); /* the folds share the fits of their common fit runs */
    int rc = fr && model && memo ? KB_OK : kb_error(KB_ENOMEM, "diagnose: out of memory");
    char msg[128];
    for (int f = 0; f < K && !rc; f++) {
        kb_diag_options o = fold_options(runs, nruns, opt, K, f);
        if (opt->progress) {
            snprintf(msg, sizeof msg, "fold %d of %d: holding out %s", f + 1, K, o.validate_run);
            opt->progress(opt->progress_ctx, msg);
        }
        if (!(rc = kbd_diagnose_one(runs, nruns, &o, memo, &model[f], &fr[f])))
            drop_series(fr[f]);
#ifdef __GLIBC__
        /* glibc raises its mmap threshold to the size of each large block freed, so
         * the next fold's buffers land on the heap beside what is still free there:
         * without giving the freed pages back, K folds held a third more memory than
         * one. malloc_trim only releases pages; it changes no setting. */
        malloc_trim(0);
#endif
    }
    kbd_memo_free(memo);
    int keep = rc ? -1 : representative(fr, K);
    if (!rc)
        rc = merge(fr, K, fr[keep]);
    for (int f = 0; fr && f < K; f++)
        if (f != keep || rc)
            kb_diag_report_free(fr[f]);
    if (!rc) {
        kb_diag_options o = fold_options(runs, nruns, opt, K, keep);
        if ((rc = kbd_report_series(runs, nruns, &o, &model[keep], fr[keep])))
            kb_diag_report_free(fr[keep]);
        else
            *out = fr[keep];
    }
    free(model);
    free(fr);
    return rc;
}
