#define _GNU_SOURCE /* asprintf */
/* The monitor thread of kneebenchd: status socket, progress in the log, SIGHUP log
 * reopening. It only reads the counters the loop publishes; it never touches the link
 * or the recorder, so nothing it does (a slow client, a slow log disk) can stall
 * acquisition. */
#include "kb_dstatus.h"
#include "kb_log.h"

#include <errno.h>
#include <jansson.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <systemd/sd-daemon.h>
#include <time.h>
#include <unistd.h>

static pthread_t kb_mon_thread;
static int kb_mon_fd = -1;
static int kb_mon_wake = -1; /* eventfd: a request for the monitor (SIGHUP, stop) */
static char kb_mon_path[sizeof(((struct sockaddr_un *)0)->sun_path)];

const char *kb_dstate_name(int s)
{
    switch (s) {
    case KB_DS_STARTING: return "starting";
    case KB_DS_APPROACH: return "approach";
    case KB_DS_OPERATOR: return "waiting-for-operator";
    case KB_DS_RECORDING: return "recording";
    case KB_DS_RECONNECT: return "reconnecting";
    case KB_DS_SAFE: return "safe";
    case KB_DS_DONE: return "done";
    default: return "unknown";
    }
}

#define LD(x) ((unsigned long long)atomic_load(&st->x))

char *kb_dstatus_format(kb_dstatus *st, int json)
{
    int ri = atomic_load(&st->run_index);
    const char *id = ri >= 0 && ri < st->nruns ? st->run_ids[ri] : "";
    char *out = NULL;
    if (json) {
        json_t *o = json_pack("{s:s, s:i, s:i, s:s, s:i, s:I, s:I, s:I, s:I, s:I, s:I, s:I, s:I, "
                              "s:I, s:I, s:s, s:s, s:b, s:b, s:i, s:i, s:i}",
                              "state", kb_dstate_name(atomic_load(&st->state)), "run", ri + 1,
                              "runs", st->nruns, "run_id", id, "cycle", atomic_load(&st->cycle),
                              "samples", (json_int_t)LD(samples), "planned", (json_int_t)LD(planned),
                              "late", (json_int_t)LD(late), "missed", (json_int_t)LD(missed),
                              "gaps", (json_int_t)LD(gaps), "flushed", (json_int_t)LD(flushed),
                              "campaign_samples", (json_int_t)LD(total_samples),
                              "campaign_late", (json_int_t)LD(total_late),
                              "campaign_missed", (json_int_t)LD(total_missed),
                              "campaign_gaps", (json_int_t)LD(total_gaps), "output", st->output,
                              "frame", st->frame, "lockstep", st->lockstep, "emulator", st->emulator,
                              "pid", (int)getpid(), "dial_flexion", atomic_load(&st->dial_flexion),
                              "dial_extension", atomic_load(&st->dial_extension));
        if (o) {
            out = json_dumps(o, JSON_COMPACT);
            json_decref(o);
        }
        if (out) {
            size_t l = strlen(out);
            char *t = realloc(out, l + 2);
            if (t) {
                t[l] = '\n';
                t[l + 1] = 0;
                out = t;
            }
        }
        return out;
    }
    if (asprintf(&out,
                 "state: %s\nrun: %d of %d %s\ndials: F%03d E%03d\ncycle: %d\nsamples: %llu of %llu\n"
                 "late: %llu\nmissed: %llu\ngaps: %llu\nflushed: %llu\ncampaign_samples: %llu\n"
                 "campaign_late: %llu\ncampaign_missed: %llu\ncampaign_gaps: %llu\noutput: %s\n"
                 "frame: %s%s%s\npid: %d\n",
                 kb_dstate_name(atomic_load(&st->state)), ri + 1, st->nruns, id,
                 atomic_load(&st->dial_flexion), atomic_load(&st->dial_extension),
                 atomic_load(&st->cycle), LD(samples), LD(planned), LD(late), LD(missed), LD(gaps),
                 LD(flushed), LD(total_samples), LD(total_late), LD(total_missed), LD(total_gaps),
                 st->output, st->frame, st->emulator ? " (emulator)" : "",
                 st->lockstep ? " (lockstep)" : "", (int)getpid()) < 0)
        return NULL;
    return out;
}

static void kb_mon_serve(kb_dstatus *st, int c)
{
    char line[64] = "";
    size_t n = 0;
    struct pollfd p = {.fd = c, .events = POLLIN};
    /* A client gets 200 ms to say what it wants; the monitor must not hang on it. */
    while (n < sizeof line - 1 && poll(&p, 1, 200) == 1) {
        ssize_t r = read(c, line + n, sizeof line - 1 - n);
        if (r <= 0)
            break;
        n += (size_t)r;
        line[n] = 0;
        if (strchr(line, '\n'))
            break;
    }
    char *nl = strchr(line, '\n');
    if (nl)
        *nl = 0;
    char *ans = NULL;
    if (!strcmp(line, "continue")) {
        if (atomic_load(&st->state) == KB_DS_OPERATOR) {
            atomic_store(&st->continue_request, 1);
            ans = strdup("ok\n");
        } else
            ans = strdup("not waiting\n");
    } else if (!strcmp(line, "status json"))
        ans = kb_dstatus_format(st, 1);
    else if (!strcmp(line, "status") || !line[0])
        ans = kb_dstatus_format(st, 0);
    else
        ans = strdup("error: unknown request\n");
    if (ans) {
        size_t len = strlen(ans), off = 0;
        while (off < len) {
            ssize_t w = send(c, ans + off, len - off, MSG_NOSIGNAL);
            if (w <= 0)
                break;
            off += (size_t)w;
        }
        free(ans);
    }
    close(c);
}

