/* interlock.c — interlock_check(), the daemon's one policy on a measurement
 * (interlock.h). Each test is a named boolean, the tests are combined in one line and
 * every failed one is named in the message together (chrony's process_response style):
 * an operator reading the log sees all that was wrong with the sample, not the first. */
#include "interlock.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

/* Append "sep fmt" to why (after the first phrase). */
static void say(char *why, size_t len, const char *sep, const char *fmt, ...)
{
    size_t n = strlen(why);
    va_list ap;
    if (n && n + strlen(sep) < len) {
        memcpy(why + n, sep, strlen(sep) + 1);
        n += strlen(sep);
    }
    if (n >= len)
        return;
    va_start(ap, fmt);
    vsnprintf(why + n, len - n, fmt, ap);
    va_end(ap);
}

/* Plausibility: what a working frame and load cell can report. Each boolean assumes the
 * ones before it in its group held (a NaN position is "not finite", not also "outside
 * the stroke"). Returns 1 when plausible; else why[] names each failed test. */
static int plausible(const struct interlock_limits *l, const struct interlock_in *in, char *why,
                     size_t len)
{
    const kb_frame_meas *m = in->m;
    int history = (in->checks & IL_HISTORY) != 0;
    double dt = in->time - in->prev_time;
    int pos_finite = isfinite(m->position);
    int pos_in_stroke = !pos_finite || (m->position >= l->plausible_min_m &&
                                        m->position <= l->plausible_max_m);
    int force_finite = isfinite(m->force);
    int force_in_range = !force_finite || fabs(m->force) <= l->load_cell_range_n;
    int time_finite = isfinite(in->time); /* the first sample of a stretch too */
    int time_forward = !history || !time_finite || dt > 0;
    int time_period = !history || !time_finite || !time_forward ||
                      (dt >= in->dt_lo && dt <= in->dt_hi);
    /* The rate over the frame's own step, when that is sound (else the time is what is
     * wrong, and said so). */
    int time_ok = time_finite && time_forward && time_period;
    double rate = history && pos_finite && time_ok ? fabs(m->position - in->prev_position) / dt : 0;
    int rate_ok = !history || !pos_finite || !pos_in_stroke || !time_ok ||
                  !(rate > l->rate_max_m_s);

    int ok = pos_finite && pos_in_stroke && rate_ok && force_finite && force_in_range &&
             time_finite && time_forward && time_period;
    if (ok)
        return 1;
    snprintf(why, len, "implausible measurement: ");
    const char *sep = "";
#define SAY(...) (say(why, len, sep, __VA_ARGS__), sep = ", ")
    if (!pos_finite)
        SAY("position %g m", m->position);
    if (!pos_in_stroke)
        SAY("position %g m outside the stroke [%.6f, %.6f] m", m->position, l->plausible_min_m,
            l->plausible_max_m);
    if (!rate_ok)
        SAY("position rate %.3g m/s beyond %.3g m/s", rate, l->rate_max_m_s);
    if (!force_finite)
        SAY("force %g N", m->force);
    if (!force_in_range)
        SAY("force %g N beyond the load-cell range %.1f N", m->force, l->load_cell_range_n);
    if (!time_finite)
        SAY("frame time %g s", in->time);
    if (!time_forward)
        SAY("frame time %.6f s not after %.6f s", in->time, in->prev_time);
    if (!time_period)
        SAY("frame time step %.6f s outside [%.6f, %.6f] s", dt, in->dt_lo, in->dt_hi);
#undef SAY
    return 0;
}

