/* kb_profile.c — angle tables and modified displacement profiles; see kb_profile.h. */
#include "kb_profile.h"
#include "kb_error.h"
#include "kb_model.h"
#include "kb_regmap.h"

#include <ctype.h>
#include <errno.h>
#include <gsl/gsl_errno.h>
#include <gsl/gsl_interp.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define DEG (M_PI / 180.0)
#define KB_TABLE_MIN_ROWS 8

/* ---- angle tables ----------------------------------------------------------------- */

void kb_angle_table_free(kb_angle_table *t)
{
    if (!t)
        return;
    free(t->pct);
    free(t->deg);
    free(t->line);
    free(t);
}

static char *trim(char *s)
{
    while (isspace((unsigned char)*s))
        s++;
    char *e = s + strlen(s);
    while (e > s && isspace((unsigned char)e[-1]))
        *--e = '\0';
    return s;
}

/* One numeric cell; 1 when it is a number at all (even NaN), 0 otherwise. */
static int parse_cell(const char *cell, double *v)
{
    char *end;
    if (!*cell)
        return 0;
    errno = 0;
    *v = strtod(cell, &end);
    return end != cell && *end == '\0';
}

static int table_push(kb_angle_table *t, size_t *cap, double pct, double deg, int line)
{
    if (t->n == *cap) {
        size_t c = *cap ? 2 * *cap : 64;
        double *p = realloc(t->pct, c * sizeof *p);
        if (p)
            t->pct = p;
        double *d = realloc(t->deg, c * sizeof *d);
        if (d)
            t->deg = d;
        int *l = realloc(t->line, c * sizeof *l);
        if (l)
            t->line = l;
        if (!p || !d || !l)
            return kb_error(KB_ENOMEM, "%s: out of memory", t->source);
        *cap = c;
    }
    t->pct[t->n] = pct, t->deg[t->n] = deg, t->line[t->n] = line;
    t->n++;
    return KB_OK;
}

static int parse_table(FILE *fp, kb_angle_table *t)
{
    char *buf = NULL;
    size_t bufcap = 0, cap = 0;
    int lineno = 0, seen_content = 0, rc = KB_OK;
    const char *f = t->source;

    while (!rc && getline(&buf, &bufcap, fp) >= 0) {
        lineno++;
        char *s = trim(buf);
        if (!*s || *s == '#')
            continue;
        char *cells[3] = {NULL, NULL, NULL};
        int nc = 0;
        for (char *c = s, *next; c && nc < 3; c = next) {
            next = strchr(c, ',');
            if (next)
                *next++ = '\0';
            cells[nc++] = trim(c);
        }
        double pct, deg;
        int first_numeric = parse_cell(cells[0], &pct);
        if (!seen_content++ && !first_numeric)
            continue; /* header row */
        if (nc < 2) {
            rc = kb_error(KB_EFORMAT, "%s:%d: expected 'percent,knee_angle_deg', found %d cell", f, lineno, nc);
            break;
        }
        if (!first_numeric) {
            rc = kb_error(KB_EFORMAT, "%s:%d: percent '%s' is not a number", f, lineno, cells[0]);
            break;
        }
        if (!parse_cell(cells[1], &deg)) {
            rc = kb_error(KB_EFORMAT, "%s:%d: knee angle '%s' is not a number", f, lineno, cells[1]);
            break;
        }
        if (!isfinite(pct) || !isfinite(deg)) {
            rc = kb_error(KB_EFORMAT, "%s:%d: %s is %s", f, lineno, isfinite(pct) ? "knee angle" : "percent",
                          isnan(isfinite(pct) ? deg : pct) ? "NaN" : "infinite");
            break;
        }
        if (pct < 0 || pct > 100) {
            rc = kb_error(KB_ERANGE, "%s:%d: percent %g is outside 0...100 %%", f, lineno, pct);
            break;
        }
        if (t->n && !(pct > t->pct[t->n - 1])) {
            rc = kb_error(KB_EFORMAT, "%s:%d: percent %g does not increase (line %d has %g)", f, lineno, pct,
                          t->line[t->n - 1], t->pct[t->n - 1]);
            break;
        }
        if (deg < KB_ANGLE_MIN_DEG || deg > KB_ANGLE_MAX_DEG) {
            rc = kb_error(KB_ERANGE, "%s:%d: knee angle %g deg is outside %g...%g deg", f, lineno, deg,
                          KB_ANGLE_MIN_DEG, KB_ANGLE_MAX_DEG);
            break;
        }
        rc = table_push(t, &cap, pct, deg, lineno);
    }
    free(buf);
    if (rc)
        return rc;
    if (ferror(fp))
        return kb_error(KB_EIO, "%s: read error", f);
    if (t->n < KB_TABLE_MIN_ROWS)
        return kb_error(KB_EFORMAT, "%s: %zu data rows; a gait cycle table needs at least %d", f, t->n,
                        KB_TABLE_MIN_ROWS);
    if (t->pct[0] != 0 || t->pct[t->n - 1] != 100)
        return kb_error(KB_ERANGE, "%s: the table covers %g...%g %% (lines %d-%d); it must cover 0...100 %%", f,
                        t->pct[0], t->pct[t->n - 1], t->line[0], t->line[t->n - 1]);
    return KB_OK;
}

