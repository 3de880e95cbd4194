/* Profiles (SPEC §3) on the project's Winter natural-cadence table: the modification
 * rule (stance minimum at 40 %, the five hold points exactly 0, nothing below the floor
 * outside the hold, no overshoot), the sampling (cycle index and phase per sample,
 * samples per cycle within one of T·rate), the dwell summary (warning at fast, not at
 * slow; checked against an independent dense measurement), and every bad-table case
 * with the file, line and problem in the message. */
#include "kb_error.h"
#include "kb_geometry.h"
#include "kb_profile.h"
#include "kb_test.h"

#include <string.h>

static char winter[1024];
static const char *tmpdir;

/* Write a table file: the Winter rows with row `bad_row` (0-based data row, -1: none)
 * replaced by `bad` (NULL: dropped), and `extra` appended. Returns the path. */
static const char *write_table(const char *name, int bad_row, const char *bad, const char *extra)
{
    static char path[1024];
    char line[256];
    snprintf(path, sizeof path, "%s/%s", tmpdir, name);
    FILE *in = fopen(winter, "r"), *out = fopen(path, "w");
    if (!in || !out) {
        if (in)
            fclose(in);
        if (out)
            fclose(out);
        return path;
    }
    int row = -2; /* header is row -1 */
    while (fgets(line, sizeof line, in)) {
        if (line[0] == '#') {
            fputs(line, out);
            continue;
        }
        row++;
        if (row == bad_row) {
            if (bad)
                fprintf(out, "%s\n", bad);
            continue;
        }
        fputs(line, out);
    }
    if (extra)
        fputs(extra, out);
    fclose(in);
    fclose(out);
    return path;
}

/* Line number (1-based) in the Winter file of data row r (comments and header counted). */
static int winter_line_of_row(int r)
{
    FILE *in = fopen(winter, "r");
    char line[256];
    int ln = 0, row = -2;
    while (in && fgets(line, sizeof line, in)) {
        ln++;
        if (line[0] == '#')
            continue;
        if (++row == r)
            break;
    }
    if (in)
        fclose(in);
    return ln;
}

static void expect_bad(const char *what, const char *path, int want_status, const char *want1, const char *want2)
{
    kb_angle_table *t = NULL;
    int rc = kb_angle_table_read(path, &t);
    const char *msg = kb_strerror(rc);
    KB_CHECK(rc == want_status, "%s: status %d, want %d (%s)", what, rc, want_status, msg);
    KB_CHECK(t == NULL, "%s: no table returned", what);
    KB_CHECK(strstr(msg, path) != NULL, "%s: message names the file: %s", what, msg);
    KB_CHECK(strstr(msg, want1) != NULL, "%s: message has '%s': %s", what, want1, msg);
    if (want2)
        KB_CHECK(strstr(msg, want2) != NULL, "%s: message has '%s': %s", what, want2, msg);
    kb_angle_table_free(t);
}

