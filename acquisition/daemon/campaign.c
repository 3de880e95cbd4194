/* campaign.c — the runs: the profile check before any motion, each run's approach and
 * recording, and one mapping from how a run ended to the daemon's exit status
 * (end_status). */
#include "daemon.h"
#include "kb_cli.h"
#include "kb_error.h"
#include "kb_log.h"

#include <errno.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <systemd/sd-daemon.h>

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

/* ---- live view (--http; acquisition/live.h, kneebenchd(8) LIVE VIEW) ---------------- */

/* The web side only reads what these calls store; they never block (live.h). */
static void live_hook(const kb_sample *s, int run_index, void *ctx)
{
    (void)run_index;
    kb_live_gaps_missed(ctx, atomic_load(&g_st.gaps), atomic_load(&g_st.missed));
    kb_live_sample(ctx, s->time, s->position_cmd, s->position, s->force, s->cycle, s->flags,
                   NULL);
}

int live_start(const char *listen, int allow_remote, size_t nruns)
{
    kb_live_options lo = {.listen = listen, .allow_remote = allow_remote};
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
    if (st->stop_reason && (!strncmp(st->stop_reason, "interlock", 9) || !strncmp(st->stop_reason, "alarm", 5)))
        kb_live_interlock(g_live, st->stop_reason);
    kb_live_run_end(g_live, status, &c);
}

int select_runs(struct acq *a, char *const *ids, size_t nids)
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

/* ---- a run resumed after a pause (kneebenchd(8) ALARMS) -------------------------- */

/* The durability run resumed after a pause of selected run g_resume_si: the plan's run
 * from its first cycle not recorded whole on (first_cycle moved on, fewer cycles, its id
 * the plan's with _rN), the rest of the campaign as planned. */
static kb_plan_run g_resume;
static size_t g_resume_si = (size_t)-1;
static int g_resumes; /* of the plan run being resumed */
/* How the last run ended: samples stored, the slot of the last one. */
static uint64_t g_end_samples, g_end_slot;
static size_t g_summ_cap; /* room in the campaign's run summaries */

static const kb_plan_run *plan_run(const struct acq *a, size_t si)
{
    return si == g_resume_si ? &g_resume : &a->plan->runs[a->sel[si]];
}

/* The cycles of run pr recorded whole when it ended after `samples` samples, the last at
 * slot `slot`: every cycle before the last sample's (that one was cut short unless the
 * run reached its end hold). kb_trend.c leaves the same cycle out of a run that did not
 * complete, so the durability's cycles are each recorded whole once. */
static int cycles_done(const kb_plan_run *pr, uint64_t samples, uint64_t slot)
{
    if (samples == 0)
        return 0;
    int32_t c = kb_plan_cycle_of(pr, slot);
    if (c >= 0)
        return c;
    return pr->rep && slot < pr->hold_n ? 0 : pr->cycles;
}

/* After a pause of selected run si: the rest of it as the next run, when it is a
 * durability run with cycles left; 0 when there is nothing to resume (a plain run,
 * whose samples are arrays, goes on with the next run of the plan). */
static int resume_setup(const struct acq *a, size_t si)
{
    const kb_plan_run *pr = plan_run(a, si), *orig = &a->plan->runs[a->sel[si]];
    int done = cycles_done(pr, g_end_samples, g_end_slot);
    if (!pr->rep || done >= pr->cycles)
        return 0;
    kb_plan_run r = *pr;
    r.first_cycle += done;
    r.cycles -= done;
    r.n = 2 * r.hold_n + (size_t)r.cycles * r.rep->n;
    if (snprintf(r.id, sizeof r.id, "%s_r%d", orig->id, ++g_resumes) >= (int)sizeof r.id)
        return 0;
    g_resume = r;
    g_resume_si = si;
    kb_info("resuming the durability as run %s: cycles %lld to %lld (%d cycles recorded whole in the "
            "paused run)",
            r.id, r.first_cycle, r.first_cycle + r.cycles - 1, done);
    return 1;
}

/* ---- the run --------------------------------------------------------------------- */

/* Tracking error: how far the measured position is from the range of the commands the
 * daemon has recently SENT (not what the frame echoes: an actuator that does not follow
 * must trip it whatever the frame says it was told). Normally that is the last
 * TRACK_STRICT commands (the servo lags a few milliseconds). After a late sample,
 * skipped slots or a gap the command jumped while the servo was still on its way, so
 * for TRACK_RELAX_S seconds the range covers the last TRACK_RING commands: a stall is
 * no servo fault, and an actuator that does not follow leaves the whole range behind
 * all the same. */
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

