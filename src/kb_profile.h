/* kb_profile.h — knee-angle tables and the hyperextension-modified piston displacement
 * profiles the load frame plays (thesis §4.2, made exact by SPEC §3).
 *
 * A table gives knee flexion [deg] against % gait cycle, 0…100 inclusive, heel strike
 * at 0 %, one cycle of a periodic gait. kb_profile_build() turns a table and a cycle
 * period into the commanded displacement of one run: a hold at x(0 %), `cycles` gait
 * cycles, and a hold at x(0 %) again, sampled at `rate_hz`, with the cycle index and
 * gait phase of every sample, and the summary the test engineer checks (stroke, peak
 * velocity, time in the hyperextension zone per cycle).
 */
#ifndef KB_PROFILE_H
#define KB_PROFILE_H

#include <stddef.h>
#include <stdint.h>

#include "kb_geometry.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Knee angles accepted in a table [deg]: beyond these it is not a knee flexion curve
 * (or it is in radians, or the sign convention is reversed). */
#define KB_ANGLE_MIN_DEG (-20.0)
#define KB_ANGLE_MAX_DEG 130.0

/* Cycle periods of Winter's cadences as the thesis used them [s] (SPEC §3). */
#define KB_PERIOD_SLOW_S 1.382
#define KB_PERIOD_NORMAL_S 1.1396
#define KB_PERIOD_FAST_S 0.975

typedef struct kb_angle_table {
    size_t n;
    double *pct;       /* % gait cycle, strictly increasing, pct[0] = 0, pct[n-1] = 100 */
    double *deg;       /* knee flexion [deg] */
    int *line;         /* line of each row in the source file (for messages) */
    char source[256];  /* file it was read from */
} kb_angle_table;

/* Read a CSV table: lines starting with '#' and blank lines are comments; the first
 * other line may be a header (its first cell not a number); then rows whose first two
 * cells are percent and knee flexion in degrees (further cells are ignored). Errors
 * (KB_EFORMAT / KB_ERANGE / KB_ENOENT) name the file, the line and the problem: too few
 * cells, a cell that is not a number, NaN or infinite, percent outside 0…100 or not
 * increasing, an angle outside KB_ANGLE_MIN_DEG…KB_ANGLE_MAX_DEG, a table that does not
 * start at 0 % and end at 100 %, fewer than 8 rows. */
int kb_angle_table_read(const char *path, kb_angle_table **out);
void kb_angle_table_free(kb_angle_table *t);

typedef struct kb_profile_settings {
    kb_geometry geom;
    double floor_deg;        /* floor of the shifted curve (extension stop), default 0.5 */
    int hold_points;         /* stance hold over table points i-h … i+h, default 2 */
    double stance_from_pct;  /* window searched for the stance minimum, default 20 … */
    double stance_to_pct;    /* … 60 */
    double rate_hz;          /* sample rate, default KB_FRAME_RATE_HZ */
    int cycles;              /* gait cycles per run, default 5 */
    double hold_s;           /* hold at x(0 %) before and after the cycles, default 0.5 */
    double x_hy;             /* hyperextension position [m] (kb_switch_default().x_hy) */
    double dwell_min_s;      /* balance-wheel time: warn when the dwell is shorter (0.1) */
} kb_profile_settings;

kb_profile_settings kb_profile_default(void);
/* KB_OK when every setting is usable; KB_EINVAL / KB_ERANGE naming the setting. */
int kb_profile_check(const kb_profile_settings *s);

typedef struct kb_profile {
    char cadence[16];
    double period_s;
    char source[256];        /* angle table it came from */

    /* The cycle at the table points (n knots, pct 0 … 100). */
    size_t nknots;
    double *pct;
    double *deg_original;    /* the table */
    double *deg_shifted;     /* shifted and floored (thesis "modified knee angle") */
    double *deg_modified;    /* shifted, floored, stance hold set to 0 */
    double *x_gait;          /* x of the shifted, floored curve (before the hold) [m] */
    double *x_knot;          /* x of deg_modified: the interpolated knots [m] */
    size_t i_min;            /* stance minimum: table point i */
    double theta_min_deg;    /* the table's stance minimum (the shift) */
    size_t hold_from, hold_to; /* table points held at 0 (inclusive) */
    double x_floor;          /* x at the floor angle [m] */
    double periodic_gap_deg; /* |modified(100 %) - modified(0 %)| before closing the cycle */

    /* The run: n samples at t = i / rate_hz. */
    size_t n;
    double *time;            /* s */
    double *x;               /* commanded displacement [m] */
    double *phase;           /* 0…1 in the cycles, 0 in the holds */
    int32_t *cycle;          /* 0…cycles-1, -1 in the holds */

    /* Summary. */
    double samples_per_cycle;  /* T · rate (not an integer) */
    size_t samples_min, samples_max; /* actual samples per cycle over the cycles */
    double stroke_m;           /* max x - min x */
    double peak_v_flex, peak_v_ext; /* largest dx/dt > 0 and most negative dx/dt [m/s] */
    double dwell_s;            /* time per cycle with x < x_hy */
    int dwell_warning;         /* dwell_s < dwell_min_s: the balance wheel may not release */

    void *interp_;             /* private: the interpolant */
} kb_profile;

/* Build one run's profile from a table (SPEC §3 steps 1–8):
 *  1. stance minimum: the smallest angle among table points in the stance window, at i;
 *  2. shift: θ' = θ − θmin;  3. floor: θ' = max(θ', floor_deg);
 *  4. hold: points i−h … i+h set to 0;  5. x = kb_geometry_x(θ');
 *  6. periodic monotone interpolation of x over the phase: GSL Steffen on the knots
 *     wrapped one cycle each side (Steffen's slopes are local, so three copies make the
 *     curve on [0, 1] exactly periodic); it never overshoots the knots. The 100 % row
 *     is the next heel strike: the cycle is closed with the 0 % value there
 *     (periodic_gap_deg says by how much the table disagreed);
 *  7. sampling: hold, cycles, hold;  8. the summary.
 * Errors: no table point in the stance window, hold points outside the table, bad
 * settings, a period that is not positive. */
int kb_profile_build(const kb_angle_table *t, const char *cadence, double period_s,
                     const kb_profile_settings *s, kb_profile **out);

/* The interpolant: x at a gait phase (wrapped into [0, 1)) and dx/dphase [m]. */
double kb_profile_x_at(const kb_profile *p, double phase);
double kb_profile_dx_at(const kb_profile *p, double phase);

void kb_profile_free(kb_profile *p);

#ifdef __cplusplus
}
#endif
#endif
