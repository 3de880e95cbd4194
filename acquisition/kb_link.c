/* The frame link: libmodbus connects, the requests and answers are ours (why: before
 * link_send_pdu). Floats are packed by kb_regmap (libmodbus 3.1.6's modbus_set_float_*
 * have the wrong word order, SPEC §9). */
#define _GNU_SOURCE /* ppoll */
#include "kb_link.h"
#include "kb_error.h"

#include <errno.h>
#include <math.h>
#include <modbus.h>
#include <poll.h>
#include <sys/socket.h>
#include <time.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct kb_link {
    modbus_t *ctx;
    char host[256];
    int port, unit, base, connected;
    int proven;   /* an FC 0x17 exchange has succeeded since kb_link_open */
    int pending;  /* a command sent, its answer not yet read */
    uint16_t seq; /* that command's seq */
    uint16_t tid; /* the transaction id of the last request sent */
    double timeout_s;
    /* Bytes read from the socket and not yet consumed: a stale answer may share a
     * read with the awaited one (link_next_adu). */
    uint8_t in[2 * MODBUS_TCP_MAX_ADU_LENGTH];
    int in_len;
    /* The setup read within the exchange (kb_link_set_setup_every) */
    unsigned setup_every, nsent;
    int wide;               /* the pending exchange reads the info block too */
    int setup_state;        /* of the last answer: 0 none, 1 read, -1 not a kneebench map */
    kb_frame_info setup;
};

/* One read from the measurement block through the end of the info block: 66 registers,
 * within FC 0x17's 125 (registers 38-63 between them are reserved and read as 0). */
#define WIDE_COUNT (KB_REG_INFO_BASE + KB_REG_INFO_COUNT - KB_REG_MEAS_BASE)

/* A failed system call on the link (errno: reset, timeout, refused): KB_ELINK, worth a
 * reconnect. The frame's own "no" (a Modbus exception) goes through link_exception. */
static int kb_link_fail(kb_link *l, const char *what)
{
    return kb_error(KB_ELINK, "frame %s:%d: %s: %s", l->host, l->port, what, modbus_strerror(errno));
}

/* The exception codes of the Modbus Application Protocol v1.1b3 §7, named as there.
 * Not modbus_strerror: libmodbus 3.1.6 has no name for a code it does not know (0 is
 * "Unknown error 112345678", 12 collides with its own EMBBADCRC, "Invalid CRC"), and
 * its names are not the specification's. transient: the frame or a gateway in front
 * of it is momentarily unable to answer; worth retrying like a dropped link. */
static const struct {
    uint8_t code;
    int transient;
    const char *name;
} kb_exceptions[] = {
    {1, 0, "illegal function"},
    {2, 0, "illegal data address"},
    {3, 0, "illegal data value"},
    {4, 0, "server device failure"},
    {5, 1, "acknowledge"},
    {6, 1, "server device busy"},
    {8, 0, "memory parity error"},
    {0x0A, 1, "gateway path unavailable"},
    {0x0B, 1, "gateway target device failed to respond"},
};

/* The frame answered WHAT with exception CODE. Transient codes (5, 6, 0x0A, 0x0B):
 * KB_ELINK, so the daemon retries them like a gap within reconnect.give_up_s. 1, 2 or
 * 3 before any exchange succeeded: the frame does not have the map where we look, a
 * configuration error (KB_EINVAL) with the settings to check. Anything else: a fault of
 * the frame (KB_EFRAME), not of the plan or the configuration. */
static int link_exception(kb_link *l, const char *what, unsigned code)
{
    size_t n = sizeof kb_exceptions / sizeof kb_exceptions[0];
    for (size_t i = 0; i < n; i++) {
        if (kb_exceptions[i].code != code)
            continue;
        if (kb_exceptions[i].transient)
            return kb_error(KB_ELINK, "frame %s:%d: %s: Modbus exception %u (%s)", l->host,
                            l->port, what, code, kb_exceptions[i].name);
        if (!l->proven && code <= 3)
            return kb_error(KB_EINVAL, "frame %s:%d: %s: Modbus exception %u (%s): check "
                            "frame.register_base and frame.unit_id", l->host, l->port, what,
                            code, kb_exceptions[i].name);
        return kb_error(KB_EFRAME, "frame %s:%d: %s: Modbus exception %u (%s)", l->host,
                        l->port, what, code, kb_exceptions[i].name);
    }
    return kb_error(KB_EFRAME, "frame %s:%d: %s: Modbus exception code %u (not defined by the "
                    "Modbus specification)", l->host, l->port, what, code);
}

