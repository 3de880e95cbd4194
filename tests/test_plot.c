/* kb_plot: a two-panel figure with markers, a dashed line and legends is written as a
 * PNG of the requested size; bad panels, bad layouts and unwritable paths are refused
 * with a status and a message naming the path. */
#include "kb_error.h"
#include "kb_plot.h"
#include "kb_test.h"

#include <stdint.h>
#include <string.h>

static uint32_t be32(const unsigned char *p)
{
    return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
}

int main(void)
{
    const char *tmp = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
    char path[512];
    double x[50], y[50], z[50];
    for (int i = 0; i < 50; i++)
        x[i] = i, y[i] = sin(i / 8.0), z[i] = i == 20 ? NAN : cos(i / 8.0);

    kb_plot *pl = NULL;
    KB_CHECK(kb_plot_new(0, 2, 640, 480, &pl) == KB_EINVAL, "0 rows refused");
    KB_CHECK(kb_plot_new(1, 2, 640, 480, &pl) == KB_OK && pl, "figure created");
    if (!pl)
        return kb_test_done("test_plot");
    KB_CHECK(kb_plot_panel(pl, 2, "t", "x", "y") == KB_EINVAL, "panel 2 of 2 refused");
    KB_CHECK(kb_plot_title(pl, "test figure") == KB_OK, "title");
    KB_CHECK(kb_plot_panel(pl, 0, "sine", "time [s]", "y [m]") == KB_OK, "panel 0");
    KB_CHECK(kb_plot_series(pl, 0, "sin", 50, x, y,
                            &(kb_plot_style){.color = 1, .marker = KB_MARK_CIRCLE, .mark_every = 5}) == KB_OK,
             "series 1");
    KB_CHECK(kb_plot_series(pl, 0, "cos (one NaN)", 50, x, z,
                            &(kb_plot_style){.color = 2, .line = KB_LINE_DASHED, .marker = KB_MARK_TRIANGLE}) == KB_OK,
             "series 2");
    KB_CHECK(kb_plot_panel(pl, 1, "limits", "x [1]", "y [1]") == KB_OK, "panel 1");
    KB_CHECK(kb_plot_limits(pl, 1, 0, 25, NAN, NAN) == KB_OK, "limits");
    KB_CHECK(kb_plot_series(pl, 1, NULL, 50, x, y, NULL) == KB_OK, "unlabelled series");
    KB_CHECK(kb_plot_legend(pl, 1, 7) == KB_EINVAL, "bad legend position refused");

    snprintf(path, sizeof path, "%s/no/such/dir/f.png", tmp);
    int rc = kb_plot_write(pl, path);
    KB_CHECK(rc == KB_EIO && strstr(kb_strerror(rc), path), "unwritable path: %s", kb_strerror(rc));

    snprintf(path, sizeof path, "%s/fig.png", tmp);
    rc = kb_plot_write(pl, path);
    KB_CHECK(rc == KB_OK, "write: %s", kb_strerror(rc));
    unsigned char hdr[24] = {0};
    FILE *fp = fopen(path, "rb");
    size_t got = fp ? fread(hdr, 1, sizeof hdr, fp) : 0;
    if (fp)
        fclose(fp);
    KB_CHECK(got == 24 && !memcmp(hdr, "\x89PNG\r\n\x1a\n", 8), "PNG signature");
    /* IHDR holds width and height right after the signature and chunk header. */
    KB_CHECK(be32(hdr + 16) == 640 && be32(hdr + 20) == 480, "PNG is %ux%u", be32(hdr + 16), be32(hdr + 20));
    kb_plot_free(pl);
    return kb_test_done("test_plot");
}
