/* pacing.c — the sample clock (SPEC §9).
 *
 * Deadline k = t0 + llround(k * 1e9 / rate) ns on CLOCK_MONOTONIC,
 * clock_nanosleep(TIMER_ABSTIME). The command of sample k is the plan's sample k, so the
 * trajectory stays true to time: when the loop wakes more than half a period after a
 * deadline, that slot and any later ones already half gone are skipped (counted as
 * missed), and the first sample taken after them is flagged late. A sample whose
 * exchange started more than a tenth of a period after its deadline is flagged late
 * too. Commands are never sent in a burst to catch up. So for every run:
 *   recorded samples + missed slots = planned samples.
 * With a lockstep frame (the emulator's --lockstep) wall time means nothing: the loop
 * runs as fast as exchanges go and nothing is late or missed.
 */
#include "daemon.h"

#include <errno.h>
#include <math.h>

void pacer_start(struct pacer *p, double rate, int lockstep)
{
    p->rate = rate;
    p->lockstep = lockstep;
    p->k0 = 0;
    p->steady = 0;
    clock_gettime(CLOCK_MONOTONIC, &p->t0);
}

/* Slot k0 is now (a run resumed after a link gap). */
void pacer_restart(struct pacer *p, uint64_t k0)
{
    p->k0 = k0;
    clock_gettime(CLOCK_MONOTONIC, &p->t0);
}

struct timespec pacer_deadline(const struct pacer *p, uint64_t k)
{
    long long ns = llround((double)(k - p->k0) * 1e9 / p->rate);
    struct timespec d = p->t0;
    d.tv_sec += ns / 1000000000LL;
    d.tv_nsec += ns % 1000000000LL;
    if (d.tv_nsec >= 1000000000L) {
        d.tv_sec++;
        d.tv_nsec -= 1000000000L;
    }
    return d;
}

static long long ts_diff_ns(const struct timespec *a, const struct timespec *b)
{
    return (a->tv_sec - b->tv_sec) * 1000000000LL + (a->tv_nsec - b->tv_nsec);
}

/* Sleep to deadline d. Returns 0 when it was reached, -1 when a stop request cut it
 * short (never for a steady pacer: a move to safety keeps its pace). */
static int sleep_to(const struct pacer *p, const struct timespec *d)
{
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, d, NULL) == EINTR)
        if (!p->steady && atomic_load(&g_stop))
            return -1;
    return 0;
}

/* Sleep to slot k's deadline (exchange_paced: between a command and its answer). */
void pacer_sleep_until(const struct pacer *p, uint64_t k)
{
    if (p->lockstep)
        return;
    struct timespec d = pacer_deadline(p, k);
    sleep_to(p, &d);
}

/* Wait for slot k; returns the slot to use (>= k: the slots in between are missed) and
 * sets *late when the sample must be flagged late. Returns early (k unchanged) when a
 * stop was requested. */
uint64_t pacer_wait(struct pacer *p, uint64_t k, int *late)
{
    struct timespec d, now;
    long long half = llround(0.5e9 / p->rate), tenth = llround(0.1e9 / p->rate);
    *late = 0;
    if (p->lockstep)
        return k;
    for (;;) {
        d = pacer_deadline(p, k);
        /* Usually exchange_paced has slept to this deadline already: no second sleep. */
        clock_gettime(CLOCK_MONOTONIC, &now);
        if (ts_diff_ns(&now, &d) < 0) {
            if (sleep_to(p, &d) < 0)
                return k;
            clock_gettime(CLOCK_MONOTONIC, &now);
        }
        long long behind = ts_diff_ns(&now, &d);
        if (behind <= half) {
            if (behind > tenth)
                *late = 1;
            return k;
        }
        /* Overrun: skip to the first slot whose deadline is less than half a period
         * ago (or still ahead), and sleep for it. */
        uint64_t j = p->k0 + (uint64_t)floor((ts_diff_ns(&now, &p->t0) - half) * p->rate / 1e9) + 1;
        if (j <= k)
            j = k + 1;
        k = j;
        *late = 1;
        d = pacer_deadline(p, k);
        if (ts_diff_ns(&now, &d) <= half) {
            sleep_to(p, &d);
            return k;
        }
    }
}