/* The speed of a catch-up (envelope_next toward the plan after a stall or a gap): the
 * plan's own speed there, doubled, and at least the approach speed, within the speed
 * limit. Jumping to the time-true plan at once would make the servo catch up at its
 * velocity limit (against a damper: a force spike); this rejoins the plan within about
 * as many samples as were skipped. On the plan nothing is changed: envelope_next returns
 * the plan's sample (the plan was checked against the envelope before any motion). */
static double catch_up_speed(const struct acq *a, const kb_plan_run *pr, uint64_t k)
{
    double step = 0;
    for (uint64_t j = k ? k - 1 : 0; j <= k + 1 && j < pr->n; j++)
        if (j > 0)
            step = fmax(step, fabs(kb_plan_x(pr, j) - kb_plan_x(pr, j - 1)));
    return fmin(a->lim.vmax, fmax(2.0 * step * a->rate, a->cfg->approach_velocity_m_s));
}

/* A channel's streak of identical readings (bit for bit: the f32 the frame sent) while
 * the command moves (kneebenchd(8) STUCK CHANNELS): counted only on samples whose command
 * differs from the one before, so a rest (the plan's dwells) neither counts nor ends it;
 * a new value ends it. Returns the streak's length, this reading included. */
static unsigned long stuck_streak(double *first, unsigned long *n, double v, int moved)
{
    if (*n == 0 || memcmp(&v, first, sizeof v)) {
        *first = v;
        return *n = 1;
    }
    if (moved)
        (*n)++;
    return *n;
}

/* One run's loop state. */
struct run {
    const kb_plan_run *pr;
    size_t si;
    struct pacer p;
    struct tracker trk;
    uint64_t k, samples, late_n, missed, gaps;
    uint64_t last_k;          /* slot of the last stored sample */
    double last_send, last_recv; /* host clock around its exchange */
    double base, offset, last_time, last_host, last_position, t_run0;
    double last_cmd;             /* the command of the last stored sample */
    double stuck_f, stuck_x;     /* the readings the streaks repeat */
    unsigned long n_stuck_f, n_stuck_x;
    int first, pending_gap;
};

static void stop_reason(struct acq *a, const char *fmt, const char *what)
{
    snprintf(a->stop_reason, sizeof a->stop_reason, fmt, what);
}

/* A link gap: reconnect and resume at the next gait-cycle boundary. The frame's state
 * across the outage is unknown: the actuator may have moved, and the cylinder's swing
 * latch cannot be trusted (a restarted frame starts unlatched, so the rest of a swing
 * would meet stance damping). Resume where a run starts from that state anyway: the
 * slots of the interrupted cycle are missed (counted), the actuator is brought to the
 * resume sample's command at the approach speed with the interlocks armed, and the
 * first sample after the gap is flagged. */
static int run_gap(struct acq *a, struct run *r)
{
    const kb_plan_run *pr = r->pr;
    atomic_store(&g_st.gaps, ++r->gaps);
    r->pending_gap = 1;
    int rc = reconnect(a, pr->dial_flexion, pr->dial_extension);
    if (rc == KB_OK) {
        uint64_t j = r->k;
        while (j < pr->n && j > 0 && kb_plan_cycle_of(pr, j) == kb_plan_cycle_of(pr, j - 1))
            j++;
        if (j >= pr->n)
            j = r->k; /* in the final hold: nothing to protect, resume in place */
        r->missed += j - r->k;
        r->k = j;
        a->in_run = 0; /* a move: its own checks against the commands */
        rc = move_and_hold(a, kb_plan_x(pr, r->k), 0.0, 0, pr->dial_flexion,
                           pr->dial_extension, IL_FORCE);
        a->in_run = 1;
        status_state(KB_DS_RECORDING);
        pacer_restart(&r->p, r->k);
    }
    if (rc == KB_EINTR)
        stop_reason(a, "%s", stop_signal_name());
    else if (rc == KB_EINTERLOCK)
        stop_reason(a, "%s", "interlock after a gap");
    else if (rc != KB_OK)
        stop_reason(a, "%s", "frame link lost");
    return rc;
}

/* The frame time step since the last stored sample that the host's clock allows: on a
 * lockstep frame one period per slot (within half a period); in real time the frame
 * took each measurement between the host's send and its read of the answer, so the step
 * lies between (send now - read then) and (read now - send then), widened by
 * FRAME_TIME_SLACK_S for the frame's own latency. A stalled frame (or host) thus
 * widens it by the stall, whereas a frame clock that jumps or lags does not fit. */
