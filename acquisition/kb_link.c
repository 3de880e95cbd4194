/* The frame link over libmodbus. Floats are packed by kb_regmap (libmodbus 3.1.6's
 * modbus_set_float_* have the wrong word order, SPEC §9). */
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
    int pending;  /* a command sent, its answer not yet read */
    uint16_t seq; /* that command's seq */
    double timeout_s;
};

/* A Modbus exception (the frame answered "no") is a map/config problem; anything else
 * (reset, timeout, refused) is the link. */
static int kb_link_fail(kb_link *l, const char *what)
{
    int e = errno;
    if (e >= MODBUS_ENOBASE && e != EMBBADCRC && e != EMBBADDATA && e != EMBBADSLAVE &&
        e != EMBUNKEXC)
        return kb_error(KB_EFORMAT, "frame %s:%d: %s: %s (check frame.register_base and "
                        "frame.unit_id)", l->host, l->port, what, modbus_strerror(e));
    return kb_error(KB_ELINK, "frame %s:%d: %s: %s", l->host, l->port, what, modbus_strerror(e));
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
    /* _pi: accepts host names as well as addresses, IPv4 and IPv6. */
    if (!(l->ctx = modbus_new_tcp_pi(l->host, port)))
        return kb_error(KB_ENOMEM, "frame %s:%d: cannot create a Modbus context", l->host, l->port);
    modbus_set_slave(l->ctx, l->unit);
    uint32_t sec = (uint32_t)l->timeout_s, usec = (uint32_t)((l->timeout_s - sec) * 1e6);
    modbus_set_response_timeout(l->ctx, sec, usec);
    modbus_set_byte_timeout(l->ctx, sec, usec);
    modbus_set_error_recovery(l->ctx, MODBUS_ERROR_RECOVERY_NONE);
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

int kb_link_read_info(kb_link *l, kb_frame_info *info)
{
    uint16_t regs[KB_REG_INFO_COUNT];
    if (!l->connected)
        return kb_error(KB_ELINK, "frame %s:%d: not connected", l->host, l->port);
    if (modbus_read_registers(l->ctx, l->base + KB_REG_INFO_BASE, KB_REG_INFO_COUNT, regs) !=
        KB_REG_INFO_COUNT)
        return kb_link_fail(l, "read the info block");
    int rc = kb_regmap_unpack_info(regs, info);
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
 * them (kb_link.h). libmodbus offers the halves as modbus_send_raw_request and
 * modbus_receive_confirmation, but then leaves checking the answer to us (its own check
 * is private): function code or exception, byte count, unit. The transaction id is not
 * exposed either; the frame's echo of the command's seq does that job, and better, as
 * it ties the answer to the command rather than to the TCP transaction. */
int kb_link_send(kb_link *l, const kb_frame_cmd *cmd)
{
    uint16_t w[KB_REG_CMD_COUNT];
    uint8_t req[11 + 2 * KB_REG_CMD_COUNT];
    int rd = l->base + KB_REG_MEAS_BASE, wr = l->base + KB_REG_CMD_BASE;
    if (!l->connected)
        return kb_error(KB_ELINK, "frame %s:%d: not connected", l->host, l->port);
    if (l->pending)
        return kb_error(KB_EINVAL, "frame %s:%d: a command is already waiting for its answer",
                        l->host, l->port);
    kb_regmap_pack_cmd(cmd, w);
    /* FC 0x17 request PDU after the unit id (Modbus Application Protocol v1.1b3 §6.17). */
    req[0] = (uint8_t)l->unit;
    req[1] = MODBUS_FC_WRITE_AND_READ_REGISTERS;
    req[2] = (uint8_t)(rd >> 8);
    req[3] = (uint8_t)rd;
    req[4] = 0;
    req[5] = KB_REG_MEAS_COUNT;
    req[6] = (uint8_t)(wr >> 8);
    req[7] = (uint8_t)wr;
    req[8] = 0;
    req[9] = KB_REG_CMD_COUNT;
    req[10] = 2 * KB_REG_CMD_COUNT;
    for (int i = 0; i < KB_REG_CMD_COUNT; i++) {
        req[11 + 2 * i] = (uint8_t)(w[i] >> 8);
        req[12 + 2 * i] = (uint8_t)w[i];
    }
    if (modbus_send_raw_request(l->ctx, req, 11 + 2 * KB_REG_CMD_COUNT) < 0) {
        int rc = kb_link_fail(l, "send the command");
        l->connected = 0;
        return rc;
    }
    l->pending = 1;
    l->seq = cmd->seq;
    return KB_OK;
}

/* Read one Modbus TCP answer (MBAP header, then as many bytes as its length field says)
 * into buf. Why not modbus_receive_confirmation: libmodbus reads an answer in three
 * select+recv steps (header and function, byte count, data), six system calls where one
 * does when the answer is already waiting, as it is by design here (kb_link.h); at
 * 361.4 Hz those calls were a quarter of the daemon's CPU (docs/BENCHMARKS.md). Only
 * the answer to the one outstanding command can be in the stream, so reading the
 * expected length at once cannot take bytes of another answer. Errors set errno for
 * kb_link_fail: ETIMEDOUT, ECONNRESET (closed), EMBBADDATA (malformed length). */
static int link_read_adu(kb_link *l, uint8_t *buf, int cap, int expect)
{
    int fd = modbus_get_socket(l->ctx), got = 0, need = 0;
    struct timespec t0, now;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (;;) {
        int want = need ? need : expect;
        ssize_t r = recv(fd, buf + got, (size_t)(want - got), MSG_DONTWAIT);
        if (r > 0) {
            got += (int)r;
            if (!need && got >= 6) {
                need = 6 + (buf[4] << 8 | buf[5]);
                if (need < 9 || need > cap) {
                    errno = EMBBADDATA;
                    return -1;
                }
            }
            if (need && got >= need)
                return got == need ? got : (errno = EMBBADDATA, -1);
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
        clock_gettime(CLOCK_MONOTONIC, &now);
        double left = l->timeout_s - ((now.tv_sec - t0.tv_sec) + (now.tv_nsec - t0.tv_nsec) * 1e-9);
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

int kb_link_receive(kb_link *l, kb_frame_meas *meas)
{
    uint8_t rsp[MODBUS_TCP_MAX_ADU_LENGTH];
    uint16_t r[KB_REG_MEAS_COUNT];
    int h = modbus_get_header_length(l->ctx), n;
    if (!l->pending)
        return kb_error(KB_EINVAL, "frame %s:%d: no command waiting for an answer", l->host,
                        l->port);
    l->pending = 0;
    if ((n = link_read_adu(l, rsp, (int)sizeof rsp, h + 2 + 2 * KB_REG_MEAS_COUNT)) < 0) {
        int rc = kb_link_fail(l, "exchange");
        if (rc == KB_ELINK)
            l->connected = 0;
        return rc;
    }
    if (n >= h + 2 && rsp[h] == (MODBUS_FC_WRITE_AND_READ_REGISTERS | 0x80)) {
        /* Same wording as libmodbus's own check: an exception is the frame's "no". */
        errno = MODBUS_ENOBASE + rsp[h + 1];
        return kb_link_fail(l, "exchange");
    }
    if (n != h + 2 + 2 * KB_REG_MEAS_COUNT || rsp[h] != MODBUS_FC_WRITE_AND_READ_REGISTERS ||
        rsp[h + 1] != 2 * KB_REG_MEAS_COUNT || rsp[h - 1] != l->unit) {
        /* As libmodbus's EMBBADDATA: the stream cannot be trusted, start it again. */
        l->connected = 0;
        return kb_error(KB_ELINK, "frame %s:%d: exchange: a malformed answer (%d bytes, "
                        "function 0x%02x, unit %u; expected %d bytes of 0x17 from unit %d)",
                        l->host, l->port, n, n > h ? rsp[h] : 0, n >= h ? rsp[h - 1] : 0,
                        h + 2 + 2 * KB_REG_MEAS_COUNT, l->unit);
    }
    for (int i = 0; i < KB_REG_MEAS_COUNT; i++)
        r[i] = (uint16_t)(rsp[h + 2 + 2 * i] << 8 | rsp[h + 3 + 2 * i]);
    kb_regmap_unpack_meas(r, meas);
    if (meas->seq != l->seq)
        return kb_error(KB_EFORMAT, "frame %s:%d: answered seq %u to command seq %u", l->host,
                        l->port, meas->seq, l->seq);
    return KB_OK;
}

int kb_link_set_dials(kb_link *l, int flexion, int extension)
{
    uint16_t regs[2] = {(uint16_t)flexion, (uint16_t)extension};
    if (modbus_write_registers(l->ctx, l->base + KB_REG_INFO_BASE + KB_INFO_DIAL_FLEXION, 2, regs) != 2)
        return kb_link_fail(l, "write the dial registers");
    return KB_OK;
}

int kb_link_set_safe_position(kb_link *l, double x)
{
    uint16_t regs[2];
    kb_reg_set_f32(regs, (float)x);
    if (modbus_write_registers(l->ctx, l->base + KB_REG_INFO_BASE + KB_INFO_SAFE_POSITION, 2, regs) != 2)
        return kb_link_fail(l, "write safe_position");
    return KB_OK;
}
