/* live.c — kneebenchd's live view: libmicrohttpd server, SSE stream, producer hooks.
 * See live.h for the contract and kneebenchd(8) LIVE VIEW for the stream format. */
#include "live.h"

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <microhttpd.h>
#include <netdb.h>
#include <netinet/in.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <jansson.h>

#include "kb_error.h"
#include "kb_log.h"
#include "live_assets.h"
#include "live_ring.h"

#ifndef PACKAGE_VERSION
#define PACKAGE_VERSION "?"
#endif

#define STREAM_VERSION 1
/* Samples put in one "samples" event at most (a client far behind catches up over
 * several events of one tick rather than one huge allocation). */
#define BATCH_MAX 4096

typedef struct stream stream;

struct kb_live {
    struct MHD_Daemon *mhd;
    kb_lring *ring;
    unsigned port;
    char url[192];
    int loopback;           /* bound to a loopback address */
    char hostname[256];     /* this machine's name, also a valid Host header */
    unsigned tick_ms, max_streams;
    atomic_int stopping;
    /* Event streams wait for their next tick suspended (MHD_suspend_connection); the
     * ticker thread resumes them. lock guards slots[] and each stream's suspended flag,
     * so that a stream is resumed only when suspended and none is left suspended at
     * MHD_stop_daemon (both undefined behaviour in libmicrohttpd). */
    pthread_mutex_t lock;
    stream **slots;         /* max_streams entries, NULL when free */
    pthread_t ticker;
    atomic_int ticker_quit;
    int ticker_started;
    atomic_uint streams;
    _Atomic uint64_t streams_total;
    /* Producer-private copy of the status, published whole after each change. */
    kb_lring_status st;
    int gaps_given;         /* this run's gaps come from kb_live_gaps_missed */
    /* /trend: the tracker's latest document (kb_live_trend), swapped under its own lock
     * so neither the producer's ring nor the stream slots' lock is involved. */
    pthread_mutex_t trend_lock;
    char *trend;
};

/* ------------------------------------------------------------------ addresses */

int kb_live_parse_listen(const char *spec, char *host, size_t hostlen, unsigned *port)
{
    if (!spec || !*spec)
        spec = KB_LIVE_DEFAULT_LISTEN;
    const char *p;
    size_t hl;
    const char *h;
    if (spec[0] == '[') {
        const char *e = strchr(spec, ']');
        if (!e || e[1] != ':')
            return kb_error(KB_EINVAL, "--http %s: expected [IPV6]:PORT", spec);
        h = spec + 1;
        hl = (size_t)(e - h);
        p = e + 2;
    } else if ((p = strrchr(spec, ':')) != NULL) {
        h = spec;
        hl = (size_t)(p - spec);
        p++;
    } else {
        h = "127.0.0.1";
        hl = strlen(h);
        p = spec;
    }
    if (hl == 0) {
        h = "127.0.0.1";
        hl = strlen(h);
    }
    if (hl + 1 > hostlen)
        return kb_error(KB_EINVAL, "--http %s: host name too long", spec);
    char *end;
    errno = 0;
    long v = strtol(p, &end, 10);
    if (!*p || *end || errno || v < 0 || v > 65535)
        return kb_error(KB_EINVAL, "--http %s: port must be a number 0-65535", spec);
    memcpy(host, h, hl);
    host[hl] = 0;
    *port = (unsigned)v;
    return KB_OK;
}

static int addr_is_loopback(const struct addrinfo *ai)
{
    if (ai->ai_family == AF_INET)
        return (ntohl(((struct sockaddr_in *)ai->ai_addr)->sin_addr.s_addr) >> 24) == 127;
    if (ai->ai_family == AF_INET6)
        return IN6_IS_ADDR_LOOPBACK(&((struct sockaddr_in6 *)ai->ai_addr)->sin6_addr);
    return 0;
}

/* Parse and resolve spec; *ai is the first address (freeaddrinfo it). */
static int resolve_listen(const char *spec, char *host, size_t hostlen, unsigned *port,
                          struct addrinfo **ai)
{
    int rc = kb_live_parse_listen(spec, host, hostlen, port);
    if (rc)
        return rc;
    struct addrinfo hints = {0};
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    hints.ai_flags = AI_NUMERICSERV;
    char portstr[8];
    snprintf(portstr, sizeof portstr, "%u", *port);
    int gai = getaddrinfo(host, portstr, &hints, ai);
    if (gai)
        return kb_error(KB_EINVAL, "--http %s: cannot resolve %s: %s", spec ? spec : "", host,
                        gai_strerror(gai));
    return KB_OK;
}

