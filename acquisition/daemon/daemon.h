/* daemon.h — the parts of kneebenchd (kneebenchd(8)) and what they share.
 *
 *   kneebenchd.c  main: the daemon's life; options and configuration
 *   service.c     signals, detaching, pidfile, readiness (--ready-fd, sd_notify)
 *   pacing.c      the sample clock (SPEC §9)
 *   writer.c      the writer thread: ring -> recorder -> flushed file
 *   motion.c      the link: connect/reconnect, the one send point, moves, safe position
 *   envelope.c    envelope_check(): the one verdict on each command (and its generator)
 *   interlock.c   interlock_check(): the one verdict on each measurement
 *   plancheck.c   every run checked before any motion (stroke, envelope, predicted force)
 *   campaign.c    the runs, one mapping from a run's end to the exit
 *
 * Threads:
 *   main     the acquisition loop: pacing, one FC 0x17 exchange per sample, interlocks.
 *            Per sample it does nothing that can block besides the exchange itself: the
 *            sample goes into a lock-free ring (kb_ring.h) and to the sample hooks.
 *   writer   drains the ring into the recorder (kb_record.h) and flushes the file at
 *            least every flush_interval_s (<= 0.5 s), so a crash loses at most that.
 *   monitor  status socket, progress in the log, SIGHUP (kb_dstatus.h).
 */
#ifndef KB_DAEMON_H
#define KB_DAEMON_H
#include "envelope.h"
#include "interlock.h"
#include "kb_config.h"
#include "kb_dstatus.h"
#include "kb_link.h"
#include "kb_meta.h"
#include "kb_plan.h"
#include "kb_record.h"
#include "kb_ring.h"
#include "live.h"

#include <pthread.h>
#include <semaphore.h>
#include <stdatomic.h>
#include <stdint.h>
#include <time.h>

/* ---- service.c --------------------------------------------------------------------- */
extern atomic_int g_stop;     /* SIGTERM/SIGINT seen */
extern atomic_int g_stop_sig;
extern kb_dstatus g_st;
extern kb_live *g_live;
extern int g_ready_fd;        /* --ready-fd */

void service_signals(void);
int service_daemonize(void);
int service_pidfile(const char *path);
void service_ready(void);
void service_failed(int code);  /* tell a waiting parent, before readiness */
void service_end(void);         /* pidfile removed, STOPPING=1 */
const char *stop_signal_name(void);
/* Stop as SIGTERM would, WHY naming the cause (an alarm rule) in stop_reason. */
void request_stop(const char *why);
/* End the run as a stop would, then wait for the operator (an alarm rule's "pause",
 * kneebenchd(8) ALARMS); pause_requested: one is pending; pause_clear: it was served. */
void request_pause(const char *why);
int pause_requested(void);
void pause_clear(void);
double now_mono(void);
void status_state(int state);

/* ---- pacing.c ---------------------------------------------------------------------- */
struct pacer {
    struct timespec t0;   /* deadline of slot k0 */
    uint64_t k0;
    double rate;
    int lockstep;
    int steady;           /* a stop request does not cut the waits short (moves to safety) */
};
void pacer_start(struct pacer *p, double rate, int lockstep);
void pacer_restart(struct pacer *p, uint64_t k0);
struct timespec pacer_deadline(const struct pacer *p, uint64_t k);
uint64_t pacer_wait(struct pacer *p, uint64_t k, int *late);
void pacer_sleep_until(const struct pacer *p, uint64_t k);

/* ---- writer.c ---------------------------------------------------------------------- */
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
    int started;
    int broken;           /* a write to the campaign file failed (disk full) */
    /* The file being written and the campaign's identity across a rotated set
     * (writer_rotate; kneebenchd(8) DURABILITY). */
    char path[KB_CONFIG_PATH_MAX + 16];
    char campaign_id[40];
    long long sequence;   /* of the file being written: 1, 2, ... */
    kb_claim *claim;      /* a rotated file's claim (the first file's is main's) */
    const kb_meta *meta;
    int lockstep, overwrite;
    long long cycles_in_file;
    double seconds_in_file; /* of recorded samples */
};
int writer_start(struct writer *w, const kb_config *cfg, const kb_geometry *geom,
                 const kb_meta *meta, int lockstep);
void writer_drain(struct writer *w);
/* Between runs: is a new file due (durability.rotation), and the switch to it: the next
 * file claimed, the current one closed, the next opened with the same identity. */
int writer_rotation_due(const struct writer *w, const kb_config *cfg);
int writer_rotate(struct writer *w, const kb_config *cfg, const kb_geometry *geom);
void writer_lost(struct writer *w, const char *why, const char *output);

/* ---- live tracking (track.c): under the writer's lock ---- */
void track_begin(const kb_run_info *info, const kb_config *cfg, const char *kind, long long first_cycle,
                 int resumed);
