/* test_live.c — the live view's ring and HTTP server (acquisition/live_ring.h, live.h).
 *
 * Ring: order and content, exact loss accounting when a reader falls behind, no torn
 * sample under a concurrent producer. Server (on loopback, port 0): the page and its
 * assets, read-only routes (every other method refused), the event stream's samples
 * against what was pushed, a client that stops reading (samples dropped and counted,
 * the producer never held up), and clients that vanish (cleaned up). Waits are bounded
 * polls; nothing here asserts on wall-clock time. */
#define _GNU_SOURCE /* memmem */
#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <netdb.h>
#include <poll.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <jansson.h>

#include "kb_error.h"
#include "kb_test.h"
#include "live.h"
#include "live_ring.h"

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

static void nap_ms(int ms)
{
    struct timespec t = {ms / 1000, (ms % 1000) * 1000000L};
    nanosleep(&t, NULL);
}

static kb_lring_sample mk(uint64_t i, uint32_t run)
{
    /* Every field derived from i, so a torn copy (fields of two samples) shows. */
    kb_lring_sample s = {.time = i / 361.4, .position_cmd = i * 1e-6, .position = i * 2e-6,
                        .force = -(double)i, .index = i, .run = run,
                        .cycle = (int16_t)(i % 7), .flags = (uint16_t)(i & 7)};
    return s;
}

static int consistent(const kb_lring_sample *s)
{
    kb_lring_sample w = mk(s->index, s->run);
    return memcmp(&w, s, sizeof w) == 0;
}

/* ------------------------------------------------------------------ ring */

static void test_ring_basic(void)
{
    kb_lring *r;
    KB_CHECK(kb_lring_new(1000, &r) == 0, "ring_new");
    KB_CHECK(kb_lring_capacity(r) == 1024, "capacity rounds up to a power of two: %zu",
             kb_lring_capacity(r));
    for (uint64_t i = 0; i < 100; i++) {
        kb_lring_sample s = mk(i, 1);
        kb_lring_push(r, &s);
    }
    kb_lring_sample out[256];
    uint64_t cur = 0, dropped = 0;
    size_t n = kb_lring_read(r, &cur, out, 256, &dropped);
    KB_CHECK(n == 100 && dropped == 0 && cur == 100, "read back %zu, dropped %llu", n,
             (unsigned long long)dropped);
    int ok = 1;
    for (size_t i = 0; i < n; i++)
        ok &= out[i].index == i && consistent(&out[i]);
    KB_CHECK(ok, "samples come back in order and intact");
    KB_CHECK(kb_lring_read(r, &cur, out, 256, &dropped) == 0, "nothing more to read");

    /* Fall far behind: everything overwritten is counted, nothing invented. */
    uint64_t pushed = 100 + 5000;
    for (uint64_t i = 100; i < pushed; i++) {
        kb_lring_sample s = mk(i, 1);
        kb_lring_push(r, &s);
    }
    uint64_t got = 0, first = UINT64_MAX, last = 0;
    ok = 1;
    while ((n = kb_lring_read(r, &cur, out, 256, &dropped)) > 0) {
        for (size_t i = 0; i < n; i++) {
            ok &= consistent(&out[i]);
            if (first == UINT64_MAX)
                first = out[i].index;
            ok &= out[i].index == first + got + i;
            last = out[i].index;
        }
        got += n;
    }
    KB_CHECK(ok, "after the jump the samples are contiguous and intact");
    KB_CHECK(dropped > 0 && got + dropped == pushed - 100,
             "read %llu + dropped %llu == pushed since %llu", (unsigned long long)got,
             (unsigned long long)dropped, (unsigned long long)(pushed - 100));
    KB_CHECK(last == pushed - 1 && first == 100 + dropped, "newest sample kept (%llu, first %llu)",
             (unsigned long long)last, (unsigned long long)first);

    kb_lring_status st, back;
    memset(&st, 0, sizeof st);
    st.run = 7;
    st.run_index = 3;
    st.samples = 12345;
    strcpy(st.run_id, "F090E180_fast");
    kb_lring_set_status(r, &st);
    KB_CHECK(kb_lring_get_status(r, &back) == 0 && memcmp(&st, &back, sizeof st) == 0,
             "status comes back whole");
    kb_lring_free(r);
}

typedef struct stress {
    kb_lring *r;
    uint64_t total;
    atomic_int done;
} stress;

static void *producer(void *p)
{
    stress *s = p;
    for (uint64_t i = 0; i < s->total; i++) {
        kb_lring_sample x = mk(i, 2);
        kb_lring_push(s->r, &x);
        kb_lring_status st;
        memset(&st, 0, sizeof st);
        st.samples = i + 1;
        st.late = i + 1; /* the reader checks both words come from one write */
        kb_lring_set_status(s->r, &st);
    }
    atomic_store(&s->done, 1);
    return NULL;
}