int kb_live_check_listen(const char *spec, int allow_remote, int *loopback)
{
    char host[128];
    unsigned port;
    struct addrinfo *ai = NULL;
    int rc = resolve_listen(spec, host, sizeof host, &port, &ai);
    if (rc)
        return rc;
    int lo = addr_is_loopback(ai);
    freeaddrinfo(ai);
    if (loopback)
        *loopback = lo;
    if (!lo && !allow_remote)
        return kb_error(KB_EINVAL, "--http %s: %s is not a loopback address, and the live view "
                        "has no authentication: anyone who can reach it would watch the "
                        "recording. Use 127.0.0.1 and an SSH tunnel, or pass --http-remote "
                        "(live.allow_remote = true) to serve it on a network anyway",
                        spec ? spec : "", host);
    return KB_OK;
}

/* ------------------------------------------------------------------ JSON */

static json_t *jnum(double v)
{
    /* JSON has no NaN or infinity; a missing reading is null. */
    return isfinite(v) ? json_real(v) : json_null();
}

static json_t *jstr(const char *s, size_t max)
{
    json_t *j = json_stringn(s, strnlen(s, max));
    return j ? j : json_string("?"); /* not UTF-8 */
}

static json_t *run_json(const kb_lring_status *st)
{
    return json_pack("{s:I,s:i,s:i,s:o,s:i,s:i,s:o,s:o,s:o,s:i,s:I}",
                     "run", (json_int_t)st->run, "index", st->run_index, "of", st->run_count,
                     "id", jstr(st->run_id, sizeof st->run_id),
                     "dial_flexion", st->dial_flexion, "dial_extension", st->dial_extension,
                     "cadence", jstr(st->cadence, sizeof st->cadence),
                     "cycle_period_s", jnum(st->cycle_period_s), "rate_hz", jnum(st->rate_hz),
                     "cycles", st->cycles, "planned", (json_int_t)st->planned);
}

static json_t *status_json(const kb_live *lv, const kb_lring_status *st)
{
    json_t *j = run_json(st);
    if (!j)
        return NULL;
    json_object_set_new(j, "cycle", json_integer(st->cycle));
    json_object_set_new(j, "samples", json_integer((json_int_t)st->samples));
    json_object_set_new(j, "late", json_integer((json_int_t)st->late));
    json_object_set_new(j, "gaps", json_integer((json_int_t)st->gaps));
    json_object_set_new(j, "missed", json_integer((json_int_t)st->missed));
    json_object_set_new(j, "interlock", json_boolean(st->interlock));
    json_object_set_new(j, "interlock_text", jstr(st->interlock_text, sizeof st->interlock_text));
    json_object_set_new(j, "alarm",
                        st->alarm_rule > 0 ? json_pack("{s:i,s:o,s:o,s:o}", "rule", st->alarm_rule, "action",
                                                       jstr(st->alarm_action, sizeof st->alarm_action), "text",
                                                       jstr(st->alarm_text, sizeof st->alarm_text), "why",
                                                       jstr(st->alarm_why, sizeof st->alarm_why))
                                           : json_null());
    json_object_set_new(j, "state", jstr(st->state, sizeof st->state));
    json_object_set_new(j, "run_status", jstr(st->run_status, sizeof st->run_status));
    json_object_set_new(j, "streams", json_integer(atomic_load(&((kb_live *)lv)->streams)));
    return j;
}

/* ------------------------------------------------------------------ one event stream */

struct stream {
    kb_live *lv;
    struct MHD_Connection *conn;
    size_t slot;           /* index in lv->slots */
    int suspended;         /* under lv->lock */
    atomic_int due;        /* the ticker resumed it: a tick is due */
    uint64_t cursor;       /* next ring sequence number to send */
    uint32_t run_sent;     /* run generation whose "run" event was sent (0: none) */
    int hello_sent;
    int final_sent;        /* the server is stopping and the last tick went out */
    uint64_t dropped_total;
    char *out;             /* pending output: out[off..len) */
    size_t len, off, cap;
    kb_lring_sample batch[BATCH_MAX];
};

static int out_add(stream *s, const char *p, size_t n)
{
    if (s->len + n > s->cap) {
        size_t nc = s->cap ? s->cap : 65536;
        while (nc < s->len + n)
            nc *= 2;
        char *q = realloc(s->out, nc);
        if (!q)
            return -1;
        s->out = q;
        s->cap = nc;
    }
    memcpy(s->out + s->len, p, n);
    s->len += n;
    return 0;
}

