/* test_interlock — interlock_check() (acquisition/daemon/interlock.h), gpsd style: one
 * row per case, one loop. Every check has a row just inside its limit (IL_OK) and one
 * just beyond (the verdict and a word the message must hold). The limits are those of
 * the default config on the emulator's stroke, lockstep.
 *
 * Legend (columns of a row):
 *   case        what the row tries
 *   pos, force  the measurement, m and N
 *   time        frame time of the sample, s
 *   prev_pos, prev_time  the previous sample (IL_HISTORY rows); the frame time step
 *               must lie in [P/2, 3P/2], P one period (a lockstep frame's window)
 *   terr        tracking error against the commands sent, m
 *   status      the frame's status word (KB_ST_INTERLOCK: latched by the frame)
 *   checks      IL_* besides plausibility and the latch
 *   want        IL_OK, IL_TRIP or IL_IMPLAUSIBLE
 *   says        a word the message must hold ("" for IL_OK)
 */
#include "interlock.h"
#include "kb_test.h"

#include <math.h>
#include <string.h>

#define P (1.0 / KB_FRAME_RATE_HZ)
#define E 1e-9 /* "just": well below any limit's scale, well above rounding */

static const struct interlock_limits L = {
    .force_max_n = 5000.0,
    .position_min_m = -0.002,
    .position_max_m = 0.030,
    .tracking_error_max_m = 0.005,
    .plausible_min_m = -0.004,
    .plausible_max_m = 0.032,
    .load_cell_range_n = 10000.0,
    .rate_max_m_s = 1.0,
    .stuck_samples = 181,
};

struct row {
    const char *name;
    double pos, force, time, prev_pos, prev_time, terr;
    unsigned status, checks;
    int want;
    const char *says;
};

