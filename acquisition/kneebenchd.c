/* kneebenchd — the acquisition daemon (kneebenchd(8)): drives the load frame through
 * every profile of the plan over Modbus TCP and records the campaign file.
 *
 * Threads:
 *   main     the acquisition loop: pacing, one FC 0x17 exchange per sample, interlocks.
 *            Per sample it does nothing that can block besides the exchange itself: the
 *            sample goes into a lock-free ring (kb_ring.h) and to the sample hooks.
 *   writer   drains the ring into the recorder (kb_record.h) and flushes the file at
 *            least every flush_interval_s (<= 0.5 s), so a crash loses at most that.
 *   monitor  status socket, progress in the log, SIGHUP (kb_dstatus.h).
 *
 * Pacing (SPEC §9): deadline k = t0 + llround(k * 1e9 / rate) ns on CLOCK_MONOTONIC,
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
#define _GNU_SOURCE /* sem_clockwait: the writer sleeps on CLOCK_MONOTONIC, immune to clock steps */
#include "kb_cli.h"
#include "kb_config.h"
#include "kb_dstatus.h"
#include "kb_error.h"
#include "kb_meta.h"
#include "kb_file.h"
#include "kb_link.h"
#include "kb_log.h"
#include "kb_plan.h"
#include "kb_record.h"
#include "kb_ring.h"
#include "live.h"

#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <sched.h>
#include <semaphore.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <systemd/sd-daemon.h>
#include <time.h>
#include <unistd.h>

/* ---- per-sample hooks ---------------------------------------------------------- */

/* A hook sees every recorded sample, called from the acquisition loop right after the
 * sample is taken. Contract: return within microseconds and never block — no locks,
 * no I/O, no allocation. The intended shape is a push into the hook's own kb_ring
 * (dropping when full) drained by another thread (e.g. a live web view). */
typedef void (*kb_sample_hook)(const kb_sample *s, int run_index, void *ctx);
#define KB_MAX_HOOKS 4
static struct {
    kb_sample_hook fn;
    void *ctx;
} kb_hooks[KB_MAX_HOOKS];
static int kb_nhooks;

int kb_add_sample_hook(kb_sample_hook fn, void *ctx);
int kb_add_sample_hook(kb_sample_hook fn, void *ctx)
{
    if (kb_nhooks == KB_MAX_HOOKS)
        return -1;
    kb_hooks[kb_nhooks].fn = fn;
    kb_hooks[kb_nhooks].ctx = ctx;
    kb_nhooks++;
    return 0;
}

/* ---- state ----------------------------------------------------------------------- */

static atomic_int g_stop;       /* SIGTERM/SIGINT seen */
static atomic_int g_stop_sig;
static kb_dstatus g_st;

static void on_stop(int sig)
{
    atomic_store(&g_stop_sig, sig);
    atomic_store(&g_stop, 1);
}
static void on_hup(int sig)
{
    (void)sig;
    atomic_store(&g_st.hup_request, 1);
    kb_dstatus_notify();
}

/* ---- live view (--http; acquisition/live.h, kneebenchd(8) LIVE VIEW) ---------------- */

/* The web side only reads what these calls store; they never block (live.h). */
static kb_live *g_live;

static void live_hook(const kb_sample *s, int run_index, void *ctx)
{
    (void)run_index;
    kb_live_gaps_missed(ctx, atomic_load(&g_st.gaps), atomic_load(&g_st.missed));
    kb_live_sample(ctx, s->time, s->position_cmd, s->position, s->force, s->cycle, s->flags,
                   NULL);
}

static int live_start(const char *listen, size_t nruns)
{
    kb_live_options lo = {.listen = listen};
    /* The server's threads leave the signals to the acquisition loop, like the writer. */
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, &old);
    int rc = kb_live_start(&lo, &g_live);
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (rc != KB_OK) {
        kb_err("--http: %s", kb_strerror(rc));
        return -1;
    }
    kb_info("live view at %s", kb_live_url(g_live));
    kb_live_campaign(g_live, (int)nruns);
    kb_add_sample_hook(live_hook, g_live);
    return 0;
}

static void live_run_end(const char *status, uint64_t samples, const kb_record_stats *st)
{
    kb_live_counters c = {.samples = samples, .late = st->late_samples, .gaps = st->gaps,
                          .missed = st->missed_slots};
    if (st->stop_reason && !strncmp(st->stop_reason, "interlock", 9))
        kb_live_interlock(g_live, st->stop_reason);
    kb_live_run_end(g_live, status, &c);
}

struct writer {
    pthread_t thread;
    pthread_mutex_t lock; /* the recorder: writer while a run records, main otherwise */
    kb_recorder *rec;
    kb_ring ring;
    atomic_int active;    /* a run is open: drain and flush */
    atomic_int drain;     /* main asks: write everything and flush now */
    atomic_int quit;
    atomic_int failed;    /* the recorder failed: the run must stop */
    sem_t drained;        /* posted when a drain request is done */
    sem_t kick;           /* posted to wake the writer before its next flush */
    char errmsg[1024];
    int errcode;
    double flush_s;
};

struct acq {
    kb_config *cfg;
    kb_plan *plan;
    size_t nsel;
    size_t *sel;          /* indices into plan->runs */
    kb_link *link;
    kb_frame_info finfo;
    int lockstep, emulator, no_pause, interactive;
    double rate, period_s;
    uint16_t seq, runno, control;
    kb_frame_meas last;   /* last measurement (any exchange) */
    int have_last;
    struct writer *w;
    char stop_reason[256];
};

static double ts_sec(const struct timespec *t) { return t->tv_sec + t->tv_nsec * 1e-9; }
static double now_mono(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return ts_sec(&t);
}

/* ---- pacing ---------------------------------------------------------------------- */

struct pacer {
    struct timespec t0;   /* deadline of slot k0 */
    uint64_t k0;
    double rate;
    int lockstep;
};

static void pacer_start(struct pacer *p, double rate, int lockstep)
{
    p->rate = rate;
    p->lockstep = lockstep;
    p->k0 = 0;
    clock_gettime(CLOCK_MONOTONIC, &p->t0);
}

/* Slot k0 is now (a run resumed after a link gap). */
static void pacer_restart(struct pacer *p, uint64_t k0)
{
    p->k0 = k0;
    clock_gettime(CLOCK_MONOTONIC, &p->t0);
}

static struct timespec pacer_deadline(const struct pacer *p, uint64_t k)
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

/* Wait for slot k; returns the slot to use (>= k: the slots in between are missed) and
 * sets *late when the sample must be flagged late. Returns early (k unchanged) when a
 * stop was requested. */
static uint64_t pacer_wait(struct pacer *p, uint64_t k, int *late)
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
            while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &d, NULL) == EINTR)
                if (atomic_load(&g_stop))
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
            while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &d, NULL) == EINTR)
                if (atomic_load(&g_stop))
                    return k;
            return k;
        }
    }
}

/* ---- writer thread ---------------------------------------------------------------- */

static void *writer_main(void *arg)
{
    struct writer *w = arg;
    enum { BATCH = 512 };
    kb_sample buf[BATCH];
    double last_flush = now_mono();
    while (!atomic_load(&w->quit)) {
        /* Wake once per flush interval (config: 0.01-0.5 s), or when kicked (a drain
         * request, quit): the ring holds minutes of samples, and each wake-up is a
         * context switch the daemon's CPU budget at 361.4 Hz pays for
         * (docs/BENCHMARKS.md). */
        int drain = atomic_load(&w->drain);
        if (!drain) {
            struct timespec until;
            double t = fmax(last_flush + w->flush_s, now_mono() + 0.005);
            until.tv_sec = (time_t)t;
            until.tv_nsec = (long)((t - floor(t)) * 1e9);
            while (sem_clockwait(&w->kick, CLOCK_MONOTONIC, &until) < 0 && errno == EINTR)
                ;
        }
        if (!atomic_load(&w->active)) {
            last_flush = now_mono(); /* nothing to flush: sleep a whole interval */
            if (atomic_exchange(&w->drain, 0))
                sem_post(&w->drained);
            continue;
        }
        pthread_mutex_lock(&w->lock);
        size_t n;
        int rc = KB_OK;
        while (rc == KB_OK && (n = kb_ring_pop(&w->ring, buf, BATCH)) > 0)
            if (!atomic_load(&w->failed))
                rc = kb_record_append(w->rec, buf, n);
        double now = now_mono();
        drain = atomic_load(&w->drain);
        if (drain || now - last_flush >= w->flush_s) {
            if (rc == KB_OK && !atomic_load(&w->failed)) {
                rc = kb_record_flush(w->rec);
                atomic_store(&g_st.flushed, kb_record_flushed(w->rec));
            }
            last_flush = now;
        }
        if (rc != KB_OK && !atomic_load(&w->failed)) {
            /* kb_strerror is per thread: copy the message for the main thread. */
            snprintf(w->errmsg, sizeof w->errmsg, "%s", kb_strerror(rc));
            w->errcode = rc;
            atomic_store(&w->failed, 1);
        }
        pthread_mutex_unlock(&w->lock);
        if (drain && kb_ring_count(&w->ring) == 0) {
            atomic_store(&w->drain, 0);
            sem_post(&w->drained);
        }
    }
    return NULL;
}