/* Append "event: NAME\ndata: JSON\n\n"; takes ownership of j. */
static int out_event(stream *s, const char *name, json_t *j)
{
    if (!j)
        return -1;
    char *txt = json_dumps(j, JSON_COMPACT | JSON_REAL_PRECISION(9));
    json_decref(j);
    if (!txt)
        return -1;
    int rc = 0;
    rc |= out_add(s, "event: ", 7);
    rc |= out_add(s, name, strlen(name));
    rc |= out_add(s, "\ndata: ", 7);
    rc |= out_add(s, txt, strlen(txt));
    rc |= out_add(s, "\n\n", 2);
    free(txt);
    return rc;
}

/* One "samples" event for batch[a..b), which are contiguous in one run. */
static int out_samples(stream *s, size_t a, size_t b)
{
    json_t *t = json_array(), *xc = json_array(), *x = json_array(), *f = json_array(),
           *cy = json_array(), *fl = json_array();
    json_t *j = json_pack("{s:I,s:I,s:o,s:o,s:o,s:o,s:o,s:o}", "run",
                          (json_int_t)s->batch[a].run, "first", (json_int_t)s->batch[a].index,
                          "t", t, "x_cmd", xc, "x", x, "F", f, "cycle", cy, "flags", fl);
    if (!j)
        return -1;
    for (size_t i = a; i < b; i++) {
        const kb_lring_sample *q = &s->batch[i];
        json_array_append_new(t, jnum(q->time));
        json_array_append_new(xc, jnum(q->position_cmd));
        json_array_append_new(x, jnum(q->position));
        json_array_append_new(f, jnum(q->force));
        json_array_append_new(cy, json_integer(q->cycle));
        json_array_append_new(fl, json_integer(q->flags));
    }
    return out_event(s, "samples", j);
}

/* Build the output of one tick: the run event when a new run began, the samples since
 * the cursor (split where the run or the numbering changes), a dropped event when
 * samples were lost, and the status. */
static int stream_tick(stream *s)
{
    kb_live *lv = s->lv;
    kb_lring_status st;
    int have_st = 0;
    if (!s->hello_sent) {
        json_t *h = json_pack("{s:s,s:s,s:i,s:i,s:I}", "server", "kneebenchd", "version",
                              PACKAGE_VERSION, "stream_version", STREAM_VERSION, "tick_ms",
                              (int)lv->tick_ms, "ring", (json_int_t)kb_lring_capacity(lv->ring));
        if (out_event(s, "hello", h))
            return -1;
        s->hello_sent = 1;
        /* Start at the current run's first sample when the ring still has it, so a page
         * opened mid-run shows the run from its start. */
        uint64_t head = kb_lring_head(lv->ring);
        s->cursor = head;
        if (kb_lring_get_status(lv->ring, &st) == 0 && st.run > 0) {
            uint64_t keep = kb_lring_capacity(lv->ring) / 2;
            s->cursor = head - st.run_first > keep ? head - keep : st.run_first;
        }
    }
    uint64_t dropped = 0;
    size_t n = kb_lring_read(lv->ring, &s->cursor, s->batch, BATCH_MAX, &dropped);
    /* Status after the samples: its run generation is then at least theirs. */
    have_st = kb_lring_get_status(lv->ring, &st) == 0;
    size_t a = 0;
    while (a < n) {
        uint32_t run = s->batch[a].run;
        size_t b = a + 1;
        while (b < n && s->batch[b].run == run && s->batch[b].index == s->batch[b - 1].index + 1)
            b++;
        if (run != s->run_sent) {
            if (have_st && st.run == run) {
                if (out_event(s, "run", run_json(&st)))
                    return -1;
                s->run_sent = run;
            } else {
                /* A run that began and ended between two ticks (lockstep runs fast):
                 * its description is gone, so its samples are not shown. */
                dropped += b - a;
                a = b;
                continue;
            }
        }
        if (out_samples(s, a, b))
            return -1;
        a = b;
    }
    if (have_st && st.run != s->run_sent && st.run > 0) {
        if (out_event(s, "run", run_json(&st)))
            return -1;
        s->run_sent = st.run;
    }
    if (dropped) {
        s->dropped_total += dropped;
        if (out_event(s, "dropped", json_pack("{s:I,s:I}", "count", (json_int_t)dropped,
                                              "total", (json_int_t)s->dropped_total)))
            return -1;
    }
    if (have_st && out_event(s, "status", status_json(lv, &st)))
        return -1;
    if (s->len == 0)
        return out_add(s, ": tick\n\n", 8); /* comment: keeps the connection busy */
    return 0;
}

/* Suspend s until the ticker resumes it, unless the server is stopping (then no stream
 * may stay suspended). Returns 1 when suspended. */