static int kb_link_connect(kb_link *l)
{
    char port[16];
    snprintf(port, sizeof port, "%d", l->port);
    if (l->ctx) {
        modbus_close(l->ctx);
        modbus_free(l->ctx);
        l->ctx = NULL;
    }
    l->connected = 0;
    l->pending = 0;
    l->in_len = 0;
    /* _pi: accepts host names as well as addresses, IPv4 and IPv6. */
    if (!(l->ctx = modbus_new_tcp_pi(l->host, port)))
        return kb_error(KB_ENOMEM, "frame %s:%d: cannot create a Modbus context", l->host, l->port);
    modbus_set_slave(l->ctx, l->unit);
    /* libmodbus's connect waits up to the response timeout. */
    uint32_t sec = (uint32_t)l->timeout_s, usec = (uint32_t)((l->timeout_s - sec) * 1e6);
    modbus_set_response_timeout(l->ctx, sec, usec);
    if (modbus_connect(l->ctx) < 0)
        return kb_link_fail(l, "cannot connect");
    l->connected = 1;
    return KB_OK;
}

int kb_link_open(const char *host, int port, int unit_id, double timeout_s, int base,
                 kb_link **out)
{
    kb_link *l = calloc(1, sizeof *l);
    int rc;
    *out = NULL;
    if (!l)
        return kb_error(KB_ENOMEM, "out of memory");
    snprintf(l->host, sizeof l->host, "%s", host);
    l->port = port;
    l->unit = unit_id;
    l->timeout_s = timeout_s;
    l->base = base;
    if ((rc = kb_link_connect(l)) != KB_OK) {
        kb_link_free(l);
        return rc;
    }
    *out = l;
    return KB_OK;
}

int kb_link_reconnect(kb_link *l) { return kb_link_connect(l); }

void kb_link_free(kb_link *l)
{
    if (!l)
        return;
    if (l->ctx) {
        modbus_close(l->ctx);
        modbus_free(l->ctx);
    }
    free(l);
}

/* ---- requests and answers -------------------------------------------------------- */

/* Every request goes out through link_send_pdu and every answer comes back through
 * link_receive_pdu; libmodbus only connects. Why not its request functions: its raw
 * request (modbus_send_raw_request) leaves the transaction id 0, so a stale answer
 * (a frame or gateway resending one) could not be told from the awaited one by its
 * header; its exception codes lose their number (above); and reading an answer takes
 * it six system calls where one does (link_next_adu). */

/* One request: the PDU (function code first) behind an MBAP header with the next
 * transaction id (Modbus Messaging on TCP/IP v1.0b §3.1.3). */
static int link_send_pdu(kb_link *l, const uint8_t *pdu, int len, const char *what)
{
    uint8_t adu[MODBUS_TCP_MAX_ADU_LENGTH];
    int fd = modbus_get_socket(l->ctx), sent = 0;
    l->tid++;
    adu[0] = (uint8_t)(l->tid >> 8);
    adu[1] = (uint8_t)l->tid;
    adu[2] = adu[3] = 0; /* protocol: Modbus */
    adu[4] = (uint8_t)((len + 1) >> 8);
    adu[5] = (uint8_t)(len + 1);
    adu[6] = (uint8_t)l->unit;
    memcpy(adu + 7, pdu, (size_t)len);
    while (sent < 7 + len) {
        ssize_t r = send(fd, adu + sent, (size_t)(7 + len - sent), MSG_NOSIGNAL);
        if (r < 0 && errno == EINTR)
            continue;
        if (r < 0) {
            int rc = kb_link_fail(l, what);
            l->connected = 0;
            return rc;
        }
        sent += (int)r;
    }
    return KB_OK;
}

static double mono_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* The next whole ADU of the stream into adu (its length returned), reading the socket
 * only when the bytes in hand do not hold one. recv takes whatever is waiting: when
 * the answer is there, as it is by design (kb_link.h), that is one system call; bytes
 * past the ADU stay for the next. Errors set errno: ETIMEDOUT past `deadline`
 * (CLOCK_MONOTONIC), ECONNRESET (closed), EMBBADDATA (a length no ADU can have). */
