/* writer.c — the writer thread: drains the ring into the recorder (kb_record.h) and
 * flushes the campaign file at least every flush_interval_s, so a crash loses at most
 * that. The acquisition loop never waits for it except at a run's end (writer_drain). */
#define _GNU_SOURCE /* sem_clockwait: the writer sleeps on CLOCK_MONOTONIC, immune to clock steps */
#include "daemon.h"
#include "kb_cli.h"
#include "kb_error.h"
#include "kb_log.h"

#include <errno.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>

static void *writer_main(void *arg)
{
    struct writer *w = arg;
    enum { BATCH = 512 };
    kb_sample buf[BATCH];
    double last_flush = now_mono();
    while (!atomic_load(&w->quit)) {
        /* Wake once per flush interval (config: 0.01-0.5 s), or when kicked (a drain
         * request, quit): the ring holds minutes of samples, and each wake-up is a
         * context switch the daemon's CPU budget at KB_FRAME_RATE_HZ pays for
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

/* The campaign file opened, the ring, the thread. Returns an exit status. */
int writer_start(struct writer *w, const kb_config *cfg, const kb_geometry *geom,
                 const kb_meta *meta, int lockstep)
{
    int rc = kb_record_open(cfg->output, geom, 1, &w->rec);
    if (rc == KB_OK) /* the specimen and test, before the first run (kneebench-file(5)) */
        rc = kb_record_write_meta(w->rec, meta);
    if (rc != KB_OK) {
        kb_err("%s", kb_strerror(rc));
        return KB_EXIT_FAIL;
    }
    kb_record_set_flush_interval(w->rec, cfg->flush_interval_s);
    /* In real time a flush holds a fraction of a chunk, which compressing would redo at
     * every flush: the recorder compresses at run end instead (kb_record.h). In
     * lockstep a flush holds thousands of samples: compressed as they come. */
    kb_record_set_compress_live(w->rec, lockstep);
    w->flush_s = cfg->flush_interval_s;
    pthread_mutex_init(&w->lock, NULL);
    sem_init(&w->drained, 0, 0);
    sem_init(&w->kick, 0, 0);
    /* 2^17 samples: six minutes at KB_FRAME_RATE_HZ before a stalled disk stops a run. */
    if (kb_ring_init(&w->ring, 17) < 0) {
        kb_err("out of memory");
        return KB_EXIT_FAIL;
    }
    /* The thread leaves the signals to the acquisition loop. */
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, &old);
    rc = pthread_create(&w->thread, NULL, writer_main, w);
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (rc) {
        kb_err("cannot start the writer thread: %s", strerror(rc));
        return KB_EXIT_FAIL;
    }
    w->started = 1;
    return KB_EXIT_OK;
}

void writer_drain(struct writer *w)
{
    atomic_store(&w->drain, 1);
    sem_post(&w->kick);
    while (sem_wait(&w->drained) < 0 && errno == EINTR)
        ;
}

/* The campaign file can take no more (disk full, I/O error): say why and how to get
 * the flushed samples back, and drop the recorder; the caller ends the campaign. */
void writer_lost(struct writer *w, const char *why, const char *output)
{
    kb_err("%s", why);
    kb_err("the samples flushed before are in %s; make it readable with: kneebench recover %s", output,
           output);
    kb_record_free(w->rec);
    w->rec = NULL;
    w->broken = 1;
}

/* The thread stopped, the file closed. Returns KB_OK or the close's error. */
int writer_stop(struct writer *w)
{
    int rc = KB_OK;
    if (w->started) {
        atomic_store(&w->quit, 1);
        sem_post(&w->kick);
        pthread_join(w->thread, NULL);
        w->started = 0;
    }
    if (w->rec && (rc = kb_record_close(w->rec)) != KB_OK)
        kb_err("%s", kb_strerror(rc));
    w->rec = NULL;
    kb_ring_destroy(&w->ring);
    return rc;
}
