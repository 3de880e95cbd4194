/* frame_observe.c — what kneebench-frame's two personalities (the native map, frame.c,
 * and the coupler, frame_io.c) share: the clock that brings a real-time frame up to now,
 * the exception reply, and the observers that count, from the frame's side, the commands
 * a client must never send (issue 16) and the steps outside the command envelope
 * (issue 20). Kept apart from frame.c so that neither personality depends on the other. */
#include "frame.h"

#include "kb_error.h"
#include "kb_log.h"
#include "kb_regmap.h"

#include <math.h>
#include <modbus.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

double frame_now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

typedef frame_server server;

/* Real time: bring the frame up to now before anything reads or writes it. */
int frame_catch_up(server *s)
{
    if (s->clock_mode != KB_CLOCK_REALTIME)
        return KB_OK;
    double t = frame_now_s(), dt = t - s->t_last;
    if (dt <= 0)
        return KB_OK;
    s->t_last = t;
    return kb_emu_advance(s->emu, dt);
}

int frame_reply_exception(server *s, const uint8_t *q, int code)
{
    if (modbus_reply_exception(s->ctx, q, (unsigned)code) < 0)
        return -1;
    return 0;
}

/* A write that sets position_cmd or safe_position to a value that is not finite or
 * lies outside the stroke the info block advertises: the commands a client must never
 * send (issue 16). The frame refuses or clamps them; counting them, refused or not,
 * lets the end-to-end tests assert that the daemon sent none (--counts), charged to the
 * client that wrote them, so that a test's own client may send what the daemon may not. */
void frame_count_bad_command(server *s, int addr, int n, const uint16_t *vals)
{
    static const int at[] = {KB_REG_CMD_BASE + KB_CMD_POSITION,
                             KB_REG_INFO_BASE + KB_INFO_SAFE_POSITION};
    const uint16_t *r = kb_emu_regs(s->emu);
    double lo = kb_reg_get_f32(r + KB_REG_INFO_BASE + KB_INFO_STROKE_MIN);
    double hi = kb_reg_get_f32(r + KB_REG_INFO_BASE + KB_INFO_STROKE_MAX);
    for (size_t k = 0; k < sizeof at / sizeof at[0]; k++) {
        if (at[k] + 1 < addr || at[k] >= addr + n)
            continue; /* this write leaves the value alone */
        uint16_t w[2];
        for (int j = 0; j < 2; j++)
            w[j] = at[k] + j >= addr && at[k] + j < addr + n ? vals[at[k] + j - addr] : r[at[k] + j];
        double x = kb_reg_get_f32(w);
        if (isfinite(x) && x >= lo && x <= hi)
            continue;
        frame_client *who = frame_who(s);
        s->bad_commands++;
        if (!who->bad_commands++)
            kb_warn("client %lu (%s) wrote %s = %g m: not finite or outside the stroke [%g, %g] m "
                    "(counted; only each client's first is logged)", who->id, who->peer,
                    k ? "safe_position" : "position_cmd", x, lo, hi);
    }
}

int frame_touches_cmd(int addr, int n)
{
    return addr < KB_REG_CMD_BASE + KB_REG_CMD_COUNT && KB_REG_CMD_BASE < addr + n;
}

/* The command envelope of kneebenchd(8), checked from the frame's side so that no test
 * trusts the daemon's own account (issue 20): per exchange, an ENABLE command's step from
 * the one before must stay within the servo's velocity limit and its second difference
 * within --envelope-accel (default 25 m/s^2, the daemon's default); the first ENABLE after
 * a hold or SAFE is measured from where the actuator is, and may take two steps (the
 * daemon resumes within one step of its last command). Counted in --counts as
 * envelope_violations, with the worst speed and acceleration commanded.
 *
 * Several clients may command the one frame (a test's own "hand" client jogging it while
 * the daemon waits). Each command is charged to the client that wrote it, but measured on
 * the frame's one command stream, whoever wrote the commands before it: at a hand-over
 * the new writer's first command is measured from the frame's commanded position and its
 * history, not from that client's own last command. Why: the servo follows the position
 * command register, not a client; the step it is asked to make is from the command it
 * was following. Measuring each client from its own last command would protect nothing:
 * two clients holding 10 mm apart, taking turns, are each still on their own stream while
 * the servo is told to jump 10 mm every exchange (tests/frame_client_envelope.sh row
 * interleaved: each is charged); and it would charge a client that resumes smoothly from
 * where another left the actuator for the distance from its own stale command. The
 * writer of the step is the one that chose to ask for it, so it is charged. */