static void check_profile(const kb_profile *p, const kb_profile_settings *s)
{
    const char *c = p->cadence;
    double T = p->period_s, r = s->rate_hz;

    /* Step 1: stance minimum in 20…60 % of Winter's curve is the 40 % point (7.72°). */
    KB_CHECK(p->pct[p->i_min] == 40.0, "%s: stance minimum at %g %%", c, p->pct[p->i_min]);
    KB_CHECK(p->deg_original[p->i_min] == 7.72, "%s: stance minimum %g deg", c, p->deg_original[p->i_min]);
    /* Step 4: the five points i-2 … i+2 (36…44 %) are exactly 0, in angle and in x. */
    KB_CHECK(p->hold_to - p->hold_from == 4 && p->pct[p->hold_from] == 36 && p->pct[p->hold_to] == 44,
             "%s: hold %g…%g %%", c, p->pct[p->hold_from], p->pct[p->hold_to]);
    for (size_t j = p->hold_from; j <= p->hold_to; j++)
        KB_CHECK(p->deg_modified[j] == 0.0 && p->x_knot[j] == 0.0, "%s: hold point %g %% is %g deg, %g m", c,
                 p->pct[j], p->deg_modified[j], p->x_knot[j]);
    /* Steps 2–3: every other point is the shifted angle or the floor, whichever is larger. */
    for (size_t j = 0; j + 1 < p->nknots; j++) {
        if (j >= p->hold_from && j <= p->hold_to)
            continue;
        double want = fmax(p->deg_original[j] - 7.72, s->floor_deg);
        KB_CHECK_CLOSE(p->deg_modified[j], want, 1e-12, "shifted/floored knot");
    }

    double x_floor = kb_geometry_x(&s->geom, s->floor_deg * M_PI / 180);
    double ph_lo = p->pct[p->hold_from - 1] / 100, ph_hi = p->pct[p->hold_to + 1] / 100;
    double step = 1.0 / (T * r);
    int below = 0, overshoot = 0, hold_nonzero = 0, phase_bad = 0, x_bad = 0;
    long count[16] = {0};
    int32_t last_cycle = -1;
    int seen_cycles = 0, order_bad = 0;
    for (size_t i = 0; i < p->n; i++) {
        double t = p->time[i], ph = p->phase[i], x = p->x[i];
        int32_t k = p->cycle[i];
        KB_CHECK(fabs(t - i / r) <= 1e-12, "%s: time[%zu] = %g", c, i, t);
        /* Cycle index from the time alone: −1 in the holds, k in [hold + kT, hold + (k+1)T). */
        double u = (t - s->hold_s) / T;
        int32_t want_k = (u < 0 || u >= s->cycles) ? -1 : (int32_t)floor(u);
        if (k != want_k && fabs(u - round(u)) > 1e-9)
            order_bad++;
        if (k >= 0) {
            count[k]++;
            if (fabs(ph - (u - k)) > 1e-9 || ph < 0 || ph >= 1)
                phase_bad++;
            if (k != last_cycle)
                seen_cycles++;
            /* Interpolant value within its knot interval's range (monotone, no overshoot). */
            size_t j = 0;
            while (j + 2 < p->nknots && p->pct[j + 1] / 100 <= ph)
                j++;
            double a = fmin(p->x_knot[j], p->x_knot[j + 1]), b = fmax(p->x_knot[j], p->x_knot[j + 1]);
            if (x < a - 1e-15 || x > b + 1e-15)
                overshoot++;
            if (fabs(x - kb_profile_x_at(p, ph)) > 1e-15)
                x_bad++;
            if ((ph < ph_lo || ph > ph_hi) && x < x_floor - 1e-15)
                below++;
            if (ph >= p->pct[p->hold_from] / 100 && ph <= p->pct[p->hold_to] / 100 && fabs(x) > 1e-15)
                hold_nonzero++;
        } else {
            if (ph != 0 || x != p->x_knot[0])
                phase_bad++;
        }
        last_cycle = k;
    }
    KB_CHECK(order_bad == 0, "%s: %d samples with the wrong cycle index", c, order_bad);
    KB_CHECK(phase_bad == 0, "%s: %d samples with the wrong phase/hold value", c, phase_bad);
    KB_CHECK(seen_cycles == s->cycles, "%s: %d cycles seen", c, seen_cycles);
    KB_CHECK(p->cycle[0] == -1 && p->cycle[p->n - 1] == -1, "%s: run starts and ends in a hold", c);
    KB_CHECK(overshoot == 0, "%s: %d samples overshoot their knots", c, overshoot);
    KB_CHECK(x_bad == 0, "%s: %d samples differ from the interpolant", c, x_bad);
    KB_CHECK(below == 0, "%s: %d samples below the floor (%g m) outside the hold", c, below, x_floor);
    KB_CHECK(hold_nonzero == 0, "%s: %d samples in the 36-44 %% hold not at 0", c, hold_nonzero);
    for (int k = 0; k < s->cycles; k++)
        KB_CHECK(fabs(count[k] - T * r) < 1.0, "%s: cycle %d has %ld samples, T*rate = %g", c, k, count[k], T * r);
    KB_CHECK(fabs((double)p->samples_min - T * r) < 1 && fabs((double)p->samples_max - T * r) < 1,
             "%s: summary samples %zu..%zu", c, p->samples_min, p->samples_max);
    KB_CHECK_CLOSE(p->samples_per_cycle, T * r, 1e-9, "samples per cycle");
    /* Consecutive samples within a cycle advance the phase by 1/(T·rate). */
    for (size_t i = 1; i < p->n; i++)
        if (p->cycle[i] >= 0 && p->cycle[i] == p->cycle[i - 1] &&
            fabs(p->phase[i] - p->phase[i - 1] - step) > 1e-9) {
            KB_CHECK(0, "%s: phase step at %zu is %g, want %g", c, i, p->phase[i] - p->phase[i - 1], step);
            break;
        }

    /* Dense check of no overshoot and periodicity of the interpolant itself. */
    int dense_over = 0;
    for (int q = 0; q < 100000; q++) {
        double ph = q / 100000.0, x = kb_profile_x_at(p, ph);
        size_t j = 0;
        while (j + 2 < p->nknots && p->pct[j + 1] / 100 <= ph)
            j++;
        if (x < fmin(p->x_knot[j], p->x_knot[j + 1]) - 1e-15 || x > fmax(p->x_knot[j], p->x_knot[j + 1]) + 1e-15)
            dense_over++;
    }
    KB_CHECK(dense_over == 0, "%s: interpolant overshoots at %d of 1e5 phases", c, dense_over);
    KB_CHECK_CLOSE(kb_profile_x_at(p, 1 - 1e-12), kb_profile_x_at(p, 0), 1e-12, "periodic: x(1-) = x(0)");
    KB_CHECK_CLOSE(kb_profile_dx_at(p, 1 - 1e-9), kb_profile_dx_at(p, 1e-9), 1e-6, "periodic: slope continuous");

    /* Stroke: the largest knot (no overshoot, hold at 0). Peak velocity vs samples. */
    double xmax = 0, vmax = 0, vmin = 0;
    for (size_t j = 0; j < p->nknots; j++)
        xmax = fmax(xmax, p->x_knot[j]);
    KB_CHECK(p->stroke_m <= xmax + 1e-15 && p->stroke_m >= xmax - 2e-4, "%s: stroke %g m, max knot %g m", c,
             p->stroke_m, xmax);
    for (size_t i = 1; i < p->n; i++) {
        double v = (p->x[i] - p->x[i - 1]) * r;
        vmax = fmax(vmax, v), vmin = fmin(vmin, v);
    }
    /* One sample interval is under 1 % of a cycle: sampled peaks within 3 % of the true ones. */
    KB_CHECK_REL(vmax, p->peak_v_flex, 0.03, "peak flexion velocity vs sampled");
    KB_CHECK_REL(vmin, p->peak_v_ext, 0.03, "peak extension velocity vs sampled");

    /* Dwell below x_hy, measured independently on a 1e6-point grid (resolution 1e-6 of a
     * cycle, so within 2e-6 * T of the bisected value). */
    long in = 0;
    for (long q = 0; q < 1000000; q++)
        in += kb_profile_x_at(p, (q + 0.5) / 1e6) < s->x_hy;
    KB_CHECK_CLOSE(p->dwell_s, in / 1e6 * T, 2e-6 * T + 1e-9, "dwell below x_hy [s]");
    KB_CHECK(p->dwell_warning == (p->dwell_s < s->dwell_min_s), "%s: warning flag consistent", c);
}