#define FRAME_TIME_SLACK_S 0.1
static void frame_step_window(const struct acq *a, const struct run *r, double *lo, double *hi)
{
    if (a->lockstep || !a->caps.has_clock) { /* without a clock, time is the slot's (sample_of) */
        double want = (double)(r->k - r->last_k) * a->period_s;
        *lo = want - 0.5 * a->period_s;
        *hi = want + 0.5 * a->period_s;
        return;
    }
    *lo = a->t_send - r->last_recv - FRAME_TIME_SLACK_S;
    *hi = a->t_recv - r->last_send + FRAME_TIME_SLACK_S;
}

/* The sample of slot r->k as stored: time from the frame's clock from run start (after a
 * gap the frame may have restarted its clock, so time continues by the host's measure of
 * the outage instead), the command sent, the flags for lateness and gaps. */
static void sample_of(const struct acq *a, struct run *r, const kb_frame_meas *m, double x,
                      int late, double t_host, kb_sample *s)
{
    const kb_plan_run *pr = r->pr;
    if (r->first || r->pending_gap) {
        r->base = m->run_time;
        r->offset = r->first ? 0.0 : r->last_time + fmax(t_host - r->last_host, 1.0 / a->rate);
    }
    /* A frame without a clock (a coupler): the sample's time is its slot over the rate,
     * as SPEC §5 defines a run's time; a gap's missed slots count like any other. */
    s->time = a->caps.has_clock ? m->run_time - r->base + r->offset : (double)r->k / a->rate;
    s->position_cmd = x; /* what was sent: the plan's sample, or on its way to it */
    s->position = m->position;
    s->force = m->force;
    s->phase = kb_plan_phase(pr, r->k);
    s->cycle = kb_plan_cycle_of(pr, r->k);
    s->host_time = t_host;
    /* Still catching up after an overrun: not the plan's command, so late too. */
    if (x != kb_plan_x(pr, r->k))
        late = 1;
    s->flags = (uint16_t)((late ? KB_FLAG_LATE : 0) | (r->pending_gap ? KB_FLAG_GAP : 0));
}

/* The one verdict on a run's sample (interlock_check with the run's history: tracking
 * against the commands sent, stuck streaks, the frame time step), and the frame's setup
 * as last read. A trip or an implausible sample ends coherence (the way to safety
 * starts with a resync); a stuck channel or a changed setup flags the samples before
 * too (a->flag_back, applied when the run closes). */
static int sample_verdict(struct acq *a, struct run *r, const kb_frame_meas *m, kb_sample *s,
                          char *why, size_t len)
{
    double x = s->position_cmd;
    if (s->flags & (KB_FLAG_LATE | KB_FLAG_GAP))
        r->trk.relax_until = s->time + TRACK_RELAX_S;
    tracker_push(&r->trk, x);
    int history = !r->first && !r->pending_gap, moved = history && x != r->last_cmd;
    struct interlock_in in = {
        .stuck_force = stuck_streak(&r->stuck_f, &r->n_stuck_f, m->force, moved),
        .stuck_position = stuck_streak(&r->stuck_x, &r->n_stuck_x, m->position, moved),
        .m = m, .time = s->time, .checks = history ? IL_RUN : IL_RUN & ~IL_HISTORY,
        .tracking_error = tracking_error(&r->trk, s->time, m->position),
        .echo_error = m->status & KB_ST_ENABLED ? fabs(m->position_cmd - x) : 0.0,
        .prev_time = r->last_time, .prev_position = r->last_position};
    frame_step_window(a, r, &in.dt_lo, &in.dt_hi);
    int verdict = interlock_check(&a->il, &in, why, len);
    if (verdict == IL_OK && a->setup_bad) {
        verdict = IL_TRIP; /* recorded under another setup than the run's */
        snprintf(why, len, "the frame's setup changed: %.400s", a->setup_why);
        a->flag_back = a->since_setup;
    }
    if (verdict != IL_OK)
        a->coherent = 0;
    if (verdict == IL_TRIP) {
        s->flags |= KB_FLAG_INTERLOCK;
        if (in.stuck_force >= a->il.stuck_samples || in.stuck_position >= a->il.stuck_samples)
            a->flag_back = in.stuck_force > in.stuck_position ? in.stuck_force : in.stuck_position;
    }
    return verdict;
}