static void writer_drain(struct writer *w)
{
    atomic_store(&w->drain, 1);
    sem_post(&w->kick);
    while (sem_wait(&w->drained) < 0 && errno == EINTR)
        ;
}

/* The campaign file can take no more (disk full, I/O error): say why and how to get
 * the flushed samples back, and drop the recorder; the caller ends the campaign. */
static void writer_lost(struct writer *w, const char *why, const char *output)
{
    kb_err("%s", why);
    kb_err("the samples flushed before are in %s; make it readable with: kneebench recover %s", output,
           output);
    kb_record_free(w->rec);
    w->rec = NULL;
}

/* ---- frame helpers --------------------------------------------------------------- */

static void status_state(int s)
{
    atomic_store(&g_st.state, s);
    kb_live_state(g_live, kb_dstate_name(s));
}

/* One paced sample: send the command, sleep until slot `next`'s deadline, then read the
 * answer, which has been waiting since a fraction of a millisecond after the send. The
 * alternative, blocking for the answer and then sleeping, wakes the thread twice per
 * sample; at 361.4 Hz those wake-ups were most of the daemon's CPU (docs/BENCHMARKS.md).
 * Nothing is lost by reading later: the next command is sent at that deadline in either
 * case, after the answer has been checked (interlocks), so the daemon reacts as soon as
 * before. The caller's pacer_wait(next) then finds its deadline passed and returns at
 * once. Lockstep: no sleep (the frame's clock is the exchange); nor without a pacer
 * (exchange(): one unpaced exchange, e.g. reading the frame's state). */
static int exchange_paced(struct acq *a, const struct pacer *p, uint64_t next, uint16_t control,
                          double x, kb_frame_meas *m)
{
    kb_frame_cmd c = {.control = control, .run = a->runno, .seq = ++a->seq, .position_cmd = x};
    int rc = kb_link_send(a->link, &c);
    if (rc != KB_OK)
        return rc;
    if (p && !p->lockstep) {
        struct timespec d = pacer_deadline(p, next);
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &d, NULL) == EINTR)
            if (atomic_load(&g_stop))
                break;
    }
    if ((rc = kb_link_receive(a->link, m)) == KB_OK) {
        a->last = *m;
        a->have_last = 1;
    }
    return rc;
}

static int exchange(struct acq *a, uint16_t control, double x, kb_frame_meas *m)
{
    return exchange_paced(a, NULL, 0, control, x, m);
}

/* Re-arm a (possibly restarted) frame: safe position, dials on the emulator. */
static int arm_frame(struct acq *a, int flexion, int extension)
{
    int rc = kb_link_set_safe_position(a->link, a->cfg->safe_position_m);
    if (rc == KB_OK && a->emulator && flexion >= 0)
        rc = kb_link_set_dials(a->link, flexion, extension);
    return rc;
}

/* Reconnect with exponential backoff until give_up_s; a stop request ends it too. */
static int reconnect(struct acq *a, int flexion, int extension)
{
    double start = now_mono(), wait = a->cfg->reconnect_initial_s;
    int prev = atomic_load(&g_st.state), rc = KB_ELINK, tries = 0;
    char first[512];
    snprintf(first, sizeof first, "%s", kb_strerror(KB_ELINK));
    status_state(KB_DS_RECONNECT);
    kb_warn("link lost (%s); reconnecting", first);
    while (!atomic_load(&g_stop)) {
        tries++;
        rc = kb_link_reconnect(a->link);
        if (rc == KB_OK && (rc = arm_frame(a, flexion, extension)) == KB_OK)
            break;
        if (rc != KB_ELINK)
            return rc;
        if (now_mono() - start >= a->cfg->reconnect_give_up_s) {
            kb_error(KB_ELINK, "frame %s:%d lost for good: no answer for %.1f s (%d attempts): %s",
                     a->cfg->frame_address, a->cfg->frame_port, now_mono() - start, tries, first);
            return KB_ELINK;
        }
        struct timespec nap = {(time_t)wait, (long)((wait - floor(wait)) * 1e9)};
        nanosleep(&nap, NULL);
        wait = fmin(wait * 2, a->cfg->reconnect_max_s);
    }
    if (atomic_load(&g_stop))
        return KB_EINTR;
    kb_info("link back after %.3f s (%d attempts)", now_mono() - start, tries);
    status_state(prev);
    return KB_OK;
}

/* Exchanges holding or ramping the command, paced like a run, not recorded: moves to a
 * run's start, rests between runs, waits for the operator. Ends when the target is
 * reached and `hold` seconds passed at it, or (operator) when confirmed. */
static int move_and_hold(struct acq *a, double target, double hold_s, int wait_operator,
                         int flexion, int extension, int check_limits)
{
    struct pacer p;
    kb_frame_meas m;
    int late, rc;
    double x;
    uint64_t k = 0, hold_left = (uint64_t)llround(hold_s * a->rate);
    if (!a->have_last) {
        /* ENABLE clear: the servo holds where it is and tells us where that is. */
        if ((rc = exchange(a, 0, 0.0, &m)) != KB_OK)
            return rc;
    }
    x = a->last.position;
    double step = a->cfg->approach_velocity_m_s / a->rate;
    pacer_start(&p, a->rate, a->lockstep && !wait_operator);
    double next_poll = 0;
    for (;;) {
        if (atomic_load(&g_stop))
            return KB_EINTR;
        k = pacer_wait(&p, k, &late) + 1;
        if (fabs(target - x) <= step)
            x = target;
        else
            x += target > x ? step : -step;
        rc = exchange_paced(a, &p, k, KB_CTL_ENABLE, x, &m);
        if (rc == KB_ELINK) {
            if ((rc = reconnect(a, flexion, extension)) != KB_OK)
                return rc;
            pacer_start(&p, a->rate, p.lockstep);
            k = 0;
            continue;
        }
        if (rc != KB_OK)
            return rc;
        if (m.status & KB_ST_INTERLOCK)
            return kb_error(KB_EINTERLOCK, "frame interlock latched (cause bits 0x%04x) while "
                            "moving to %.6f m", m.interlock, target);
        if (check_limits && fabs(m.force) > a->cfg->force_max_n)
            return kb_error(KB_EINTERLOCK, "force %.1f N beyond the limit %.1f N while moving to "
                            "%.6f m", m.force, a->cfg->force_max_n, target);
        if (x != target)
            continue;
        if (wait_operator) {
            if (atomic_exchange(&g_st.continue_request, 0))
                return KB_OK;
            double t = now_mono();
            if (a->interactive && t >= next_poll) {
                struct pollfd pf = {.fd = 0, .events = POLLIN};
                next_poll = t + 0.1;
                if (poll(&pf, 1, 0) == 1) {
                    char line[128];
                    if (!fgets(line, sizeof line, stdin))
                        a->interactive = 0;
                    else
                        return KB_OK;
                }
            }
            continue;
        }
        if (hold_left == 0)
            return KB_OK;
        hold_left--;
    }
}

/* Bring the frame to its safe position: a ramp at the approach speed (the frame's own
 * SAFE move runs at its velocity limit, which against a damper means a force spike),
 * then SAFE so the frame holds there on its own, until it reports being there and at
 * rest (or, for a gateway without that bit, 20 samples within 10 um; at most 10 s). The
 * software limits are not checked on the way: stopping halfway would be less safe. */
