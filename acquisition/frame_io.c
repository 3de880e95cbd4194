/* frame_io.c — kneebench frame --io-map FILE: the emulated frame presented as the I/O
 * coupler that an io-map file describes (kb_iomap.h, kneebench-registers(7) I/O MAP).
 *
 * The coupler has raw tables only: coils, discrete inputs, input and holding registers,
 * each as large as the map's highest address in it. Its outputs (command, watchdog, run,
 * enable, safe) are the only units a client may write (exception 2 elsewhere); every
 * write is turned into the native command block of kb_emu (command decoded from counts as
 * the controller would read its External Command: quantised to the counts written,
 * clipped at the module's range like a DAC; ENABLE and SAFE from the bits, CLEAR on a
 * rise of enable, the run number from the run register), so the servo, the cylinder and
 * the world are the native frame's, unchanged. Its inputs are written from the native
 * measurement as an ADC would: rounded to the nearest count and saturated at or beyond
 * the module's rail, so a client sees a railed channel as the map's KB_IO_RANGE.
 *
 * The dial signals (emulator only: a real coupler has no dials) are the native dial
 * registers, degrees as written; a value other than 0, 90, 180 is refused (exception 3).
 *
 * No clock, no seq, no info block (a coupler has none). Lockstep: the frame advances one
 * period each time the watchdog register changes value. The advance is made when the
 * NEXT change arrives, before that request's writes act: a sample is then write command
 * k, measure, [advance at change k+1], exactly the order of a native FC 0x17 exchange
 * (write, measure, advance), so a campaign through the coupler sees the native frame's
 * samples whether the client uses one FC 0x17 or a write followed by reads. */
#include "frame.h"

#include "kb_cli.h"
#include "kb_error.h"
#include "kb_log.h"
#include "kb_regmap.h"

#include <errno.h>
#include <math.h>
#include <string.h>

/* The outputs of a map: what a client may write. */
static int is_output(int k)
{
    return k == KB_SIG_COMMAND || k == KB_SIG_ENABLE || k == KB_SIG_SAFE ||
           k == KB_SIG_WATCHDOG || k == KB_SIG_RUN || k == KB_SIG_DIAL_FLEXION ||
           k == KB_SIG_DIAL_EXTENSION;
}

static const kb_io_signal *sig(const frame_server *s, kb_io_sig k)
{
    return &s->iomap.sig[k];
}

static int wired(const frame_server *s, kb_io_sig k)
{
    return s->iomap.sig[k].table != KB_IO_NONE;
}

/* A table's size: its highest unit used + 1 (0: the table is absent, libmodbus answers
 * exception 2 there). */
static int table_size(const kb_iomap *m, kb_io_table t)
{
    int n = 0;
    for (int k = 0; k < KB_SIG_COUNT; k++)
        if (m->sig[k].table == t && m->sig[k].address + kb_iomap_width(&m->sig[k]) > n)
            n = m->sig[k].address + kb_iomap_width(&m->sig[k]);
    return n;
}

/* ---- the tables: raw units of the libmodbus mapping ---- */

static uint16_t *regs_of(frame_server *s, kb_io_table t)
{
    return t == KB_IO_HOLDING ? s->map->tab_registers : s->map->tab_input_registers;
}

static uint8_t *bits_of(frame_server *s, kb_io_table t)
{
    return t == KB_IO_COIL ? s->map->tab_bits : s->map->tab_input_bits;
}

/* Raw counts into a signal's registers (the counts within the type: kb_iomap_read made
 * sure the type's extremes lie at or beyond the module's window). */
static void put_counts(const kb_io_signal *g, double c, uint16_t *r)
{
    uint32_t w;
    float f = (float)c;
    switch (g->type) {
    case KB_IO_INT16: r[0] = (uint16_t)(int16_t)c; return;
    case KB_IO_UINT16: r[0] = (uint16_t)c; return;
    case KB_IO_INT32: w = (uint32_t)(int32_t)c; break;
    case KB_IO_UINT32: w = (uint32_t)c; break;
    default: memcpy(&w, &f, sizeof w); break;
    }
    r[g->order == KB_IO_CDAB ? 1 : 0] = (uint16_t)(w >> 16);
    r[g->order == KB_IO_CDAB ? 0 : 1] = (uint16_t)w;
}