/* A stored sample counted, in the status and for the next sample's history. */
static void sample_stored(struct acq *a, struct run *r, const kb_sample *s, double t_host)
{
    for (int h = 0; h < kb_nhooks; h++)
        kb_hooks[h].fn(s, (int)r->si, kb_hooks[h].ctx);
    r->samples++;
    if (s->flags & KB_FLAG_LATE) {
        r->late_n++;
        atomic_fetch_add(&g_st.total_late, 1);
    }
    atomic_store(&g_st.samples, r->samples);
    atomic_store(&g_st.late, r->late_n);
    atomic_store(&g_st.missed, r->missed);
    atomic_store(&g_st.cycle, s->cycle);
    atomic_fetch_add(&g_st.total_samples, 1);
    r->first = r->pending_gap = 0;
    r->last_time = s->time;
    r->last_host = t_host;
    r->last_position = s->position;
    r->last_cmd = s->position_cmd;
    r->last_send = a->t_send;
    r->last_recv = a->t_recv;
    r->last_k = r->k++;
}

/* The measurement of slot r->k, sent command x: judged (sample_verdict), stored unless
 * implausible (an implausible measurement is never data: it ends the run), counted. */
static int run_sample(struct acq *a, struct run *r, const kb_frame_meas *m, double x, int late,
                      double t_host)
{
    kb_sample s;
    char why[512];
    sample_of(a, r, m, x, late, t_host, &s);
    int verdict = sample_verdict(a, r, m, &s, why, sizeof why);
    if (verdict == IL_IMPLAUSIBLE) {
        const char *note = kb_link_note(a->link); /* a coupler's input at its rail */
        snprintf(a->stop_reason, sizeof a->stop_reason, "interlock: %.200s at sample %llu", why,
                 (unsigned long long)r->k);
        return kb_error(KB_EINTERLOCK, "interlock: %s%s%s at sample %llu (not recorded)", why,
                        *note ? ": " : "", note, (unsigned long long)r->k);
    }
    if (!kb_ring_push(&a->w->ring, &s)) {
        stop_reason(a, "%s", "recorder overrun");
        return kb_error(KB_EIO, "%s: the recorder cannot keep up (ring of %zu samples full)",
                        a->cfg->output, a->w->ring.mask + 1);
    }
    sample_stored(a, r, &s, t_host);
    if (verdict == IL_TRIP) {
        snprintf(a->stop_reason, sizeof a->stop_reason, "interlock: %.240s", why);
        return kb_error(KB_EINTERLOCK, "sample %llu: interlock: %s", (unsigned long long)r->k - 1,
                        why);
    }
    return KB_OK;
}

/* A stop request or a failed writer ends the run before its next sample. */
static int run_should_stop(struct acq *a)
{
    if (atomic_load(&g_stop)) {
        stop_reason(a, "%s", stop_signal_name());
        return KB_EINTR;
    }
    if (pause_requested()) {
        struct alarm_fired al;
        alarm_last(&al);
        stop_reason(a, "%.255s", al.why);
        return KB_EINTR;
    }
    if (atomic_load(&a->w->failed)) {
        stop_reason(a, "%s", "recording failed");
        return kb_error(a->w->errcode, "%s", a->w->errmsg);
    }
    return KB_OK;
}

static int run_one(struct acq *a, size_t si, kb_record_stats *stats)
{
    struct run r = {.pr = plan_run(a, si), .si = si, .first = 1, .trk = {.relax_until = -1.0}};
    const kb_plan_run *pr = r.pr;
    kb_frame_meas m;
    int late, rc = KB_OK;
    a->runno = (uint16_t)(si + 1);
    status_state(KB_DS_RECORDING);
    pacer_start(&r.p, a->rate, a->lockstep);
    r.t_run0 = now_mono();
    a->in_run = 1;
    while (r.k < pr->n && (rc = run_should_stop(a)) == KB_OK) {
        uint64_t slot = pacer_wait(&r.p, r.k, &late);
        if (atomic_load(&g_stop))
            continue;
        /* An overrun near the end may skip past it: only the run's own slots count. */
        r.missed += (slot < pr->n ? slot : pr->n) - r.k;
        r.k = slot;
        if (r.k >= pr->n)
            break;
        double t_host = now_mono() - r.t_run0;
        double x = envelope_next(&a->env, &a->chain, kb_plan_x(pr, r.k ? r.k - 1 : 0),
                                 kb_plan_x(pr, r.k), catch_up_speed(a, pr, r.k));
        rc = exchange_paced(a, &r.p, r.k + 1, KB_CTL_ENABLE, x, &m);
        if (rc == KB_ELINK) {
            if ((rc = run_gap(a, &r)) != KB_OK)
                break;
            continue;
        }
        if (rc != KB_OK) {
            stop_reason(a, "%s", rc == KB_EINTERLOCK ? kb_strerror(rc) : "frame error");
            break;
        }
        if ((rc = run_sample(a, &r, &m, x, late, t_host)) != KB_OK)
            break;
    }
    a->in_run = 0;
    g_end_samples = r.samples, g_end_slot = r.last_k;
    atomic_fetch_add(&g_st.total_missed, r.missed);
    atomic_fetch_add(&g_st.total_gaps, r.gaps);
    atomic_store(&g_st.missed, r.missed);
    stats->late_samples = r.late_n;
    stats->missed_slots = r.missed;
    stats->gaps = r.gaps;
    stats->planned = pr->n;
    stats->stop_reason = a->stop_reason[0] ? a->stop_reason : NULL;
    return rc;
}

