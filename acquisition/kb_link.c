/* The frame link over libmodbus. Floats are packed by kb_regmap (libmodbus 3.1.6's
 * modbus_set_float_* have the wrong word order, SPEC §9). */
#include "kb_link.h"
#include "kb_error.h"

#include <errno.h>
#include <math.h>
#include <modbus.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct kb_link {
    modbus_t *ctx;
    char host[256];
    int port, unit, base, connected;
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
    uint16_t w[KB_REG_CMD_COUNT], r[KB_REG_MEAS_COUNT];
    if (!l->connected)
        return kb_error(KB_ELINK, "frame %s:%d: not connected", l->host, l->port);
    kb_regmap_pack_cmd(cmd, w);
    if (modbus_write_and_read_registers(l->ctx, l->base + KB_REG_CMD_BASE, KB_REG_CMD_COUNT, w,
                                        l->base + KB_REG_MEAS_BASE, KB_REG_MEAS_COUNT,
                                        r) != KB_REG_MEAS_COUNT) {
        int rc = kb_link_fail(l, "exchange");
        if (rc == KB_ELINK)
            l->connected = 0;
        return rc;
    }
    kb_regmap_unpack_meas(r, meas);
    if (meas->seq != cmd->seq)
        return kb_error(KB_EFORMAT, "frame %s:%d: answered seq %u to command seq %u", l->host,
                        l->port, meas->seq, cmd->seq);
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