static int go_safe(struct acq *a)
{
    struct pacer p;
    kb_frame_meas m;
    int late, rc = KB_OK, near = 0;
    uint64_t k = 0, limit = (uint64_t)llround(10.0 * a->rate);
    status_state(KB_DS_SAFE);
    if (!(a->have_last && (a->last.status & KB_ST_INTERLOCK))) {
        rc = move_and_hold(a, a->cfg->safe_position_m, 0.0, 0, -1, -1, 0);
        if (rc != KB_OK && rc != KB_EINTERLOCK)
            kb_warn("ramp to the safe position: %s; commanding SAFE", kb_strerror(rc));
    }
    pacer_start(&p, a->rate, a->lockstep);
    for (; k < limit; k++) {
        pacer_wait(&p, k, &late);
        rc = exchange_paced(a, &p, k + 1, KB_CTL_SAFE, a->cfg->safe_position_m, &m);
        if (rc != KB_OK)
            return rc;
        near = fabs(m.position - a->cfg->safe_position_m) < 1e-5 ? near + 1 : 0;
        if ((m.status & KB_ST_AT_SAFE) || near >= 20)
            break;
    }
    kb_info("frame at the safe position %.6f m (measured %.6f m, status 0x%04x)",
            a->cfg->safe_position_m, m.position, m.status);
    return KB_OK;
}

/* ---- the run --------------------------------------------------------------------- */

/* Tracking error: how far the measured position is from the range of the commands the
 * servo has recently been given. Normally that is the last TRACK_STRICT commands (the
 * servo lags a few milliseconds). After a late sample, skipped slots or a gap the
 * command jumped while the servo was still on its way, so for TRACK_RELAX_S seconds the
 * range covers the last TRACK_RING commands: a stall is no servo fault, and an actuator
 * that does not follow leaves the whole range behind all the same. */
#define TRACK_RING 64
#define TRACK_STRICT 3
#define TRACK_RELAX_S 0.1
struct tracker {
    double cmd[TRACK_RING];
    uint64_t n;
    double relax_until;
};

static void tracker_push(struct tracker *t, double cmd) { t->cmd[t->n++ % TRACK_RING] = cmd; }

static double tracking_error(const struct tracker *t, double now, double pos)
{
    uint64_t w = now < t->relax_until ? TRACK_RING : TRACK_STRICT;
    double lo = INFINITY, hi = -INFINITY;
    if (w > t->n)
        w = t->n;
    for (uint64_t i = 0; i < w; i++) {
        double c = t->cmd[(t->n - 1 - i) % TRACK_RING];
        lo = fmin(lo, c);
        hi = fmax(hi, c);
    }
    if (!w)
        return 0.0;
    return pos < lo ? lo - pos : pos > hi ? pos - hi : 0.0;
}

/* The command for sample k. Normally the plan's sample k. After an overrun the plan has
 * moved on while the frame held the last command; jumping there at once would make the
 * servo catch up at its velocity limit (against a damper: a force spike, on the
 * emulator enough to trip its load-cell interlock). So one sample's command never moves
 * more than twice the profile's own local step from the last one sent: the command
 * rejoins the time-true plan within about as many samples as were skipped, never
 * faster than twice the speed the profile has there. Inactive when nothing was skipped
 * (the profile's steps are within the limit by construction). */
static double catch_up_limit(const kb_plan_run *pr, uint64_t k, int have_sent, double last_sent)
{
    double x = pr->position_cmd[k];
    if (!have_sent)
        return x;
    double step = 0;
    for (uint64_t j = k ? k - 1 : 0; j <= k + 1 && j < pr->n; j++)
        if (j > 0)
            step = fmax(step, fabs(pr->position_cmd[j] - pr->position_cmd[j - 1]));
    double lim = 2.0 * step + 1e-6;
    if (x > last_sent + lim)
        return last_sent + lim;
    if (x < last_sent - lim)
        return last_sent - lim;
    return x;
}

enum run_end { RUN_COMPLETE, RUN_STOPPED, RUN_INTERLOCK, RUN_LINK, RUN_IO, RUN_OTHER };

static int run_one(struct acq *a, size_t si, kb_record_stats *stats)
{
    const kb_plan_run *pr = &a->plan->runs[a->sel[si]];
    struct writer *w = a->w;
    struct pacer p;
    kb_frame_meas m;
    kb_sample s;
    int late, rc, pending_gap = 0, first = 1;
    uint64_t k = 0, samples = 0, late_n = 0, missed = 0, gaps = 0;
    double base = 0, offset = 0, last_time = 0, last_host = 0, t_run0;
    struct tracker trk = {.n = 0, .relax_until = -1.0};
    int have_sent = 0;
    double last_sent = 0;
    const kb_config *c = a->cfg;

    a->runno = (uint16_t)(si + 1);
    status_state(KB_DS_RECORDING);
    pacer_start(&p, a->rate, a->lockstep);
    t_run0 = ts_sec(&p.t0);
    rc = KB_OK;
    while (k < pr->n) {
        if (atomic_load(&g_stop)) {
            snprintf(a->stop_reason, sizeof a->stop_reason, "%s",
                     atomic_load(&g_stop_sig) == SIGINT ? "SIGINT" : "SIGTERM");
            rc = KB_EINTR;
            break;
        }
        if (atomic_load(&w->failed)) {
            rc = kb_error(w->errcode, "%s", w->errmsg);
            snprintf(a->stop_reason, sizeof a->stop_reason, "recording failed");
            break;
        }
        uint64_t slot = pacer_wait(&p, k, &late);
        if (atomic_load(&g_stop))
            continue;
        /* An overrun near the end may skip past it: only the run's own slots count. */
        missed += (slot < pr->n ? slot : pr->n) - k;
        k = slot;
        if (k >= pr->n)
            break;
        double t_host = now_mono() - t_run0;
        double x = catch_up_limit(pr, k, have_sent, last_sent);
        rc = exchange_paced(a, &p, k + 1, KB_CTL_ENABLE, x, &m);
        if (rc == KB_ELINK) {
            gaps++;
            atomic_store(&g_st.gaps, gaps);
            pending_gap = 1;
            rc = reconnect(a, pr->dial_flexion, pr->dial_extension);
            if (rc == KB_OK) {
                /* The frame's state across the outage is unknown: the actuator may
                 * have moved, and the cylinder's swing latch cannot be trusted (a
                 * restarted frame starts unlatched, so the rest of a swing would meet
                 * stance damping). Resume at the next gait-cycle boundary, where a run
                 * starts from that state anyway: the slots of the interrupted cycle
                 * are missed (counted), the actuator is brought to the resume sample's
                 * command at the approach speed with the interlocks armed, and the
                 * first sample after the gap is flagged. */
                uint64_t j = k;
                while (j < pr->n && j > 0 && pr->cycle[j] == pr->cycle[j - 1])
                    j++;
                if (j >= pr->n)
                    j = k; /* in the final hold: nothing to protect, resume in place */
                missed += j - k;
                k = j;
                a->have_last = 0;
                rc = move_and_hold(a, pr->position_cmd[k], 0.0, 0, pr->dial_flexion,
                                   pr->dial_extension, 1);
                status_state(KB_DS_RECORDING);
                pacer_restart(&p, k);
                last_sent = pr->position_cmd[k];
                    }
            if (rc != KB_OK) {
                snprintf(a->stop_reason, sizeof a->stop_reason, "%s",
                         rc == KB_EINTR ? "SIGTERM" : rc == KB_EINTERLOCK ? "interlock after a gap"
                                                                          : "frame link lost");
                break;
            }
            continue;
        }
        if (rc != KB_OK) {
            snprintf(a->stop_reason, sizeof a->stop_reason, "frame error");
            break;
        }
        /* Frame clock from run start; after a gap the frame may have restarted its clock,
         * so time continues by the host's measure of the outage instead. */
        if (first || pending_gap) {
            base = m.run_time;
            offset = first ? 0.0 : last_time + fmax(t_host - last_host, 1.0 / a->rate);
        }
        s.time = m.run_time - base + offset;
        s.position_cmd = x; /* what was sent: the plan's sample, or on its way to it */
        s.position = m.position;
        s.force = m.force;
        s.phase = pr->phase[k];
        s.cycle = pr->cycle[k];
        s.host_time = t_host;
        /* Still catching up after an overrun: not the plan's command, so late too. */
        if (x != pr->position_cmd[k])
            late = 1;
        s.flags = (uint16_t)((late ? KB_FLAG_LATE : 0) | (pending_gap ? KB_FLAG_GAP : 0));
        have_sent = 1;
        last_sent = x;
        const char *why = NULL;
        char whybuf[200];
        double terr;
        if (s.flags & (KB_FLAG_LATE | KB_FLAG_GAP))
            trk.relax_until = s.time + TRACK_RELAX_S;
        tracker_push(&trk, m.position_cmd);
        if (m.status & KB_ST_INTERLOCK) {
            snprintf(whybuf, sizeof whybuf, "frame interlock latched (cause bits 0x%04x)",
                     m.interlock);
            why = whybuf;
        } else if (fabs(m.force) > c->force_max_n) {
            snprintf(whybuf, sizeof whybuf, "force %.1f N beyond the limit %.1f N", m.force,
                     c->force_max_n);
            why = whybuf;
        } else if (m.position < c->position_min_m || m.position > c->position_max_m) {
            snprintf(whybuf, sizeof whybuf, "position %.6f m outside [%.6f, %.6f] m", m.position,
                     c->position_min_m, c->position_max_m);
            why = whybuf;
        } else if ((terr = tracking_error(&trk, s.time, m.position)) > c->tracking_error_max_m) {
            snprintf(whybuf, sizeof whybuf, "tracking error %.6f m beyond the limit %.6f m", terr,
                     c->tracking_error_max_m);
            why = whybuf;
        }
        if (why)
            s.flags |= KB_FLAG_INTERLOCK;
        if (!kb_ring_push(&w->ring, &s)) {
            rc = kb_error(KB_EIO, "%s: the recorder cannot keep up (ring of %zu samples full)",
                          c->output, w->ring.mask + 1);
            snprintf(a->stop_reason, sizeof a->stop_reason, "recorder overrun");
            break;
        }
        for (int h = 0; h < kb_nhooks; h++)
            kb_hooks[h].fn(&s, (int)si, kb_hooks[h].ctx);
        samples++;
        if (s.flags & KB_FLAG_LATE)
            late_n++;
        atomic_store(&g_st.samples, samples);
        atomic_store(&g_st.late, late_n);
        atomic_store(&g_st.missed, missed);
        atomic_store(&g_st.cycle, s.cycle);
        atomic_fetch_add(&g_st.total_samples, 1);
        if (s.flags & KB_FLAG_LATE)
            atomic_fetch_add(&g_st.total_late, 1);
        first = 0;
        pending_gap = 0;
        last_time = s.time;
        last_host = t_host;
        k++;
        if (why) {
            snprintf(a->stop_reason, sizeof a->stop_reason, "interlock: %s", why);
            rc = kb_error(KB_EINTERLOCK, "run %s sample %llu: interlock: %s", pr->id,
                          (unsigned long long)k - 1, why);
            break;
        }
    }
    atomic_fetch_add(&g_st.total_missed, missed);
    atomic_fetch_add(&g_st.total_gaps, gaps);
    atomic_store(&g_st.missed, missed);
    stats->late_samples = late_n;
    stats->missed_slots = missed;
    stats->gaps = gaps;
    stats->planned = pr->n;
    stats->stop_reason = a->stop_reason[0] ? a->stop_reason : NULL;
    return rc;
}