int kb_angle_table_read(const char *path, kb_angle_table **out)
{
    *out = NULL;
    kb_angle_table *t = calloc(1, sizeof *t);
    if (!t)
        return kb_error(KB_ENOMEM, "%s: out of memory", path);
    snprintf(t->source, sizeof t->source, "%s", path);
    FILE *fp = fopen(path, "r");
    if (!fp) {
        int e = errno;
        kb_angle_table_free(t);
        return kb_error(e == ENOENT ? KB_ENOENT : KB_EIO, "%s: cannot open: %s", path, strerror(e));
    }
    int rc = parse_table(fp, t);
    fclose(fp);
    if (rc) {
        kb_angle_table_free(t);
        return rc;
    }
    *out = t;
    return KB_OK;
}

/* ---- settings --------------------------------------------------------------------- */

kb_profile_settings kb_profile_default(void)
{
    kb_profile_settings s = {
        .geom = kb_geometry_default(),
        .floor_deg = 0.5,
        .hold_points = 2,
        .stance_from_pct = 20,
        .stance_to_pct = 60,
        .rate_hz = KB_FRAME_RATE_HZ,
        .cycles = 5,
        .hold_s = 0.5,
        .x_hy = kb_switch_default().x_hy,
        .dwell_min_s = 0.1,
    };
    return s;
}

int kb_profile_check(const kb_profile_settings *s)
{
    int rc = kb_geometry_check(&s->geom);
    if (rc)
        return rc;
    if (!isfinite(s->rate_hz) || s->rate_hz <= 0)
        return kb_error(KB_EINVAL, "rate %g Hz: must be positive", s->rate_hz);
    if (s->cycles < 1 || s->cycles > 1000)
        return kb_error(KB_EINVAL, "cycles %d: must be 1...1000", s->cycles);
    if (!isfinite(s->hold_s) || s->hold_s < 0 || s->hold_s > 600)
        return kb_error(KB_EINVAL, "hold %g s: must be 0...600 s", s->hold_s);
    if (!isfinite(s->floor_deg) || s->floor_deg < 0 || s->floor_deg > 30)
        return kb_error(KB_EINVAL, "floor %g deg: must be 0...30 deg", s->floor_deg);
    if (s->hold_points < 0 || s->hold_points > 10)
        return kb_error(KB_EINVAL, "hold points %d: must be 0...10", s->hold_points);
    if (!(s->stance_from_pct >= 0 && s->stance_from_pct < s->stance_to_pct && s->stance_to_pct <= 100))
        return kb_error(KB_EINVAL, "stance window %g...%g %%: must lie in 0...100 %% and not be empty",
                        s->stance_from_pct, s->stance_to_pct);
    if (!isfinite(s->x_hy) || !isfinite(s->dwell_min_s) || s->dwell_min_s < 0)
        return kb_error(KB_EINVAL, "x_hy %g m / dwell %g s: must be finite (dwell not negative)", s->x_hy,
                        s->dwell_min_s);
    return KB_OK;
}