static double kb_mon_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

static void kb_mon_progress(kb_dstatus *st)
{
    int ri = atomic_load(&st->run_index), s = atomic_load(&st->state);
    if (s != KB_DS_RECORDING && s != KB_DS_RECONNECT)
        return;
    kb_info("run %d of %d %s: cycle %d, samples %llu of %llu, late %llu, gaps %llu, flushed %llu",
            ri + 1, st->nruns, ri >= 0 && ri < st->nruns ? st->run_ids[ri] : "",
            atomic_load(&st->cycle), LD(samples), LD(planned), LD(late), LD(gaps), LD(flushed));
    sd_notifyf(0, "STATUS=run %d of %d, %llu samples, %llu late", ri + 1, st->nruns, LD(samples),
               LD(late));
}

static void *kb_mon_main(void *arg)
{
    kb_dstatus *st = arg;
    double next = kb_mon_now() + st->progress_interval_s;
    while (!atomic_load(&st->quit)) {
        /* Asleep until a client, a request (kb_dstatus_notify) or the next progress
         * line: waking every so often to look at flags would be CPU the daemon's
         * budget at 361.4 Hz pays for (docs/BENCHMARKS.md). */
        struct pollfd p[2] = {{.fd = kb_mon_fd, .events = POLLIN}, {.fd = kb_mon_wake, .events = POLLIN}};
        double wait = next - kb_mon_now();
        int r = poll(p, 2, wait > 0 ? (int)ceil(wait * 1e3) : 0);
        if (r > 0 && (p[1].revents & POLLIN)) {
            uint64_t v;
            if (read(kb_mon_wake, &v, sizeof v) < 0 && errno != EAGAIN)
                kb_warn("monitor wake-up: %s", strerror(errno));
        }
        if (r > 0 && (p[0].revents & POLLIN)) {
            int c = accept(kb_mon_fd, NULL, NULL);
            if (c >= 0)
                kb_mon_serve(st, c);
        }
        if (atomic_exchange(&st->hup_request, 0)) {
            if (kb_log_reopen() < 0)
                kb_err("SIGHUP: cannot reopen the log: %s", strerror(errno));
            else
                kb_info("SIGHUP: log reopened");
        }
        if (kb_mon_now() >= next) {
            kb_mon_progress(st);
            next += st->progress_interval_s;
        }
    }
    return NULL;
}

int kb_dstatus_start(kb_dstatus *st, const char *sockpath)
{
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    sigset_t all, old;
    if (strlen(sockpath) >= sizeof a.sun_path) {
        kb_err("status socket path too long (%zu > %zu bytes): %s", strlen(sockpath),
               sizeof a.sun_path - 1, sockpath);
        return -1;
    }
    snprintf(a.sun_path, sizeof a.sun_path, "%s", sockpath);
    snprintf(kb_mon_path, sizeof kb_mon_path, "%s", sockpath);
    unlink(sockpath);
    if ((kb_mon_fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0)) < 0 ||
        bind(kb_mon_fd, (struct sockaddr *)&a, sizeof a) < 0 || listen(kb_mon_fd, 8) < 0) {
        kb_err("status socket %s: %s", sockpath, strerror(errno));
        if (kb_mon_fd >= 0)
            close(kb_mon_fd);
        kb_mon_fd = -1;
        return -1;
    }
    if ((kb_mon_wake = eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK)) < 0) {
        kb_err("monitor wake-up eventfd: %s", strerror(errno));
        close(kb_mon_fd);
        kb_mon_fd = -1;
        return -1;
    }
    /* Signals go to the acquisition (main) thread only. */
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, &old);
    int rc = pthread_create(&kb_mon_thread, NULL, kb_mon_main, st);
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (rc) {
        kb_err("cannot start the monitor thread: %s", strerror(rc));
        close(kb_mon_fd);
        close(kb_mon_wake);
        kb_mon_fd = kb_mon_wake = -1;
        return -1;
    }
    return 0;
}

void kb_dstatus_notify(void)
{
    uint64_t one = 1;
    int e = errno; /* async-signal-safe: called from signal handlers */
    if (kb_mon_wake >= 0 && write(kb_mon_wake, &one, sizeof one) < 0) {
        /* EAGAIN: the counter is full, so a wake-up is pending anyway */
    }
    errno = e;
}

void kb_dstatus_stop(kb_dstatus *st)
{
    if (kb_mon_fd < 0)
        return;
    atomic_store(&st->quit, 1);
    kb_dstatus_notify();
    pthread_join(kb_mon_thread, NULL);
    close(kb_mon_fd);
    close(kb_mon_wake);
    kb_mon_fd = kb_mon_wake = -1;
    unlink(kb_mon_path);
}
