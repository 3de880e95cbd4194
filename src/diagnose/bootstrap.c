/* bootstrap.c — the held-out test of a candidate: its gain in held-out squared error
 * and a block bootstrap of that gain. */
#include <gsl/gsl_sort.h>
#include <math.h>
#include <stdlib.h>

#include "internal.h"

/* Blocks (gait cycles, or time blocks longer than the residual correlation)
 * resampled with replacement, so the serial correlation inside a block is kept. */
void kbd_block_bootstrap(gsl_rng *rng, unsigned long seed, int B, int nb, const double *cur,
                         const double *nw, double *gain, double *p, double *lo, double *hi)
{
    double sc = 0, sn = 0;
    int le = 0;
    for (int b = 0; b < nb; b++)
        sc += cur[b], sn += nw[b];
    *gain = sc > 0 ? 1 - sn / sc : 0;
    double *g = B > 0 ? malloc(sizeof(double) * (size_t)B) : NULL;
    if (!g || nb < 1) {
        free(g);
        *p = 1;
        *lo = *hi = NAN;
        return;
    }
    gsl_rng_set(rng, seed);
    for (int k = 0; k < B; k++) {
        double a = 0, n = 0;
        for (int j = 0; j < nb; j++) {
            int b = (int)gsl_rng_uniform_int(rng, (unsigned long)nb);
            a += cur[b];
            n += nw[b];
        }
        g[k] = a > 0 ? 1 - n / a : 0;
        if (g[k] <= 0)
            le++;
    }
    gsl_sort(g, 1, (size_t)B);
    *p = (le + 1.0) / (B + 1.0);
    *lo = g[(int)(0.025 * (B - 1))];
    *hi = g[(int)(0.975 * (B - 1))];
    free(g);
}

/* Block sums of squared held-out errors of the current (e_cur) and new (e_new) model. */
static void block_sums(ctx *c)
{
    for (int b = 0; b < c->nblocks; b++)
        c->bs_cur[b] = c->bs_new[b] = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role != ROLE_HELDOUT)
            continue;
        for (size_t i = 0; i < d->nw; i++)
            if (d->block[i] >= 0) {
                c->bs_cur[d->block[i]] += d->e_cur[i] * d->e_cur[i];
                c->bs_new[d->block[i]] += d->e_new[i] * d->e_new[i];
            }
    }
}

void kbd_bootstrap(ctx *c, double *gain, double *p, double *lo, double *hi)
{
    block_sums(c);
    kbd_block_bootstrap(c->rng, c->opt->seed, c->opt->n_boot > 0 ? c->opt->n_boot : 2000, c->nblocks,
                        c->bs_cur, c->bs_new, gain, p, lo, hi);
}

double kbd_heldout_rmse(ctx *c, int which_new)
{
    double ss = 0;
    size_t n = 0;
    for (size_t r = 0; r < c->nruns; r++) {
        drun *d = &c->runs[r];
        if (d->role != ROLE_HELDOUT)
            continue;
        for (size_t i = 0; i < d->nw; i++)
            if (d->block[i] >= 0) {
                double e = which_new ? d->e_new[i] : d->e_cur[i];
                ss += e * e;
                n++;
            }
    }
    return n ? sqrt(ss / (double)n) : NAN;
}
