/* test_link — kb_link, the daemon's Modbus TCP link, against a scripted fake frame.
 *
 * The fake is a raw TCP server in a thread (not libmodbus: it must be able to answer
 * wrongly). Per request it checks the FC 0x17 request on the wire (addresses with the
 * register base, counts, byte count) and answers as the current mode says: correctly,
 * in pieces, with an exception, with a bad byte count, another command's seq, an
 * impossible length, silence, or a closed connection. Each mode's status from kb_link
 * is checked, and values must survive the round trip. */
#include "kb_error.h"
#include "kb_link.h"
#include "kb_test.h"

#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <pthread.h>
#include <stdatomic.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

enum mode { M_OK, M_SPLIT, M_EXCEPTION, M_BADCOUNT, M_WRONGSEQ, M_TOOLONG, M_SILENT, M_CLOSE };

#define BASE 100
#define UNIT 7

static int g_listen;
static atomic_int g_mode;
static atomic_int g_bad_request; /* the server saw a request it did not expect */
static atomic_int g_requests;

static int read_full(int fd, uint8_t *b, size_t n)
{
    size_t got = 0;
    while (got < n) {
        ssize_t r = recv(fd, b + got, n - got, 0);
        if (r <= 0)
            return -1;
        got += (size_t)r;
    }
    return 0;
}

static void nap_ms(int ms)
{
    struct timespec t = {0, ms * 1000000L};
    nanosleep(&t, NULL);
}

/* One client until it hangs up (or the mode closes it). */
static void serve(int fd)
{
    for (;;) {
        uint8_t q[260], a[260];
        if (read_full(fd, q, 7) < 0)
            return;
        int len = q[4] << 8 | q[5];
        if (len < 2 || len > 250 || read_full(fd, q + 7, (size_t)len - 1) < 0)
            return;
        atomic_fetch_add(&g_requests, 1);
        /* 0x17: read addr, read count, write addr, write count, byte count, data */
        int ok = q[6] == UNIT && q[7] == 0x17 && (q[8] << 8 | q[9]) == BASE + KB_REG_MEAS_BASE &&
                 (q[10] << 8 | q[11]) == KB_REG_MEAS_COUNT &&
                 (q[12] << 8 | q[13]) == BASE + KB_REG_CMD_BASE &&
                 (q[14] << 8 | q[15]) == KB_REG_CMD_COUNT && q[16] == 2 * KB_REG_CMD_COUNT &&
                 len == 11 + 2 * KB_REG_CMD_COUNT;
        if (!ok) {
            atomic_store(&g_bad_request, 1);
            return;
        }
        uint16_t w[KB_REG_CMD_COUNT], r[KB_REG_MEAS_COUNT];
        for (int i = 0; i < KB_REG_CMD_COUNT; i++)
            w[i] = (uint16_t)(q[17 + 2 * i] << 8 | q[18 + 2 * i]);
        kb_frame_cmd c;
        kb_regmap_unpack_cmd(w, &c);
        kb_frame_meas m = {.status = 1, .seq = c.seq, .run = c.run, .sample = 41,
                           .run_time = 1.25, .position = c.position_cmd, .force = -12.5,
                           .position_cmd = c.position_cmd};
        int mode = atomic_load(&g_mode);
        if (mode == M_WRONGSEQ)
            m.seq++;
        kb_regmap_pack_meas(&m, r);
        int n;
        memcpy(a, q, 4); /* transaction and protocol id */
        a[6] = UNIT;
        if (mode == M_EXCEPTION) {
            a[7] = 0x97;
            a[8] = 2; /* illegal data address */
            n = 9;
        } else {
            a[7] = 0x17;
            a[8] = mode == M_BADCOUNT ? 2 * KB_REG_MEAS_COUNT - 2 : 2 * KB_REG_MEAS_COUNT;
            for (int i = 0; i < KB_REG_MEAS_COUNT; i++) {
                a[9 + 2 * i] = (uint8_t)(r[i] >> 8);
                a[10 + 2 * i] = (uint8_t)r[i];
            }
            n = 9 + 2 * KB_REG_MEAS_COUNT;
            if (mode == M_BADCOUNT)
                n -= 2;
        }
        int mbap = n - 6;
        if (mode == M_TOOLONG)
            mbap = 300;
        a[4] = (uint8_t)(mbap >> 8);
        a[5] = (uint8_t)mbap;
        if (mode == M_SILENT)
            continue;
        if (mode == M_CLOSE)
            return;
        if (mode == M_SPLIT) {
            /* header, then the function and byte count, then the registers */
            if (send(fd, a, 5, 0) != 5)
                return;
            nap_ms(20);
            if (send(fd, a + 5, 4, 0) != 4)
                return;
            nap_ms(20);
            if (send(fd, a + 9, (size_t)n - 9, 0) != n - 9)
                return;
        } else if (send(fd, a, (size_t)n, 0) != n)
            return;
    }
}

static void *server_main(void *arg)
{
    (void)arg;
    for (;;) {
        int fd = accept(g_listen, NULL, NULL);
        if (fd < 0)
            return NULL;
        serve(fd);
        close(fd);
    }
}