static void test_ring_concurrent(void)
{
    stress s = {.total = 400000};
    atomic_init(&s.done, 0);
    KB_CHECK(kb_lring_new(256, &s.r) == 0, "ring_new");
    pthread_t th;
    pthread_create(&th, NULL, producer, &s);
    uint64_t cur = 0, dropped = 0, got = 0, prev = 0;
    int ok = 1, st_ok = 1;
    kb_lring_sample out[64];
    for (;;) {
        int fin = atomic_load(&s.done);
        size_t n = kb_lring_read(s.r, &cur, out, 64, &dropped);
        for (size_t i = 0; i < n; i++) {
            ok &= consistent(&out[i]) && (got + i == 0 && prev == 0 ? 1 : out[i].index > prev);
            prev = out[i].index;
        }
        got += n;
        kb_lring_status st;
        if (kb_lring_get_status(s.r, &st) == 0)
            st_ok &= st.samples == st.late;
        if (fin && n == 0)
            break;
    }
    pthread_join(th, NULL);
    KB_CHECK(ok, "no torn or out-of-order sample under a concurrent producer");
    KB_CHECK(st_ok, "no torn status");
    KB_CHECK(got + dropped == s.total, "read %llu + dropped %llu == %llu pushed",
             (unsigned long long)got, (unsigned long long)dropped,
             (unsigned long long)s.total);
    kb_lring_free(s.r);
}

/* ------------------------------------------------------------------ HTTP client */

static int connect_to(unsigned port, int rcvbuf)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    if (fd < 0)
        return -1;
    if (rcvbuf > 0)
        setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
    struct sockaddr_in a = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port)};
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (connect(fd, (struct sockaddr *)&a, sizeof a) != 0) {
        close(fd);
        return -1;
    }
    return fd;
}

