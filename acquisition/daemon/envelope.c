/* envelope.c — the command envelope (envelope.h): the check, in chrony's
 * process_response style (each test a named boolean, combined in one line, every failed
 * one named together), and the generator that stays inside it. */
#include "envelope.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

/* The command travels as f32: two commands 30 mm from zero differ from their doubles by
 * up to 2 ulps (1.9e-9 m each). The check allows that much beyond a limit, no more. */
#define ROUNDING_M 1e-8
/* The generator aims this far inside the limits, so its commands pass after rounding. */
#define AIM 0.999

static void say(char *why, size_t len, const char *fmt, ...)
{
    size_t n = strlen(why);
    va_list ap;
    if (n && n + 2 < len) {
        memcpy(why + n, ", ", 3);
        n += 2;
    }
    if (n >= len)
        return;
    va_start(ap, fmt);
    vsnprintf(why + n, len - n, fmt, ap);
    va_end(ap);
}

int envelope_check(const struct envelope *e, const struct env_chain *c, double x, char *why, size_t len)
{
    const double step_max = e->v_max / e->rate, acc_max = e->a_max / (e->rate * e->rate);
    double d1 = c->have ? x - c->x1 : 0.0, d2 = c->have ? x - 2.0 * c->x1 + c->x2 : 0.0;
    int finite = isfinite(x);
    int in_stroke = !finite || (x >= e->smin && x <= e->smax);
    int started = c->have != 0;
    int speed_ok = !finite || !started || fabs(d1) <= step_max + ROUNDING_M;
    int accel_ok = !finite || !started || fabs(d2) <= acc_max + ROUNDING_M;

    int ok = finite && in_stroke && started && speed_ok && accel_ok;
    if (len)
        why[0] = 0;
    if (ok)
        return 1;
    if (!finite)
        say(why, len, "command %g m not finite", x);
    if (!in_stroke)
        say(why, len, "command %.6f m outside the stroke [%.6f, %.6f] m", x, e->smin, e->smax);
    if (!started)
        say(why, len, "no command sent before it (no known start)");
    if (!speed_ok)
        say(why, len,
            "step %.6f m from the last command %.6f m beyond %.6f m (%.3f m/s at "
            "%.1f Hz)",
            d1, c->x1, step_max, e->v_max, e->rate);
    if (!accel_ok)
        say(why, len, "second difference %.3g m beyond %.3g m (%.3g m/s^2 at %.1f Hz)", d2, acc_max, e->a_max, e->rate);
    return 0;
}

void envelope_sent(struct env_chain *c, double x)
{
    c->x2 = c->have ? c->x1 : x;
    c->x1 = x;
    c->have = 1;
}

void envelope_rest(struct env_chain *c) { c->x2 = c->x1; }

void envelope_seed(struct env_chain *c, double x)
{
    c->x1 = c->x2 = x;
    c->have = 1;
}

static double clamp(double v, double lo, double hi) { return v < lo ? lo : v > hi ? hi : v; }

/* Per-sample units throughout: v is a step (m per sample), a a change of step. The
 * approach to the path is near time-optimal under |a| <= da: close the gap p at the speed
 * from which decelerating by da each sample stops within |p| (v + (v - da) + ... = |p|
 * gives v = sqrt(da^2/4 + 2 da |p|) - da/2), taken da/2 lower so that the discrete steps
 * never overshoot, at least da so that the last fraction of a step is closed, and never
 * faster than the gap itself. */
double envelope_next(const struct envelope *e, const struct env_chain *c, double target_prev, double target,
                     double vcap)
{
    const double dv = fmin(vcap, e->v_max) / e->rate * AIM;
    const double da = e->a_max / (e->rate * e->rate) * AIM;
    if (!c->have)
        return target; /* refused at the send: no start known */
    double v1 = c->x1 - c->x2, vt = target - target_prev, exact = target - c->x1;
    /* On the path, or landing on it with a speed the next sample can match. */
    if (fabs(exact) <= dv && fabs(exact - v1) <= da && fabs(exact - vt) <= da)
        return target;
    double p = c->x1 - target_prev; /* ahead (> 0) or behind the path */
    double brake = fmin(fabs(p), fmax(da, sqrt(0.25 * da * da + 2.0 * da * fabs(p)) - da));
    double v = vt - copysign(brake, p);
    v = clamp(v, -dv, dv);          /* the speed cap ... */
    v = clamp(v, v1 - da, v1 + da); /* ... reached by accelerating, not by a jump */
    return clamp(c->x1 + v, e->smin, e->smax);
}