/* ---- the campaign ------------------------------------------------------------------ */

/* How a run (or the approach to it) ended, as the daemon's exit status: the one place
 * that decides it (kneebench(1) codes; a stop request is 6, a frame fault 4). */
static int end_status(int rc) { return rc == KB_OK ? KB_EXIT_OK : kb_exit_code(rc); }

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
        fprintf(f, "%-4zu %-18s %-10s %8llu %8llu %6llu %7llu %5llu\n", i + 1, rs[i].id, rs[i].status,
                (unsigned long long)rs[i].samples, (unsigned long long)rs[i].st.planned,
                (unsigned long long)rs[i].st.late_samples, (unsigned long long)rs[i].st.missed_slots,
                (unsigned long long)rs[i].st.gaps);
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

/* The status names this run from its approach on: its counters start there too, not
 * with the previous run's. */
static void status_run(size_t si, const kb_plan_run *pr)
{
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
}

static void operator_prompt(const struct acq *a, size_t si, const kb_plan_run *pr)
{
    status_state(KB_DS_OPERATOR);
    atomic_store(&g_st.continue_request, 0);
    kb_warn("set the dials to flexion %d, extension %d for run %zu of %zu (%s), then "
            "confirm: kneebench status --continue%s", pr->dial_flexion, pr->dial_extension,
            si + 1, a->nsel, pr->id, a->interactive ? " or press Enter" : "");
    if (a->interactive) {
        fprintf(stderr, "Set the dials to F%03d E%03d and press Enter: ", pr->dial_flexion,
                pr->dial_extension);
        fflush(stderr);
    }
    sd_notifyf(0, "STATUS=waiting for the operator: dials F%03d E%03d", pr->dial_flexion,
               pr->dial_extension);
}

/* Before run si records: its samples checked again (the file could have changed since),
 * the dials (emulator) or the operator, the approach to its first command. */
static int run_prepare(struct acq *a, size_t si, int *prev_f, int *prev_e)
{
    const kb_plan_run *pr = plan_run(a, si);
    int rc;
    if ((rc = kb_plan_load_run(a->plan, a->sel[si])) != KB_OK || (rc = check_plan_run(a, pr)) != KB_OK)
        return rc;
    if (a->emulator) {
        if ((rc = kb_link_set_dials(a->link, pr->dial_flexion, pr->dial_extension)) != KB_OK)
            return rc;
        a->want_setup.dial_flexion = (uint16_t)pr->dial_flexion;
        a->want_setup.dial_extension = (uint16_t)pr->dial_extension;
        a->dials_set = 1;
    }
    if ((rc = setup_verify(a)) != KB_OK) /* every run starts on a verified setup */
        return rc;
    status_state(KB_DS_APPROACH);
    int operator_wait = !a->emulator && a->cfg->pause_operator && !a->no_pause &&
                        (pr->dial_flexion != *prev_f || pr->dial_extension != *prev_e);
    if (operator_wait)
        operator_prompt(a, si, pr);
    rc = move_and_hold(a, kb_plan_x(pr, 0), si == 0 ? 0.1 : a->cfg->settle_s, operator_wait,
                       pr->dial_flexion, pr->dial_extension, IL_FORCE);
    if (rc == KB_OK && operator_wait) {
        status_state(KB_DS_APPROACH);
        kb_info("operator confirmed the dials F%03d E%03d", pr->dial_flexion, pr->dial_extension);
    }
    *prev_f = pr->dial_flexion;
    *prev_e = pr->dial_extension;
    return rc;
}