/* An ADC's reading of an input signal: the nearest count; out of the module's range, the
 * count at or just beyond the window's end (rounded outward), so that a saturated reading
 * decodes as KB_IO_RANGE, never as a plausible value. */
static void adc(frame_server *s, kb_io_sig k, double si)
{
    const kb_io_signal *g = sig(s, k);
    uint16_t r[2] = {0, 0};
    if (!wired(s, k))
        return;
    if (kb_iomap_encode(g, si, r) != KB_OK) {
        double v = (si - g->offset) * g->cal_volts / g->cal_value;
        int high = !(v < g->volts_max); /* NaN rails high */
        double c = (high ? g->volts_max : g->volts_min) * g->counts_full / g->volts_full;
        int up = high == (g->volts_full / g->counts_full > 0);
        double lo, hi;
        kb_iomap_type_span(g->type, &lo, &hi);
        if (g->type != KB_IO_FLOAT32)
            c = fmin(fmax(up ? ceil(c) : floor(c), lo), hi);
        put_counts(g, c, r);
    }
    memcpy(regs_of(s, g->table) + g->address, r, (size_t)kb_iomap_width(g) * sizeof r[0]);
}

static void bit_out(frame_server *s, kb_io_sig k, int level)
{
    const kb_io_signal *g = sig(s, k);
    if (wired(s, k))
        bits_of(s, g->table)[g->address] = (uint8_t)kb_iomap_bit_level(g, level);
}

/* The inputs from the native measurement block: position, force, command in effect,
 * at_safe and the latched interlock. */
static void io_image(frame_server *s)
{
    kb_frame_meas m;
    kb_regmap_unpack_meas(kb_emu_regs(s->emu) + KB_REG_MEAS_BASE, &m);
    adc(s, KB_SIG_POSITION, m.position);
    adc(s, KB_SIG_FORCE, m.force);
    adc(s, KB_SIG_COMMAND_ECHO, m.position_cmd);
    bit_out(s, KB_SIG_AT_SAFE, (m.status & KB_ST_AT_SAFE) != 0);
    bit_out(s, KB_SIG_INTERLOCK, (m.status & KB_ST_INTERLOCK) != 0);
}

/* ---- writes ---- */

/* What a write request sets: table, first unit, count and the values (bits as 0/1). */
typedef struct io_write {
    kb_io_table table;
    int fc, addr, n;
    uint16_t v[MODBUS_MAX_WRITE_BITS];
} io_write;

static int get16(const uint8_t *q)
{
    return (q[0] << 8) | q[1];
}

/* The write part of a request into *w: 1 when parsed, 0 when the request writes
 * nothing, -1 when it is malformed (libmodbus answers it). */
static int parse_write(const uint8_t *q, int h, int len, io_write *w)
{
    int fc = q[h], nb;
    w->fc = fc;
    w->table = fc == MODBUS_FC_WRITE_SINGLE_COIL || fc == MODBUS_FC_WRITE_MULTIPLE_COILS
                   ? KB_IO_COIL : KB_IO_HOLDING;
    switch (fc) {
    case MODBUS_FC_WRITE_SINGLE_COIL:
    case MODBUS_FC_WRITE_SINGLE_REGISTER:
        if (len < h + 5)
            return -1;
        w->addr = get16(q + h + 1), w->n = 1, w->v[0] = (uint16_t)get16(q + h + 3);
        if (fc == MODBUS_FC_WRITE_SINGLE_COIL && w->v[0] != 0xFF00 && w->v[0] != 0)
            return -1;
        if (fc == MODBUS_FC_WRITE_SINGLE_COIL)
            w->v[0] = w->v[0] != 0;
        return 1;
    case MODBUS_FC_WRITE_MULTIPLE_COILS:
        if (len < h + 6)
            return -1;
        w->addr = get16(q + h + 1), w->n = get16(q + h + 3), nb = q[h + 5];
        if (w->n < 1 || w->n > MODBUS_MAX_WRITE_BITS || nb != (w->n + 7) / 8 || len < h + 6 + nb)
            return -1;
        for (int i = 0; i < w->n; i++)
            w->v[i] = (q[h + 6 + i / 8] >> (i % 8)) & 1;
        return 1;
    case MODBUS_FC_WRITE_MULTIPLE_REGISTERS:
    case MODBUS_FC_WRITE_AND_READ_REGISTERS: {
        int o = fc == MODBUS_FC_WRITE_AND_READ_REGISTERS ? 4 : 0;
        if (len < h + 6 + o)
            return -1;
        w->addr = get16(q + h + 1 + o), w->n = get16(q + h + 3 + o), nb = q[h + 5 + o];
        if (w->n < 1 || w->n > KB_FC17_MAX_WRITE || nb != 2 * w->n || len < h + 6 + o + nb)
            return -1;
        for (int i = 0; i < w->n; i++)
            w->v[i] = (uint16_t)get16(q + h + 6 + o + 2 * i);
        return 1;
    }
    default:
        return 0;
    }
}