#define ALL IL_RUN
#define T1 (100 * P) /* a sample's time; the previous one is T1 - P */
static const struct row rows[] = {
    /* case                          pos          force          time        prev_pos prev_time terr  status checks want says */
    {"nominal",                      0.010,       100.0,         T1,         0.010,  T1 - P,  0.0,  0, ALL, IL_OK, ""},
    {"force just inside",            0.010,       5000.0 - E,    T1,         0.010,  T1 - P,  0.0,  0, ALL, IL_OK, ""},
    {"force just beyond",            0.010,       5000.0 + 1e-6, T1,         0.010,  T1 - P,  0.0,  0, ALL, IL_TRIP, "force"},
    {"force negative beyond",        0.010,       -5000.0 - 1e-6, T1,        0.010,  T1 - P,  0.0,  0, ALL, IL_TRIP, "force"},
    {"force beyond, not checked",    0.010,       6000.0,        T1,         0.010,  T1 - P,  0.0,  0, 0,   IL_OK, ""},
    {"position max just inside",     0.030 - E,   0.0,           T1,         0.030,  T1 - P,  0.0,  0, ALL, IL_OK, ""},
    {"position max just beyond",     0.030 + 1e-7, 0.0,          T1,         0.030,  T1 - P,  0.0,  0, ALL, IL_TRIP, "position"},
    {"position min just inside",     -0.002 + E,  0.0,           T1,         -0.002, T1 - P,  0.0,  0, ALL, IL_OK, ""},
    {"position min just beyond",     -0.002 - 1e-7, 0.0,         T1,         -0.002, T1 - P,  0.0,  0, ALL, IL_TRIP, "position"},
    {"tracking just inside",         0.010,       0.0,           T1,         0.010,  T1 - P,  0.005 - E, 0, ALL, IL_OK, ""},
    {"tracking just beyond",         0.010,       0.0,           T1,         0.010,  T1 - P,  0.005 + 1e-7, 0, ALL, IL_TRIP, "tracking error"},
    {"tracking beyond, not checked", 0.010,       0.0,           T1,         0.010,  T1 - P,  0.01, 0, IL_FORCE, IL_OK, ""},
    {"latched by the frame",         0.010,       0.0,           T1,         0.010,  T1 - P,  0.0,  KB_ST_INTERLOCK, 0, IL_TRIP, "latched"},
    {"force NaN",                    0.010,       NAN,           T1,         0.010,  T1 - P,  0.0,  0, 0,   IL_IMPLAUSIBLE, "force nan N"},
    {"force infinite",               0.010,       INFINITY,      T1,         0.010,  T1 - P,  0.0,  0, 0,   IL_IMPLAUSIBLE, "force inf"},
    {"load cell just inside",        0.010,       10000.0 - E,   T1,         0.010,  T1 - P,  0.0,  0, 0,   IL_OK, ""},
    {"load cell just beyond",        0.010,       -10000.0 - 1e-6, T1,       0.010,  T1 - P,  0.0,  0, 0,   IL_IMPLAUSIBLE, "load-cell range"},
    {"position NaN",                 NAN,         0.0,           T1,         0.010,  T1 - P,  0.0,  0, 0,   IL_IMPLAUSIBLE, "position nan m"},
    {"position NaN, in a run",       NAN,         0.0,           T1,         0.010,  T1 - P,  NAN,  0, ALL, IL_IMPLAUSIBLE, "position nan m"},
    {"stroke max just inside",       0.032 - E,   0.0,           T1,         0.032,  T1 - P,  0.0,  0, 0,   IL_OK, ""},
    {"stroke max just beyond",       0.032 + 1e-7, 0.0,          T1,         0.032,  T1 - P,  0.0,  0, 0,   IL_IMPLAUSIBLE, "outside the stroke"},
    {"stroke min just beyond",       -0.004 - 1e-7, 0.0,         T1,         -0.004, T1 - P,  0.0,  0, 0,   IL_IMPLAUSIBLE, "outside the stroke"},
    {"position 1e30",                1e30,        0.0,           T1,         0.010,  T1 - P,  0.0,  0, ALL, IL_IMPLAUSIBLE, "1e+30 m outside the stroke"},
    {"rate just inside",             0.010 + P - 1e-9, 0.0,      T1,         0.010,  T1 - P,  0.0,  0, IL_HISTORY, IL_OK, ""},
    {"rate just beyond",             0.010 + P + 1e-9, 0.0,      T1,         0.010,  T1 - P,  0.0,  0, IL_HISTORY, IL_IMPLAUSIBLE, "position rate"},
    {"rate beyond, no history",      0.020,       0.0,           T1,         0.010,  T1 - P,  0.0,  0, 0,   IL_OK, ""},
    {"time NaN",                     0.010,       0.0,           NAN,        0.010,  T1 - P,  0.0,  0, ALL, IL_IMPLAUSIBLE, "frame time nan s"},
    {"time NaN, first sample",       0.010,       0.0,           NAN,        0.010,  T1 - P,  0.0,  0, IL_FORCE, IL_IMPLAUSIBLE, "frame time nan s"},
    {"time stuck",                   0.010,       0.0,           T1 - P,     0.010,  T1 - P,  0.0,  0, ALL, IL_IMPLAUSIBLE, "not after"},
    {"time backwards",               0.010,       0.0,           T1 - 2 * P, 0.010,  T1 - P,  0.0,  0, ALL, IL_IMPLAUSIBLE, "not after"},
    {"time step just inside (short)", 0.010,      0.0,           T1 - 0.5 * P + 1e-9, 0.010, T1 - P, 0.0, 0, ALL, IL_OK, ""},
    {"time step just beyond (short)", 0.010,      0.0,           T1 - 0.5 * P - 1e-9, 0.010, T1 - P, 0.0, 0, ALL, IL_IMPLAUSIBLE, "time step"},
    {"time step just inside (long)", 0.010,       0.0,           T1 + 0.5 * P - 1e-9, 0.010, T1 - P, 0.0, 0, ALL, IL_OK, ""},
    {"time step just beyond (long)", 0.010,       0.0,           T1 + 0.5 * P + 1e-9, 0.010, T1 - P, 0.0, 0, ALL, IL_IMPLAUSIBLE, "time step"},
    {"time jump 1e6 s",              0.010,       0.0,           1e6,        0.010,  T1 - P,  0.0,  0, ALL, IL_IMPLAUSIBLE, "time step"},
    {"all named together",           NAN,         NAN,           NAN,        0.010,  T1 - P,  0.0,  0, ALL, IL_IMPLAUSIBLE, "position nan m, force nan N, frame time nan s"},
    {"trips named together",         0.031,       5001.0,        T1,         0.031,  T1 - P,  0.006, KB_ST_INTERLOCK, ALL, IL_TRIP,
     "latched (cause bits 0x0000); force 5001.0 N beyond the limit 5000.0 N; position 0.031000 m outside"},
};