void frame_observe_envelope(server *s, int addr, int n, const uint16_t *vals)
{
    struct observer *o = &s->obs;
    frame_client *cl = frame_who(s);
    const double r = KB_FRAME_RATE_HZ, slack = 1e-8;
    uint16_t w[KB_REG_CMD_COUNT];
    if (!frame_touches_cmd(addr, n))
        return;
    cl->commands++;
    memcpy(w, kb_emu_regs(s->emu) + KB_REG_CMD_BASE, sizeof w);
    for (int i = 0; i < n; i++)
        if (addr + i >= KB_REG_CMD_BASE && addr + i < KB_REG_CMD_BASE + KB_REG_CMD_COUNT)
            w[addr + i - KB_REG_CMD_BASE] = vals[i];
    kb_frame_cmd c;
    kb_regmap_unpack_cmd(w, &c);
    if (!(c.control & KB_CTL_ENABLE) || (c.control & KB_CTL_SAFE) || !isfinite(c.position_cmd)) {
        o->n = 0;
        return;
    }
    kb_world_state st;
    kb_world_get_state(kb_emu_world(s->emu), &st);
    double from = o->n ? o->x1 : st.x, step = fabs(c.position_cmd - from);
    double acc = o->n ? fabs(c.position_cmd - 2 * o->x1 + o->x2) : 0.0;
    int handover = o->n && o->writer != cl->id;
    int bad = step > (o->n ? 1.0 : 2.0) * o->vmax / r + slack || acc > o->amax / (r * r) + slack;
    if (handover)
        kb_debug("client %lu (%s) takes over the command from client %lu at %.6f m: its first "
                 "command %.6f m measured from there", cl->id, cl->peer, o->writer, o->x1,
                 c.position_cmd);
    if (o->n) {
        o->worst_v = fmax(o->worst_v, step * r);
        o->worst_a = fmax(o->worst_a, acc * r * r);
        cl->worst_v = fmax(cl->worst_v, step * r);
        cl->worst_a = fmax(cl->worst_a, acc * r * r);
    }
    o->violations += bad;
    if (bad && !cl->violations++)
        kb_warn("client %lu (%s) commanded a step of %.6f m (%.3f m/s), second difference %.3g m "
                "(%.3g m/s^2)%s: outside the envelope %.3f m/s, %.3g m/s^2 (counted; only each "
                "client's first is logged)", cl->id, cl->peer, step, step * r, acc, acc * r * r,
                handover ? ", taking over from another client's command" : "", o->vmax, o->amax);
    o->x2 = o->n ? o->x1 : c.position_cmd;
    o->x1 = c.position_cmd;
    o->writer = cl->id;
    o->n++;
}

frame_client *frame_who(server *s)
{
    return s->cur ? s->cur : &s->anon;
}

int frame_client_new(server *s, int fd, const char *peer, frame_client **out)
{
    frame_client *c = calloc(1, sizeof *c);
    if (!c)
        return kb_error(KB_ENOMEM, "out of memory for a client record");
    c->id = ++s->connections;
    c->fd = fd;
    snprintf(c->peer, sizeof c->peer, "%s", peer);
    *out = c;
    return KB_OK;
}

void frame_client_log(const frame_client *c, const char *when)
{
    kb_info("client %lu (%s) %s: %lu commands, %lu non-finite or outside the stroke, %lu outside "
            "the envelope (worst %.6f m/s, %.3f m/s^2)", c->id, c->peer, when, c->commands,
            c->bad_commands, c->violations, c->worst_v, c->worst_a);
}

/* Only the clients that commanded are kept: a monitor that only reads has nothing to
 * report, and a long-lived frame polled by many monitors keeps no record of them. */
void frame_client_gone(server *s, frame_client *c)
{
    if (!c->commands) {
        free(c);
        return;
    }
    frame_client_log(c, "gone");
    c->fd = -1;
    if (s->ngone == s->gone_cap) {
        size_t cap = s->gone_cap ? 2 * s->gone_cap : 16;
        frame_client **g = realloc(s->gone, cap * sizeof *g);
        if (!g) { /* its counts stay in the totals; only its own lines are lost */
            kb_warn("out of memory: client %lu's counts are left out of --counts' client lines", c->id);
            free(c);
            return;
        }
        s->gone = g;
        s->gone_cap = cap;
    }
    s->gone[s->ngone++] = c;
}

static int by_id(const void *a, const void *b)
{
    const frame_client *x = *(frame_client *const *)a, *y = *(frame_client *const *)b;
    return (x->id > y->id) - (x->id < y->id);
}

/* client.N.KEY VALUE, one pair a line as the totals are (every reader of --counts splits
 * a line into one name and one value). */
void frame_clients_write(const server *s, FILE *f)
{
    size_t n = 0, cap = s->ngone + (size_t)s->nclients + 1;
    frame_client **all = malloc(cap * sizeof *all);
    if (!all)
        return;
    for (size_t i = 0; i < s->ngone; i++)
        all[n++] = s->gone[i];
    for (int i = 0; i < s->nclients; i++)
        if (s->clients[i]->commands)
            all[n++] = s->clients[i];
    if (s->rtu_client && s->rtu_client->commands)
        all[n++] = s->rtu_client;
    qsort(all, n, sizeof *all, by_id);
    for (size_t i = 0; i < n; i++) {
        const frame_client *c = all[i];
        fprintf(f, "client.%lu.id %lu\nclient.%lu.peer %s\nclient.%lu.commands %lu\n", c->id, c->id, c->id,
                c->peer, c->id, c->commands);
        fprintf(f, "client.%lu.bad_commands %lu\nclient.%lu.envelope_violations %lu\n", c->id,
                c->bad_commands, c->id, c->violations);
        fprintf(f, "client.%lu.max_command_speed_m_s %.6f\nclient.%lu.max_command_accel_m_s2 %.3f\n", c->id,
                c->worst_v, c->id, c->worst_a);
    }
    free(all);
}

void frame_clients_free(server *s)
{
    for (size_t i = 0; i < s->ngone; i++)
        free(s->gone[i]);
    free(s->gone);
    s->gone = NULL;
    s->ngone = s->gone_cap = 0;
    free(s->rtu_client);
    s->rtu_client = NULL;
}