static int stream_wait(stream *s)
{
    kb_live *lv = s->lv;
    int waiting = 0;
    pthread_mutex_lock(&lv->lock);
    if (!atomic_load(&lv->stopping)) {
        MHD_suspend_connection(s->conn);
        s->suspended = waiting = 1;
    }
    pthread_mutex_unlock(&lv->lock);
    return waiting;
}

/* libmicrohttpd content reader, called from an event-loop thread: it must never wait.
 * With nothing left to send, the stream builds its next tick when one is due (the
 * ticker resumed it) and otherwise suspends itself and returns 0 (libmicrohttpd's way
 * to say "later"). */
static ssize_t stream_read(void *cls, uint64_t pos, char *buf, size_t max)
{
    stream *s = cls;
    kb_live *lv = s->lv;
    if (s->off == s->len) {
        s->off = s->len = 0;
        if (s->final_sent)
            return MHD_CONTENT_READER_END_OF_STREAM;
        int due = !s->hello_sent || atomic_exchange(&s->due, 0);
        if (!due && !atomic_load(&lv->stopping) && stream_wait(s))
            return 0;
        if (atomic_load(&lv->stopping)) {
            /* One last tick, so a page sees how the campaign ended. */
            s->final_sent = 1;
            if (stream_tick(s) ||
                out_event(s, "end", json_pack("{s:s}", "reason", "server stopping")))
                return MHD_CONTENT_READER_END_WITH_ERROR;
        } else if (stream_tick(s))
            return MHD_CONTENT_READER_END_WITH_ERROR;
    }
    size_t k = s->len - s->off < max ? s->len - s->off : max;
    memcpy(buf, s->out + s->off, k);
    s->off += k;
    return (ssize_t)k;
}

/* Resume every suspended stream (due: it is time for their tick). */
static void resume_streams(kb_live *lv)
{
    for (unsigned i = 0; i < lv->max_streams; i++) {
        stream *s = lv->slots[i];
        if (s && s->suspended) {
            s->suspended = 0;
            atomic_store(&s->due, 1);
            MHD_resume_connection(s->conn);
        }
    }
}

static void *ticker_main(void *arg)
{
    kb_live *lv = arg;
    while (!atomic_load(&lv->ticker_quit)) {
        struct timespec nap = {lv->tick_ms / 1000, (long)(lv->tick_ms % 1000) * 1000000L};
        nanosleep(&nap, NULL);
        pthread_mutex_lock(&lv->lock);
        resume_streams(lv);
        pthread_mutex_unlock(&lv->lock);
    }
    return NULL;
}

static void stream_free(void *cls)
{
    stream *s = cls;
    kb_live *lv = s->lv;
    pthread_mutex_lock(&lv->lock);
    if (lv->slots[s->slot] == s)
        lv->slots[s->slot] = NULL;
    pthread_mutex_unlock(&lv->lock);
    atomic_fetch_sub(&lv->streams, 1);
    kb_debug("live view: event stream closed (%u open)", atomic_load(&lv->streams));
    free(s->out);
    free(s);
}

/* ------------------------------------------------------------------ requests */

static enum MHD_Result reply_text(struct MHD_Connection *c, unsigned code, const char *text,
                                  const char *allow)
{
    struct MHD_Response *r = MHD_create_response_from_buffer(strlen(text), (void *)text,
                                                             MHD_RESPMEM_PERSISTENT);
    if (!r)
        return MHD_NO;
    MHD_add_response_header(r, "Content-Type", "text/plain; charset=utf-8");
    if (allow)
        MHD_add_response_header(r, "Allow", allow);
    enum MHD_Result ret = MHD_queue_response(c, code, r);
    MHD_destroy_response(r);
    return ret;
}

/* The page must not be readable by a web site that rebinds its own name to this
 * machine's address (127.0.0.1, or its LAN address when remote access is allowed):
 * accept only Host headers naming an address, localhost or this machine's own name,
 * which a rebinding site cannot make a browser send. */
static int host_ok(const kb_live *lv, const char *host)
{
    if (!host)
        return 1; /* HTTP/1.0 */
    char h[256];
    size_t n = strlen(host);
    if (n >= sizeof h)
        return 0;
    memcpy(h, host, n + 1);
    if (h[0] == '[')
        return strchr(h, ']') != NULL; /* IPv6 literal */
    char *colon = strrchr(h, ':');
    if (colon)
        *colon = 0;
    if (strcmp(h, "localhost") == 0 || (lv->hostname[0] && strcasecmp(h, lv->hostname) == 0))
        return 1;
    struct in_addr a;
    return inet_pton(AF_INET, h, &a) == 1;
}