/* ---- profile check before any motion ------------------------------------------------ */

/* The stroke and velocity limits a profile must keep: the config's, or the frame's
 * where tighter; what each came from, for the message. */
struct limits {
    double smin, smax, vmax;
    const char *src_s, *src_v;
};

static int profile_limits(const struct acq *a, struct limits *l)
{
    double smin = a->cfg->stroke_min_m, smax = a->cfg->stroke_max_m, vmax = a->cfg->velocity_max_m_s;
    const char *src_s = "config limits", *src_v = "config limits";
    /* The frame's own limits count too, whichever is tighter. */
    if (isfinite(a->finfo.stroke_min) && a->finfo.stroke_min > smin) {
        smin = a->finfo.stroke_min;
        src_s = "the frame's stroke";
    }
    if (isfinite(a->finfo.stroke_max) && a->finfo.stroke_max > 0 && a->finfo.stroke_max < smax) {
        smax = a->finfo.stroke_max;
        src_s = "the frame's stroke";
    }
    if (isfinite(a->finfo.velocity_max) && a->finfo.velocity_max > 0 && a->finfo.velocity_max < vmax) {
        vmax = a->finfo.velocity_max;
        src_v = "the frame's velocity limit";
    }
    if (a->cfg->safe_position_m < smin || a->cfg->safe_position_m > smax)
        return kb_error(KB_ERANGE, "safe position %.6f m is outside the stroke [%.6f, %.6f] m (%s)",
                        a->cfg->safe_position_m, smin, smax, src_s);
    *l = (struct limits){smin, smax, vmax, src_s, src_v};
    return KB_OK;
}

/* One run's profile inside the limits, sampled at the daemon's rate. */
static int check_run(const struct acq *a, const kb_plan_run *r)
{
    struct limits l;
    int rc = profile_limits(a, &l);
    double smin = l.smin, smax = l.smax, vmax = l.vmax;
    const char *src_s = l.src_s, *src_v = l.src_v;
    if (rc != KB_OK)
        return rc;
    if (fabs(r->rate_hz - a->rate) > 1e-9 * a->rate)
        return kb_error(KB_ERANGE, "run %s: profile sampled at %.4f Hz, the daemon runs at "
                        "%.4f Hz", r->id, r->rate_hz, a->rate);
    for (size_t k = 0; k < r->n; k++) {
        double x = r->position_cmd[k];
        if (!isfinite(x) || x < smin || x > smax)
            return kb_error(KB_ERANGE, "run %s sample %zu: position %.6f m is outside the "
                            "stroke [%.6f, %.6f] m (%s): refused before any motion",
                            r->id, k, x, smin, smax, src_s);
        if (k > 0) {
            double v = fabs(x - r->position_cmd[k - 1]) * a->rate;
            if (v > vmax)
                return kb_error(KB_ERANGE, "run %s sample %zu: velocity %.6f m/s is beyond "
                                "%.6f m/s (%s): refused before any motion", r->id, k, v,
                                vmax, src_v);
        }
    }
    return KB_OK;
}

/* Every selected run checked before any motion. The runs' samples are read one at a
 * time (kb_plan_read_index): the daemon's memory does not grow with the plan. */
static int check_profiles(struct acq *a)
{
    struct limits l;
    int rc = profile_limits(a, &l);
    for (size_t i = 0; rc == KB_OK && i < a->nsel; i++) {
        if ((rc = kb_plan_load_run(a->plan, a->sel[i])) == KB_OK)
            rc = check_run(a, &a->plan->runs[a->sel[i]]);
        kb_plan_unload_run(a->plan, a->sel[i]);
    }
    return rc;
}

/* ---- daemon plumbing ----------------------------------------------------------------- */

static int g_ready_fd = -1;      /* --ready-fd */
static int g_parent_fd = -1;     /* daemonized: tell the waiting parent */

static void signal_ready(void)
{
    if (g_ready_fd >= 0) {
        if (write(g_ready_fd, "ready\n", 6) != 6)
            kb_warn("--ready-fd: write failed: %s", strerror(errno));
        close(g_ready_fd);
        g_ready_fd = -1;
    }
    if (g_parent_fd >= 0) {
        unsigned char ok = 0;
        if (write(g_parent_fd, &ok, 1) != 1)
            kb_warn("cannot tell the parent we are ready");
        close(g_parent_fd);
        g_parent_fd = -1;
    }
    sd_notify(0, "READY=1");
}

/* Exit code for the parent when we fail before readiness. */
static void signal_failure(int code)
{
    if (g_parent_fd >= 0) {
        unsigned char c = (unsigned char)code;
        if (write(g_parent_fd, &c, 1) != 1)
            kb_warn("cannot tell the parent we failed");
        close(g_parent_fd);
        g_parent_fd = -1;
    }
}

/* Classic double fork; the original process waits until the daemon is ready (or has
 * failed) and exits with that status, so an init script or a shell knows. */
static int daemonize(void)
{
    int p[2];
    if (pipe(p) < 0)
        return -1;
    pid_t pid = fork();
    if (pid < 0)
        return -1;
    if (pid > 0) {
        unsigned char c = KB_EXIT_FAIL;
        close(p[1]);
        if (read(p[0], &c, 1) != 1)
            c = KB_EXIT_FAIL;
        _exit(c);
    }
    close(p[0]);
    if (setsid() < 0)
        return -1;
    pid = fork();
    if (pid < 0)
        return -1;
    if (pid > 0)
        _exit(0);
    g_parent_fd = p[1];
    int fd = open("/dev/null", O_RDWR);
    if (fd >= 0) {
        dup2(fd, 0);
        dup2(fd, 1);
        dup2(fd, 2);
        if (fd > 2)
            close(fd);
    }
    umask(022);
    return 0;
}

static int g_pid_fd = -1;
static char g_pid_path[KB_CONFIG_PATH_MAX];