/* ---- profiles --------------------------------------------------------------------- */

typedef struct interp {
    size_t m;
    double *ph, *x;
    gsl_interp *gi;
    gsl_interp_accel *acc;
} interp;

static void interp_free(interp *ip)
{
    if (!ip)
        return;
    if (ip->gi)
        gsl_interp_free(ip->gi);
    if (ip->acc)
        gsl_interp_accel_free(ip->acc);
    free(ip->ph);
    free(ip->x);
    free(ip);
}

void kb_profile_free(kb_profile *p)
{
    if (!p)
        return;
    free(p->pct), free(p->deg_original), free(p->deg_shifted), free(p->deg_modified), free(p->x_gait), free(p->x_knot);
    free(p->time), free(p->x), free(p->phase), free(p->cycle);
    interp_free(p->interp_);
    free(p);
}

static double wrap01(double ph)
{
    ph -= floor(ph);
    return ph >= 1.0 ? 0.0 : ph;
}

double kb_profile_x_at(const kb_profile *p, double phase)
{
    interp *ip = p->interp_;
    return gsl_interp_eval(ip->gi, ip->ph, ip->x, wrap01(phase), ip->acc);
}

double kb_profile_dx_at(const kb_profile *p, double phase)
{
    interp *ip = p->interp_;
    return gsl_interp_eval_deriv(ip->gi, ip->ph, ip->x, wrap01(phase), ip->acc);
}

/* Knots over three cycles: the table's points 0 … n−2 (the 100 % row is the next
 * heel strike) at phases −1 … 2, closed with the 0 % value at phase 2. Steffen's slope
 * at a knot depends only on its two neighbours, so the curve on [0, 1] equals the one
 * a periodic spline would give, with no overshoot (Steffen 1990, monotone). */
static int make_interp(kb_profile *p)
{
    size_t k = p->nknots - 1; /* distinct points per cycle */
    interp *ip = calloc(1, sizeof *ip);
    if (!ip)
        return kb_error(KB_ENOMEM, "profile: out of memory");
    p->interp_ = ip;
    ip->m = 3 * k + 1;
    ip->ph = malloc(ip->m * sizeof *ip->ph);
    ip->x = malloc(ip->m * sizeof *ip->x);
    if (!ip->ph || !ip->x)
        return kb_error(KB_ENOMEM, "profile: out of memory");
    for (int c = 0; c < 3; c++)
        for (size_t j = 0; j < k; j++) {
            ip->ph[c * k + j] = (c - 1) + p->pct[j] / 100.0;
            ip->x[c * k + j] = p->x_knot[j];
        }
    ip->ph[3 * k] = 2.0;
    ip->x[3 * k] = p->x_knot[0];
    ip->gi = gsl_interp_alloc(gsl_interp_steffen, ip->m);
    ip->acc = gsl_interp_accel_alloc();
    if (!ip->gi || !ip->acc)
        return kb_error(KB_ENOMEM, "profile: out of memory for the interpolant");
    gsl_error_handler_t *old = gsl_set_error_handler_off();
    int g = gsl_interp_init(ip->gi, ip->ph, ip->x, ip->m);
    gsl_set_error_handler(old);
    if (g)
        return kb_error(KB_ENUMERIC, "%s: interpolation failed: %s", p->source, gsl_strerror(g));
    return KB_OK;
}