/* Issue 20's checks on a sample that is otherwise nominal: the echo of the command in
 * effect against the command sent (IL_TRACKING), and channels repeating one reading while
 * the command moves (IL_STUCK: the count includes this reading; 181 trips).
 *   case, echo error [m], identical force readings, identical positions, checks, want, says */
static const struct {
    const char *name;
    double echo_error;
    unsigned long stuck_f, stuck_x;
    unsigned checks;
    int want;
    const char *says;
} extra_rows[] = {
    {"echo just inside", 0.005 - E, 1, 1, ALL, IL_OK, ""},
    {"echo just beyond", 0.005 + 1e-7, 1, 1, ALL, IL_TRIP, "frame echo of the command"},
    {"echo NaN", NAN, 1, 1, ALL, IL_TRIP, "frame echo of the command"},
    {"echo beyond, not checked", 0.02, 1, 1, IL_FORCE, IL_OK, ""},
    {"force stuck just inside", 0.0, 180, 1, ALL, IL_OK, ""},
    {"force stuck just beyond", 0.0, 181, 1, ALL, IL_TRIP, "force stuck at 100 N for 181 readings"},
    {"position stuck just beyond", 0.0, 1, 181, ALL, IL_TRIP, "position stuck at 0.01 m"},
    {"stuck, not checked", 0.0, 5000, 5000, IL_RUN & ~IL_STUCK, IL_OK, ""},
};

static void extra_part(void)
{
    for (size_t i = 0; i < sizeof extra_rows / sizeof extra_rows[0]; i++) {
        kb_frame_meas m = {.position = 0.010, .force = 100.0, .run_time = T1};
        struct interlock_in in = {.m = &m, .time = T1, .checks = extra_rows[i].checks,
                                  .echo_error = extra_rows[i].echo_error,
                                  .stuck_force = extra_rows[i].stuck_f,
                                  .stuck_position = extra_rows[i].stuck_x, .prev_time = T1 - P,
                                  .prev_position = 0.010, .dt_lo = 0.5 * P, .dt_hi = 1.5 * P};
        char why[512];
        int got = interlock_check(&L, &in, why, sizeof why);
        KB_CHECK(got == extra_rows[i].want, "%s: verdict %d, want %d (%s)", extra_rows[i].name,
                 got, extra_rows[i].want, why);
        KB_CHECK(got == IL_OK ? why[0] == 0 : strstr(why, extra_rows[i].says) != NULL,
                 "%s: '%s' lacks '%s'", extra_rows[i].name, why, extra_rows[i].says);
        printf("%-32s %d %s\n", extra_rows[i].name, got, why);
    }
}

int main(void)
{
    extra_part();
    static const char *verdict[] = {"IL_OK", "IL_TRIP", "IL_IMPLAUSIBLE"};
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        const struct row *r = &rows[i];
        kb_frame_meas m = {.status = (uint16_t)r->status, .position = r->pos, .force = r->force,
                           .run_time = r->time};
        struct interlock_in in = {.m = &m, .time = r->time, .checks = r->checks,
                                  .tracking_error = r->terr, .prev_time = r->prev_time,
                                  .prev_position = r->prev_pos, .dt_lo = 0.5 * P,
                                  .dt_hi = 1.5 * P};
        char why[512];
        int got = interlock_check(&L, &in, why, sizeof why);
        KB_CHECK(got == r->want, "%s: verdict %s, want %s (%s)", r->name, verdict[got],
                 verdict[r->want], why);
        KB_CHECK(r->want == IL_OK ? why[0] == 0 : strstr(why, r->says) != NULL,
                 "%s: message '%s' lacks '%s'", r->name, why, r->says);
        KB_CHECK((got == IL_IMPLAUSIBLE) == !strncmp(why, "implausible measurement: ", 25),
                 "%s: an implausible verdict, and only it, says so: '%s'", r->name, why);
        printf("%-32s %-15s %s\n", r->name, verdict[got], why);
    }
    return kb_test_done("test_interlock");
}
