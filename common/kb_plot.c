/* kb_plot.c — see kb_plot.h. Series are buffered and drawn at kb_plot_write() so that
 * axis ranges cover every series; each figure uses its own PLplot stream (plmkstrm /
 * plend1) so figures never share state. Markers are drawn as Unicode glyphs with
 * plstring, which the cairo driver renders with the system font, so legend and plot
 * use the same glyph. */
#include "kb_plot.h"
#include "kb_error.h"

#include <errno.h>
#include <math.h>
#include <plplot.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct series {
    char *label;
    size_t n;
    double *x, *y;
    kb_plot_style style;
} series;

typedef struct panel {
    char *title, *xlabel, *ylabel;
    double lim[4]; /* xmin xmax ymin ymax, NAN = auto */
    int legend;
    size_t nseries, cap;
    series *s;
} panel;

struct kb_plot {
    int rows, cols, width, height;
    char *title;
    panel *panels;
};

/* Colour-blind-friendly palette (Okabe-Ito), black first. */
static const int kb_palette[8][3] = {{0, 0, 0},       {0, 114, 178},  {213, 94, 0},  {0, 158, 115},
                                     {230, 159, 0},   {204, 121, 167}, {120, 120, 120}, {86, 180, 233}};
/* Character height scale: PLplot's default is sized for a printed page and far too
 * large on a screen-sized PNG. */
#define KB_PLOT_CHR 0.6
#define PAL_BASE 2 /* cmap0 0: background (white), 1: axes (black) */

static const char *marker_glyph(kb_plot_marker m)
{
    switch (m) {
    case KB_MARK_CIRCLE: return "○";
    case KB_MARK_SQUARE: return "□";
    case KB_MARK_TRIANGLE: return "△";
    case KB_MARK_DIAMOND: return "◇";
    case KB_MARK_CROSS: return "×";
    case KB_MARK_PLUS: return "+";
    case KB_MARK_DOT: return "•";
    default: return "";
    }
}

static char *dupstr(const char *s)
{
    return s ? strdup(s) : NULL;
}

int kb_plot_new(int rows, int cols, int width, int height, kb_plot **out)
{
    if (rows < 1 || cols < 1 || rows * cols > 64 || width < 100 || height < 100)
        return kb_error(KB_EINVAL, "plot: bad layout %dx%d panels, %dx%d pixels", rows, cols, width, height);
    kb_plot *pl = calloc(1, sizeof *pl);
    if (!pl || !(pl->panels = calloc((size_t)(rows * cols), sizeof *pl->panels))) {
        free(pl);
        return kb_error(KB_ENOMEM, "plot: out of memory");
    }
    pl->rows = rows, pl->cols = cols, pl->width = width, pl->height = height;
    for (int i = 0; i < rows * cols; i++)
        for (int k = 0; k < 4; k++)
            pl->panels[i].lim[k] = NAN;
    *out = pl;
    return KB_OK;
}

void kb_plot_free(kb_plot *pl)
{
    if (!pl)
        return;
    for (int i = 0; i < pl->rows * pl->cols; i++) {
        panel *p = &pl->panels[i];
        for (size_t k = 0; k < p->nseries; k++) {
            free(p->s[k].label);
            free(p->s[k].x);
            free(p->s[k].y);
        }
        free(p->s);
        free(p->title), free(p->xlabel), free(p->ylabel);
    }
    free(pl->panels);
    free(pl->title);
    free(pl);
}

static panel *get_panel(kb_plot *pl, int index)
{
    if (!pl || index < 0 || index >= pl->rows * pl->cols) {
        kb_error(KB_EINVAL, "plot: no panel %d", index);
        return NULL;
    }
    return &pl->panels[index];
}

int kb_plot_title(kb_plot *pl, const char *title)
{
    free(pl->title);
    pl->title = dupstr(title);
    return title && !pl->title ? kb_error(KB_ENOMEM, "plot: out of memory") : KB_OK;
}

int kb_plot_panel(kb_plot *pl, int index, const char *title, const char *xlabel, const char *ylabel)
{
    panel *p = get_panel(pl, index);
    if (!p)
        return KB_EINVAL;
    free(p->title), free(p->xlabel), free(p->ylabel);
    p->title = dupstr(title), p->xlabel = dupstr(xlabel), p->ylabel = dupstr(ylabel);
    if ((title && !p->title) || (xlabel && !p->xlabel) || (ylabel && !p->ylabel))
        return kb_error(KB_ENOMEM, "plot: out of memory");
    return KB_OK;
}

int kb_plot_limits(kb_plot *pl, int index, double xmin, double xmax, double ymin, double ymax)
{
    panel *p = get_panel(pl, index);
    if (!p)
        return KB_EINVAL;
    p->lim[0] = xmin, p->lim[1] = xmax, p->lim[2] = ymin, p->lim[3] = ymax;
    return KB_OK;
}