/* Every unit of the write belongs to an output signal (a coupler's inputs and the gaps
 * between its modules are not writable: exception 2). */
static int writable(const frame_server *s, const io_write *w)
{
    for (int a = w->addr; a < w->addr + w->n; a++) {
        int ok = 0;
        for (int k = 0; k < KB_SIG_COUNT && !ok; k++) {
            const kb_io_signal *g = sig(s, (kb_io_sig)k);
            ok = is_output(k) && g->table == w->table && a >= g->address &&
                 a < g->address + kb_iomap_width(g);
        }
        if (!ok)
            return 0;
    }
    return 1;
}

static int touches(const io_write *w, const kb_io_signal *g)
{
    return g->table == w->table && w->addr < g->address + kb_iomap_width(g) &&
           g->address < w->addr + w->n;
}

/* A unit of an output signal as it is after the write: the write's value, else the
 * table's. */
static uint16_t unit(frame_server *s, const io_write *w, const kb_io_signal *g, int i)
{
    int a = g->address + i;
    if (g->table == w->table && a >= w->addr && a < w->addr + w->n)
        return w->v[a - w->addr];
    return g->table == KB_IO_COIL ? bits_of(s, g->table)[a] : regs_of(s, g->table)[a];
}

/* The outputs after the write, as the emulated controller reads them. */
typedef struct io_out {
    double command; /* m; clipped to the module's range as a DAC would */
    int enable, safe;
    uint16_t watchdog, run;
} io_out;

static void outputs_after(frame_server *s, const io_write *w, io_out *o)
{
    const kb_io_signal *c = sig(s, KB_SIG_COMMAND);
    uint16_t r[2] = {unit(s, w, c, 0), kb_iomap_width(c) == 2 ? unit(s, w, c, 1) : 0};
    kb_iomap_decode(c, r, &o->command);
    double v = (o->command - c->offset) * c->cal_volts / c->cal_value;
    if (isfinite(v) && (v < c->volts_min || v > c->volts_max))
        o->command = c->offset + fmin(fmax(v, c->volts_min), c->volts_max) * c->cal_value / c->cal_volts;
    o->enable = kb_iomap_bit_level(sig(s, KB_SIG_ENABLE), unit(s, w, sig(s, KB_SIG_ENABLE), 0));
    o->safe = wired(s, KB_SIG_SAFE) && kb_iomap_bit_level(sig(s, KB_SIG_SAFE),
                                                         unit(s, w, sig(s, KB_SIG_SAFE), 0));
    o->watchdog = wired(s, KB_SIG_WATCHDOG) ? unit(s, w, sig(s, KB_SIG_WATCHDOG), 0) : 0;
    o->run = wired(s, KB_SIG_RUN) ? unit(s, w, sig(s, KB_SIG_RUN), 0) : 0;
}

/* A write touching the dial signals: both dials as they are after it into the native
 * dial registers. 1 applied, 0 refused (exception 3 sent), -1 link error. */