/* Steps 1–5 at the table points. */
static int modify(kb_profile *p, const kb_angle_table *t, const kb_profile_settings *s)
{
    size_t n = t->n, imin = n;
    for (size_t j = 0; j < n; j++)
        if (t->pct[j] >= s->stance_from_pct && t->pct[j] <= s->stance_to_pct && (imin == n || t->deg[j] < t->deg[imin]))
            imin = j;
    if (imin == n)
        return kb_error(KB_EFORMAT, "%s: no table point in the stance window %g...%g %%", t->source,
                        s->stance_from_pct, s->stance_to_pct);
    size_t h = (size_t)s->hold_points;
    if (imin < h || imin + h > n - 2)
        return kb_error(KB_ERANGE,
                        "%s:%d: the stance minimum at %g %% is too close to the table's ends to hold %zu points "
                        "either side",
                        t->source, t->line[imin], t->pct[imin], h);
    p->i_min = imin;
    p->theta_min_deg = t->deg[imin];
    p->hold_from = imin - h;
    p->hold_to = imin + h;
    p->x_floor = kb_geometry_x(&s->geom, s->floor_deg * DEG);
    for (size_t j = 0; j < n; j++) {
        double th = t->deg[j] - p->theta_min_deg;
        if (th < s->floor_deg)
            th = s->floor_deg;
        p->pct[j] = t->pct[j];
        p->deg_original[j] = t->deg[j];
        p->deg_shifted[j] = th;
        p->x_gait[j] = kb_geometry_x(&s->geom, th * DEG);
        if (j >= p->hold_from && j <= p->hold_to)
            th = 0;
        p->deg_modified[j] = th;
        p->x_knot[j] = kb_geometry_x(&s->geom, th * DEG);
    }
    p->periodic_gap_deg = fabs(p->deg_modified[n - 1] - p->deg_modified[0]);
    /* Close the cycle: 100 % is the next cycle's 0 %. */
    p->deg_modified[n - 1] = p->deg_modified[0];
    p->deg_shifted[n - 1] = p->deg_shifted[0];
    p->x_knot[n - 1] = p->x_knot[0];
    p->x_gait[n - 1] = p->x_gait[0];
    return KB_OK;
}

/* Step 7: hold, cycles, hold at t = i / rate. A sample belongs to cycle k when
 * hold + k·T <= t < hold + (k+1)·T; the run ends with the sample at or just before
 * 2·hold + cycles·T. */
static int sample(kb_profile *p, const kb_profile_settings *s)
{
    double T = p->period_s, r = s->rate_hz, t0 = s->hold_s, t1 = s->hold_s + s->cycles * T;
    double tend = t1 + s->hold_s;
    size_t n = (size_t)floor(tend * r + 1e-9) + 1;
    p->time = malloc(n * sizeof *p->time);
    p->x = malloc(n * sizeof *p->x);
    p->phase = malloc(n * sizeof *p->phase);
    p->cycle = malloc(n * sizeof *p->cycle);
    if (!p->time || !p->x || !p->phase || !p->cycle)
        return kb_error(KB_ENOMEM, "profile: out of memory for %zu samples", n);
    p->n = n;
    double x0 = p->x_knot[0];
    for (size_t i = 0; i < n; i++) {
        double t = i / r;
        p->time[i] = t;
        if (t < t0 || t >= t1) {
            p->cycle[i] = -1, p->phase[i] = 0, p->x[i] = x0;
            continue;
        }
        double u = (t - t0) / T;
        long k = (long)floor(u);
        if (k >= s->cycles)
            k = s->cycles - 1;
        double ph = u - k;
        if (ph >= 1.0)
            ph = nextafter(1.0, 0.0);
        p->cycle[i] = (int32_t)k;
        p->phase[i] = ph;
        p->x[i] = kb_profile_x_at(p, ph);
    }
    return KB_OK;
}

/* Step 8. The dwell is measured on the interpolant, not by counting samples: each knot
 * interval is monotone (Steffen), so the zone x < x_hy is one end of the interval and
 * its edge is found by bisection to 1e-12 of a cycle. */