static int send_all(int fd, const char *p, size_t n)
{
    while (n) {
        ssize_t k = send(fd, p, n, MSG_NOSIGNAL);
        if (k <= 0)
            return -1;
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

/* One HTTP/1.0 request; the whole response (headers and body) into *resp. */
static int http(unsigned port, const char *method, const char *path, const char *extra,
                char **resp)
{
    *resp = NULL;
    int fd = connect_to(port, 0);
    if (fd < 0)
        return -1;
    char req[1024];
    snprintf(req, sizeof req, "%s %s HTTP/1.0\r\nHost: 127.0.0.1:%u\r\n%s\r\n", method, path,
             port, extra ? extra : "");
    if (send_all(fd, req, strlen(req))) {
        close(fd);
        return -1;
    }
    size_t len = 0, cap = 4096;
    char *buf = malloc(cap);
    double deadline = now_s() + 10;
    for (;;) {
        struct pollfd p = {fd, POLLIN, 0};
        if (poll(&p, 1, 200) <= 0) {
            if (now_s() > deadline)
                break;
            continue;
        }
        if (len + 4096 > cap)
            buf = realloc(buf, cap *= 2);
        ssize_t k = recv(fd, buf + len, cap - len - 1, 0);
        if (k <= 0)
            break;
        len += (size_t)k;
    }
    close(fd);
    buf[len] = 0;
    *resp = buf;
    int code = 0;
    sscanf(buf, "HTTP/1.%*d %d", &code);
    return code;
}

/* An event stream reader over a raw socket (HTTP/1.0: no chunked encoding). */
typedef struct sse {
    int fd;
    char *buf;
    size_t len, cap;
    int headers_done;
} sse;

static int sse_open(sse *s, unsigned port, int rcvbuf)
{
    memset(s, 0, sizeof *s);
    s->fd = connect_to(port, rcvbuf);
    if (s->fd < 0)
        return -1;
    char req[256];
    snprintf(req, sizeof req, "GET /events HTTP/1.0\r\nHost: 127.0.0.1:%u\r\n\r\n", port);
    s->cap = 1 << 16;
    s->buf = malloc(s->cap);
    return send_all(s->fd, req, strlen(req));
}

static void sse_close(sse *s)
{
    if (s->fd >= 0)
        close(s->fd);
    free(s->buf);
    s->fd = -1;
    s->buf = NULL;
}

/* Next event within timeout seconds: name into name, parsed data returned (NULL on
 * timeout or end of stream). Comments are skipped. */
static json_t *sse_next(sse *s, char *name, size_t namelen, double timeout)
{
    double deadline = now_s() + timeout;
    for (;;) {
        if (!s->headers_done) {
            char *e = memmem(s->buf, s->len, "\r\n\r\n", 4);
            if (e) {
                size_t h = (size_t)(e + 4 - s->buf);
                memmove(s->buf, s->buf + h, s->len - h);
                s->len -= h;
                s->headers_done = 1;
            }
        }
        if (s->headers_done) {
            char *e = memmem(s->buf, s->len, "\n\n", 2);
            if (e) {
                size_t blen = (size_t)(e - s->buf);
                char *block = strndup(s->buf, blen);
                memmove(s->buf, e + 2, s->len - blen - 2);
                s->len -= blen + 2;
                char *ev = strstr(block, "event: "), *data = strstr(block, "data: ");
                if (ev && data) {
                    char *nl = strchr(ev, '\n');
                    size_t k = (size_t)(nl - ev - 7);
                    if (k >= namelen)
                        k = namelen - 1;
                    memcpy(name, ev + 7, k);
                    name[k] = 0;
                    json_t *j = json_loads(data + 6, 0, NULL);
                    free(block);
                    return j;
                }
                free(block);
                continue;
            }
        }
        double left = deadline - now_s();
        if (left <= 0)
            return NULL;
        struct pollfd p = {s->fd, POLLIN, 0};
        if (poll(&p, 1, (int)(left * 1000) + 1) <= 0)
            continue;
        if (s->len + 65536 > s->cap)
            s->buf = realloc(s->buf, s->cap *= 2);
        ssize_t k = recv(s->fd, s->buf + s->len, s->cap - s->len, 0);
        if (k <= 0)
            return NULL;
        s->len += (size_t)k;
    }
}

/* Pushes sample i of the current run (index i) with counters. */
static void push(kb_live *lv, uint64_t i, uint64_t late)
{
    kb_live_counters c = {.samples = i + 1, .late = late, .gaps = 0, .missed = 0};
    kb_lring_sample m = mk(i, 0);
    kb_live_sample(lv, m.time, m.position_cmd, m.position, m.force, m.cycle, m.flags, &c);
}

/* What a stream reader saw. */
typedef struct seen {
    uint64_t samples, dropped, last_status_samples, last_index;
    int bad, runs, status_events;
    char run_id[64];
    int run_index, run_count;
} seen;

static void account(seen *w, const char *name, json_t *j)
{
    if (strcmp(name, "samples") == 0) {
        json_t *t = json_object_get(j, "t"), *f = json_object_get(j, "F"),
               *x = json_object_get(j, "x");
        uint64_t first = (uint64_t)json_integer_value(json_object_get(j, "first"));
        size_t n = json_array_size(t);
        for (size_t i = 0; i < n; i++) {
            kb_lring_sample want = mk(first + i, 0);
            /* JSON carries 9 significant digits. */
            if (fabs(json_number_value(json_array_get(f, i)) - want.force) >
                    1e-8 * (1 + fabs(want.force)) ||
                fabs(json_number_value(json_array_get(x, i)) - want.position) >
                    1e-8 * (1 + fabs(want.position)) ||
                fabs(json_number_value(json_array_get(t, i)) - want.time) > 1e-6)
                w->bad++;
        }
        if (n && w->samples && first <= w->last_index && !w->bad)
            w->bad++; /* going backwards */
        w->samples += n;
        if (n)
            w->last_index = first + n - 1;
    } else if (strcmp(name, "dropped") == 0) {
        w->dropped += (uint64_t)json_integer_value(json_object_get(j, "count"));
        if ((uint64_t)json_integer_value(json_object_get(j, "total")) != w->dropped)
            w->bad++;
    } else if (strcmp(name, "status") == 0) {
        w->status_events++;
        w->last_status_samples = (uint64_t)json_integer_value(json_object_get(j, "samples"));
    } else if (strcmp(name, "run") == 0) {
        w->runs++;
        snprintf(w->run_id, sizeof w->run_id, "%s",
                 json_string_value(json_object_get(j, "id")));
        w->run_index = (int)json_integer_value(json_object_get(j, "index"));
        w->run_count = (int)json_integer_value(json_object_get(j, "of"));
    }
}

/* Read events until the reader has accounted for total samples (delivered or dropped)
 * and seen a status saying so; bounded. */
static int drain(sse *s, seen *w, uint64_t total, double timeout)
{
    double deadline = now_s() + timeout;
    char name[32];
    while (now_s() < deadline) {
        json_t *j = sse_next(s, name, sizeof name, 1.0);
        if (!j)
            continue;
        account(w, name, j);
        json_decref(j);
        if (w->samples + w->dropped == total && w->last_status_samples == total)
            return 0;
    }
    return -1;
}

static void test_parse_listen(void)
{
    char h[64];
    unsigned p;
    KB_CHECK(kb_live_parse_listen("127.0.0.1:8080", h, sizeof h, &p) == 0 &&
                 strcmp(h, "127.0.0.1") == 0 && p == 8080, "host:port");
    KB_CHECK(kb_live_parse_listen("0", h, sizeof h, &p) == 0 && strcmp(h, "127.0.0.1") == 0 &&
                 p == 0, "a bare port listens on loopback");
    KB_CHECK(kb_live_parse_listen("[::1]:9", h, sizeof h, &p) == 0 && strcmp(h, "::1") == 0 &&
                 p == 9, "[v6]:port");
    KB_CHECK(kb_live_parse_listen(NULL, h, sizeof h, &p) == 0 && strcmp(h, "127.0.0.1") == 0 &&
                 p == 0, "default");
    KB_CHECK(kb_live_parse_listen("127.0.0.1:99999", h, sizeof h, &p) != 0, "port range");
    KB_CHECK(kb_live_parse_listen("localhost:http", h, sizeof h, &p) != 0, "numeric port");
    KB_CHECK(kb_live_parse_listen("[::1", h, sizeof h, &p) != 0, "unclosed bracket");
}

static void test_server(void)
{
    kb_live *lv = NULL;
    kb_live_options o = {.listen = "127.0.0.1:0", .ring_capacity = 16384};
    int rc = kb_live_start(&o, &lv);
    KB_CHECK(rc == 0 && lv, "server starts: %s", kb_strerror(rc));
    if (!lv)
        return;
    unsigned port = kb_live_port(lv);
    KB_CHECK(port > 0, "port 0 picked a free port: %u", port);
    char url[64];
    snprintf(url, sizeof url, "http://127.0.0.1:%u/", port);
    KB_CHECK(strcmp(kb_live_url(lv), url) == 0, "url %s", kb_live_url(lv));

    /* A second server on the same port must fail clearly. */
    char spec[32];
    snprintf(spec, sizeof spec, "127.0.0.1:%u", port);
    kb_live_options o2 = {.listen = spec};
    kb_live *lv2 = NULL;
    KB_CHECK(kb_live_start(&o2, &lv2) != 0 && !lv2, "port in use is refused");

    char *r;
    int code = http(port, "GET", "/", NULL, &r);
    KB_CHECK(code == 200 && strstr(r, "<title>kneebench live view</title>") &&
                 strstr(r, "text/html"), "GET / serves the page (%d)", code);
    free(r);
    code = http(port, "GET", "/live.js", NULL, &r);
    KB_CHECK(code == 200 && strstr(r, "EventSource"), "GET /live.js (%d)", code);
    free(r);
    code = http(port, "GET", "/vendor/uplot/uPlot.iife.min.js", NULL, &r);
    KB_CHECK(code == 200 && strstr(r, "uPlot"), "GET uPlot (%d)", code);
    free(r);
    code = http(port, "HEAD", "/live.css", NULL, &r);
    KB_CHECK(code == 200, "HEAD (%d)", code);
    free(r);
    code = http(port, "GET", "/status", NULL, &r);
    KB_CHECK(code == 200 && strstr(r, "\"state\":\"idle\""), "GET /status before any run: %s",
             r ? strstr(r, "\r\n\r\n") : "");
    free(r);

    /* Read-only: every other method, on every route, is refused; unknown paths too. */
    const char *methods[] = {"POST", "PUT", "DELETE", "PATCH", "OPTIONS"};
    const char *paths[] = {"/", "/events", "/status", "/command"};
    for (size_t m = 0; m < 5; m++)
        for (size_t p = 0; p < 4; p++) {
            code = http(port, methods[m], paths[p],
                        "Content-Type: application/json\r\nContent-Length: 17\r\n\r\n"
                        "{\"position\":0.01}",
                        &r);
            KB_CHECK(code == 405 && strstr(r, "Allow: GET, HEAD"), "%s %s refused with 405 (%d)",
                     methods[m], paths[p], code);
            free(r);
        }
    code = http(port, "GET", "/command?position=0.01", NULL, &r);
    KB_CHECK(code == 404, "unknown route 404 (%d)", code);
    free(r);
    code = http(port, "GET", "/../../etc/passwd", NULL, &r);
    KB_CHECK(code == 404 && !strstr(r, "root:"), "no file system access (%d)", code);
    free(r);
    {
        /* DNS rebinding: a foreign Host on a loopback server. */
        int fd = connect_to(port, 0);
        const char *req = "GET /status HTTP/1.0\r\nHost: attacker.example:80\r\n\r\n";
        send_all(fd, req, strlen(req));
        char b[256] = {0};
        struct pollfd p = {fd, POLLIN, 0};
        poll(&p, 1, 5000);
        recv(fd, b, sizeof b - 1, 0);
        close(fd);
        KB_CHECK(strncmp(b, "HTTP/1.0 403", 12) == 0 || strncmp(b, "HTTP/1.1 403", 12) == 0,
                 "foreign Host refused: %.20s", b);
    }

    /* A run, a stream that keeps up: every sample arrives, in order, intact. */
    kb_run_info info = {0};
    snprintf(info.id, sizeof info.id, "F090E000_normal");
    info.dial_flexion = 90;
    snprintf(info.cadence, sizeof info.cadence, "normal");
    info.cycle_period_s = 1.1396;
    info.rate_hz = 361.4;
    info.cycles = 5;
    kb_live_campaign(lv, 27);
    kb_live_run_begin(lv, &info, 3, 2421);
    for (uint64_t i = 0; i < 300; i++)
        push(lv, i, i / 100);
    sse a;
    KB_CHECK(sse_open(&a, port, 0) == 0, "open stream");
    seen wa = {0};
    KB_CHECK(drain(&a, &wa, 300, 20) == 0, "stream opened mid-run gets the run from its start "
             "(%llu samples, %llu dropped)", (unsigned long long)wa.samples,
             (unsigned long long)wa.dropped);
    KB_CHECK(wa.dropped == 0 && wa.bad == 0 && wa.runs == 1, "none dropped, %d bad, %d runs",
             wa.bad, wa.runs);
    KB_CHECK(strcmp(wa.run_id, "F090E000_normal") == 0 && wa.run_index == 3 &&
                 wa.run_count == 27, "run event: %s %d of %d", wa.run_id, wa.run_index,
             wa.run_count);
    for (uint64_t i = 300; i < 700; i++)
        push(lv, i, 3);
    KB_CHECK(drain(&a, &wa, 700, 20) == 0 && wa.dropped == 0 && wa.bad == 0,
             "live samples follow (%llu)", (unsigned long long)wa.samples);
    int polls = 0;
    while (kb_live_streams(lv) != 1 && polls++ < 100)
        nap_ms(20);
    KB_CHECK(kb_live_streams(lv) == 1, "one stream open: %u", kb_live_streams(lv));

    /* A client that stops reading (tiny receive buffer), while the producer pushes many
     * ring capacities: the producer is never held up, the stream drops and says so,
     * and when the client reads again it accounts for every sample. */
    sse slow;
    KB_CHECK(sse_open(&slow, port, 2048) == 0, "open slow stream");
    char name[32];
    json_t *j = sse_next(&slow, name, sizeof name, 10); /* hello: its cursor is set */
    KB_CHECK(j && strcmp(name, "hello") == 0, "hello first");
    json_decref(j);
    uint64_t total = 700;
    for (int burst = 0; burst < 60; burst++) {
        for (int k = 0; k < 1000; k++, total++)
            push(lv, total, 3);
        nap_ms(25); /* spread over many ticks; not a timing assertion */
        /* the fast client keeps reading meanwhile */
        json_t *e;
        while ((e = sse_next(&a, name, sizeof name, 0.001)) != NULL) {
            account(&wa, name, e);
            json_decref(e);
        }
    }
    seen ws = {0};
    int drained = drain(&slow, &ws, total, 30);
    /* The slow stream started at the run's first sample still in the ring; whatever it
     * did not get before it stalled is in its dropped count. */
    KB_CHECK(drained == 0, "slow client accounted for all %llu samples: got %llu dropped %llu",
             (unsigned long long)total, (unsigned long long)ws.samples,
             (unsigned long long)ws.dropped);
    printf("slow client: %llu delivered, %llu dropped of %llu; fast client: %llu delivered\n",
           (unsigned long long)ws.samples, (unsigned long long)ws.dropped,
           (unsigned long long)total, (unsigned long long)wa.samples);
    KB_CHECK(ws.dropped > 0, "slow client was told samples were dropped (%llu)",
             (unsigned long long)ws.dropped);
    KB_CHECK(ws.bad == 0, "what the slow client got is intact (%d bad)", ws.bad);
    KB_CHECK(drain(&a, &wa, total, 20) == 0 && wa.bad == 0 && wa.dropped == 0,
             "fast client unaffected by the slow one: %llu + %llu dropped of %llu",
             (unsigned long long)wa.samples, (unsigned long long)wa.dropped,
             (unsigned long long)total);

    /* Clients that vanish mid-stream (reset, no goodbye) are cleaned up. */
    sse gone[3];
    for (int i = 0; i < 3; i++) {
        sse_open(&gone[i], port, 0);
        j = sse_next(&gone[i], name, sizeof name, 10);
        json_decref(j);
    }
    polls = 0;
    while (kb_live_streams(lv) != 5 && polls++ < 200)
        nap_ms(20);
    KB_CHECK(kb_live_streams(lv) == 5, "five streams open: %u", kb_live_streams(lv));
    for (int i = 0; i < 3; i++) {
        struct linger lg = {1, 0}; /* close with RST */
        setsockopt(gone[i].fd, SOL_SOCKET, SO_LINGER, &lg, sizeof lg);
        sse_close(&gone[i]);
    }
    sse_close(&slow);
    for (int k = 0; k < 200; k++, total++)
        push(lv, total, 3); /* the server notices on its next writes */
    polls = 0;
    while (kb_live_streams(lv) != 1 && polls++ < 500)
        nap_ms(20);
    KB_CHECK(kb_live_streams(lv) == 1, "vanished clients cleaned up: %u open",
             kb_live_streams(lv));
    KB_CHECK(kb_live_streams_total(lv) == 5, "streams opened in all: %llu",
             (unsigned long long)kb_live_streams_total(lv));

    /* End of run: status carries the final counters and run status. */
    kb_live_counters fin = {.samples = total, .late = 3, .gaps = 1, .missed = 2};
    kb_live_run_end(lv, "complete", &fin);
    double deadline = now_s() + 10;
    int ended = 0;
    while (!ended && now_s() < deadline) {
        json_t *e = sse_next(&a, name, sizeof name, 1);
        if (e && strcmp(name, "status") == 0 &&
            strcmp(json_string_value(json_object_get(e, "run_status")), "complete") == 0 &&
            json_integer_value(json_object_get(e, "gaps")) == 1 &&
            json_integer_value(json_object_get(e, "missed")) == 2)
            ended = 1;
        json_decref(e);
    }
    KB_CHECK(ended, "status event shows the run complete with its final counters");

    /* Stop with a stream still open: the stream gets a last "end" event, then EOF, and
     * kb_live_stop returns (threads joined). */
    kb_live_stop(lv);
    int eof = 0, got_end = 0;
    deadline = now_s() + 10;
    while (now_s() < deadline) {
        json_t *e = sse_next(&a, name, sizeof name, 0.5);
        if (!e) {
            char c;
            struct pollfd p = {a.fd, POLLIN, 0};
            if (poll(&p, 1, 100) > 0 && recv(a.fd, &c, 1, MSG_PEEK) == 0) {
                eof = 1;
                break;
            }
        }
        if (e && strcmp(name, "end") == 0)
            got_end = 1;
        json_decref(e);
    }
    KB_CHECK(got_end, "an end event before the stream closes");
    KB_CHECK(eof, "stream ends when the server stops");
    sse_close(&a);

    /* Producer calls on a NULL server are no-ops (daemon without --http). */
    kb_live_sample(NULL, 0, 0, 0, 0, 0, 0, NULL);
    kb_live_run_end(NULL, "complete", NULL);
    KB_CHECK(kb_live_port(NULL) == 0, "NULL server");
}

static long long status_int(unsigned port, const char *key)
{
    char *r;
    long long v = -1;
    if (http(port, "GET", "/status", NULL, &r) == 200) {
        json_t *j = json_loads(strstr(r, "\r\n\r\n") + 4, 0, NULL);
        json_t *x = json_object_get(j, key);
        v = json_is_boolean(x) ? json_is_true(x) : json_integer_value(x);
        json_decref(j);
    }
    free(r);
    return v;
}

/* Without counters the live view counts from the flags, as the file's flags would. */
static void test_self_count(void)
{
    kb_live *lv = NULL;
    KB_CHECK(kb_live_start(NULL, &lv) == 0, "default server starts");
    if (!lv)
        return;
    unsigned port = kb_live_port(lv);
    kb_run_info info = {0};
    strcpy(info.id, "F000E000_slow");
    kb_live_campaign(lv, 2);
    kb_live_run_begin(lv, &info, 1, 100);
    unsigned flags[10] = {0, KB_FLAG_LATE, 0, 0, KB_FLAG_GAP | KB_FLAG_LATE, 0, 0, 0, 0, 0};
    for (int i = 0; i < 10; i++)
        kb_live_sample(lv, i / 361.4, 0, 0, 0, 0, flags[i], NULL);
    KB_CHECK(status_int(port, "samples") == 10 && status_int(port, "late") == 2 &&
                 status_int(port, "gaps") == 1 && status_int(port, "interlock") == 0,
             "counted from flags: samples %lld late %lld gaps %lld",
             status_int(port, "samples"), status_int(port, "late"), status_int(port, "gaps"));
    kb_live_gaps_missed(lv, 3, 7);
    kb_live_sample(lv, 10 / 361.4, 0, 0, 0, 0, KB_FLAG_GAP | KB_FLAG_INTERLOCK, NULL);
    KB_CHECK(status_int(port, "gaps") == 3 && status_int(port, "missed") == 7 &&
                 status_int(port, "interlock") == 1 && status_int(port, "samples") == 11,
             "gaps and missed as the daemon counts them, interlock from the flag");
    /* A HEAD on the stream opens no stream that lingers. */
    char *r;
    int code = http(port, "HEAD", "/events", NULL, &r);
    free(r);
    KB_CHECK(code == 200, "HEAD /events (%d)", code);
    int polls = 0;
    while (kb_live_streams(lv) != 0 && polls++ < 250)
        nap_ms(20);
    KB_CHECK(kb_live_streams(lv) == 0, "no stream left after HEAD: %u", kb_live_streams(lv));
    kb_live_run_begin(lv, &info, 2, 100);
    KB_CHECK(status_int(port, "samples") == 0 && status_int(port, "index") == 2 &&
                 status_int(port, "of") == 2 && status_int(port, "run") == 2,
             "a new run starts from zero");
    kb_live_stop(lv);
}

/* More streams than allowed: the extra one is refused (503), the others unaffected. */
/* --http addresses: a row per case (legend: spec, allow_remote, want accepted, want
 * loopback). A remote address needs the explicit option. */
static const struct {
    const char *spec;
    int allow_remote, ok, loopback;
} listen_cases[] = {
    {"127.0.0.1:0", 0, 1, 1},
    {"0", 0, 1, 1},
    {"127.1.2.3:0", 0, 1, 1},
    {"[::1]:0", 0, 1, 1},
    {"localhost:0", 0, 1, 1},
    {"0.0.0.0:0", 0, 0, 0},
    {"0.0.0.0:0", 1, 1, 0},
    {"[::]:0", 0, 0, 0},
    {"[::]:0", 1, 1, 0},
    {"127.0.0.1:99999", 1, 0, 1},
};

/* Does this machine resolve NAME at all? A minimal root may have no /etc/hosts: then
 * a name is refused as unresolvable, which is the right answer there too. */
static int resolves(const char *name)
{
    struct addrinfo *ai = NULL;
    int ok = getaddrinfo(name, NULL, NULL, &ai) == 0;
    if (ai)
        freeaddrinfo(ai);
    return ok;
}

static void test_check_listen(void)
{
    for (size_t i = 0; i < sizeof listen_cases / sizeof listen_cases[0]; i++) {
        int lo = -1, rc = kb_live_check_listen(listen_cases[i].spec, listen_cases[i].allow_remote, &lo);
        if (!strncmp(listen_cases[i].spec, "localhost:", 10) && !resolves("localhost")) {
            KB_CHECK(rc != KB_OK && strstr(kb_strerror(rc), "cannot resolve localhost"),
                     "listen row %zu (%s) on a machine that does not resolve localhost: %s", i,
                     listen_cases[i].spec, kb_strerror(rc));
            continue;
        }
        KB_CHECK((rc == KB_OK) == listen_cases[i].ok, "listen row %zu (%s, remote %d): %s", i,
                 listen_cases[i].spec, listen_cases[i].allow_remote, kb_strerror(rc));
        if (rc == KB_OK)
            KB_CHECK(lo == listen_cases[i].loopback, "listen row %zu: loopback %d", i, lo);
        if (!listen_cases[i].ok && listen_cases[i].loopback == 0)
            KB_CHECK(strstr(kb_strerror(rc), "--http-remote") != NULL,
                     "refusal names the option: %s", kb_strerror(rc));
    }
    kb_live *lv = NULL;
    kb_live_options o = {.listen = "0.0.0.0:0"};
    KB_CHECK(kb_live_start(&o, &lv) == KB_EINVAL && !lv, "0.0.0.0 served without allow_remote");
}

static int host_code(unsigned port, const char *host)
{
    int fd = connect_to(port, 0);
    char req[256], b[256] = {0};
    snprintf(req, sizeof req, "GET /status HTTP/1.0\r\nHost: %s\r\n\r\n", host);
    send_all(fd, req, strlen(req));
    struct pollfd p = {fd, POLLIN, 0};
    poll(&p, 1, 5000);
    recv(fd, b, sizeof b - 1, 0);
    close(fd);
    int code = 0;
    sscanf(b, "HTTP/1.%*d %d", &code);
    return code;
}

/* Allowed on all addresses, the Host check stays on (DNS rebinding to a LAN address). */
static void test_remote(void)
{
    kb_live *lv = NULL;
    kb_live_options o = {.listen = "0.0.0.0:0", .allow_remote = 1};
    int rc = kb_live_start(&o, &lv);
    KB_CHECK(rc == KB_OK && lv, "0.0.0.0 with allow_remote: %s", kb_strerror(rc));
    if (!lv)
        return;
    unsigned port = kb_live_port(lv);
    char h[300], name[256];
    snprintf(h, sizeof h, "127.0.0.1:%u", port);
    KB_CHECK(host_code(port, h) == 200, "Host %s", h);
    KB_CHECK(host_code(port, "attacker.example") == 403, "foreign Host on a remote server");
    KB_CHECK(host_code(port, "attacker.example:80") == 403, "foreign Host with port");
    if (gethostname(name, sizeof name) == 0) {
        name[sizeof name - 1] = 0;
        snprintf(h, sizeof h, "%s:%u", name, port);
        KB_CHECK(host_code(port, h) == 200, "this machine's name %s", h);
    }
    kb_live_stop(lv);
}

/* Many idle connections: served beside them (functional; the 1 s bound is checked end
 * to end in tests/live_limits.sh); beyond the limit refused; idle ones closed after
 * idle_timeout_s. */
static void test_idle_connections(void)
{
    enum { N = 300 };
    static int fds[N];
    kb_live *lv = NULL;
    kb_live_options o = {.idle_timeout_s = 1};
    KB_CHECK(kb_live_start(&o, &lv) == 0, "server starts");
    if (!lv)
        return;
    unsigned port = kb_live_port(lv);
    int n = 0;
    for (int i = 0; i < N; i++)
        n += (fds[i] = connect_to(port, 0)) >= 0;
    send_all(fds[0], "GET /sta", 8); /* one slowloris among them */
    char *r;
    int code = http(port, "GET", "/status", NULL, &r);
    KB_CHECK(code == 200, "/status beside %d idle connections: %d", n, code);
    free(r);
    /* The idle ones are closed by the server after idle_timeout_s (bounded wait). */
    int closed = 0;
    double end = now_s() + 10;
    for (int i = 0; i < N && now_s() < end; i++) {
        struct pollfd p = {fds[i], POLLIN, 0};
        char b[64];
        if (fds[i] >= 0 && poll(&p, 1, (int)((end - now_s()) * 1000)) == 1 && recv(fds[i], b, sizeof b, 0) <= 0)
            closed++;
    }
    KB_CHECK(closed == n, "%d of %d idle connections closed by the server", closed, n);
    for (int i = 0; i < N; i++)
        if (fds[i] >= 0)
            close(fds[i]);
    kb_live_stop(lv);

    /* A limit of 8: with eight idle connections a ninth waits in the backlog, and is
     * served once idle ones timed out (at least one already closed when its answer
     * comes; the limit is split between the two event loops, so one loop's four may
     * free before the other's). */
    kb_live_options o8 = {.max_connections = 8, .idle_timeout_s = 1};
    KB_CHECK(kb_live_start(&o8, &lv) == 0, "server starts");
    if (!lv)
        return;
    port = kb_live_port(lv);
    for (int i = 0; i < 8; i++)
        fds[i] = connect_to(port, 0);
    code = http(port, "GET", "/status", NULL, &r);
    free(r);
    closed = 0;
    for (int i = 0; i < 8; i++) {
        struct pollfd p = {fds[i], POLLIN, 0};
        char b[64];
        closed += poll(&p, 1, 0) == 1 && recv(fds[i], b, sizeof b, 0) <= 0;
        close(fds[i]);
    }
    KB_CHECK(code == 200 && closed >= 1,
             "limit 8: the ninth answered %d with %d of the 8 idle ones closed before", code, closed);
    kb_live_stop(lv);
}

static void test_stream_limit(void)
{
    kb_live *lv = NULL;
    kb_live_options o = {.max_streams = 2};
    KB_CHECK(kb_live_start(&o, &lv) == 0, "server starts");
    if (!lv)
        return;
    unsigned port = kb_live_port(lv);
    sse a, b;
    char name[32];
    sse_open(&a, port, 0);
    sse_open(&b, port, 0);
    json_t *j = sse_next(&a, name, sizeof name, 10);
    json_decref(j);
    j = sse_next(&b, name, sizeof name, 10);
    json_decref(j);
    char *r;
    int code = http(port, "GET", "/events", NULL, &r);
    free(r);
    KB_CHECK(code == 503, "third stream refused (%d)", code);
    j = sse_next(&a, name, sizeof name, 10);
    KB_CHECK(j != NULL, "first stream still served");
    json_decref(j);
    sse_close(&a);
    sse_close(&b);
    kb_live_stop(lv);
}

int main(void)
{
    test_ring_basic();
    test_ring_concurrent();
    test_parse_listen();
    test_server();
    test_self_count();
    test_stream_limit();
    test_check_listen();
    test_remote();
    test_idle_connections();
    return kb_test_done("test_live");
}
