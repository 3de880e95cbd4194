/* swing_plot.c — the README's swing figure from the trajectories swing.c prints:
 * knee flexion (top) and the cylinder's knee moment (bottom, without the extension
 * stop's) against time, one line per CSV.
 *
 *   swing_plot OUT.png LABEL CSV [LABEL CSV ...]     (at most 8 lines)
 *
 * PLplot with the pngcairo driver, like the other figures in docs/. */
#include <plplot.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAXL 8
#define MAXN 2000

typedef struct line {
    const char *label;
    int n;
    PLFLT t[MAXN], th[MAXN], m[MAXN];
} line;

static int load(const char *path, line *l)
{
    FILE *fp = fopen(path, "r");
    char buf[512];
    l->n = 0;
    if (!fp || !fgets(buf, sizeof buf, fp))
        return -1;
    while (l->n < MAXN && fgets(buf, sizeof buf, fp)) {
        double t, thigh, th, rate, L, m;
        if (sscanf(buf, "%lf,%lf,%lf,%lf,%lf,%lf", &t, &thigh, &th, &rate, &L, &m) != 6)
            break;
        l->t[l->n] = t;
        l->th[l->n] = th;
        l->m[l->n++] = m;
    }
    fclose(fp);
    return l->n > 1 ? 0 : -1;
}

static void panel(line *ls, int nl, int which, const char *ylab, PLFLT lo, PLFLT hi)
{
    static const int color[MAXL] = {1, 9, 3, 4, 8, 12, 13, 14};
    static const PLINT style[MAXL] = {1, 1, 1, 2, 2, 2, 3, 3};
    plcol0(15);
    plenv(0, ls[0].t[ls[0].n - 1], lo, hi, 0, 0);
    pllab("time from toe-off [s]", ylab, "");
    for (int k = 0; k < nl; k++) {
        plcol0(color[k]);
        pllsty(style[k]);
        plwidth(2);
        plline(ls[k].n, ls[k].t, which ? ls[k].m : ls[k].th);
        plwidth(1);
        pllsty(1);
    }
}

int main(int argc, char **argv)
{
    static line ls[MAXL];
    int nl = 0;
    PLFLT mlo = 0, mhi = 0;
    if (argc < 4 || (argc - 2) % 2) {
        fprintf(stderr, "usage: swing_plot OUT.png LABEL CSV [LABEL CSV ...]\n");
        return 2;
    }
    for (int i = 2; i + 1 < argc && nl < MAXL; i += 2) {
        ls[nl].label = argv[i];
        if (load(argv[i + 1], &ls[nl])) {
            fprintf(stderr, "swing_plot: cannot read %s\n", argv[i + 1]);
            return 1;
        }
        for (int j = 0; j < ls[nl].n; j++) {
            if (ls[nl].m[j] < mlo) mlo = ls[nl].m[j];
            if (ls[nl].m[j] > mhi) mhi = ls[nl].m[j];
        }
        nl++;
    }
    plsdev("pngcairo");
    plsfnam(argv[1]);
    plspage(0, 0, 1000, 800, 0, 0);
    plscolbg(255, 255, 255);
    plscol0(15, 0, 0, 0);
    plstar(1, 2);
    panel(ls, nl, 0, "knee flexion [deg]", -5, 80);
    plcol0(15);
    plmtex("t", 1.5, 0.5, 0.5, "Swing phase with the exported S-N-S knee (4-phase model, latch set at toe-off unless said)");
    /* legend as text lines */
    for (int k = 0; k < nl; k++) {
        static const int color[MAXL] = {1, 9, 3, 4, 8, 12, 13, 14};
        plcol0(color[k]);
        plmtex("rv", -1.0, 0.95 - 0.08 * k, 1.0, ls[k].label);
    }
    panel(ls, nl, 1, "knee moment from the cylinder [N*m]", mlo - 2, mhi + 2);
    plend();
    return 0;
}
