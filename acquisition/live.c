/* live.c — kneebenchd's live view: libmicrohttpd server, SSE stream, producer hooks.
 * See live.h for the contract and kneebenchd(8) LIVE VIEW for the stream format. */
#include "live.h"

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <microhttpd.h>
#include <netdb.h>
#include <netinet/in.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>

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

struct kb_live {
    struct MHD_Daemon *mhd;
    kb_lring *ring;
    unsigned port;
    char url[192];
    int loopback;           /* bound to a loopback address: check Host (DNS rebinding) */
    unsigned tick_ms, max_streams;
    atomic_int stopping;
    atomic_uint streams;
    _Atomic uint64_t streams_total;
    /* Producer-private copy of the status, published whole after each change. */
    kb_lring_status st;
    int gaps_given;         /* this run's gaps come from kb_live_gaps_missed */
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
    json_object_set_new(j, "state", jstr(st->state, sizeof st->state));
    json_object_set_new(j, "run_status", jstr(st->run_status, sizeof st->run_status));
    json_object_set_new(j, "streams", json_integer(atomic_load(&((kb_live *)lv)->streams)));
    return j;
}

/* ------------------------------------------------------------------ one event stream */

typedef struct stream {
    kb_live *lv;
    uint64_t cursor;       /* next ring sequence number to send */
    uint32_t run_sent;     /* run generation whose "run" event was sent (0: none) */
    int hello_sent;
    int final_sent;        /* the server is stopping and the last tick went out */
    uint64_t dropped_total;
    struct timespec next_tick;
    char *out;             /* pending output: out[off..len) */
    size_t len, off, cap;
    kb_lring_sample batch[BATCH_MAX];
} stream;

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

static void ts_add_ms(struct timespec *t, unsigned ms)
{
    t->tv_nsec += (long)(ms % 1000) * 1000000L;
    t->tv_sec += ms / 1000 + t->tv_nsec / 1000000000L;
    t->tv_nsec %= 1000000000L;
}

