/* test_envelope — the command envelope (acquisition/daemon/envelope.h), gpsd style.
 *
 * Part 1, envelope_check: one row per check, just inside and just beyond each limit,
 * from a chain at rest and from one moving at the speed limit. Replacing the check by
 * "accept everything" fails every "beyond" row.
 *
 * Legend (columns of a row):
 *   case    what the row tries
 *   x2, x1  the last two commands sent, m (have = 0: nothing sent)
 *   have    the chain is started
 *   x       the command under test, m
 *   want    1 inside, 0 refused
 *   says    a phrase the message must hold ("" for inside)
 *
 * Part 2, envelope_next: from seeded random starts (position, speed within the limits)
 * toward seeded random fixed targets and along a gait-like path, every command it makes
 * passes envelope_check, a fixed target is reached and held without overshooting by more
 * than one acceleration step, and a path started on is followed exactly. */
#include "envelope.h"
#include "kb_test.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

#define R 361.4
#define VMAX 0.5
#define AMAX 25.0
#define DX (VMAX / R)       /* the step limit, m */
#define DA (AMAX / (R * R)) /* the second-difference limit, m */
#define J 2e-8              /* "just beyond": past the 1e-8 m rounding allowance */

static const struct envelope E = {.smin = -0.001, .smax = 0.028, .v_max = VMAX, .a_max = AMAX, .rate = R};

struct row {
    const char *name;
    double x2, x1;
    int have;
    double x;
    int want;
    const char *says;
};

#define X0 0.010
/* clang-format off: one row a line, columns aligned */
static const struct row rows[] = {
    /* case                          x2              x1              have x                          want says */
    {"hold", X0, X0, 1, X0, 1, ""},
    {"from rest, accel just inside", X0, X0, 1, X0 + DA, 1, ""},
    {"from rest, accel just beyond", X0, X0, 1, X0 + DA + J, 0, "second difference"},
    {"from rest, backwards beyond", X0, X0, 1, X0 - DA - J, 0, "second difference"},
    {"at speed, step just inside", X0 - DX + DA, X0, 1, X0 + DX, 1, ""},
    {"at speed, step just beyond", X0 - DX + DA, X0, 1, X0 + DX + J, 0, "step"},
    {"at speed, stop at once", X0 - DX, X0, 1, X0, 0, "second difference"},
    {"at speed, decelerate", X0 - DX, X0, 1, X0 + DX - DA, 1, ""},
    {"glitch: a 21 mm step", X0, X0, 1, X0 + 0.021, 0, "step 0.021000 m"},
    {"bang-bang reversal", X0 - DX, X0, 1, X0 - DX, 0, "second difference"},
    {"stroke max just inside", 0.028, 0.028, 1, 0.028, 1, ""},
    {"stroke max just beyond", 0.028, 0.028, 1, 0.028 + 1e-9, 0, "outside the stroke"},
    {"stroke min just beyond", -0.001, -0.001, 1, -0.001 - 1e-9, 0, "outside the stroke"},
    {"NaN", X0, X0, 1, NAN, 0, "not finite"},
    {"infinite", X0, X0, 1, INFINITY, 0, "not finite"},
    {"nothing sent before", 0, 0, 0, X0, 0, "no command sent"},
    {"all named together", X0, X0, 1, 0.05, 0, "outside the stroke [-0.001000, 0.028000] m, step"},
};
/* clang-format on */

static void part_check(void)
{
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        const struct row *r = &rows[i];
        struct env_chain c = {.x1 = r->x1, .x2 = r->x2, .have = r->have};
        char why[512];
        int got = envelope_check(&E, &c, r->x, why, sizeof why);
        KB_CHECK(got == r->want, "%s: %s, want %s (%s)", r->name, got ? "inside" : "refused",
                 r->want ? "inside" : "refused", why);
        KB_CHECK(r->want ? why[0] == 0 : strstr(why, r->says) != NULL, "%s: message '%s' lacks '%s'", r->name, why,
                 r->says);
        printf("%-32s %-8s %s\n", r->name, got ? "inside" : "refused", why);
    }
}