/* A new event stream in a free slot; NULL (503) when max_streams are open or the
 * server is stopping. */
static stream *stream_new(kb_live *lv, struct MHD_Connection *c)
{
    stream *s = NULL;
    pthread_mutex_lock(&lv->lock);
    for (unsigned i = 0; i < lv->max_streams && !atomic_load(&lv->stopping); i++)
        if (!lv->slots[i]) {
            if ((s = calloc(1, sizeof *s))) {
                s->lv = lv;
                s->conn = c;
                s->slot = i;
                lv->slots[i] = s;
                atomic_fetch_add(&lv->streams, 1);
                atomic_fetch_add(&lv->streams_total, 1);
            }
            break;
        }
    pthread_mutex_unlock(&lv->lock);
    return s;
}

/* A JSON document TXT (malloc'd; taken over) as a 200 answer nobody caches. */
static enum MHD_Result reply_json(struct MHD_Connection *c, char *txt)
{
    struct MHD_Response *r = MHD_create_response_from_buffer(strlen(txt), txt, MHD_RESPMEM_MUST_FREE);
    if (!r) {
        free(txt);
        return MHD_NO;
    }
    MHD_add_response_header(r, "Content-Type", "application/json");
    MHD_add_response_header(r, "Cache-Control", "no-store");
    enum MHD_Result ret = MHD_queue_response(c, MHD_HTTP_OK, r);
    MHD_destroy_response(r);
    return ret;
}

/* /trend: a copy of the tracker's latest document; before any run was tracked, 204 No
 * Content: nothing to show yet is no error (a 404 there, polled by the page from its
 * load, was logged by every browser as a failed resource). */
static enum MHD_Result reply_trend(kb_live *lv, struct MHD_Connection *c)
{
    pthread_mutex_lock(&lv->trend_lock);
    char *txt = lv->trend ? strdup(lv->trend) : NULL;
    pthread_mutex_unlock(&lv->trend_lock);
    if (!txt)
        return reply_text(c, MHD_HTTP_NO_CONTENT, "", NULL);
    return reply_json(c, txt);
}

void kb_live_trend(kb_live *lv, const char *json)
{
    if (!lv || !json)
        return;
    char *copy = strdup(json), *old;
    if (!copy)
        return;
    pthread_mutex_lock(&lv->trend_lock);
    old = lv->trend;
    lv->trend = copy;
    pthread_mutex_unlock(&lv->trend_lock);
    free(old);
}

static enum MHD_Result on_request(void *cls, struct MHD_Connection *c, const char *url,
                                  const char *method, const char *version,
                                  const char *upload_data, size_t *upload_data_size,
                                  void **con_cls)
{
    kb_live *lv = cls;
    int head = strcmp(method, MHD_HTTP_METHOD_HEAD) == 0;
    if (strcmp(method, MHD_HTTP_METHOD_GET) != 0 && !head)
        return reply_text(c, MHD_HTTP_METHOD_NOT_ALLOWED,
                          "405 the live view is read-only: only GET and HEAD\n", "GET, HEAD");
    if (*upload_data_size) /* a GET with a body: not ours */
        return reply_text(c, MHD_HTTP_BAD_REQUEST, "400 unexpected request body\n", NULL);
    if (!host_ok(lv, MHD_lookup_connection_value(c, MHD_HEADER_KIND, MHD_HTTP_HEADER_HOST)))
        return reply_text(c, MHD_HTTP_FORBIDDEN, "403 unexpected Host header\n", NULL);

    if (strcmp(url, "/events") == 0) {
        stream *s = stream_new(lv, c);
        if (!s)
            return reply_text(c, MHD_HTTP_SERVICE_UNAVAILABLE, "503 too many live streams\n",
                              NULL);
        /* A stream makes progress every tick: one that made none for this long has a
         * client that stopped reading. */
        MHD_set_connection_option(c, MHD_CONNECTION_OPTION_TIMEOUT, (unsigned)30);
        struct MHD_Response *r =
            MHD_create_response_from_callback(MHD_SIZE_UNKNOWN, 64 * 1024, stream_read, s,
                                              stream_free);
        if (!r) {
            stream_free(s);
            return MHD_NO;
        }
        /* Keep what waits in the kernel for a slow client small: it then gets recent
         * samples with a "dropped" event rather than ever older ones. */
        const union MHD_ConnectionInfo *ci =
            MHD_get_connection_info(c, MHD_CONNECTION_INFO_CONNECTION_FD);
        if (ci) {
            int sndbuf = 64 * 1024;
            setsockopt(ci->connect_fd, SOL_SOCKET, SO_SNDBUF, &sndbuf, sizeof sndbuf);
        }
        kb_debug("live view: event stream opened (%u open)", atomic_load(&lv->streams));
        MHD_add_response_header(r, "Content-Type", "text/event-stream");
        MHD_add_response_header(r, "Cache-Control", "no-store");
        enum MHD_Result ret = MHD_queue_response(c, MHD_HTTP_OK, r);
        MHD_destroy_response(r);
        return ret;
    }
    if (strcmp(url, "/status") == 0) {
        kb_lring_status st;
        if (kb_lring_get_status(lv->ring, &st) != 0)
            return reply_text(c, MHD_HTTP_SERVICE_UNAVAILABLE, "503 busy, retry\n", NULL);
        json_t *j = status_json(lv, &st);
        char *txt = j ? json_dumps(j, JSON_COMPACT | JSON_REAL_PRECISION(9)) : NULL;
        json_decref(j);
        if (!txt)
            return MHD_NO;
        return reply_json(c, txt);
    }
    if (strcmp(url, "/trend") == 0)
        return reply_trend(lv, c);
    const char *path = strcmp(url, "/") == 0 ? "/index.html" : url;
    for (const kb_live_asset *a = kb_live_assets; a->path; a++) {
        if (strcmp(a->path, path) != 0)
            continue;
        struct MHD_Response *r = MHD_create_response_from_buffer(
            a->size, (void *)a->data, MHD_RESPMEM_PERSISTENT);
        if (!r)
            return MHD_NO;
        MHD_add_response_header(r, "Content-Type", a->type);
        MHD_add_response_header(r, "Cache-Control", "no-cache");
        MHD_add_response_header(r, "X-Content-Type-Options", "nosniff");
        enum MHD_Result ret = MHD_queue_response(c, MHD_HTTP_OK, r);
        MHD_destroy_response(r);
        return ret;
    }
    return reply_text(c, MHD_HTTP_NOT_FOUND, "404 not found\n", NULL);
}