static void summarize(kb_profile *p, const kb_profile_settings *s)
{
    double T = p->period_s;
    interp *ip = p->interp_;
    p->samples_per_cycle = T * s->rate_hz;
    p->samples_min = (size_t)-1, p->samples_max = 0;
    for (int k = 0; k < s->cycles; k++) {
        size_t c = 0;
        for (size_t i = 0; i < p->n; i++)
            c += p->cycle[i] == k;
        p->samples_min = c < p->samples_min ? c : p->samples_min;
        p->samples_max = c > p->samples_max ? c : p->samples_max;
    }
    double lo = INFINITY, hi = -INFINITY;
    for (size_t i = 0; i < p->n; i++) {
        lo = p->x[i] < lo ? p->x[i] : lo;
        hi = p->x[i] > hi ? p->x[i] : hi;
    }
    p->stroke_m = hi - lo;

    /* Peak velocity: dense evaluation of the interpolant's derivative (the peak of a
     * cubic piece lies inside a knot interval, not at a knot). */
    p->peak_v_flex = 0, p->peak_v_ext = 0;
    const int per = 200;
    size_t k = p->nknots - 1;
    for (size_t j = 0; j < k; j++)
        for (int q = 0; q < per; q++) {
            double ph = (p->pct[j] + (p->pct[j + 1] - p->pct[j]) * q / per) / 100.0;
            double v = kb_profile_dx_at(p, ph) / T;
            p->peak_v_flex = v > p->peak_v_flex ? v : p->peak_v_flex;
            p->peak_v_ext = v < p->peak_v_ext ? v : p->peak_v_ext;
        }

    double below = 0;
    for (size_t j = 0; j < k; j++) {
        double a = ip->ph[k + j], b = ip->ph[k + j + 1];
        double xa = ip->x[k + j], xb = ip->x[k + j + 1];
        int ina = xa < s->x_hy, inb = xb < s->x_hy;
        if (ina && inb)
            below += b - a;
        else if (ina != inb) {
            double l = a, r = b;
            while (r - l > 1e-12) {
                double m = 0.5 * (l + r);
                if ((kb_profile_x_at(p, m) < s->x_hy) == ina)
                    l = m;
                else
                    r = m;
            }
            below += ina ? l - a : b - r;
        }
    }
    p->dwell_s = below * T;
    p->dwell_warning = p->dwell_s < s->dwell_min_s;
}

int kb_profile_build(const kb_angle_table *t, const char *cadence, double period_s, const kb_profile_settings *s,
                     kb_profile **out)
{
    *out = NULL;
    int rc = kb_profile_check(s);
    if (rc)
        return rc;
    if (!isfinite(period_s) || period_s <= 0)
        return kb_error(KB_EINVAL, "cadence %s: period %g s must be positive", cadence, period_s);
    if (!t || t->n < KB_TABLE_MIN_ROWS)
        return kb_error(KB_EINVAL, "cadence %s: no usable angle table", cadence);
    kb_profile *p = calloc(1, sizeof *p);
    if (!p)
        return kb_error(KB_ENOMEM, "profile: out of memory");
    snprintf(p->cadence, sizeof p->cadence, "%s", cadence);
    snprintf(p->source, sizeof p->source, "%s", t->source);
    p->period_s = period_s;
    p->nknots = t->n;
    p->pct = malloc(t->n * sizeof *p->pct);
    p->deg_original = malloc(t->n * sizeof *p->deg_original);
    p->deg_modified = malloc(t->n * sizeof *p->deg_modified);
    p->deg_shifted = malloc(t->n * sizeof *p->deg_shifted);
    p->x_gait = malloc(t->n * sizeof *p->x_gait);
    p->x_knot = malloc(t->n * sizeof *p->x_knot);
    if (!p->pct || !p->deg_original || !p->deg_modified || !p->deg_shifted || !p->x_gait || !p->x_knot)
        rc = kb_error(KB_ENOMEM, "profile: out of memory");
    if (!rc)
        rc = modify(p, t, s);
    if (!rc)
        rc = make_interp(p);
    if (!rc)
        rc = sample(p, s);
    if (rc) {
        kb_profile_free(p);
        return rc;
    }
    summarize(p, s);
    *out = p;
    return KB_OK;
}