static int io_dials(frame_server *s, const uint8_t *q, const io_write *w)
{
    const kb_io_signal *f = sig(s, KB_SIG_DIAL_FLEXION), *e = sig(s, KB_SIG_DIAL_EXTENSION);
    if (!touches(w, f) && !touches(w, e))
        return 1;
    uint16_t d[2] = {wired(s, KB_SIG_DIAL_FLEXION) ? unit(s, w, f, 0) : 0,
                     wired(s, KB_SIG_DIAL_EXTENSION) ? unit(s, w, e, 0) : 0};
    int rc = kb_emu_write(s->emu, KB_REG_INFO_BASE + KB_INFO_DIAL_FLEXION, 2, d);
    if (rc) {
        kb_debug("refused dials %u/%u: %s", d[0], d[1], kb_strerror(rc));
        return frame_reply_exception(s, q, MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE) < 0 ? -1 : 0;
    }
    kb_info("dials set: flexion %u, extension %u", d[0], d[1]);
    return 1;
}

/* Apply a write to the emulated frame: 1 applied, 0 refused (exception sent), -1 link
 * error. A watchdog change is a lockstep tick: the pending period first, then the write,
 * then the measurement the reads of this sample see. */
static int io_apply(frame_server *s, const uint8_t *q, const io_write *w)
{
    io_out o;
    int rc;
    if (!writable(s, w)) {
        kb_debug("refused write of %d units at %d: not an output of the map", w->n, w->addr);
        return frame_reply_exception(s, q, MODBUS_EXCEPTION_ILLEGAL_DATA_ADDRESS) < 0 ? -1 : 0;
    }
    if ((rc = io_dials(s, q, w)) <= 0)
        return rc;
    outputs_after(s, w, &o);
    int to_cmd = touches(w, sig(s, KB_SIG_COMMAND));
    int tick = wired(s, KB_SIG_WATCHDOG) ? o.watchdog != s->io_st.watchdog : to_cmd;
    if (!isfinite(o.command)) {
        s->bad_commands++;
        frame_client *who = frame_who(s);
        if (!who->bad_commands++)
            kb_warn("client %lu (%s) wrote a command that is not a number (counted; only each "
                    "client's first is logged)", who->id, who->peer);
        return frame_reply_exception(s, q, MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE) < 0 ? -1 : 0;
    }
    if (tick && s->io_st.pending && s->clock_mode == KB_CLOCK_LOCKSTEP) {
        if ((rc = kb_emu_advance(s->emu, 1.0 / KB_FRAME_RATE_HZ))) {
            kb_err("%s", kb_strerror(rc));
            return -1;
        }
        s->io_st.pending = 0;
    }
    kb_frame_cmd c = {.control = (uint16_t)((o.enable ? KB_CTL_ENABLE : 0) | (o.safe ? KB_CTL_SAFE : 0) |
                                            (o.enable && !s->io_st.enable ? KB_CTL_CLEAR : 0)),
                      .run = o.run, .seq = o.watchdog, .position_cmd = o.command};
    uint16_t regs[KB_REG_CMD_COUNT];
    kb_regmap_pack_cmd(&c, regs);
    /* The same outputs again are the same voltages and levels: the controller sees no
     * change (a native command write would restart the servo's setpoint ramp). A tick
     * always differs (seq is the watchdog). */
    if (!memcmp(regs, s->io_st.native, sizeof regs))
        return 1;
    memcpy(s->io_st.native, regs, sizeof regs);
    if (to_cmd) {
        frame_count_bad_command(s, KB_REG_CMD_BASE, KB_REG_CMD_COUNT, regs);
        frame_observe_envelope(s, KB_REG_CMD_BASE, KB_REG_CMD_COUNT, regs);
    }
    if ((rc = kb_emu_write(s->emu, KB_REG_CMD_BASE, KB_REG_CMD_COUNT, regs))) {
        kb_debug("refused write: %s", kb_strerror(rc));
        return frame_reply_exception(s, q, MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE) < 0 ? -1 : 0;
    }
    s->io_st.enable = o.enable;
    s->io_st.watchdog = o.watchdog;
    if (tick) {
        kb_emu_measure(s->emu, 1);
        s->io_st.pending = 1;
        s->exchanges++;
    }
    return 1;
}

/* FC 0x17's read range must fit before its write is applied: libmodbus would refuse the
 * request after the frame had already taken the command. */
