/* hum.c — where the mains hum is: the spectral peak of the base model's residual near
 * 50 or 60 Hz that the mains_hum entry of the effects table starts its search from. A
 * leaf of the engine (only the memo below it), so that the table reaches it without a
 * call back into the search that reads the table. */
#include <math.h>
#include <string.h>

#include "internal.h"

/* Mains at 50 or 60 Hz, +-1 Hz. The fit RSS ripples in f with period ~1/record, so
 * first a periodogram of the current fit residual on a 0.005 Hz grid (cheap: no
 * refit); the full fits are then made around its peak. */
static double hum_peak(const ctx *c)
{
    enum { NF = 401 };
    double P[2][NF], bestP = -1, f0 = 50;
    memset(P, 0, sizeof P);
    for (size_t r = 0; r < c->nruns; r++) {
        const drun *d = &c->runs[r];
        if (d->role != ROLE_FIT)
            continue;
        double a[2][NF], b[2][NF];
        memset(a, 0, sizeof a);
        memset(b, 0, sizeof b);
        for (size_t k = 0; k < d->nw; k++) {
            if (!d->sel[k])
                continue;
            double tk = d->r->time[d->w0 + k], e = d->e_cur[k];
            /* exp(i 2 pi f t) stepped in f by a rotor: two sincos per sample instead
             * of one per sample and frequency */
            double sd = sin(2 * M_PI * 0.005 * tk), cd = cos(2 * M_PI * 0.005 * tk);
            for (int w = 0; w < 2; w++) {
                double f = w ? 59.0 : 49.0, sn = sin(2 * M_PI * f * tk), cs = cos(2 * M_PI * f * tk);
                for (int i = 0; i < NF; i++) {
                    a[w][i] += e * sn;
                    b[w][i] += e * cs;
                    double s2 = sn * cd + cs * sd;
                    cs = cs * cd - sn * sd;
                    sn = s2;
                }
            }
        }
        for (int w = 0; w < 2; w++)
            for (int i = 0; i < NF; i++)
                P[w][i] += a[w][i] * a[w][i] + b[w][i] * b[w][i];
    }
    for (int w = 0; w < 2; w++)
        for (int i = 0; i < NF; i++)
            if (P[w][i] > bestP)
                bestP = P[w][i], f0 = (w ? 59.0 : 49.0) + 0.005 * i;
    return f0;
}

double kbd_hum_peak(ctx *c)
{
    double f0;
    int keyed = c->cur_ok && c->cur_alt == c->alt; /* e_cur is cur_spec's residual */
    if (!(keyed && kbd_memo_get_hum(c->memo, c, &c->cur_spec, &f0))) {
        f0 = hum_peak(c);
        if (keyed)
            kbd_memo_put_hum(c->memo, c, &c->cur_spec, f0);
    }
    return f0;
}