static int link_next_adu(kb_link *l, uint8_t *adu, double deadline)
{
    int fd = modbus_get_socket(l->ctx);
    for (;;) {
        if (l->in_len >= 6) {
            int need = 6 + (l->in[4] << 8 | l->in[5]);
            if (need < 9 || need > MODBUS_TCP_MAX_ADU_LENGTH) {
                errno = EMBBADDATA;
                return -1;
            }
            if (l->in_len >= need) {
                memcpy(adu, l->in, (size_t)need);
                l->in_len -= need;
                memmove(l->in, l->in + need, (size_t)l->in_len);
                return need;
            }
        }
        ssize_t r = recv(fd, l->in + l->in_len, sizeof l->in - (size_t)l->in_len, MSG_DONTWAIT);
        if (r > 0) {
            l->in_len += (int)r;
            continue;
        }
        if (r == 0) {
            errno = ECONNRESET;
            return -1;
        }
        if (errno == EINTR)
            continue;
        if (errno != EAGAIN && errno != EWOULDBLOCK)
            return -1;
        double left = deadline - mono_s();
        if (left <= 0) {
            errno = ETIMEDOUT;
            return -1;
        }
        struct pollfd pf = {.fd = fd, .events = POLLIN};
        struct timespec ts = {(time_t)left, (long)((left - floor(left)) * 1e9)};
        if (ppoll(&pf, 1, &ts, NULL) < 0 && errno != EINTR)
            return -1;
    }
}

/* Is transaction id t one sent before the last one (modulo 2^16)? */
static int tid_earlier(uint16_t t, uint16_t last)
{
    uint16_t d = (uint16_t)(last - t);
    return d != 0 && d < 0x8000;
}

/* The answer to the last request sent, function fc: its PDU (function code first)
 * copied into pdu, its length returned; or a KB status (< 0). An answer with an
 * earlier transaction id is a stale one (a resent or late answer to a request already
 * answered or given up): skipped, and reading goes on within the timeout. A Modbus
 * exception is named (link_exception). Anything else that is not fc's answer from our
 * unit means the stream cannot be trusted: the connection is dropped (KB_ELINK). */
static int link_receive_pdu(kb_link *l, uint8_t fc, uint8_t *pdu, const char *what)
{
    uint8_t adu[MODBUS_TCP_MAX_ADU_LENGTH];
    double deadline = mono_s() + l->timeout_s;
    for (int skipped = 0;; skipped++) {
        int n = link_next_adu(l, adu, deadline);
        if (n < 0) {
            l->connected = 0;
            if (!skipped)
                return kb_link_fail(l, what);
            /* e.g. a gateway that answers every request with the same id */
            return kb_error(KB_ELINK, "frame %s:%d: %s: %s, after skipping %d answer%s with an "
                            "earlier transaction id than %u's", l->host, l->port, what,
                            modbus_strerror(errno), skipped, skipped == 1 ? "" : "s", l->tid);
        }
        uint16_t tid = (uint16_t)(adu[0] << 8 | adu[1]);
        if (tid_earlier(tid, l->tid))
            continue;
        if (tid != l->tid || adu[2] || adu[3] || adu[6] != l->unit) {
            l->connected = 0;
            return kb_error(KB_ELINK, "frame %s:%d: %s: an answer to transaction %u, protocol "
                            "%u, unit %u (expected transaction %u, protocol 0, unit %d)",
                            l->host, l->port, what, tid, adu[2] << 8 | adu[3], adu[6], l->tid,
                            l->unit);
        }
        if (adu[7] == (fc | 0x80))
            return n >= 9 ? link_exception(l, what, adu[8])
                          : kb_error(KB_ELINK, "frame %s:%d: %s: an exception without a code",
                                     l->host, l->port, what);
        if (adu[7] != fc) {
            l->connected = 0;
            return kb_error(KB_ELINK, "frame %s:%d: %s: an answer of function 0x%02x to a "
                            "request of function 0x%02x", l->host, l->port, what, adu[7], fc);
        }
        memcpy(pdu, adu + 7, (size_t)(n - 7));
        return n - 7;
    }
}

/* A read's answer PDU (function, byte count, registers) holds `count` registers: else
 * a malformed answer, naming what differs (KB_ELINK: the stream is not trusted). */