static int fc23_read_fits(const frame_server *s, const uint8_t *q, int h, int len)
{
    if (len < h + 5)
        return 1; /* malformed: libmodbus answers */
    int raddr = get16(q + h + 1), rn = get16(q + h + 3);
    return raddr + rn <= s->map->nb_registers;
}

int frame_io_handle(frame_server *s, const uint8_t *q, int len)
{
    int h = modbus_get_header_length(s->ctx), fc = q[h], rc;
    io_write w;
    if ((rc = frame_catch_up(s))) {
        kb_err("%s", kb_strerror(rc));
        return -1;
    }
    if (fc == MODBUS_FC_WRITE_AND_READ_REGISTERS && s->no_fc23)
        return frame_reply_exception(s, q, MODBUS_EXCEPTION_ILLEGAL_FUNCTION);
    if (fc == MODBUS_FC_MASK_WRITE_REGISTER) /* would bypass the map's checks */
        return frame_reply_exception(s, q, MODBUS_EXCEPTION_ILLEGAL_FUNCTION);
    if (fc == MODBUS_FC_WRITE_AND_READ_REGISTERS && !fc23_read_fits(s, q, h, len))
        return frame_reply_exception(s, q, MODBUS_EXCEPTION_ILLEGAL_DATA_ADDRESS);
    switch (parse_write(q, h, len, &w)) {
    case 1:
        if ((rc = io_apply(s, q, &w)) <= 0)
            return rc;
        break;
    case 0: /* a read: in real time a fresh reading, in lockstep the sample's */
        if (s->clock_mode == KB_CLOCK_REALTIME)
            kb_emu_measure(s->emu, 0);
        break;
    default:
        break; /* malformed: libmodbus answers */
    }
    io_image(s);
    return modbus_reply(s->ctx, q, len, s->map) < 0 ? -1 : 0;
}

/* The map's frame limits should be the emulated servo's: a daemon reading the map would
 * otherwise check against limits the frame does not have. */
static void compare_limits(const kb_iomap *m, const kb_world_params *wp)
{
    const kb_servo_params *sv = &wp->servo;
    if (m->stroke_min_m != sv->stroke_min || m->stroke_max_m != sv->stroke_max ||
        m->velocity_max_m_s != sv->velocity_max || m->force_max_n != sv->force_max)
        kb_warn("the map's frame group (stroke [%g, %g] m, %g m/s, %g N) is not the emulated "
                "servo's (stroke [%g, %g] m, %g m/s, %g N)", m->stroke_min_m, m->stroke_max_m,
                m->velocity_max_m_s, m->force_max_n, sv->stroke_min, sv->stroke_max,
                sv->velocity_max, sv->force_max);
}

int frame_io_open(frame_server *s, const char *path, const kb_world_params *wp)
{
    int rc = kb_iomap_read(path, &s->iomap);
    if (rc) {
        kb_err("%s", kb_strerror(rc));
        return rc == KB_EIO ? KB_EXIT_FAIL : KB_EXIT_DATA;
    }
    if (s->clock_mode == KB_CLOCK_LOCKSTEP && !wired(s, KB_SIG_WATCHDOG)) {
        kb_err("%s: a lockstep coupler needs a watchdog signal: its changes are the clock", path);
        return KB_EXIT_DATA;
    }
    compare_limits(&s->iomap, wp);
    s->io = 1;
    /* No command block given yet: the first write always reaches the frame. */
    memset(s->io_st.native, 0xFF, sizeof s->io_st.native);
    s->map = modbus_mapping_new(table_size(&s->iomap, KB_IO_COIL),
                                table_size(&s->iomap, KB_IO_DISCRETE),
                                table_size(&s->iomap, KB_IO_HOLDING),
                                table_size(&s->iomap, KB_IO_INPUT));
    if (!s->map) {
        kb_err("cannot allocate the tables of %s: %s", path, modbus_strerror(errno));
        return KB_EXIT_FAIL;
    }
    io_image(s);
    kb_info("io-map %s: %s; quantum %.4g um of position, %.4g N of force", path,
            s->iomap.description[0] ? s->iomap.description : "(no description)",
            1e6 * kb_iomap_quantum(sig(s, KB_SIG_POSITION)), kb_iomap_quantum(sig(s, KB_SIG_FORCE)));
    return -1;
}