int interlock_check(const struct interlock_limits *l, const struct interlock_in *in, char *why,
                    size_t len)
{
    const kb_frame_meas *m = in->m;
    why[0] = 0;
    if (!plausible(l, in, why, len))
        return IL_IMPLAUSIBLE;
    unsigned ch = in->checks;
    int unlatched = !(m->status & KB_ST_INTERLOCK);
    int force_ok = !(ch & IL_FORCE) || fabs(m->force) <= l->force_max_n;
    int position_ok = !(ch & IL_POSITION) || (m->position >= l->position_min_m &&
                                              m->position <= l->position_max_m);
    int tracking_ok = !(ch & IL_TRACKING) || !(in->tracking_error > l->tracking_error_max_m);
    /* A frame applying another command than the one sent (a reset, a reboot to home, a
     * gateway holding a stale value) is a tracking fault whatever the actuator does. */
    int echo_ok = !(ch & IL_TRACKING) || in->echo_error <= l->tracking_error_max_m; /* NaN fails */
    /* A live channel changes while the actuator moves; one that repeats itself is frozen
     * (a load cell amplifier or a gateway serving a stale register). */
    int force_live = !(ch & IL_STUCK) || in->stuck_force < l->stuck_samples;
    int position_live = !(ch & IL_STUCK) || in->stuck_position < l->stuck_samples;

    int ok = unlatched && force_ok && position_ok && tracking_ok && echo_ok && force_live &&
             position_live;
    if (ok)
        return IL_OK;
    if (!unlatched)
        say(why, len, "; ", "frame interlock latched (cause bits 0x%04x)", m->interlock);
    if (!force_ok)
        say(why, len, "; ", "force %.1f N beyond the limit %.1f N", m->force, l->force_max_n);
    if (!position_ok)
        say(why, len, "; ", "position %.6f m outside [%.6f, %.6f] m", m->position,
            l->position_min_m, l->position_max_m);
    if (!tracking_ok)
        say(why, len, "; ", "tracking error %.6f m beyond the limit %.6f m", in->tracking_error,
            l->tracking_error_max_m);
    if (!echo_ok)
        say(why, len, "; ", "frame echo of the command %.6f m from the command sent, beyond the "
            "tracking limit %.6f m", in->echo_error, l->tracking_error_max_m);
    if (!force_live)
        say(why, len, "; ", "force stuck at %g N for %lu readings while the command moved "
            "(limits.stuck_samples %lu)", m->force, in->stuck_force, l->stuck_samples);
    if (!position_live)
        say(why, len, "; ", "position stuck at %g m for %lu readings while the command moved "
            "(limits.stuck_samples %lu)", m->position, in->stuck_position, l->stuck_samples);
    return IL_TRIP;
}

int setup_check(const kb_frame_info *want, const kb_frame_info *got, int dials, char *why,
                size_t len)
{
    /* Values travel as f32 both times: equal means bit for bit, no tolerance. */
    int map_ok = got->magic == want->magic && got->version == want->version;
    int safe_ok = got->safe_position == want->safe_position;
    int stroke_ok = got->stroke_min == want->stroke_min && got->stroke_max == want->stroke_max;
    int speed_ok = got->velocity_max == want->velocity_max;
    int cell_ok = got->force_max == want->force_max;
    int clock_ok = got->rate_hz == want->rate_hz && got->clock_mode == want->clock_mode;
    int dials_ok = !dials || (got->dial_flexion == want->dial_flexion &&
                              got->dial_extension == want->dial_extension);

    int ok = map_ok && safe_ok && stroke_ok && speed_ok && cell_ok && clock_ok && dials_ok;
    why[0] = 0;
    if (ok)
        return 1;
    if (!map_ok)
        say(why, len, "; ", "map magic 0x%04x version %u, read 0x%04x version %u at connect",
            got->magic, got->version, want->magic, want->version);
    if (!safe_ok)
        say(why, len, "; ", "safe_position %g m, set %g m", got->safe_position, want->safe_position);
    if (!stroke_ok)
        say(why, len, "; ", "stroke [%g, %g] m, [%g, %g] m at connect", got->stroke_min,
            got->stroke_max, want->stroke_min, want->stroke_max);
    if (!speed_ok)
        say(why, len, "; ", "velocity_max %g m/s, %g m/s at connect", got->velocity_max,
            want->velocity_max);
    if (!cell_ok)
        say(why, len, "; ", "force_max %g N, %g N at connect", got->force_max, want->force_max);
    if (!clock_ok)
        say(why, len, "; ", "rate %g Hz clock %u, %g Hz clock %u at connect", got->rate_hz,
            got->clock_mode, want->rate_hz, want->clock_mode);
    if (!dials_ok)
        say(why, len, "; ", "dials F%u E%u, set F%u E%u", got->dial_flexion, got->dial_extension,
            want->dial_flexion, want->dial_extension);
    return 0;
}
