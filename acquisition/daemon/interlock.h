/* interlock.h — the one decision on every measurement the daemon takes (kneebenchd(8)
 * INTERLOCKS): is it plausible at all, and is it inside the software limits?
 *
 * Pure: no I/O, no state, no clock; the caller says what came before. The table test
 * tests/test_interlock.c holds one row per check, just inside and just beyond each
 * limit. */
#ifndef KB_INTERLOCK_H
#define KB_INTERLOCK_H
#include "kb_regmap.h"
#include <stddef.h>

/* The limits, fixed for a campaign (interlock_limits() in motion.c fills them from the
 * config and the frame). */
struct interlock_limits {
    double force_max_n;                      /* |force| above trips (limits.force_max_n) */
    double position_min_m, position_max_m;   /* measured position outside trips */
    double tracking_error_max_m;             /* against the commands sent */
    /* plausibility: a measurement outside cannot be true, and is never data */
    double plausible_min_m, plausible_max_m; /* the stroke with a margin */
    double load_cell_range_n;                /* |force| the load cell can report */
    double rate_max_m_s;                     /* a position rate the actuator can have */
    unsigned long stuck_samples;             /* identical readings in a row, the command
                                              * moving, that a live channel cannot give */
};

/* Which checks apply besides plausibility and the frame's own latch (always). */
enum {
    IL_FORCE = 1u << 0,    /* |force| within limits.force_max_n */
    IL_POSITION = 1u << 1, /* position within limits.position_min_m/position_max_m */
    IL_TRACKING = 1u << 2, /* tracking error against the commands sent */
    IL_HISTORY = 1u << 3,  /* frame time and position rate against the previous sample */
    IL_STUCK = 1u << 4,    /* a channel repeating one reading while the command moves */
    IL_RUN = IL_FORCE | IL_POSITION | IL_TRACKING | IL_HISTORY | IL_STUCK /* a recorded sample */
};

struct interlock_in {
    const kb_frame_meas *m;
    double time;            /* frame time of this sample, s (the run time, as stored) */
    unsigned checks;        /* IL_* */
    double tracking_error;  /* m (IL_TRACKING) */
    double echo_error;      /* m (IL_TRACKING): the frame's echo of the command in effect
                             * against the command sent (0 when it did not follow one) */
    /* IL_HISTORY: the previous sample of this stretch (same run, no gap between), and
     * the frame time step the host's clock allows since it: [dt_lo, dt_hi] s */
    double prev_time, prev_position;
    double dt_lo, dt_hi;
    /* IL_STUCK: how many readings in a row, this one included, equal the first of them
     * bit for bit while the command moved (stuck_streak) */
    unsigned long stuck_force, stuck_position;
};

enum interlock_verdict {
    IL_OK = 0,
    IL_TRIP = 1,       /* plausible, beyond a limit (or latched): store flagged, stop */
    IL_IMPLAUSIBLE = 2 /* cannot be true: never stored, stop */
};

/* The verdict on one measurement; unless IL_OK, why[] names every failed check with its
 * value ("implausible measurement: force nan N", "force 5012.3 N beyond the limit
 * 5000.0 N"). */
int interlock_check(const struct interlock_limits *l, const struct interlock_in *in, char *why,
                    size_t len);
/* The frame's setup (the info block) against what the daemon set and read at connect:
 * everything it relies on, each a named test, every difference named with both values
 * ("safe_position 0 m, set 0.003 m; dial_flexion 0, set 90"). dials: compare the dial
 * registers too (the emulator, whose dials the daemon sets). Returns 1 when equal. */
int setup_check(const kb_frame_info *want, const kb_frame_info *got, int dials, char *why,
                size_t len);
#endif