int kb_plot_legend(kb_plot *pl, int index, int where)
{
    panel *p = get_panel(pl, index);
    if (!p)
        return KB_EINVAL;
    if (where < -1 || where > 3)
        return kb_error(KB_EINVAL, "plot: legend position %d (want -1..3)", where);
    p->legend = where;
    return KB_OK;
}

int kb_plot_series(kb_plot *pl, int index, const char *label, size_t n, const double *x, const double *y,
                   const kb_plot_style *style)
{
    panel *p = get_panel(pl, index);
    if (!p)
        return KB_EINVAL;
    if (n && (!x || !y))
        return kb_error(KB_EINVAL, "plot: series without data");
    if (p->nseries == p->cap) {
        size_t cap = p->cap ? 2 * p->cap : 4;
        series *s = realloc(p->s, cap * sizeof *s);
        if (!s)
            return kb_error(KB_ENOMEM, "plot: out of memory");
        p->s = s, p->cap = cap;
    }
    series *s = &p->s[p->nseries];
    memset(s, 0, sizeof *s);
    s->label = dupstr(label);
    s->x = malloc((n ? n : 1) * sizeof *s->x);
    s->y = malloc((n ? n : 1) * sizeof *s->y);
    if ((label && !s->label) || !s->x || !s->y) {
        free(s->label), free(s->x), free(s->y);
        return kb_error(KB_ENOMEM, "plot: out of memory for %zu points", n);
    }
    /* Keep only finite points: PLplot draws NaN as garbage. */
    size_t m = 0;
    for (size_t i = 0; i < n; i++)
        if (isfinite(x[i]) && isfinite(y[i]))
            s->x[m] = x[i], s->y[m] = y[i], m++;
    s->n = m;
    if (style)
        s->style = *style;
    else
        s->style.color = (int)(p->nseries % 7) + 1;
    if (s->style.color < 0 || s->style.color > 7)
        s->style.color = 0;
    p->nseries++;
    return KB_OK;
}

/* Data range over a panel's series on one axis, padded 4 %, with fixed limits applied. */
static void panel_range(const panel *p, int axis, double *lo, double *hi)
{
    double a = INFINITY, b = -INFINITY;
    for (size_t k = 0; k < p->nseries; k++)
        for (size_t i = 0; i < p->s[k].n; i++) {
            double v = axis ? p->s[k].y[i] : p->s[k].x[i];
            a = v < a ? v : a;
            b = v > b ? v : b;
        }
    if (!(a <= b))
        a = 0, b = 1;
    if (b - a < 1e-12 * (fabs(a) + fabs(b)) || b == a) {
        double d = fabs(a) > 0 ? 0.1 * fabs(a) : 1;
        a -= d, b += d;
    } else if (axis) { /* pad y only: x is usually a fixed span (time, % cycle) */
        double d = 0.04 * (b - a);
        a -= d, b += d;
    }
    if (isfinite(p->lim[2 * axis]))
        a = p->lim[2 * axis];
    if (isfinite(p->lim[2 * axis + 1]))
        b = p->lim[2 * axis + 1];
    *lo = a, *hi = b;
}