/* xorshift64*: the seeded draws, reproducible on every machine. */
static uint64_t rng = 0x9E3779B97F4A7C15ull;
static double uniform(double lo, double hi)
{
    rng ^= rng >> 12;
    rng ^= rng << 25;
    rng ^= rng >> 27;
    return lo + (hi - lo) * (double)((rng * 2685821657736338717ull) >> 11) / 9007199254740992.0;
}

/* One command through the check, as the send point does; counts refusals. */
static int send(struct env_chain *c, double x, int *refused, const char *what)
{
    char why[512];
    if (!envelope_check(&E, c, x, why, sizeof why)) {
        if (!(*refused)++)
            printf("FAIL %s: the generator made a command outside the envelope: %s\n", what, why);
        return 0;
    }
    envelope_sent(c, x);
    return 1;
}

static void part_fixed_targets(void)
{
    int refused = 0, unreached = 0, overshoot = 0;
    for (int trial = 0; trial < 2000; trial++) {
        /* Odd trials start moving (an overshoot may then be unavoidable), even at rest. */
        double x = uniform(E.smin, E.smax), v = trial % 2 ? uniform(-DX, DX) : 0.0;
        /* ... but never toward a stroke end it could not stop before. */
        double room = v > 0 ? E.smax - x : x - E.smin;
        if (1.1 * (v * v / (2 * DA) + fabs(v)) > room)
            v = 0.0;
        double target = uniform(E.smin, E.smax), vcap = uniform(0.002, 0.6);
        struct env_chain c = {.x1 = x, .x2 = fmin(fmax(x - v, E.smin), E.smax), .have = 1};
        double worst = 0;
        int k, at = 0;
        for (k = 0; k < 40000 && at < 5; k++) {
            double n = envelope_next(&E, &c, target, target, vcap);
            if (!send(&c, n, &refused, "fixed target"))
                break;
            at = c.x1 == target ? at + 1 : 0;
            if (v == 0.0 && (c.x1 - target) * (x - target) < 0)
                worst = fmax(worst, fabs(c.x1 - target));
        }
        if (at < 5)
            printf("unreached: start %.9f speed %.3g target %.9f vcap %.4f: at %.9f after %d\n", x, v, target, vcap,
                   c.x1, k);
        unreached += at < 5;
        overshoot += worst > DA + 1e-9;
    }
    KB_CHECK(refused == 0, "%d generated commands refused", refused);
    KB_CHECK(unreached == 0, "%d of 2000 fixed targets not reached and held", unreached);
    KB_CHECK(overshoot == 0, "%d of 1000 approaches from rest overshot by more than one acceleration step", overshoot);
}

/* A gait-like path (two sines, inside the limits): followed exactly once on it; after a
 * stall (the chain at rest behind the path) it rejoins within the envelope. */
static void part_path(void)
{
    int refused = 0, off = 0;
    double x[4000];
    for (int k = 0; k < 4000; k++) {
        double t = k / R;
        x[k] = 0.012 + 0.008 * sin(2 * M_PI * t / 1.14) + 0.002 * sin(6 * M_PI * t / 1.14);
    }
    struct env_chain c;
    envelope_seed(&c, x[0]);
    for (int k = 1; k < 2000; k++) {
        double n = envelope_next(&E, &c, x[k - 1], x[k], VMAX);
        send(&c, n, &refused, "path");
        off += c.x1 != x[k];
    }
    KB_CHECK(off < 3, "a path inside the envelope followed exactly: %d samples off it", off);
    /* Stall: 40 samples missed, the chain at rest 40 samples behind. */
    envelope_rest(&c);
    int joined = -1;
    for (int k = 2040; k < 4000; k++) {
        double n = envelope_next(&E, &c, x[k - 1], x[k], 2 * 0.2);
        send(&c, n, &refused, "catch-up");
        if (joined < 0 && fabs(c.x1 - x[k]) < 1e-9)
            joined = k - 2040;
    }
    KB_CHECK(refused == 0, "%d commands refused along the path", refused);
    KB_CHECK(joined >= 0 && joined < 200,
             "rejoined the path after a 40-sample stall in %d "
             "samples (want < 200)",
             joined);
    printf("path: off %d samples; catch-up after a 40-sample stall rejoined in %d samples\n", off, joined);
}

int main(void)
{
    part_check();
    part_fixed_targets();
    part_path();
    return kb_test_done("test_envelope");
}