/* The run's group opened in the file (the recorder belongs to main until the writer is
 * told a run is open). */
static int run_open(struct acq *a, size_t si, const kb_plan_run *pr)
{
    struct writer *w = a->w;
    char spacemsg[2200];
    if (space_short(w->path, pr->n, spacemsg, sizeof spacemsg)) {
        kb_err("disk full: %s; stopping before run %s (%s is closed properly, %zu runs "
               "in it)", spacemsg, pr->id, w->path, si);
        return KB_EIO;
    }
    kb_run_info info = {0};
    snprintf(info.id, sizeof info.id, "%s", pr->id);
    info.dial_flexion = pr->dial_flexion;
    info.dial_extension = pr->dial_extension;
    snprintf(info.cadence, sizeof info.cadence, "%s", pr->cadence);
    info.cycle_period_s = pr->cycle_period_s;
    info.rate_hz = pr->rate_hz;
    info.cycles = pr->cycles;
    kb_record_iso8601(info.started, sizeof info.started);
    pthread_mutex_lock(&w->lock);
    if (pr->kind[0]) /* a durability plan's run: where it is in the durability */
        kb_record_set_durability(w->rec, pr->first_cycle, pr->kind);
    int rc = kb_record_run_begin(w->rec, &info);
    if (rc == KB_OK)
        track_begin(&info, a->cfg, pr->kind, pr->first_cycle, si == g_resume_si);
    pthread_mutex_unlock(&w->lock);
    if (rc != KB_OK) {
        writer_lost(w, kb_strerror(rc), w->path);
        return KB_EIO;
    }
    kb_live_run_begin(g_live, &info, (int)si + 1, pr->n);
    kb_info("run %zu of %zu: %s (dials F%03d E%03d, %s, %zu samples)", si + 1, a->nsel, pr->id,
            pr->dial_flexion, pr->dial_extension, pr->cadence, pr->n);
    return KB_OK;
}

/* The run's end in the file: its status and counters, or the file is lost (KB_EIO). */
static int run_close(struct acq *a, size_t si, struct campaign *c, const char *status,
                     const kb_record_stats *stats)
{
    const kb_plan_run *pr = plan_run(a, si);
    struct writer *w = a->w;
    uint64_t samples = atomic_load(&g_st.samples);
    int rc;
    pthread_mutex_lock(&w->lock);
    track_end(!strcmp(status, "complete"));
    if (atomic_load(&w->failed)) {
        /* The file cannot take more: leave it for kneebench recover. */
        writer_lost(w, w->errmsg, w->path);
        rc = KB_EIO;
    } else if ((a->flag_back && (rc = kb_record_flag_last(w->rec, a->flag_back,
                                                          KB_FLAG_INTERLOCK)) != KB_OK) ||
               (rc = kb_record_run_end(w->rec, status, stats)) != KB_OK) {
        writer_lost(w, kb_strerror(rc), w->path);
        rc = KB_EIO;
    } else {
        if (c->nsumm == g_summ_cap) { /* resumed runs: more runs than selected */
            struct run_summary *t = realloc(c->summ, 2 * g_summ_cap * sizeof *t);
            if (t)
                c->summ = t, g_summ_cap *= 2;
        }
        struct run_summary *rs = &c->summ[c->nsumm < g_summ_cap ? c->nsumm++ : c->nsumm - 1];
        rs->run = a->sel[si];
        snprintf(rs->id, sizeof rs->id, "%s", pr->id);
        snprintf(rs->status, sizeof rs->status, "%s", status);
        rs->samples = samples;
        rs->st = *stats;
        w->cycles_in_file += cycles_done(pr, g_end_samples, g_end_slot);
        w->seconds_in_file += (double)samples / a->rate;
        kb_info("run %zu of %zu: %s %s: %llu samples of %llu planned, %llu late, %llu missed, "
                "%llu gaps", si + 1, a->nsel, pr->id, status, (unsigned long long)samples,
                (unsigned long long)pr->n, (unsigned long long)stats->late_samples,
                (unsigned long long)stats->missed_slots, (unsigned long long)stats->gaps);
    }
    pthread_mutex_unlock(&w->lock);
    live_run_end(status, samples, stats);
    return rc;
}

/* However the run ended, the frame's setup once more: a change since the last match (up
 * to SETUP_EVERY samples, not yet read within the exchanges) flags those samples and the
 * run is not complete. The link may be down (a gap given up): then nothing to read. */