static void mhd_log(void *cls, const char *fmt, va_list ap)
{
    char msg[512];
    vsnprintf(msg, sizeof msg, fmt, ap);
    size_t n = strlen(msg);
    while (n && (msg[n - 1] == '\n'))
        msg[--n] = 0;
    kb_debug("live view: libmicrohttpd: %s", msg);
}

/* ------------------------------------------------------------------ start / stop */

/* Connections at once: what was asked, and fewer when the descriptor limit is low. The
 * process keeps its descriptors below 1024 that way (with the default soft limit), which
 * matters: libmodbus waits for the frame with select(), which cannot take a higher fd. */
static unsigned connection_limit(unsigned want)
{
    struct rlimit rl;
    if (getrlimit(RLIMIT_NOFILE, &rl) == 0 && rl.rlim_cur != RLIM_INFINITY &&
        rl.rlim_cur < (rlim_t)want + 128)
        want = rl.rlim_cur > 160 ? (unsigned)(rl.rlim_cur - 128) : 32;
    return want;
}

static void live_free(kb_live *lv)
{
    if (lv->ticker_started) {
        atomic_store(&lv->ticker_quit, 1);
        pthread_join(lv->ticker, NULL);
    }
    if (lv->mhd)
        MHD_stop_daemon(lv->mhd); /* closes every connection */
    pthread_mutex_destroy(&lv->lock);
    pthread_mutex_destroy(&lv->trend_lock);
    free(lv->trend);
    kb_lring_free(lv->ring);
    free(lv->slots);
    free(lv);
}

static kb_live *live_new(const kb_live_options *o)
{
    kb_live *lv = calloc(1, sizeof *lv);
    if (!lv)
        return NULL;
    lv->tick_ms = o->tick_ms ? o->tick_ms : 50;
    lv->max_streams = o->max_streams ? o->max_streams : 16;
    atomic_init(&lv->stopping, 0);
    atomic_init(&lv->streams, 0);
    atomic_init(&lv->streams_total, 0);
    atomic_init(&lv->ticker_quit, 0);
    pthread_mutex_init(&lv->lock, NULL);
    pthread_mutex_init(&lv->trend_lock, NULL);
    if (gethostname(lv->hostname, sizeof lv->hostname) < 0)
        lv->hostname[0] = 0;
    lv->hostname[sizeof lv->hostname - 1] = 0;
    lv->slots = calloc(lv->max_streams, sizeof *lv->slots);
    if (!lv->slots || kb_lring_new(o->ring_capacity ? o->ring_capacity : 16384, &lv->ring)) {
        free(lv->slots);
        free(lv);
        return NULL;
    }
    kb_lring_get_status(lv->ring, &lv->st);
    return lv;
}