int main(void)
{
    const char *src = getenv("KB_SRCDIR") ? getenv("KB_SRCDIR") : KB_SRCDIR;
    tmpdir = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
    snprintf(winter, sizeof winter, "%s/profiles/data/winter-natural-knee.csv", src);

    kb_angle_table *t = NULL;
    int rc = kb_angle_table_read(winter, &t);
    KB_CHECK(rc == KB_OK, "read Winter table: %s", kb_strerror(rc));
    if (rc)
        return kb_test_done("test_profile");
    KB_CHECK(t->n == 51 && t->pct[0] == 0 && t->pct[50] == 100, "Winter table: %zu rows", t->n);
    KB_CHECK(t->line[0] == winter_line_of_row(0), "line numbers kept (%d)", t->line[0]);

    kb_profile_settings s = kb_profile_default();
    KB_CHECK(s.x_hy == 5e-5 && s.rate_hz == 361.4 && s.floor_deg == 0.5 && s.cycles == 5, "SPEC defaults");
    const char *cad[3] = {"slow", "normal", "fast"};
    double per[3] = {KB_PERIOD_SLOW_S, KB_PERIOD_NORMAL_S, KB_PERIOD_FAST_S};
    kb_profile *p[3] = {NULL, NULL, NULL};
    for (int k = 0; k < 3; k++) {
        rc = kb_profile_build(t, cad[k], per[k], &s, &p[k]);
        KB_CHECK(rc == KB_OK, "build %s: %s", cad[k], kb_strerror(rc));
        if (p[k])
            check_profile(p[k], &s);
    }
    if (p[0] && p[2]) {
        /* The hold is 8 % of a cycle plus the approach: ~0.12 s at slow, ~0.08 s at fast,
         * against the balance wheel's 0.1 s (SPEC §3: the warning is raised at fast). */
        KB_CHECK(!p[0]->dwell_warning, "no dwell warning at slow (%g s)", p[0]->dwell_s);
        KB_CHECK(p[2]->dwell_warning, "dwell warning at fast (%g s)", p[2]->dwell_s);
        /* Same shape: the stroke differs only by where the samples fall near the flat
         * peak (a sample interval of 0.5 % of a cycle there moves x by < 1 um). */
        KB_CHECK_CLOSE(p[0]->stroke_m, p[2]->stroke_m, 1e-6, "time scaling keeps the stroke");
        printf("dwell slow %.4f s, normal %.4f s, fast %.4f s\n", p[0]->dwell_s, p[1]->dwell_s, p[2]->dwell_s);
        KB_CHECK_REL(p[2]->peak_v_flex, p[0]->peak_v_flex * per[0] / per[2], 1e-9, "velocity scales with 1/T");
    }
    for (int k = 0; k < 3; k++)
        kb_profile_free(p[k]);

    /* Settings errors. */
    kb_profile *q = NULL;
    kb_profile_settings b = s;
    b.rate_hz = 0;
    KB_CHECK(kb_profile_build(t, "normal", 1.1, &b, &q) == KB_EINVAL && !q, "rate 0 refused");
    b = s, b.geom.ac = b.geom.ab;
    KB_CHECK(kb_profile_build(t, "normal", 1.1, &b, &q) == KB_ERANGE && !q, "ac >= ab refused");
    b = s, b.geom.ab = -1;
    KB_CHECK(kb_profile_build(t, "normal", 1.1, &b, &q) == KB_ERANGE && !q, "negative length refused");
    KB_CHECK(kb_profile_build(t, "normal", 0, &s, &q) == KB_EINVAL && !q, "period 0 refused");
    kb_angle_table_free(t);

    /* Bad tables: each names file, line and problem. Data row 10 is 20 %. */
    char want[64];
    int ln = winter_line_of_row(10);
    snprintf(want, sizeof want, ":%d:", ln);
    expect_bad("percent repeated", write_table("rep.csv", 10, "16,20.0", NULL), KB_EFORMAT, want,
               "does not increase");
    expect_bad("NaN angle", write_table("nan.csv", 10, "20,nan", NULL), KB_EFORMAT, want, "NaN");
    expect_bad("NaN percent", write_table("nanp.csv", 10, "NaN,18.86", NULL), KB_EFORMAT, want, "NaN");
    expect_bad("infinite angle", write_table("inf.csv", 10, "20,inf", NULL), KB_EFORMAT, want, "infinite");
    expect_bad("non-numeric angle", write_table("abc.csv", 10, "20,abc", NULL), KB_EFORMAT, want, "not a number");
    expect_bad("empty angle", write_table("empty.csv", 10, "20,", NULL), KB_EFORMAT, want, "not a number");
    expect_bad("non-numeric percent", write_table("pabc.csv", 10, "2O,18.86", NULL), KB_EFORMAT, want,
               "not a number");
    expect_bad("one cell", write_table("one.csv", 10, "20", NULL), KB_EFORMAT, want, "found 1 cell");
    expect_bad("angle too large", write_table("big.csv", 10, "20,150", NULL), KB_ERANGE, want, "outside -20...130");
    expect_bad("angle too small", write_table("small.csv", 10, "20,-25", NULL), KB_ERANGE, want,
               "outside -20...130");
    expect_bad("percent over 100", write_table("over.csv", -1, NULL, "102,3.0\n"), KB_ERANGE, ":", "outside 0...100");
    expect_bad("no 0 % row", write_table("no0.csv", 0, NULL, NULL), KB_ERANGE, "must cover 0...100", "2...100");
    expect_bad("no 100 % row", write_table("no100.csv", 50, NULL, NULL), KB_ERANGE, "must cover 0...100", "0...98");
    expect_bad("missing file", "/nonexistent/table.csv", KB_ENOENT, "cannot open", NULL);
    {
        char path[1024];
        snprintf(path, sizeof path, "%s/short.csv", tmpdir);
        FILE *fp = fopen(path, "w");
        if (fp) {
            fputs("percent,deg\n0,1\n50,2\n100,1\n", fp);
            fclose(fp);
        }
        expect_bad("too few rows", path, KB_EFORMAT, "3 data rows", NULL);
        /* No point in the 20-60 % stance window: refused when building. */
        snprintf(path, sizeof path, "%s/nostance.csv", tmpdir);
        fp = fopen(path, "w");
        if (fp) {
            fputs("0,5\n5,10\n10,15\n15,20\n65,50\n70,60\n80,40\n90,10\n100,5\n", fp);
            fclose(fp);
        }
        rc = kb_angle_table_read(path, &t);
        KB_CHECK(rc == KB_OK, "no-stance table parses: %s", kb_strerror(rc));
        if (!rc) {
            rc = kb_profile_build(t, "normal", 1.1, &s, &q);
            KB_CHECK(rc == KB_EFORMAT && !q && strstr(kb_strerror(rc), "stance window") &&
                         strstr(kb_strerror(rc), path),
                     "no stance point refused: %s", kb_strerror(rc));
            kb_angle_table_free(t);
        }
    }
    return kb_test_done("test_profile");
}
