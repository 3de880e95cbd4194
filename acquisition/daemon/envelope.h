/* envelope.h — the command envelope (kneebenchd(8) COMMAND ENVELOPE): the one check every
 * position command the actuator will follow passes at the one send point, and the one
 * generator of commands toward a target that stays inside it.
 *
 * Per sample, at the frame rate r, a command x is inside the envelope when it is
 *   finite, inside the stroke [smin, smax],
 *   |x - x1| <= v_max / r                    (speed),
 *   |x - 2 x1 + x2| <= a_max / r^2           (acceleration),
 * where x1, x2 are the last two commands SENT (never a measurement: a glitching
 * transducer must not move the start of anything), command by command whatever the time
 * between them: after a stall in real time the sequence goes on where it was (the frame
 * held the last command meanwhile), so the frame never sees a step beyond the limits
 * from one command to the next. After a rest (ENABLE clear: the servo held) the chain
 * restarts at zero speed, x2 = x1. The limits allow 1e-8 m beyond them for the f32 rounding of the command
 * register (the frame sees f32: 2 ulps at 30 mm); nothing else.
 *
 * Pure: no I/O, no state besides the chain the caller keeps, no clock. The table test
 * tests/test_envelope.c has one row per check, just inside and just beyond each limit. */
#ifndef KB_ENVELOPE_H
#define KB_ENVELOPE_H
#include <stddef.h>

struct envelope {
    double smin, smax;   /* m: the stroke commands must stay in */
    double v_max, a_max; /* m/s, m/s^2 */
    double rate;         /* Hz */
};

/* The commands the actuator followed, newest first. */
struct env_chain {
    double x1, x2; /* m */
    int have;      /* 0: nothing sent yet (no start is known) */
};

/* 1 when x is inside the envelope after chain c; else 0 and why[] names every failed
 * test with its value and limit ("step 0.021000 m beyond 0.001384 m (v_max 0.500 m/s)"). */
int envelope_check(const struct envelope *e, const struct env_chain *c, double x, char *why, size_t len);
/* x was sent and the actuator follows it. */
void envelope_sent(struct env_chain *c, double x);
/* The servo held (or no command for more than a period in real time): zero speed. */
void envelope_rest(struct env_chain *c);
/* A chain that starts at rest at x (the one start not taken from a command: the
 * actuator's position at connect, after consistent readings; see motion.c). */
void envelope_seed(struct env_chain *c, double x);

/* The next command toward a target moving along a path (target_prev at the sample before,
 * target now; equal for a fixed target), at most vcap m/s, inside the envelope: the
 * target itself when it can be reached with a speed the next sample can match, else the
 * time-optimal approach (braking curve), which never overshoots a fixed target by more
 * than one acceleration step. On a path that is inside the envelope and started on, it
 * returns the path exactly. */
double envelope_next(const struct envelope *e, const struct env_chain *c, double target_prev, double target,
                     double vcap);
#endif