static int ts_before(const struct timespec *a, const struct timespec *b)
{
    return a->tv_sec < b->tv_sec || (a->tv_sec == b->tv_sec && a->tv_nsec < b->tv_nsec);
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

/* libmicrohttpd content reader. One thread per connection (MHD_USE_THREAD_PER_CONNECTION)
 * so waiting here for the next tick holds only this client's thread. */
static ssize_t stream_read(void *cls, uint64_t pos, char *buf, size_t max)
{
    stream *s = cls;
    kb_live *lv = s->lv;
    if (s->off == s->len) {
        s->off = s->len = 0;
        if (s->hello_sent) {
            for (;;) {
                if (atomic_load(&lv->stopping)) {
                    /* One last tick, so a page sees how the campaign ended. */
                    if (s->final_sent)
                        return MHD_CONTENT_READER_END_OF_STREAM;
                    s->final_sent = 1;
                    if (stream_tick(s) ||
                        out_event(s, "end", json_pack("{s:s}", "reason", "server stopping")))
                        return MHD_CONTENT_READER_END_WITH_ERROR;
                    goto copy;
                }
                struct timespec now;
                clock_gettime(CLOCK_MONOTONIC, &now);
                if (!ts_before(&now, &s->next_tick))
                    break;
                struct timespec nap = {0, 10 * 1000000L}; /* re-check stopping often */
                nanosleep(&nap, NULL);
            }
        }
        clock_gettime(CLOCK_MONOTONIC, &s->next_tick);
        ts_add_ms(&s->next_tick, lv->tick_ms);
        if (stream_tick(s))
            return MHD_CONTENT_READER_END_WITH_ERROR;
    }
copy:;
    size_t k = s->len - s->off < max ? s->len - s->off : max;
    memcpy(buf, s->out + s->off, k);
    s->off += k;
    return (ssize_t)k;
}

static void stream_free(void *cls)
{
    stream *s = cls;
    atomic_fetch_sub(&s->lv->streams, 1);
    kb_debug("live view: event stream closed (%u open)", atomic_load(&s->lv->streams));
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

/* A page on loopback must not be readable by a web site that rebinds its own name to
 * 127.0.0.1: accept only Host headers naming an address or localhost. */
static int host_ok(const char *host)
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
    if (strcmp(h, "localhost") == 0)
        return 1;
    struct in_addr a;
    return inet_pton(AF_INET, h, &a) == 1;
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
    if (lv->loopback &&
        !host_ok(MHD_lookup_connection_value(c, MHD_HEADER_KIND, MHD_HTTP_HEADER_HOST)))
        return reply_text(c, MHD_HTTP_FORBIDDEN, "403 unexpected Host header\n", NULL);

    if (strcmp(url, "/events") == 0) {
        if (atomic_fetch_add(&lv->streams, 1) >= lv->max_streams) {
            atomic_fetch_sub(&lv->streams, 1);
            return reply_text(c, MHD_HTTP_SERVICE_UNAVAILABLE, "503 too many live streams\n",
                              NULL);
        }
        stream *s = calloc(1, sizeof *s);
        if (!s) {
            atomic_fetch_sub(&lv->streams, 1);
            return MHD_NO;
        }
        s->lv = lv;
        atomic_fetch_add(&lv->streams_total, 1);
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
        struct MHD_Response *r =
            MHD_create_response_from_buffer(strlen(txt), txt, MHD_RESPMEM_MUST_FREE);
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

int kb_live_start(const kb_live_options *opt, kb_live **out)
{
    *out = NULL;
    kb_live_options o = {0};
    if (opt)
        o = *opt;
    char host[128];
    unsigned port;
    int rc = kb_live_parse_listen(o.listen, host, sizeof host, &port);
    if (rc)
        return rc;
    struct addrinfo hints = {0}, *ai = NULL;
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    hints.ai_flags = AI_NUMERICSERV;
    char portstr[8];
    snprintf(portstr, sizeof portstr, "%u", port);
    int gai = getaddrinfo(host, portstr, &hints, &ai);
    if (gai)
        return kb_error(KB_EINVAL, "--http %s: cannot resolve %s: %s", o.listen ? o.listen : "",
                        host, gai_strerror(gai));

    kb_live *lv = calloc(1, sizeof *lv);
    if (!lv) {
        freeaddrinfo(ai);
        return kb_error(KB_ENOMEM, "live view: out of memory");
    }
    lv->tick_ms = o.tick_ms ? o.tick_ms : 50;
    lv->max_streams = o.max_streams ? o.max_streams : 16;
    atomic_init(&lv->stopping, 0);
    atomic_init(&lv->streams, 0);
    atomic_init(&lv->streams_total, 0);
    rc = kb_lring_new(o.ring_capacity ? o.ring_capacity : 16384, &lv->ring);
    if (rc) {
        free(lv);
        freeaddrinfo(ai);
        return rc;
    }
    kb_lring_get_status(lv->ring, &lv->st);

    unsigned flags = MHD_USE_THREAD_PER_CONNECTION | MHD_USE_INTERNAL_POLLING_THREAD |
                     MHD_USE_ERROR_LOG | MHD_USE_ITC;
    if (ai->ai_family == AF_INET6)
        flags |= MHD_USE_IPv6;
    if (ai->ai_family == AF_INET)
        lv->loopback = (ntohl(((struct sockaddr_in *)ai->ai_addr)->sin_addr.s_addr) >> 24) == 127;
    else if (ai->ai_family == AF_INET6)
        lv->loopback = IN6_IS_ADDR_LOOPBACK(&((struct sockaddr_in6 *)ai->ai_addr)->sin6_addr);
    lv->mhd = MHD_start_daemon(
        flags, (uint16_t)port, NULL, NULL, on_request, lv,
        MHD_OPTION_EXTERNAL_LOGGER, mhd_log, NULL, /* first, so that it gets every message */
        MHD_OPTION_SOCK_ADDR, ai->ai_addr,
        MHD_OPTION_CONNECTION_LIMIT, (unsigned)(lv->max_streams + 8),
        /* A client that stops reading altogether is closed after this; a slow one
         * keeps making progress and stays (dropping samples). */
        MHD_OPTION_CONNECTION_TIMEOUT, (unsigned)30, MHD_OPTION_END);
    int family = ai->ai_family;
    freeaddrinfo(ai);
    if (!lv->mhd) {
        kb_lring_free(lv->ring);
        free(lv);
        return kb_error(KB_EIO, "live view: cannot listen on %s port %u (in use, or not an "
                        "address of this machine)", host, port);
    }
    const union MHD_DaemonInfo *di = MHD_get_daemon_info(lv->mhd, MHD_DAEMON_INFO_BIND_PORT);
    lv->port = di ? di->port : port;
    if (family == AF_INET6)
        snprintf(lv->url, sizeof lv->url, "http://[%s]:%u/", host, lv->port);
    else
        snprintf(lv->url, sizeof lv->url, "http://%s:%u/", host, lv->port);
    *out = lv;
    return KB_OK;
}

void kb_live_stop(kb_live *lv)
{
    if (!lv)
        return;
    atomic_store(&lv->stopping, 1);
    /* Give open streams up to 2 s to send their last tick and "end" (a client that
     * does not read is not waited for longer), then close everything. */
    for (int i = 0; i < 100 && atomic_load(&lv->streams) > 0; i++) {
        struct timespec nap = {0, 20 * 1000000L};
        nanosleep(&nap, NULL);
    }
    MHD_stop_daemon(lv->mhd); /* joins every connection thread */
    kb_lring_free(lv->ring);
    free(lv);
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