void track_feed(const kb_sample *s, size_t n);
void track_end(int complete);
void track_free(void);
/* The alarm rule that fired last (kneebenchd(8) ALARMS): its number (1-based; 0 none),
 * action, its text as configured, why it fired (the stop_reason), at which durability
 * cycle of which run. */
struct alarm_fired {
    int rule, pause;
    long seq; /* rules fired so far */
    long cycle;
    char action[8];
    char text[200];
    char run[KB_RUN_ID_MAX + 1];
    char why[400];
};
int alarm_last(struct alarm_fired *out);
void alarm_acknowledge(int rule);
void alarm_rule_text(const kb_config_alarm *a, char *out, size_t n);
int writer_stop(struct writer *w);

/* ---- the acquisition ---------------------------------------------------------------- */
/* The stroke and velocity limits: the config's, or the frame's where tighter; what each
 * came from, for the messages. */
struct limits {
    double smin, smax, vmax;
    const char *src_s, *src_v;
};

struct acq {
    kb_config *cfg;
    kb_plan *plan;
    size_t nsel;
    size_t *sel;          /* indices into plan->runs */
    kb_link *link;
    kb_iomap iomap;       /* frame.backend io-map: the map, read with the configuration */
    kb_link_caps caps;    /* what the frame can tell and do: checks needing more are off */
    kb_frame_info finfo;
    struct limits lim;    /* commands outside [smin, smax] are never sent */
    struct envelope env;  /* ... nor outside the envelope after the commands sent */
    struct env_chain chain; /* the commands the actuator followed (envelope.h) */
    int coherent;         /* the actuator is where the last command put it: a ramp may start */
    int steady_move;      /* a move to safety that a stop request does not cut short (the
                           * only way to safety of a frame without a SAFE routine) */
    int in_run;           /* recording: the run's tracking interlock judges the measurement */
    int clock_known;      /* a->last.clock holds a frame clock: one going back (on this
                           * connection or the next) is a restart */
    int frame_restarted;  /* ... seen: no ramp ever again, SAFE (restart_why says how) */
    char restart_why[128];
    struct interlock_limits il;
    int lockstep, emulator, no_pause, interactive;
    double rate, period_s;
    uint16_t seq, runno;
    kb_frame_meas last;   /* last measurement (any exchange) */
    int have_last;
    int last_plausible;   /* it passed the plausibility checks: a move may start there */
    double lost_since;    /* the link failed then, and no exchange has succeeded since; 0: up */
    int final_try;        /* one more connection attempt, even after giving up */
    double t_send, t_recv; /* host clock: the last command sent, its answer read */
    struct writer *w;
    uint64_t flag_back;   /* at run end, flag this many last samples (a stuck channel) */
    kb_frame_info want_setup; /* what the frame's info block must say (setup_check) */
    int setup_armed;      /* want_setup is set: verify every setup the link reads */
    int dials_set;        /* the emulator's dials were set for the run: verify them too */
    int setup_bad;        /* the last setup read differs: setup_why says how */
    char setup_why[512];
    uint64_t since_setup; /* exchanges since the last setup that matched */
    char stop_reason[256];
};

/* ---- motion.c ---------------------------------------------------------------------- */
int connect_frame(struct acq *a);
int reconnect(struct acq *a, int flexion, int extension);
int profile_limits(struct acq *a);
int exchange_paced(struct acq *a, const struct pacer *p, uint64_t next, uint16_t control,
                   double x, kb_frame_meas *m);
int resync(struct acq *a);
int setup_arm(struct acq *a);
int setup_verify(struct acq *a);
int exchange(struct acq *a, uint16_t control, kb_frame_meas *m);
int move_and_hold(struct acq *a, double target, double hold_s, int wait_operator, int flexion,
                  int extension, unsigned checks);
int go_safe(struct acq *a);

/* ---- plancheck.c ------------------------------------------------------------------- */
int check_run(const struct acq *a, const kb_plan_run *r);
int check_run_force(const struct acq *a, const kb_plan_run *r);
int check_plan_run(const struct acq *a, const kb_plan_run *r); /* a durability run: its probe */
int check_profiles(struct acq *a);

/* ---- campaign.c -------------------------------------------------------------------- */
int select_runs(struct acq *a, char *const *ids, size_t nids);
struct run_summary {
    size_t run;
    char id[64]; /* the plan's, or a resumed run's (_rN) */
    char status[16];
    uint64_t samples;
    kb_record_stats st;
};
struct campaign {
    struct run_summary *summ;
    size_t nsumm;
    int code;         /* the exit status */
    int complete;     /* every run complete, or resumed to its end after a pause, or (a
                       * plain run) left aborted by a pause the operator confirmed */
    int paused;       /* pauses by an alarm rule, each confirmed by the operator */
    int left_aborted; /* runs such a pause cut short and that were not resumed (plain runs) */
};
int campaign_run(struct acq *a, struct campaign *c);
void campaign_finish(struct acq *a, struct campaign *c, const char *summary_path);
int live_start(const char *listen, int allow_remote, size_t nruns);
#endif