static int run_end_setup(struct acq *a, int rc, kb_record_stats *stats)
{
    if (rc == KB_ELINK || a->lost_since != 0 || !a->setup_armed)
        return rc;
    uint64_t since = a->since_setup;
    int vrc = setup_verify(a);
    if (vrc != KB_EINTERLOCK)
        return rc;
    if (since > a->flag_back)
        a->flag_back = since;
    if (rc == KB_OK || !a->stop_reason[0])
        snprintf(a->stop_reason, sizeof a->stop_reason, "interlock: the frame's setup changed: "
                 "%.200s", a->setup_why);
    kb_err("run end: %s", kb_strerror(vrc));
    stats->stop_reason = a->stop_reason;
    a->setup_bad = 1;
    return rc == KB_OK ? vrc : rc;
}

/* Run si recorded: opened, sampled, closed. The file's failure outranks the run's. */
static int run_record(struct acq *a, size_t si, struct campaign *c)
{
    const kb_plan_run *pr = plan_run(a, si);
    kb_record_stats stats = {0};
    int rc = run_open(a, si, pr);
    if (rc != KB_OK)
        return rc;
    atomic_store(&a->w->active, 1);
    rc = run_one(a, si, &stats);
    rc = run_end_setup(a, rc, &stats);
    writer_drain(a->w);
    atomic_store(&a->w->active, 0);
    if (rc == KB_EINTR)
        kb_warn("run %s: stopped by %s; run marked aborted", pr->id, a->stop_reason);
    else if (rc != KB_OK)
        kb_err("run %s: %s; run marked aborted", pr->id, kb_strerror(rc));
    int frc = run_close(a, si, c, rc == KB_OK ? "complete" : "aborted", &stats);
    return frc != KB_OK ? frc : rc;
}

/* A pause (an alarm rule's action "pause"): the run has ended (aborted, its stop_reason
 * naming the rule) and the frame goes to its safe position as after any stop (go_safe:
 * the ramp through exchange_paced and the envelope, then SAFE), then holds SAFE, paced in
 * real time (a person is awaited), until the operator confirms (kneebench status
 * --continue) or a stop request. A frame that latches an interlock or answers
 * implausibly meanwhile ends the wait as an interlock. The resume is an ordinary run
 * start (run_prepare): SAFE leaves the actuator incoherent, so the first move resyncs,
 * and an actuator found elsewhere than the safe position (moved while paused) is never
 * driven back. */
static int pause_wait(struct acq *a, const struct alarm_fired *al)
{
    struct pacer p;
    kb_frame_meas m;
    int late, rc = go_safe(a);
    if (rc != KB_OK)
        return rc;
    status_state(KB_DS_OPERATOR);
    atomic_store(&g_st.continue_request, 0);
    kb_warn("paused by durability.alarms rule %d %s: the frame is at the safe position; check the "
            "specimen, then confirm: kneebench status --continue",
            al->rule, al->text);
    sd_notifyf(0, "STATUS=paused by alarm rule %d: waiting for the operator", al->rule);
    pacer_start(&p, a->rate, 0);
    for (uint64_t k = 0; !atomic_exchange(&g_st.continue_request, 0); k++) {
        if (atomic_load(&g_stop))
            return KB_EINTR;
        pacer_wait(&p, k, &late);
        rc = exchange_paced(a, &p, k + 1, KB_CTL_SAFE, a->cfg->safe_position_m, &m);
        if (rc == KB_ELINK && (rc = reconnect(a, -1, -1)) == KB_OK) {
            pacer_start(&p, a->rate, 0);
            k = 0;
            continue;
        }
        if (rc != KB_OK)
            return rc;
        if (!a->last_plausible || (m.status & KB_ST_INTERLOCK))
            return kb_error(KB_EINTERLOCK, "interlock: the frame %s while paused (status 0x%04x, position %g m)",
                            a->last_plausible ? "latched an interlock" : "answered implausibly", m.status, m.position);
    }
    kb_info("operator confirmed: resuming after the pause by rule %d", al->rule);
    alarm_acknowledge(al->rule);
    pause_clear();
    return KB_OK;
}

/* After run si: a pause pending (its rule fired in the run, or on its last cycle) is
 * served; *again: the durability resumes as the next run (resume_setup). A run the
 * pause cut short and that is not resumed (a plain run) stays aborted: the log says so
 * there and at the end, since the campaign still ends with exit 0. */