int kb_live_start(const kb_live_options *opt, kb_live **out)
{
    *out = NULL;
    kb_live_options o = {0};
    if (opt)
        o = *opt;
    char host[128];
    unsigned port;
    struct addrinfo *ai = NULL;
    int loopback, rc = kb_live_check_listen(o.listen, o.allow_remote, &loopback);
    if (rc || (rc = resolve_listen(o.listen, host, sizeof host, &port, &ai)))
        return rc;
    kb_live *lv = live_new(&o);
    if (!lv) {
        freeaddrinfo(ai);
        return kb_error(KB_ENOMEM, "live view: out of memory");
    }
    lv->loopback = loopback;

    /* Event loops (epoll on Linux), not a thread per connection: an idle or slowloris
     * connection then holds a socket and its 32 KiB buffer, never a thread, and the
     * limit can be in the hundreds. Two loops, so that building one stream's tick does
     * not delay a /status on the other. */
    unsigned flags = MHD_USE_AUTO | MHD_USE_INTERNAL_POLLING_THREAD | MHD_ALLOW_SUSPEND_RESUME |
                     MHD_USE_ERROR_LOG | MHD_USE_ITC;
    if (ai->ai_family == AF_INET6)
        flags |= MHD_USE_IPv6;
    unsigned limit = connection_limit(o.max_connections ? o.max_connections : 512);
    /* On a network, one client address cannot take every connection; on loopback every
     * client is 127.0.0.1 (an SSH tunnel too), so no such limit there. */
    unsigned per_ip = loopback ? 0 : 32;
    lv->mhd = MHD_start_daemon(
        flags, (uint16_t)port, NULL, NULL, on_request, lv,
        MHD_OPTION_EXTERNAL_LOGGER, mhd_log, NULL, /* first, so that it gets every message */
        MHD_OPTION_SOCK_ADDR, ai->ai_addr,
        MHD_OPTION_THREAD_POOL_SIZE, (unsigned)2,
        MHD_OPTION_CONNECTION_LIMIT, limit,
        MHD_OPTION_PER_IP_CONNECTION_LIMIT, per_ip,
        /* A connection that sends nothing (an idle or half-open one) for this long is
         * closed; a slow stream reader keeps making progress and stays (dropping samples). */
        MHD_OPTION_CONNECTION_TIMEOUT, o.idle_timeout_s ? o.idle_timeout_s : 10u,
        MHD_OPTION_END);
    int family = ai->ai_family;
    freeaddrinfo(ai);
    if (!lv->mhd) {
        live_free(lv);
        return kb_error(KB_EIO, "live view: cannot listen on %s port %u (in use, or not an "
                        "address of this machine)", host, port);
    }
    if ((rc = pthread_create(&lv->ticker, NULL, ticker_main, lv)) != 0) {
        live_free(lv);
        return kb_error(KB_EIO, "live view: cannot start its ticker thread: %s", strerror(rc));
    }
    lv->ticker_started = 1;
    const union MHD_DaemonInfo *di = MHD_get_daemon_info(lv->mhd, MHD_DAEMON_INFO_BIND_PORT);
    lv->port = di ? di->port : port;
    if (family == AF_INET6)
        snprintf(lv->url, sizeof lv->url, "http://[%s]:%u/", host, lv->port);
    else
        snprintf(lv->url, sizeof lv->url, "http://%s:%u/", host, lv->port);
    if (!loopback)
        kb_warn("live view on %s port %u, not a loopback address (--http-remote): anyone who "
                "can reach this machine can watch the recording, there is no authentication",
                host, lv->port);
    kb_debug("live view: at most %u connections, %u event streams", limit, lv->max_streams);
    *out = lv;
    return KB_OK;
}

void kb_live_stop(kb_live *lv)
{
    if (!lv)
        return;
    /* Stopping, and every waiting stream resumed: from now on none suspends again. */
    pthread_mutex_lock(&lv->lock);
    atomic_store(&lv->stopping, 1);
    resume_streams(lv);
    pthread_mutex_unlock(&lv->lock);
    /* Give open streams up to 2 s to send their last tick and "end" (a client that
     * does not read is not waited for longer), then close everything. */
    for (int i = 0; i < 100 && atomic_load(&lv->streams) > 0; i++) {
        struct timespec nap = {0, 20 * 1000000L};
        nanosleep(&nap, NULL);
    }
    live_free(lv);
}