static void draw_panel(const kb_plot *pl, const panel *p, int index, double top)
{
    int r = index / pl->cols, c = index % pl->cols;
    double cw = 1.0 / pl->cols, ch = top / pl->rows;
    /* Margins leave room for tick labels, axis labels and the title of each panel. */
    double x0 = c * cw + 0.075 + 0.02 * cw, x1 = (c + 1) * cw - 0.025 * cw;
    double y1 = top - r * ch - 0.045 - 0.02 * ch, y0 = top - (r + 1) * ch + 0.07 + 0.02 * ch;
    double xmin, xmax, ymin, ymax;
    panel_range(p, 0, &xmin, &xmax);
    panel_range(p, 1, &ymin, &ymax);

    plvpor(x0, x1, y0, y1);
    plwind(xmin, xmax, ymin, ymax);
    plwidth(1.0);
    pllsty(1);
    plcol0(15); /* light grid under the data, black frame and ticks */
    plbox("g", 0, 0, "g", 0, 0);
    plcol0(1);
    plbox("bcnst", 0, 0, "bcnstv", 0, 0);
    pllab(p->xlabel ? p->xlabel : "", p->ylabel ? p->ylabel : "", p->title ? p->title : "");

    PLINT nl = 0, opt[64], tcol[64], lcol[64], lsty[64], scol[64], snum[64];
    PLFLT lwid[64], sscale[64];
    const char *text[64], *sym[64];
    for (size_t k = 0; k < p->nseries; k++) {
        const series *s = &p->s[k];
        const kb_plot_style *st = &s->style;
        PLINT col = PAL_BASE + st->color;
        PLINT sty = st->line == KB_LINE_DASHED ? 3 : st->line == KB_LINE_DOTTED ? 2 : 1;
        double w = st->width > 0 ? st->width : 1.5;
        plcol0(col);
        if (st->line != KB_LINE_NONE && s->n > 1) {
            pllsty(sty);
            plwidth(w);
            plline((PLINT)s->n, s->x, s->y);
            pllsty(1);
            plwidth(1.0);
        }
        if (st->marker != KB_MARK_NONE && s->n) {
            size_t every = st->mark_every > 1 ? (size_t)st->mark_every : 1;
            plschr(0, KB_PLOT_CHR * 0.8);
            for (size_t i = 0; i < s->n; i += every)
                plstring(1, &s->x[i], &s->y[i], marker_glyph(st->marker));
            plschr(0, KB_PLOT_CHR);
        }
        if (s->label && nl < 64) {
            opt[nl] = (st->line != KB_LINE_NONE ? PL_LEGEND_LINE : 0) |
                      (st->marker != KB_MARK_NONE ? PL_LEGEND_SYMBOL : 0);
            if (!opt[nl])
                opt[nl] = PL_LEGEND_NONE;
            text[nl] = s->label;
            tcol[nl] = 1;
            lcol[nl] = col, lsty[nl] = sty, lwid[nl] = w;
            scol[nl] = col, sscale[nl] = 0.8 * KB_PLOT_CHR, snum[nl] = 1;
            sym[nl] = marker_glyph(st->marker);
            nl++;
        }
    }
    if (nl && p->legend >= 0) {
        PLINT pos = PL_POSITION_INSIDE | PL_POSITION_VIEWPORT;
        pos |= (p->legend == 1 || p->legend == 3) ? PL_POSITION_LEFT : PL_POSITION_RIGHT;
        pos |= (p->legend >= 2) ? PL_POSITION_BOTTOM : PL_POSITION_TOP;
        PLFLT lw, lh;
        plcol0(1);
        pllegend(&lw, &lh, PL_LEGEND_BACKGROUND | PL_LEGEND_BOUNDING_BOX, pos, 0.01, 0.01, 0.06, 0, 1, 1, 0, 0, nl,
                 opt, 1.0, KB_PLOT_CHR, 2.0, 0.0, tcol, text, NULL, NULL, NULL, NULL, lcol, lsty, lwid, scol, sscale, snum,
                 sym);
    }
}

int kb_plot_write(kb_plot *pl, const char *path)
{
    /* PLplot exits the process when it cannot open its output; find out first. */
    FILE *fp = fopen(path, "wb");
    if (!fp)
        return kb_error(KB_EIO, "%s: cannot write the figure: %s", path, strerror(errno));
    fclose(fp);

    PLINT strm, old;
    plgstrm(&old);
    plmkstrm(&strm);
    if (strm < 0)
        return kb_error(KB_EIO, "%s: PLplot has no free stream", path);
    plsdev("pngcairo");
    plsfnam(path);
    plspage(0, 0, pl->width, pl->height, 0, 0);
    plscmap0n(16);
    plscol0(0, 255, 255, 255);
    plscol0(1, 0, 0, 0);
    for (int i = 0; i < 8; i++)
        plscol0(PAL_BASE + i, kb_palette[i][0], kb_palette[i][1], kb_palette[i][2]);
    plscol0(15, 225, 225, 225);
    plinit();
    pladv(0);
    double top = 1.0;
    if (pl->title) {
        top = 0.96;
        plvpor(0, 1, top, 1);
        plwind(0, 1, 0, 1);
        plcol0(1);
        plschr(0, KB_PLOT_CHR * 1.1);
        plmtex("t", -1.8, 0.5, 0.5, pl->title);
    }
    plschr(0, KB_PLOT_CHR);
    for (int i = 0; i < pl->rows * pl->cols; i++)
        if (pl->panels[i].nseries || pl->panels[i].title)
            draw_panel(pl, &pl->panels[i], i, top);
    plend1();
    plsstrm(old);

    /* The cairo driver reports write failures only on its stderr; check the result. */
    fp = fopen(path, "rb");
    unsigned char sig[8] = {0};
    size_t got = fp ? fread(sig, 1, sizeof sig, fp) : 0;
    if (fp)
        fclose(fp);
    if (got != 8 || memcmp(sig, "\x89PNG\r\n\x1a\n", 8))
        return kb_error(KB_EIO, "%s: the figure was not written (disk full?)", path);
    return KB_OK;
}