static int write_pidfile(const char *path)
{
    char buf[32];
    int fd = open(path, O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0) {
        kb_err("pidfile %s: %s", path, strerror(errno));
        return -1;
    }
    if (flock(fd, LOCK_EX | LOCK_NB) < 0) {
        ssize_t n = read(fd, buf, sizeof buf - 1);
        buf[n > 0 ? n : 0] = 0;
        kb_err("pidfile %s is locked: kneebenchd already runs (pid %s)", path,
               strtok(buf, "\n") ? buf : "?");
        close(fd);
        return -1;
    }
    int n = snprintf(buf, sizeof buf, "%d\n", (int)getpid());
    if (ftruncate(fd, 0) < 0 || write(fd, buf, (size_t)n) != n) {
        kb_err("pidfile %s: %s", path, strerror(errno));
        close(fd);
        return -1;
    }
    g_pid_fd = fd;
    snprintf(g_pid_path, sizeof g_pid_path, "%s", path);
    return 0;
}

static void remove_pidfile(void)
{
    if (g_pid_fd >= 0) {
        unlink(g_pid_path);
        close(g_pid_fd);
        g_pid_fd = -1;
    }
}

static void usage(FILE *out)
{
    fprintf(out,
            "usage: kneebenchd [OPTIONS]\n"
            "Drive the load frame through the test plan and record the campaign (kneebenchd(8)).\n\n"
            "  -c, --config FILE     configuration file (default: built-in defaults)\n"
            "  -f, --foreground      do not detach (systemd, tests)\n"
            "      --ready-fd FD     write \"ready\\n\" to FD once recording can start\n"
            "      --lockstep        the frame is lockstep: do not pace on wall time\n"
            "      --no-pause        never wait for the operator between dial settings\n"
            "      --frame HOST:PORT the frame's Modbus TCP address\n"
            "      --plan FILE       the plan from kneebench profile\n"
            "  -o, --out FILE        the campaign file to write (must not exist, or be empty)\n"
            "      --overwrite       replace the campaign file if it exists (its runs are lost)\n"
            "      --meta KEY=VALUE  specimen/test metadata for the file, over the config's\n"
            "                        specimen/test groups (kneebench-file(5))\n"
            "      --runs ID,ID...   record only these runs\n"
            "      --run-dir DIR     where the status socket lives\n"
            "      --pidfile FILE    write the pid there (locked while running)\n"
            "      --log FILE        log to FILE (reopened on SIGHUP)\n"
            "      --log-level L     error|warn|info|debug\n"
            "      --summary FILE    at the end, write a table of the runs recorded\n"
            "      --http ADDR       serve the live view on ADDR (HOST:PORT, loopback; port 0:\n"
            "                        any free port, logged)\n"
            "  -h, --help, --version\n\n"
            "Exit: 0 campaign complete, 1 failure (I/O, disk full), 2 usage or config (also:\n"
            "the campaign file exists), 3 bad plan or profile refused, 4 frame unreachable or\n"
            "lost, 5 interlock, 6 stopped by SIGTERM/SIGINT.\n");
}

/* Is there room for one more run? HDF5 cannot be relied on when the disk fills while
 * a run's metadata is being written (the half-written header may be lost for good), so
 * the daemon stops cleanly before a run that might not fit: free space and the file size
 * limit (ulimit -f) must leave room for the run at a generous 300 bytes a sample (SWMR
 * flushes rewrite partial chunks; lockstep campaigns take about 30) plus 256 KiB. A disk
 * that fills faster than that during a run is still caught by the failing flush. */
static int space_short(const char *path, size_t n, char *msg, size_t len)
{
    unsigned long long need = 300ULL * n + 256ULL * 1024, size = 0;
    struct stat st;
    struct statvfs v;
    struct rlimit rl;
    if (stat(path, &st) == 0)
        size = (unsigned long long)st.st_size;
    if (statvfs(path, &v) == 0) {
        unsigned long long avail = (unsigned long long)v.f_bavail * v.f_frsize;
        if (avail < need) {
            snprintf(msg, len, "%llu bytes free where %.1024s lives, the next run needs up to %llu",
                     avail, path, need);
            return 1;
        }
    }
    if (getrlimit(RLIMIT_FSIZE, &rl) == 0 && rl.rlim_cur != RLIM_INFINITY &&
        size + need > (unsigned long long)rl.rlim_cur) {
        snprintf(msg, len, "file size limit %llu bytes (ulimit -f), %.1024s has %llu, the next run "
                 "needs up to %llu", (unsigned long long)rl.rlim_cur, path, size, need);
        return 1;
    }
    return 0;
}

struct run_summary {
    size_t run;
    char status[16];
    uint64_t samples;
    kb_record_stats st;
};

/* The table kneebench demo shows: one line per run recorded, then the totals. */
static void write_summary(const char *path, const struct acq *a, const struct run_summary *rs,
                          size_t n)
{
    FILE *f = !strcmp(path, "-") ? stdout : fopen(path, "w");
    unsigned long long ts = 0, tl = 0, tm = 0, tg = 0;
    if (!f) {
        kb_err("summary %s: %s", path, strerror(errno));
        return;
    }
    fprintf(f, "%-4s %-18s %-10s %8s %8s %6s %7s %5s\n", "#", "run", "status", "samples",
            "planned", "late", "missed", "gaps");
    for (size_t i = 0; i < n; i++) {
        const kb_plan_run *pr = &a->plan->runs[rs[i].run];
        fprintf(f, "%-4zu %-18s %-10s %8llu %8zu %6llu %7llu %5llu\n", i + 1, pr->id, rs[i].status,
                (unsigned long long)rs[i].samples, pr->n, (unsigned long long)rs[i].st.late_samples,
                (unsigned long long)rs[i].st.missed_slots, (unsigned long long)rs[i].st.gaps);
        ts += rs[i].samples;
        tl += rs[i].st.late_samples;
        tm += rs[i].st.missed_slots;
        tg += rs[i].st.gaps;
    }
    fprintf(f, "runs %zu of %zu, samples %llu, late %llu, missed %llu, gaps %llu, file %s\n", n,
            a->nsel, ts, tl, tm, tg, a->cfg->output);
    if (f != stdout)
        fclose(f);
}

static int select_runs(struct acq *a, char *const *ids, size_t nids)
{
    a->sel = calloc(a->plan->nruns ? a->plan->nruns : 1, sizeof *a->sel);
    if (!a->sel)
        return kb_error(KB_ENOMEM, "out of memory");
    if (!nids) {
        for (size_t i = 0; i < a->plan->nruns; i++)
            a->sel[i] = i;
        a->nsel = a->plan->nruns;
        return KB_OK;
    }
    /* In plan order, whatever order they were given in. */
    for (size_t j = 0; j < nids; j++) {
        size_t i;
        for (i = 0; i < a->plan->nruns; i++)
            if (!strcmp(a->plan->runs[i].id, ids[j]))
                break;
        if (i == a->plan->nruns)
            return kb_error(KB_ENOENT, "run %s is not in the plan", ids[j]);
    }
    for (size_t i = 0; i < a->plan->nruns; i++)
        for (size_t j = 0; j < nids; j++)
            if (!strcmp(a->plan->runs[i].id, ids[j])) {
                a->sel[a->nsel++] = i;
                break;
            }
    return KB_OK;
}

/* The campaign's specimen/test metadata: the config's specimen/test groups, then
 * --meta over them (kb_meta.h); written into the file before the first run. */
static int campaign_meta(const char *config_path, const char *const *kv, size_t nkv, kb_meta **out)
{
    kb_meta *m = kb_meta_new();
    int rc = m ? KB_OK : kb_error(KB_ENOMEM, "out of memory");
    if (rc == KB_OK && config_path)
        rc = kb_config_read_meta(config_path, m);
    for (size_t i = 0; rc == KB_OK && i < nkv; i++)
        if ((rc = kb_meta_set_kv(m, kv[i])) != KB_OK)
            kb_error_prefix(rc, "--meta: ");
    if (rc) {
        kb_meta_free(m);
        m = NULL;
    }
    *out = m;
    return rc;
}