static int link_check_read(kb_link *l, const uint8_t *pdu, int len, int count, const char *what)
{
    char why[160] = "";
    size_t w = 0;
    if (pdu[1] != 2 * count)
        w += (size_t)snprintf(why + w, sizeof why - w, "byte count %u, expected %d (%d registers)",
                              pdu[1], 2 * count, count);
    if (len != 2 + 2 * count && w < sizeof why)
        w += (size_t)snprintf(why + w, sizeof why - w, "%s%d bytes after the unit id, expected %d",
                              w ? "; " : "", len, 2 + 2 * count);
    if (!w)
        return KB_OK;
    l->connected = 0;
    return kb_error(KB_ELINK, "frame %s:%d: %s: a malformed answer: %s", l->host, l->port, what, why);
}

static void regs_from_bytes(const uint8_t *b, int count, uint16_t *regs)
{
    for (int i = 0; i < count; i++)
        regs[i] = (uint16_t)(b[2 * i] << 8 | b[2 * i + 1]);
}

/* The bytes of a register count / address pair, big-endian, at p. */
static void put_u16(uint8_t *p, int v)
{
    p[0] = (uint8_t)(v >> 8);
    p[1] = (uint8_t)v;
}

/* Before a request that is not a sample: no command is outstanding, so whatever the
 * stream holds is stale (a late answer to a command given up on). */
static void link_drain(kb_link *l)
{
    uint8_t junk[256];
    l->in_len = 0;
    while (recv(modbus_get_socket(l->ctx), junk, sizeof junk, MSG_DONTWAIT) > 0)
        ;
}

/* A request that is not a sample (no command outstanding), start to end: the stream
 * drained, the PDU sent, the answer of the same function code into rsp; its length
 * returned, or a KB status (< 0). */
static int link_request(kb_link *l, const uint8_t *pdu, int len, uint8_t *rsp, const char *what)
{
    int rc;
    if (!l->connected)
        return kb_error(KB_ELINK, "frame %s:%d: not connected", l->host, l->port);
    link_drain(l);
    if ((rc = link_send_pdu(l, pdu, len, what)) != KB_OK)
        return rc;
    return link_receive_pdu(l, pdu[0], rsp, what);
}

/* FC 0x10: write `count` registers at addr (offset from the register base). */
static int link_write_registers(kb_link *l, int addr, int count, const uint16_t *regs,
                                const char *what)
{
    uint8_t pdu[6 + 2 * 123], rsp[MODBUS_TCP_MAX_ADU_LENGTH];
    int n;
    pdu[0] = MODBUS_FC_WRITE_MULTIPLE_REGISTERS;
    put_u16(pdu + 1, l->base + addr);
    put_u16(pdu + 3, count);
    pdu[5] = (uint8_t)(2 * count);
    for (int i = 0; i < count; i++)
        put_u16(pdu + 6 + 2 * i, regs[i]);
    if ((n = link_request(l, pdu, 6 + 2 * count, rsp, what)) < 0)
        return n;
    if (n != 5 || memcmp(rsp + 1, pdu + 1, 4) != 0) {
        l->connected = 0;
        return kb_error(KB_ELINK, "frame %s:%d: %s: a malformed answer (%d bytes, not the "
                        "request's address and count)", l->host, l->port, what, n);
    }
    return KB_OK;
}

int kb_link_read_info(kb_link *l, kb_frame_info *info)
{
    uint8_t pdu[5], rsp[MODBUS_TCP_MAX_ADU_LENGTH];
    uint16_t regs[KB_REG_INFO_COUNT];
    const char *what = "read the info block";
    int rc, n;
    pdu[0] = MODBUS_FC_READ_HOLDING_REGISTERS;
    put_u16(pdu + 1, l->base + KB_REG_INFO_BASE);
    put_u16(pdu + 3, KB_REG_INFO_COUNT);
    if ((n = link_request(l, pdu, 5, rsp, what)) < 0)
        return n;
    if ((rc = link_check_read(l, rsp, n, KB_REG_INFO_COUNT, what)) != KB_OK)
        return rc;
    regs_from_bytes(rsp + 2, KB_REG_INFO_COUNT, regs);
    rc = kb_regmap_unpack_info(regs, info);
    if (rc != KB_OK)
        return kb_error_prefix(rc, "frame %s:%d: ", l->host, l->port);
    return KB_OK;
}

