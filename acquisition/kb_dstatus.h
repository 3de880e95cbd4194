/* kb_dstatus.h — what a running kneebenchd tells about itself: progress counters
 * written by the acquisition loop (plain atomic stores, nothing that can block) and
 * read by the monitor thread, which logs progress and answers `kneebench status`
 * over a UNIX stream socket RUN_DIR/kneebenchd.sock.
 *
 * Protocol (one request per connection, one line, answer then close):
 *   "status\n"       -> "key: value" lines (kneebench-status(1) documents the keys)
 *   "status json\n"  -> one JSON object with the same keys
 *   "continue\n"     -> "ok\n" (the operator has set the dials), or "not waiting\n"
 */
#ifndef KB_DSTATUS_H
#define KB_DSTATUS_H

#include <stdatomic.h>
#include <stddef.h>

#define KB_STATUS_SOCKET "kneebenchd.sock"

enum kb_dstate {
    KB_DS_STARTING = 0,
    KB_DS_APPROACH,   /* moving to a run's start position */
    KB_DS_OPERATOR,   /* waiting for the operator to set the dials */
    KB_DS_RECORDING,
    KB_DS_RECONNECT,  /* link dropped, retrying */
    KB_DS_SAFE,       /* moving to the safe position */
    KB_DS_DONE
};

typedef struct kb_dstatus {
    atomic_int state;
    atomic_int run_index;   /* 0-based in the runs being recorded, -1 before the first */
    int nruns;
    const char *const *run_ids; /* nruns ids (immutable while the daemon runs) */
    atomic_int cycle;
    atomic_ullong samples, planned, late, missed, gaps, flushed;
    atomic_ullong total_samples, total_late, total_missed, total_gaps;
    atomic_int dial_flexion, dial_extension;
    atomic_int continue_request;  /* set by "continue", cleared by the loop */
    atomic_int hup_request;       /* SIGHUP seen: the monitor reopens the log (set it,
                                   * then kb_dstatus_notify) */
    atomic_int quit;              /* monitor thread: stop */
    char output[1024];
    char frame[300];
    int lockstep, emulator;
    double progress_interval_s;   /* how often progress goes to the log */
} kb_dstatus;

const char *kb_dstate_name(int state);

/* Start the monitor thread: listen on sockpath (removed and recreated), log progress,
 * reopen the log on hup_request. */
int kb_dstatus_start(kb_dstatus *st, const char *sockpath);
/* Wake the monitor thread to look at hup_request (async-signal-safe: for handlers). */
void kb_dstatus_notify(void);
/* Stop it and remove the socket. */
void kb_dstatus_stop(kb_dstatus *st);

/* The answer to "status" (text) or "status json"; malloc'ed. */
char *kb_dstatus_format(kb_dstatus *st, int json);

#endif