unsigned kb_live_port(const kb_live *lv) { return lv ? lv->port : 0; }
const char *kb_live_url(const kb_live *lv) { return lv ? lv->url : ""; }
unsigned kb_live_streams(const kb_live *lv)
{
    return lv ? atomic_load(&((kb_live *)lv)->streams) : 0;
}
uint64_t kb_live_streams_total(const kb_live *lv)
{
    return lv ? atomic_load(&((kb_live *)lv)->streams_total) : 0;
}

/* ------------------------------------------------------------------ producer */

static void copy_text(char *dst, size_t n, const char *src)
{
    if (!src)
        src = "";
    size_t k = strnlen(src, n - 1);
    memcpy(dst, src, k);
    memset(dst + k, 0, n - k);
}

static void publish(kb_live *lv) { kb_lring_set_status(lv->ring, &lv->st); }

static void set_counters(kb_lring_status *st, const kb_live_counters *c)
{
    if (!c)
        return;
    st->samples = c->samples;
    st->late = c->late;
    st->gaps = c->gaps;
    st->missed = c->missed;
}

void kb_live_campaign(kb_live *lv, int run_count)
{
    if (!lv)
        return;
    lv->st.run_count = run_count;
    publish(lv);
}

void kb_live_run_begin(kb_live *lv, const kb_run_info *info, int index, uint64_t planned)
{
    if (!lv)
        return;
    kb_lring_status *st = &lv->st;
    st->run++;
    st->run_index = index;
    if (st->run_count < index)
        st->run_count = index;
    copy_text(st->run_id, sizeof st->run_id, info->id);
    st->dial_flexion = info->dial_flexion;
    st->dial_extension = info->dial_extension;
    copy_text(st->cadence, sizeof st->cadence, info->cadence);
    st->cycle_period_s = info->cycle_period_s;
    st->rate_hz = info->rate_hz;
    st->cycles = info->cycles;
    st->planned = planned;
    st->run_first = kb_lring_head(lv->ring);
    st->cycle = -1;
    st->samples = st->late = st->gaps = st->missed = 0;
    lv->gaps_given = 0;
    copy_text(st->state, sizeof st->state, "recording");
    copy_text(st->run_status, sizeof st->run_status, "");
    publish(lv);
}

void kb_live_sample(kb_live *lv, double time, double position_cmd, double position,
                    double force, int cycle, unsigned flags, const kb_live_counters *c)
{
    if (!lv)
        return;
    kb_lring_sample s = {
        .time = time,
        .position_cmd = position_cmd,
        .position = position,
        .force = force,
        .index = c ? (c->samples ? c->samples - 1 : 0) : lv->st.samples,
        .run = lv->st.run,
        .cycle = (int16_t)(cycle < -1 ? -1 : cycle > 32767 ? 32767 : cycle),
        .flags = (uint16_t)flags,
    };
    kb_lring_push(lv->ring, &s);
    lv->st.cycle = cycle;
    if (c) {
        set_counters(&lv->st, c);
    } else {
        lv->st.samples++;
        lv->st.late += (flags & KB_FLAG_LATE) != 0;
        if ((flags & KB_FLAG_GAP) && !lv->gaps_given)
            lv->st.gaps++;
    }
    if (flags & KB_FLAG_INTERLOCK)
        lv->st.interlock = 1;
    publish(lv);
}

void kb_live_gaps_missed(kb_live *lv, uint64_t gaps, uint64_t missed)
{
    if (!lv)
        return;
    lv->gaps_given = 1;
    lv->st.gaps = gaps;
    lv->st.missed = missed;
}

void kb_live_interlock(kb_live *lv, const char *why)
{
    if (!lv)
        return;
    lv->st.interlock = why != NULL;
    copy_text(lv->st.interlock_text, sizeof lv->st.interlock_text, why);
    publish(lv);
}

void kb_live_alarm(kb_live *lv, int rule, const char *action, const char *text, const char *why)
{
    if (!lv)
        return;
    lv->st.alarm_rule = rule;
    copy_text(lv->st.alarm_action, sizeof lv->st.alarm_action, action);
    copy_text(lv->st.alarm_text, sizeof lv->st.alarm_text, text);
    copy_text(lv->st.alarm_why, sizeof lv->st.alarm_why, why);
    publish(lv);
}

void kb_live_state(kb_live *lv, const char *state)
{
    if (!lv)
        return;
    copy_text(lv->st.state, sizeof lv->st.state, state);
    publish(lv);
}

void kb_live_run_end(kb_live *lv, const char *status, const kb_live_counters *c)
{
    if (!lv)
        return;
    set_counters(&lv->st, c);
    copy_text(lv->st.run_status, sizeof lv->st.run_status, status);
    copy_text(lv->st.state, sizeof lv->st.state, "ended");
    publish(lv);
}