int kb_link_exchange(kb_link *l, const kb_frame_cmd *cmd, kb_frame_meas *meas)
{
    int rc = kb_link_send(l, cmd);
    return rc == KB_OK ? kb_link_receive(l, meas) : rc;
}

/* The exchange split in two so that the daemon can sleep to the next deadline between
 * them (kb_link.h). The transaction id ties the answer to the request on the wire; the
 * frame's echo of the command's seq ties it to the command the frame applied. */
int kb_link_send(kb_link *l, const kb_frame_cmd *cmd)
{
    uint16_t w[KB_REG_CMD_COUNT];
    uint8_t pdu[10 + 2 * KB_REG_CMD_COUNT];
    if (!l->connected)
        return kb_error(KB_ELINK, "frame %s:%d: not connected", l->host, l->port);
    if (l->pending)
        return kb_error(KB_EINVAL, "frame %s:%d: a command is already waiting for its answer",
                        l->host, l->port);
    kb_regmap_pack_cmd(cmd, w);
    l->wide = l->setup_every && l->nsent++ % l->setup_every == 0;
    /* FC 0x17 request PDU (Modbus Application Protocol v1.1b3 §6.17). */
    pdu[0] = MODBUS_FC_WRITE_AND_READ_REGISTERS;
    put_u16(pdu + 1, l->base + KB_REG_MEAS_BASE);
    put_u16(pdu + 3, l->wide ? WIDE_COUNT : KB_REG_MEAS_COUNT);
    put_u16(pdu + 5, l->base + KB_REG_CMD_BASE);
    put_u16(pdu + 7, KB_REG_CMD_COUNT);
    pdu[9] = 2 * KB_REG_CMD_COUNT;
    for (int i = 0; i < KB_REG_CMD_COUNT; i++)
        put_u16(pdu + 10 + 2 * i, w[i]);
    int rc = link_send_pdu(l, pdu, (int)sizeof pdu, "send the command");
    if (rc != KB_OK)
        return rc;
    l->pending = 1;
    l->seq = cmd->seq;
    return KB_OK;
}

int kb_link_receive(kb_link *l, kb_frame_meas *meas)
{
    uint8_t rsp[MODBUS_TCP_MAX_ADU_LENGTH];
    uint16_t r[WIDE_COUNT];
    int n, rc, count = l->wide ? WIDE_COUNT : KB_REG_MEAS_COUNT;
    if (!l->pending)
        return kb_error(KB_EINVAL, "frame %s:%d: no command waiting for an answer", l->host,
                        l->port);
    l->pending = 0;
    l->setup_state = 0;
    if ((n = link_receive_pdu(l, MODBUS_FC_WRITE_AND_READ_REGISTERS, rsp, "exchange")) < 0)
        return n;
    if ((rc = link_check_read(l, rsp, n, count, "exchange")) != KB_OK)
        return rc;
    regs_from_bytes(rsp + 2, count, r);
    kb_regmap_unpack_meas(r, meas);
    if (l->wide)
        l->setup_state = kb_regmap_unpack_info(r + KB_REG_INFO_BASE - KB_REG_MEAS_BASE,
                                               &l->setup) == KB_OK ? 1 : -1;
    if (meas->seq != l->seq)
        return kb_error(KB_EFRAME, "frame %s:%d: answered seq %u to command seq %u", l->host,
                        l->port, meas->seq, l->seq);
    l->proven = 1;
    return KB_OK;
}

void kb_link_set_setup_every(kb_link *l, unsigned n)
{
    l->setup_every = n;
    l->nsent = 0;
}

int kb_link_setup(const kb_link *l, kb_frame_info *info)
{
    if (l->setup_state)
        *info = l->setup;
    return l->setup_state;
}

int kb_link_set_dials(kb_link *l, int flexion, int extension)
{
    uint16_t regs[2] = {(uint16_t)flexion, (uint16_t)extension};
    return link_write_registers(l, KB_REG_INFO_BASE + KB_INFO_DIAL_FLEXION, 2, regs,
                                "write the dial registers");
}

int kb_link_set_safe_position(kb_link *l, double x)
{
    uint16_t regs[2];
    kb_reg_set_f32(regs, (float)x);
    return link_write_registers(l, KB_REG_INFO_BASE + KB_INFO_SAFE_POSITION, 2, regs,
                                "write safe_position");
}