static int after_run(struct acq *a, size_t si, int rc, struct campaign *c, int *again)
{
    static long shown; /* the live view has the rules fired up to this one */
    struct alarm_fired al;
    *again = 0;
    if (alarm_last(&al) && al.seq != shown) {
        kb_live_alarm(g_live, al.rule, al.action, al.text, al.why);
        shown = al.seq;
    }
    if (!pause_requested() || (rc != KB_OK && rc != KB_EINTR) || atomic_load(&g_stop))
        return rc;
    int cut = rc == KB_EINTR; /* else it fired on the run's last cycle: the run is complete */
    if ((rc = pause_wait(a, &al)) != KB_OK)
        return rc;
    c->paused++;
    *again = resume_setup(a, si);
    if (cut && !*again) {
        c->left_aborted++;
        kb_warn("run %s stays aborted: a paused plain run is not resumed; the campaign goes on with the "
                "next run", plan_run(a, si)->id);
    }
    return KB_OK;
}

/* Every selected run in turn until one does not complete; c->code says how it ended. */
int campaign_run(struct acq *a, struct campaign *c)
{
    int prev_f = -1, prev_e = -1, rc = KB_OK, again = 0;
    g_summ_cap = a->nsel ? a->nsel : 1;
    c->summ = calloc(g_summ_cap, sizeof *c->summ);
    if (!c->summ) {
        kb_err("out of memory");
        return c->code = KB_EXIT_FAIL;
    }
    for (size_t si = 0; si < a->nsel && rc == KB_OK; si += !again) {
        if (!again)
            g_resume_si = (size_t)-1, g_resumes = 0;
        status_run(si, plan_run(a, si));
        a->stop_reason[0] = 0;
        a->flag_back = 0;
        if ((rc = run_prepare(a, si, &prev_f, &prev_e)) == KB_OK)
            rc = run_record(a, si, c);
        else if (rc != KB_EINTR)
            kb_err("before run %s: %s", plan_run(a, si)->id, kb_strerror(rc));
        rc = after_run(a, si, rc, c, &again);
        /* A rotation between runs only, and only with a run to come: every run is whole
         * in one file (kneebench-file(5) ROTATED SETS). */
        if (rc == KB_OK && (again || si + 1 < a->nsel) && writer_rotation_due(a->w, a->cfg) &&
            (rc = writer_rotate(a->w, a->cfg, &a->plan->geom)) != KB_OK)
            kb_err("after run %s: %s", plan_run(a, si)->id, kb_strerror(rc));
        if (!again)
            kb_plan_unload_run(a->plan, a->sel[si]);
    }
    c->complete = rc == KB_OK;
    return c->code = end_status(rc);
}

/* Whatever happened, the frame goes to its safe position if it can be reached (a link
 * lost for good gets one more attempt); a frame that does not get there is an
 * interlock, a stop request during the move a stop (each only where the campaign had
 * not already failed). Then the status socket closes and the summary is written. */
void campaign_finish(struct acq *a, struct campaign *c, const char *summary_path)
{
    a->final_try = 1;
    int rc = go_safe(a);
    if (rc != KB_OK)
        kb_err("could not send the frame to the safe position: %s", kb_strerror(rc));
    if (c->code == KB_EXIT_OK && rc != KB_OK)
        c->code = end_status(rc);
    if (c->code == KB_EXIT_OK && atomic_load(&g_stop)) {
        kb_warn("stopped by %s during the move to the safe position", stop_signal_name());
        c->code = KB_EXIT_STOPPED;
    }
    status_state(KB_DS_DONE);
    char paused[96] = "";
    if (c->left_aborted)
        snprintf(paused, sizeof paused, " (a pause by an alarm rule left %d run%s aborted: a plain run is not resumed)",
                 c->left_aborted, c->left_aborted == 1 ? "" : "s");
    else if (c->paused)
        snprintf(paused, sizeof paused, " (resumed after a pause by an alarm rule)");
    if (c->complete)
        kb_info("campaign complete: %zu runs, %llu samples, %llu late, %llu missed, %llu gaps -> %s%s", a->nsel,
                (unsigned long long)atomic_load(&g_st.total_samples), (unsigned long long)atomic_load(&g_st.total_late),
                (unsigned long long)atomic_load(&g_st.total_missed), (unsigned long long)atomic_load(&g_st.total_gaps),
                a->cfg->output, paused);
    kb_dstatus_stop(&g_st);
    pthread_mutex_lock(&a->w->lock);
    track_free();
    pthread_mutex_unlock(&a->w->lock);
    if (summary_path)
        write_summary(summary_path, a, c->summ, c->nsumm);
}
