/* kb_plot.h — multi-panel line plots to PNG, a thin layer over PLplot (pngcairo).
 *
 * A figure is a grid of panels; each panel has a title, axis labels (put the units in
 * them: "x [mm]"), optional fixed limits, and any number of series (line and/or
 * markers, a legend entry when labelled). Nothing is drawn until kb_plot_write(): the
 * layer keeps copies of the series so that axis ranges can be computed from all of them.
 *
 * Usage:
 *     kb_plot *pl;
 *     kb_plot_new(2, 2, 1400, 1000, &pl);
 *     kb_plot_panel(pl, 0, "Original knee angle", "gait cycle [%]", "knee flexion [deg]");
 *     kb_plot_series(pl, 0, "normal", n, pct, deg, &(kb_plot_style){.color = 1, .marker = KB_MARK_CIRCLE});
 *     rc = kb_plot_write(pl, "fig.png");
 *     kb_plot_free(pl);
 *
 * Returns kb_status codes (kb_error.h) with a detailed message. PLplot itself is not
 * thread-safe: plot from one thread at a time.
 */
#ifndef KB_PLOT_H
#define KB_PLOT_H

#include <stddef.h>

typedef struct kb_plot kb_plot;

typedef enum kb_plot_marker {
    KB_MARK_NONE = 0,
    KB_MARK_CIRCLE,
    KB_MARK_SQUARE,
    KB_MARK_TRIANGLE,
    KB_MARK_DIAMOND,
    KB_MARK_CROSS,
    KB_MARK_PLUS,
    KB_MARK_DOT
} kb_plot_marker;

typedef enum kb_plot_line { KB_LINE_SOLID = 0, KB_LINE_NONE, KB_LINE_DASHED, KB_LINE_DOTTED } kb_plot_line;

typedef struct kb_plot_style {
    int color;             /* palette index 0..7 (0 black, 1 blue, 2 red, 3 green, 4 orange,
                              5 purple, 6 grey, 7 cyan) */
    kb_plot_line line;     /* KB_LINE_SOLID by default (zeroed struct) */
    kb_plot_marker marker; /* KB_MARK_NONE by default */
    int mark_every;        /* a marker on every k-th point (0 or 1: every point) */
    double width;          /* line width, 0: default (1.5) */
} kb_plot_style;

/* A figure of rows x cols panels, width x height pixels. */
int kb_plot_new(int rows, int cols, int width, int height, kb_plot **out);
void kb_plot_free(kb_plot *pl);

/* Title above the whole figure (optional). */
int kb_plot_title(kb_plot *pl, const char *title);

/* Panel `index` (row-major, 0-based): title and axis labels (any may be NULL). */
int kb_plot_panel(kb_plot *pl, int index, const char *title, const char *xlabel, const char *ylabel);

/* Fixed axis limits for a panel; pass NAN for any limit to keep it automatic. */
int kb_plot_limits(kb_plot *pl, int index, double xmin, double xmax, double ymin, double ymax);

/* Add a series (copied) to panel `index`. label NULL: no legend entry. style NULL:
 * solid line, color by series order. Non-finite points are skipped. */
int kb_plot_series(kb_plot *pl, int index, const char *label, size_t n, const double *x, const double *y,
                   const kb_plot_style *style);

/* Legend position for a panel: 0 top right (default), 1 top left, 2 bottom right,
 * 3 bottom left, -1 no legend. */
int kb_plot_legend(kb_plot *pl, int index, int where);

/* Render every panel to a PNG at path. KB_EIO when the file cannot be written. */
int kb_plot_write(kb_plot *pl, const char *path);

#endif