int main(int argc, char **argv)
{
    static kb_config cfg;
    struct acq a = {0};
    struct writer w = {0};
    const char *config_path = NULL, *runs_arg = NULL;
    char *ovr_frame = NULL, *ovr_plan = NULL, *ovr_out = NULL, *ovr_rundir = NULL;
    char *ovr_pid = NULL, *ovr_log = NULL, *ovr_level = NULL, *summary_path = NULL;
    const char *http_listen = NULL;
    int foreground = 0, lockstep = 0, overwrite = 0, rc, code = KB_EXIT_OK;
    const char **ids_p = NULL;
    int h5_broken = 0; /* a write to the campaign file failed (disk full) */
    struct run_summary *summ = NULL;
    size_t nsumm = 0;
    enum { O_READY = 256, O_LOCKSTEP, O_NOPAUSE, O_FRAME, O_PLAN, O_RUNS, O_RUNDIR, O_PID, O_LOG,
           O_LEVEL, O_VERSION, O_SUMMARY, O_HTTP, O_OVERWRITE, O_META };
    static const struct option opts[] = {
        {"config", required_argument, 0, 'c'}, {"foreground", no_argument, 0, 'f'},
        {"ready-fd", required_argument, 0, O_READY}, {"lockstep", no_argument, 0, O_LOCKSTEP},
        {"no-pause", no_argument, 0, O_NOPAUSE}, {"frame", required_argument, 0, O_FRAME},
        {"plan", required_argument, 0, O_PLAN}, {"out", required_argument, 0, 'o'},
        {"runs", required_argument, 0, O_RUNS}, {"run-dir", required_argument, 0, O_RUNDIR},
        {"pidfile", required_argument, 0, O_PID}, {"log", required_argument, 0, O_LOG},
        {"log-level", required_argument, 0, O_LEVEL}, {"help", no_argument, 0, 'h'},
        {"summary", required_argument, 0, O_SUMMARY}, {"http", required_argument, 0, O_HTTP},
        {"version", no_argument, 0, O_VERSION}, {"overwrite", no_argument, 0, O_OVERWRITE},
        {"meta", required_argument, 0, O_META}, {0, 0, 0, 0}};
    const char *metas[64]; /* --meta, over the config's specimen/test (campaign_meta) */
    size_t nmeta = 0;
    kb_meta *meta_cli = NULL;

    kb_log_init(argv[0], KB_LOG_INFO);
    int o;
    while ((o = getopt_long(argc, argv, "c:fo:h", opts, NULL)) != -1) {
        switch (o) {
        case 'c': config_path = optarg; break;
        case 'f': foreground = 1; break;
        case O_READY: g_ready_fd = atoi(optarg); break;
        case O_LOCKSTEP: lockstep = 1; break;
        case O_NOPAUSE: a.no_pause = 1; break;
        case O_FRAME: ovr_frame = optarg; break;
        case O_PLAN: ovr_plan = optarg; break;
        case 'o': ovr_out = optarg; break;
        case O_RUNS: runs_arg = optarg; break;
        case O_RUNDIR: ovr_rundir = optarg; break;
        case O_PID: ovr_pid = optarg; break;
        case O_LOG: ovr_log = optarg; break;
        case O_LEVEL: ovr_level = optarg; break;
        case O_SUMMARY: summary_path = optarg; break;
        case O_HTTP: http_listen = optarg; break;
        case O_OVERWRITE: overwrite = 1; break;
        case O_META:
            if (nmeta == sizeof metas / sizeof metas[0]) {
                kb_err("--meta: at most %zu", nmeta);
                return KB_EXIT_USAGE;
            }
            metas[nmeta++] = optarg;
            break;
        case 'h': usage(stdout); return KB_EXIT_OK;
        case O_VERSION: kb_cli_version("kneebenchd"); return KB_EXIT_OK;
        default: usage(stderr); return KB_EXIT_USAGE;
        }
    }
    if (optind < argc) {
        kb_err("unexpected argument '%s'", argv[optind]);
        usage(stderr);
        return KB_EXIT_USAGE;
    }
    if (http_listen) {
        char host[128];
        unsigned port;
        if ((rc = kb_live_parse_listen(http_listen, host, sizeof host, &port)) != KB_OK) {
            kb_err("%s", kb_strerror(rc));
            return KB_EXIT_USAGE;
        }
    }
    if (g_ready_fd >= 0 && fcntl(g_ready_fd, F_GETFD) < 0) {
        kb_err("--ready-fd %d is not an open file descriptor", g_ready_fd);
        return KB_EXIT_USAGE;
    }

    kb_config_defaults(&cfg);
    if (!getenv("KNEEBENCHD_SYSTEM_RUNDIR") && geteuid() != 0) {
        /* /run/kneebench is root's; others get a directory of their own. */
        const char *x = getenv("XDG_RUNTIME_DIR");
        snprintf(cfg.run_dir, sizeof cfg.run_dir, "%s/kneebench", x && *x ? x : "/tmp");
    }
    if (config_path && (rc = kb_config_read(config_path, &cfg)) != KB_OK) {
        kb_err("%s", kb_strerror(rc));
        return rc == KB_ENOENT ? KB_EXIT_USAGE : KB_EXIT_USAGE;
    }
    /* Checked now, so a typo stops the daemon before the frame is touched; read again
     * where it is written (nothing held across the early exits between). */
    if ((rc = campaign_meta(config_path, metas, nmeta, &meta_cli)) != KB_OK) {
        kb_err("%s", kb_strerror(rc));
        return KB_EXIT_USAGE;
    }
    kb_meta_free(meta_cli);
    if (ovr_frame) {
        char *colon = strrchr(ovr_frame, ':');
        if (colon) {
            *colon = 0;
            cfg.frame_port = atoi(colon + 1);
        }
        snprintf(cfg.frame_address, sizeof cfg.frame_address, "%s", ovr_frame);
        if (cfg.frame_port <= 0 || cfg.frame_port > 65535) {
            kb_err("--frame: bad port in '%s'", ovr_frame);
            return KB_EXIT_USAGE;
        }
    }
#define OVR(field, v) if (v) snprintf(cfg.field, sizeof cfg.field, "%s", v)
    OVR(plan, ovr_plan);
    OVR(output, ovr_out);
    OVR(run_dir, ovr_rundir);
    OVR(pid_file, ovr_pid);
    OVR(log_file, ovr_log);
    OVR(log_level, ovr_level);
    if (lockstep)
        cfg.frame_lockstep = 1;
    if ((rc = kb_config_check(&cfg)) != KB_OK) {
        kb_err("%s", kb_strerror(rc));
        return KB_EXIT_USAGE;
    }
    /* The campaign file is created anew (truncated): an existing one holds recorded
     * runs, so it is replaced only when asked, before anything moves. An empty file
     * (mktemp) holds nothing and is taken as it is. */
    struct stat out_st;
    if (!overwrite && lstat(cfg.output, &out_st) == 0 && (!S_ISREG(out_st.st_mode) || out_st.st_size > 0)) {
        kb_err("campaign file %s already exists; not overwriting it (its runs would be lost): "
               "give another file with -o/--out (or output in the configuration), move it away, "
               "or pass --overwrite to replace it", cfg.output);
        return KB_EXIT_USAGE;
    }
    kb_log_set_level((enum kb_log_level)kb_log_parse_level(cfg.log_level));
    if (!foreground && !cfg.log_file[0]) {
        /* Detached, stderr goes nowhere: log next to the status socket. */
        if (snprintf(cfg.log_file, sizeof cfg.log_file, "%.1000s/kneebenchd.log", cfg.run_dir) >=
            (int)sizeof cfg.log_file) {
            kb_err("run directory path too long: %s", cfg.run_dir);
            return KB_EXIT_USAGE;
        }
    }
    if (mkdir(cfg.run_dir, 0755) < 0 && errno != EEXIST) {
        kb_err("run directory %s: %s", cfg.run_dir, strerror(errno));
        return KB_EXIT_FAIL;
    }
    if (cfg.log_file[0] && kb_log_open(cfg.log_file) < 0) {
        kb_err("log file %s: %s", cfg.log_file, strerror(errno));
        return KB_EXIT_FAIL;
    }

    /* The plan and which runs. */
    char *ids[KB_CONFIG_MAX_RUNS];
    size_t nids = 0;
    char *runs_copy = runs_arg ? strdup(runs_arg) : NULL;
    if (runs_copy) {
        for (char *t = strtok(runs_copy, ","); t && nids < KB_CONFIG_MAX_RUNS; t = strtok(NULL, ","))
            ids[nids++] = t;
    } else
        for (size_t i = 0; i < cfg.nruns; i++)
            ids[nids++] = cfg.runs[i];
    if ((rc = kb_plan_read_index(cfg.plan, &a.plan)) != KB_OK) {
        kb_err("plan: %s", kb_strerror(rc));
        return rc == KB_ENOENT ? KB_EXIT_USAGE : kb_exit_code(rc);
    }
    if ((rc = select_runs(&a, ids, nids)) != KB_OK) {
        kb_err("%s", kb_strerror(rc));
        return KB_EXIT_USAGE;
    }
    a.cfg = &cfg;
    a.rate = cfg.rate_hz;
    a.period_s = 1.0 / cfg.rate_hz;
    a.interactive = foreground && isatty(0);

    if (!foreground && daemonize() < 0) {
        kb_err("cannot detach: %s", strerror(errno));
        return KB_EXIT_FAIL;
    }
    if (cfg.pid_file[0] && write_pidfile(cfg.pid_file) < 0) {
        signal_failure(KB_EXIT_FAIL);
        return KB_EXIT_FAIL;
    }
    struct sigaction sa = {0};
    sa.sa_handler = on_stop;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    sa.sa_handler = on_hup;
    sigaction(SIGHUP, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);
    /* A file size limit (ulimit -f) then fails the write with EFBIG, reported like a
     * full disk, instead of killing the daemon with the samples in flight. */
    signal(SIGXFSZ, SIG_IGN);

    /* The frame: connect (retrying within give_up_s), learn what it is. */
    double t_conn = now_mono(), wait = cfg.reconnect_initial_s;
    int tries = 0;
    for (;;) {
        tries++;
        rc = kb_link_open(cfg.frame_address, cfg.frame_port, cfg.frame_unit_id, cfg.frame_timeout_s,
                          cfg.register_base, &a.link);
        if (rc != KB_ELINK || atomic_load(&g_stop) || now_mono() - t_conn >= cfg.reconnect_give_up_s)
            break;
        struct timespec nap = {(time_t)wait, (long)((wait - floor(wait)) * 1e9)};
        nanosleep(&nap, NULL);
        wait = fmin(wait * 2, cfg.reconnect_max_s);
    }
    if (rc == KB_OK)
        rc = kb_link_read_info(a.link, &a.finfo);
    if (rc != KB_OK) {
        if (rc == KB_ELINK)
            kb_err("frame unreachable after %d attempts in %.1f s: %s", tries,
                   now_mono() - t_conn, kb_strerror(rc));
        else
            kb_err("frame: %s", kb_strerror(rc));
        code = rc == KB_ELINK ? KB_EXIT_FRAME : kb_exit_code(rc);
        goto out_early;
    }
    a.lockstep = cfg.frame_lockstep || a.finfo.clock_mode == KB_CLOCK_LOCKSTEP;
    a.emulator = cfg.frame_kind == KB_FRAME_EMULATOR; /* auto: from the first status word */
    {
        kb_frame_meas m;
        /* ENABLE clear: the servo holds; this only reads the status word and position. */
        if ((rc = exchange(&a, 0, 0.0, &m)) != KB_OK) {
            kb_err("frame: %s", kb_strerror(rc));
            code = rc == KB_ELINK ? KB_EXIT_FRAME : kb_exit_code(rc);
            goto out_early;
        }
        if (cfg.frame_kind == KB_FRAME_AUTO)
            a.emulator = (m.status & KB_ST_EMULATOR) != 0;
        if (m.status & KB_ST_LOCKSTEP)
            a.lockstep = 1;
    }
    if (fabs(a.finfo.rate_hz - cfg.rate_hz) > 1e-3 * cfg.rate_hz && a.finfo.rate_hz > 0)
        kb_warn("the frame reports %.3f Hz, the daemon paces at %.3f Hz", a.finfo.rate_hz,
                cfg.rate_hz);
    kb_info("frame %s:%d: %s, %s clock, stroke [%.4f, %.4f] m, velocity limit %.3f m/s",
            cfg.frame_address, cfg.frame_port, a.emulator ? "emulator" : "hardware",
            a.lockstep ? "lockstep" : "real-time", a.finfo.stroke_min, a.finfo.stroke_max,
            a.finfo.velocity_max);
    if ((rc = check_profiles(&a)) != KB_OK) {
        kb_err("%s", kb_strerror(rc));
        code = KB_EXIT_DATA;
        goto out_early;
    }
    if ((rc = kb_link_set_safe_position(a.link, cfg.safe_position_m)) != KB_OK) {
        kb_err("frame: %s", kb_strerror(rc));
        code = kb_exit_code(rc);
        goto out_early;
    }

    /* The campaign file, the writer, the status socket. */
    if ((rc = kb_record_open(cfg.output, &a.plan->geom, 1, &w.rec)) != KB_OK) {
        kb_err("%s", kb_strerror(rc));
        code = KB_EXIT_FAIL;
        goto out_early;
    }
    if ((rc = campaign_meta(config_path, metas, nmeta, &meta_cli)) == KB_OK)
        rc = kb_record_write_meta(w.rec, meta_cli);
    kb_meta_free(meta_cli);
    if (rc != KB_OK) {
        kb_err("%s", kb_strerror(rc));
        code = KB_EXIT_FAIL;
        goto out_early;
    }
    kb_record_set_flush_interval(w.rec, cfg.flush_interval_s);
    /* In real time a flush holds a fraction of a chunk, which compressing would redo at
     * every flush: the recorder compresses at run end instead (kb_record.h). In
     * lockstep a flush holds thousands of samples: compressed as they come. */
    kb_record_set_compress_live(w.rec, a.lockstep);
    w.flush_s = cfg.flush_interval_s;
    pthread_mutex_init(&w.lock, NULL);
    sem_init(&w.drained, 0, 0);
    sem_init(&w.kick, 0, 0);
    /* 2^17 samples: six minutes at 361.4 Hz before a stalled disk stops a run. */
    if (kb_ring_init(&w.ring, 17) < 0) {
        kb_err("out of memory");
        code = KB_EXIT_FAIL;
        goto out_early;
    }
    {
        sigset_t all, old;
        sigfillset(&all);
        pthread_sigmask(SIG_BLOCK, &all, &old);
        rc = pthread_create(&w.thread, NULL, writer_main, &w);
        pthread_sigmask(SIG_SETMASK, &old, NULL);
        if (rc) {
            kb_err("cannot start the writer thread: %s", strerror(rc));
            code = KB_EXIT_FAIL;
            goto out_early;
        }
    }
    a.w = &w;

    if (http_listen && live_start(http_listen, a.nsel) < 0) {
        code = KB_EXIT_USAGE;
        goto out_stop_writer;
    }
    ids_p = calloc(a.nsel ? a.nsel : 1, sizeof *ids_p);
    if (!ids_p) {
        kb_err("out of memory");
        code = KB_EXIT_FAIL;
        goto out_stop_writer;
    }
    for (size_t i = 0; i < a.nsel; i++)
        ids_p[i] = a.plan->runs[a.sel[i]].id;
    g_st.run_ids = ids_p;
    g_st.nruns = (int)a.nsel;
    atomic_store(&g_st.run_index, -1);
    snprintf(g_st.output, sizeof g_st.output, "%s", cfg.output);
    snprintf(g_st.frame, sizeof g_st.frame, "%s:%d", cfg.frame_address, cfg.frame_port);
    g_st.lockstep = a.lockstep;
    g_st.emulator = a.emulator;
    g_st.progress_interval_s = a.lockstep ? 1.0 : 2.0;
    char sock[KB_CONFIG_PATH_MAX + 32];
    snprintf(sock, sizeof sock, "%s/%s", cfg.run_dir, KB_STATUS_SOCKET);
    if (kb_dstatus_start(&g_st, sock) < 0) {
        code = KB_EXIT_FAIL;
        goto out_stop_writer;
    }
    if (!a.lockstep) {
        /* Best effort: a real-time priority for the loop shortens wake-up latency (the
         * other threads were created before and keep the normal policy). Reset on fork:
         * the recorder's compaction at run end is a forked child that copies and
         * compresses the campaign for tens to hundreds of ms, and at this priority it
         * would hold its CPU against every normal process (a 10 ms probe at SCHED_FIFO
         * 30 saw a 28 ms stall at a run end). sched_setscheduler(0, ...) sets the
         * calling thread only, as pthread_setschedparam would. */
        struct sched_param sp = {.sched_priority = 50};
        if (sched_setscheduler(0, SCHED_FIFO | SCHED_RESET_ON_FORK, &sp) != 0)
            kb_debug("no SCHED_FIFO for the acquisition loop (not permitted): normal priority");
    }
    kb_info("ready: %zu runs from %s into %s; status: kneebench status --socket %s", a.nsel,
            cfg.plan, cfg.output, sock);
    signal_ready();

    /* The campaign. */
    int prev_f = -1, prev_e = -1;
    summ = calloc(a.nsel ? a.nsel : 1, sizeof *summ);
    if (!summ) {
        kb_err("out of memory");
        code = KB_EXIT_FAIL;
        goto out_stop_writer;
    }
    enum run_end end = RUN_COMPLETE;
    for (size_t si = 0; si < a.nsel && end == RUN_COMPLETE; si++) {
        const kb_plan_run *pr = &a.plan->runs[a.sel[si]];
        kb_record_stats stats = {0};
        /* The status names this run from its approach on: its counters start there too,
         * not with the previous run's. */
        atomic_store(&g_st.samples, 0);
        atomic_store(&g_st.late, 0);
        atomic_store(&g_st.missed, 0);
        atomic_store(&g_st.gaps, 0);
        atomic_store(&g_st.flushed, 0);
        atomic_store(&g_st.planned, pr->n);
        atomic_store(&g_st.cycle, 0);
        atomic_store(&g_st.run_index, (int)si);
        atomic_store(&g_st.dial_flexion, pr->dial_flexion);
        atomic_store(&g_st.dial_extension, pr->dial_extension);
        a.stop_reason[0] = 0;
        /* This run's samples, checked again: the file could have changed since. */
        if ((rc = kb_plan_load_run(a.plan, a.sel[si])) != KB_OK ||
            (rc = check_run(&a, pr)) != KB_OK)
            goto run_failed_before;
        if (a.emulator) {
            if ((rc = kb_link_set_dials(a.link, pr->dial_flexion, pr->dial_extension)) != KB_OK)
                goto run_failed_before;
        }
        status_state(KB_DS_APPROACH);
        int operator_wait = !a.emulator && cfg.pause_operator && !a.no_pause &&
                            (pr->dial_flexion != prev_f || pr->dial_extension != prev_e);
        if (operator_wait) {
            status_state(KB_DS_OPERATOR);
            atomic_store(&g_st.continue_request, 0);
            kb_warn("set the dials to flexion %d, extension %d for run %zu of %zu (%s), then "
                    "confirm: kneebench status --continue%s", pr->dial_flexion,
                    pr->dial_extension, si + 1, a.nsel, pr->id,
                    a.interactive ? " or press Enter" : "");
            if (a.interactive) {
                fprintf(stderr, "Set the dials to F%03d E%03d and press Enter: ", pr->dial_flexion,
                        pr->dial_extension);
                fflush(stderr);
            }
            sd_notifyf(0, "STATUS=waiting for the operator: dials F%03d E%03d", pr->dial_flexion,
                       pr->dial_extension);
        }
        rc = move_and_hold(&a, pr->position_cmd[0], si == 0 ? 0.1 : cfg.settle_s, operator_wait,
                           pr->dial_flexion, pr->dial_extension, 1);
        if (rc == KB_OK && operator_wait) {
            status_state(KB_DS_APPROACH);
            kb_info("operator confirmed the dials F%03d E%03d", pr->dial_flexion, pr->dial_extension);
        }
        prev_f = pr->dial_flexion;
        prev_e = pr->dial_extension;
    run_failed_before:
        if (rc != KB_OK) {
            end = rc == KB_EINTR ? RUN_STOPPED : rc == KB_EINTERLOCK ? RUN_INTERLOCK
                  : rc == KB_ELINK ? RUN_LINK : RUN_OTHER;
            if (rc != KB_EINTR)
                kb_err("before run %s: %s", pr->id, kb_strerror(rc));
            code = rc == KB_EINTR ? KB_EXIT_STOPPED : kb_exit_code(rc);
            break;
        }

        char spacemsg[2200];
        if (space_short(cfg.output, pr->n, spacemsg, sizeof spacemsg)) {
            kb_err("disk full: %s; stopping before run %s (%s is closed properly, %zu runs "
                   "in it)", spacemsg, pr->id, cfg.output, si);
            code = KB_EXIT_FAIL;
            end = RUN_IO;
            break;
        }
        /* The recorder belongs to main until the writer is told a run is open. */
        pthread_mutex_lock(&w.lock);
        kb_run_info info = {0};
        snprintf(info.id, sizeof info.id, "%s", pr->id);
        info.dial_flexion = pr->dial_flexion;
        info.dial_extension = pr->dial_extension;
        snprintf(info.cadence, sizeof info.cadence, "%s", pr->cadence);
        info.cycle_period_s = pr->cycle_period_s;
        info.rate_hz = pr->rate_hz;
        info.cycles = pr->cycles;
        kb_record_iso8601(info.started, sizeof info.started);
        rc = kb_record_run_begin(w.rec, &info);
        pthread_mutex_unlock(&w.lock);
        if (rc != KB_OK) {
            writer_lost(&w, kb_strerror(rc), cfg.output);
            h5_broken = 1;
            code = KB_EXIT_FAIL;
            end = RUN_IO;
            break;
        }
        kb_live_run_begin(g_live, &info, (int)si + 1, pr->n);
        kb_info("run %zu of %zu: %s (dials F%03d E%03d, %s, %zu samples)", si + 1, a.nsel, pr->id,
                pr->dial_flexion, pr->dial_extension, pr->cadence, pr->n);
        atomic_store(&w.active, 1);
        rc = run_one(&a, si, &stats);
        writer_drain(&w);
        atomic_store(&w.active, 0);
        const char *status = "complete";
        if (rc != KB_OK) {
            status = "aborted";
            end = rc == KB_EINTR ? RUN_STOPPED : rc == KB_EINTERLOCK ? RUN_INTERLOCK
                  : rc == KB_ELINK ? RUN_LINK : rc == KB_EIO ? RUN_IO : RUN_OTHER;
            code = rc == KB_EINTR ? KB_EXIT_STOPPED : kb_exit_code(rc);
            if (rc == KB_EINTR)
                kb_warn("run %s: stopped by %s; run marked aborted", pr->id, a.stop_reason);
            else
                kb_err("run %s: %s; run marked aborted", pr->id, kb_strerror(rc));
        }
        pthread_mutex_lock(&w.lock);
        if (atomic_load(&w.failed)) {
            /* The file cannot take more: leave it for kneebench recover. */
            writer_lost(&w, w.errmsg, cfg.output);
            h5_broken = 1;
            code = KB_EXIT_FAIL;
            end = RUN_IO;
        } else if ((rc = kb_record_run_end(w.rec, status, &stats)) != KB_OK) {
            writer_lost(&w, kb_strerror(rc), cfg.output);
            h5_broken = 1;
            code = KB_EXIT_FAIL;
            end = RUN_IO;
        } else {
            struct run_summary *rs = &summ[nsumm++];
            rs->run = a.sel[si];
            snprintf(rs->status, sizeof rs->status, "%s", status);
            rs->samples = atomic_load(&g_st.samples);
            rs->st = stats;
            kb_info("run %zu of %zu: %s %s: %llu samples of %llu planned, %llu late, %llu missed, "
                    "%llu gaps", si + 1, a.nsel, pr->id, status,
                    (unsigned long long)atomic_load(&g_st.samples), (unsigned long long)pr->n,
                    (unsigned long long)stats.late_samples, (unsigned long long)stats.missed_slots,
                    (unsigned long long)stats.gaps);
        }
        pthread_mutex_unlock(&w.lock);
        live_run_end(status, atomic_load(&g_st.samples), &stats);
        kb_plan_unload_run(a.plan, a.sel[si]);
    }

    /* Whatever happened, the frame goes to its safe position if we can reach it. */
    if (end != RUN_LINK) {
        int src = go_safe(&a);
        if (src != KB_OK)
            kb_err("could not send the frame to the safe position: %s", kb_strerror(src));
    }
    status_state(KB_DS_DONE);
    if (end == RUN_COMPLETE)
        kb_info("campaign complete: %zu runs, %llu samples, %llu late, %llu missed, %llu gaps -> %s",
                a.nsel, (unsigned long long)atomic_load(&g_st.total_samples),
                (unsigned long long)atomic_load(&g_st.total_late),
                (unsigned long long)atomic_load(&g_st.total_missed),
                (unsigned long long)atomic_load(&g_st.total_gaps), cfg.output);
    kb_dstatus_stop(&g_st);
    if (summary_path)
        write_summary(summary_path, &a, summ, nsumm);

out_stop_writer:
    atomic_store(&w.quit, 1);
    sem_post(&w.kick);
    pthread_join(w.thread, NULL);
    if (w.rec && (rc = kb_record_close(w.rec)) != KB_OK) {
        kb_err("%s", kb_strerror(rc));
        code = KB_EXIT_FAIL;
    }
    w.rec = NULL;
    kb_ring_destroy(&w.ring);
    free(ids_p);
    free(summ);
out_early:
    kb_live_stop(g_live); /* open pages get the last status and an end event */
    g_live = NULL;
    if (code != KB_EXIT_OK)
        signal_failure(code);
    if (w.rec)
        kb_record_close(w.rec);
    kb_link_free(a.link);
    kb_plan_free(a.plan);
    free(a.sel);
    free(runs_copy);
    remove_pidfile();
    sd_notify(0, "STOPPING=1");
    kb_log_finish();
    /* After a failed write HDF5 keeps a half-closed file that its exit-time cleanup
     * crashes on (1.10.8); nothing is left to write, so leave without it. */
    if (h5_broken)
        _exit(code);
    return code;
}