static int expect(kb_link *l, int mode, int want_rc, const char *what)
{
    kb_frame_cmd c = {.control = 1, .run = 3, .seq = 0, .position_cmd = 0.0125};
    kb_frame_meas m;
    static uint16_t seq;
    c.seq = ++seq;
    atomic_store(&g_mode, mode);
    int rc = kb_link_send(l, &c);
    KB_CHECK(rc == KB_OK, "%s: send: %s", what, kb_strerror(rc));
    rc = kb_link_receive(l, &m);
    KB_CHECK(rc == want_rc, "%s: receive returned %d (%s), want %d", what, rc,
             rc ? kb_strerror(rc) : "ok", want_rc);
    if (want_rc == KB_OK && rc == KB_OK) {
        KB_CHECK(m.seq == c.seq, "%s: seq %u, want %u", what, m.seq, c.seq);
        KB_CHECK(m.run == 3 && m.sample == 41 && m.status == 1, "%s: run %u sample %u", what,
                 m.run, m.sample);
        KB_CHECK_CLOSE(m.position, 0.0125, 1e-9, "position echoed (f32)");
        KB_CHECK_CLOSE(m.force, -12.5, 0, "force");
        KB_CHECK_CLOSE(m.run_time, 1.25, 0, "run_time (f64)");
    }
    if (rc == KB_ELINK) {
        int r2 = kb_link_reconnect(l);
        KB_CHECK(r2 == KB_OK, "%s: reconnect: %s", what, kb_strerror(r2));
    }
    return rc;
}

int main(void)
{
    struct sockaddr_in sa = {.sin_family = AF_INET, .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
    socklen_t sl = sizeof sa;
    pthread_t th;
    kb_link *l = NULL;
    g_listen = socket(AF_INET, SOCK_STREAM, 0);
    if (g_listen < 0 || bind(g_listen, (struct sockaddr *)&sa, sizeof sa) < 0 ||
        listen(g_listen, 4) < 0 || getsockname(g_listen, (struct sockaddr *)&sa, &sl) < 0) {
        perror("test_link: listen");
        return 1;
    }
    pthread_create(&th, NULL, server_main, NULL);
    int rc = kb_link_open("127.0.0.1", ntohs(sa.sin_port), UNIT, 0.2, BASE, &l);
    KB_CHECK(rc == KB_OK, "open: %s", kb_strerror(rc));
    if (rc != KB_OK)
        return kb_test_done("test_link");

    expect(l, M_OK, KB_OK, "a correct answer");
    expect(l, M_SPLIT, KB_OK, "an answer in three pieces");
    rc = expect(l, M_EXCEPTION, KB_EFORMAT, "an exception (illegal data address)");
    KB_CHECK(rc != KB_EFORMAT || strstr(kb_strerror(rc), "register_base"),
             "the exception names the configuration to check: %s", kb_strerror(rc));
    expect(l, M_OK, KB_OK, "after an exception the stream is in step");
    expect(l, M_WRONGSEQ, KB_EFORMAT, "an answer to another command");
    expect(l, M_BADCOUNT, KB_ELINK, "a wrong byte count");
    expect(l, M_OK, KB_OK, "after a reconnect");
    expect(l, M_TOOLONG, KB_ELINK, "an impossible length");
    expect(l, M_SILENT, KB_ELINK, "no answer (timeout)");
    expect(l, M_CLOSE, KB_ELINK, "the frame hangs up");
    expect(l, M_OK, KB_OK, "after the hang-up");

    /* The synchronous exchange is the two halves. */
    {
        kb_frame_cmd c = {.control = 1, .run = 3, .seq = 999, .position_cmd = -0.002};
        kb_frame_meas m;
        atomic_store(&g_mode, M_OK);
        rc = kb_link_exchange(l, &c, &m);
        KB_CHECK(rc == KB_OK && m.seq == 999, "exchange: %s, seq %u", kb_strerror(rc), m.seq);
        KB_CHECK_CLOSE(m.position, -0.002, 1e-9, "exchange: position");
    }
    /* One command at a time, and no answer without a command. */
    {
        kb_frame_cmd c = {.seq = 5};
        kb_frame_meas m;
        rc = kb_link_receive(l, &m);
        KB_CHECK(rc == KB_EINVAL, "receive with nothing sent: %d", rc);
        KB_CHECK(kb_link_send(l, &c) == KB_OK, "send");
        rc = kb_link_send(l, &c);
        KB_CHECK(rc == KB_EINVAL, "second send before the answer: %d", rc);
        rc = kb_link_receive(l, &m);
        KB_CHECK(rc == KB_OK && m.seq == 5, "the first command's answer: %s", kb_strerror(rc));
    }
    KB_CHECK(!atomic_load(&g_bad_request), "every request on the wire was a correct FC 0x17");
    KB_CHECK(atomic_load(&g_requests) == 13, "requests seen: %d", atomic_load(&g_requests));
    kb_link_free(l);
    shutdown(g_listen, SHUT_RDWR);
    close(g_listen);
    pthread_join(th, NULL);
    return kb_test_done("test_link");
}
