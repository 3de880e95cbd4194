/* frame.c — kneebench-frame: the in-tree load-frame emulator, a Modbus TCP server
 * (libmodbus) with the register map of kneebench-registers(7), serving several clients
 * at once (a daemon and monitors) from one select() loop; or, with --generate, a whole
 * campaign recorded directly from the same emulated frame (frame_gen.c).
 *
 * Each request is inspected before libmodbus answers it: writes are checked against
 * the map and applied to the emulated frame (kb_emu), the frame measures, the
 * registers are copied into the libmodbus mapping, modbus_reply answers, and in
 * lockstep a command exchange then advances the frame by one period. So one FC 0x17
 * exchange = command in, measurement out, as the daemon expects. */
#define _GNU_SOURCE /* posix_openpt, ptsname_r, cfmakeraw */
#include "frame.h"

#include "kb_cli.h"
#include "kb_error.h"
#include "kb_log.h"
#include "kb_regmap.h"

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <getopt.h>
#include <modbus.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#define PROG "kneebench-frame"
#define MAX_CLIENTS_DEFAULT 8

static volatile sig_atomic_t stop_signal;

static void on_signal(int sig)
{
    stop_signal = sig;
}

static void usage(FILE *out)
{
    fprintf(out,
            "usage: " PROG " [OPTIONS]                   serve the emulated frame (Modbus TCP or RTU)\n"
            "       " PROG " --generate OUT.h5 [--plan profiles.h5] [--world FILE] [--seed N]\n"
            "\n"
            "  --listen ADDR:PORT  where to listen (default 127.0.0.1:1502; port 0 picks a free port)\n"
            "  --clock MODE        realtime (default) or lockstep (each FC 0x17 command exchange\n"
            "                      advances the frame by exactly 1/" KB_FRAME_RATE_TEXT " s)\n"
            "  --lockstep          the same as --clock lockstep\n"
            "  --io-map FILE       present the frame as the I/O coupler FILE describes (raw\n"
            "                      counts, no clock; lockstep: one period per watchdog change)\n"
            "  --no-fc23           answer FC 0x17 with exception 1 (illegal function)\n"
            "  --rtu               serve Modbus RTU on a new pseudo-terminal instead of TCP;\n"
            "                      the ready line names its path (\"ready /dev/pts/N\")\n"
            "  --unit N            RTU slave address answered (default 1)\n"
            "  --world FILE        world file (effects, noise, seed; default: the built-in world)\n"
            "  --clean             the clean world: thesis Table 2 model, no effect, no noise\n"
            "  --seed N            noise seed (overrides the world file's)\n"
            "  --ready-fd FD       write \"ready PORT\\n\" (or the pty's path) to FD once listening\n"
            "                      (default: stdout)\n"
            "  --max-clients N     simultaneous clients (default %d)\n"
            "  --counts FILE       at exit, write the exchanges served and the commands\n"
            "                      received non-finite or outside the stroke (bad_commands)\n"
            "                      or outside the command envelope (envelope_violations):\n"
            "                      the totals, then each commanding client's (client.N.*,\n"
            "                      N the order of connection, client.N.peer its ADDR:PORT)\n"
            "  --envelope-accel A  the envelope's acceleration limit, m/s^2 (default 25)\n"
            "  --envelope-speed V  the envelope's speed limit, m/s (default: the servo's)\n"
            "  --log-level LEVEL   error, warn, info (default), debug\n"
            "  --generate OUT.h5   record the plan's runs into a campaign file, no network\n"
            "  --plan FILE         the plan (profiles.h5 from 'kneebench profile'); default:\n"
            "                      a small built-in gait-like plan\n"
            "  --help, --version\n"
            "\nExit: 0 ok (also after SIGTERM/SIGINT), 1 failure, 2 usage, 3 bad world/plan file.\n"
            "See kneebench-frame(1) and kneebench-registers(7).\n",
            MAX_CLIENTS_DEFAULT);
}

typedef frame_server server;

static void sync_map(server *s)
{
    const uint16_t *r = kb_emu_regs(s->emu);
    memcpy(s->map->tab_registers, r, KB_REG_MAP_SIZE * sizeof *r);
    memcpy(s->map->tab_input_registers, r, KB_REG_MAP_SIZE * sizeof *r);
}

static int get16(const uint8_t *q)
{
    return (q[0] << 8) | q[1];
}

/* Apply a write request's registers to the frame; an exception for what the map or
 * the frame refuses. Returns 1 when the write was applied, 0 when an exception was
 * sent, -1 on a link error. */
static int apply_write(server *s, const uint8_t *q, int addr, int n, const uint8_t *bytes)
{
    uint16_t vals[KB_REG_MAP_SIZE];
    if (n < 1 || n > KB_REG_MAP_SIZE || !kb_regmap_writable(addr, n)) {
        kb_debug("refused write of %d registers at %d: not writable", n, addr);
        return frame_reply_exception(s, q, MODBUS_EXCEPTION_ILLEGAL_DATA_ADDRESS) < 0 ? -1 : 0;
    }
    for (int i = 0; i < n; i++)
        vals[i] = (uint16_t)get16(bytes + 2 * i);
    frame_count_bad_command(s, addr, n, vals);
    frame_observe_envelope(s, addr, n, vals);
    int rc = kb_emu_write(s->emu, addr, n, vals);
    if (rc) {
        kb_debug("refused write at %d: %s", addr, kb_strerror(rc));
        return frame_reply_exception(s, q, rc == KB_ERANGE && !kb_regmap_writable(addr, n)
                                          ? MODBUS_EXCEPTION_ILLEGAL_DATA_ADDRESS
                                          : MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE) < 0 ? -1 : 0;
    }
    return 1;
}

/* One request from one client. -1: drop the client. */
static int handle(server *s, const uint8_t *q, int len)
{
    int h = modbus_get_header_length(s->ctx), fc = q[h], rc, exchange = 0;
    if (s->io)
        return frame_io_handle(s, q, len);
    if ((rc = frame_catch_up(s))) {
        kb_err("%s", kb_strerror(rc));
        return -1;
    }
    switch (fc) {
    case MODBUS_FC_WRITE_AND_READ_REGISTERS: {
        if (s->no_fc23) /* as OpenPLC's server: FC 1-6, 15 and 16 only */
            return frame_reply_exception(s, q, MODBUS_EXCEPTION_ILLEGAL_FUNCTION);
        if (len < h + 10)
            break; /* libmodbus answers the malformed request */
        int waddr = get16(q + h + 5), wn = get16(q + h + 7), nb = q[h + 9];
        int raddr = get16(q + h + 1), rn = get16(q + h + 3);
        if (wn < 1 || wn > KB_FC17_MAX_WRITE || rn < 1 || rn > KB_FC17_MAX_READ || nb != 2 * wn ||
            len < h + 10 + nb)
            break;
        if (raddr + rn > KB_REG_MAP_SIZE)
            break; /* libmodbus: illegal data address */
        if ((rc = apply_write(s, q, waddr, wn, q + h + 10)) <= 0)
            return rc;
        exchange = frame_touches_cmd(waddr, wn);
        if (exchange)
            kb_emu_measure(s->emu, 1);
        break;
    }
    case MODBUS_FC_WRITE_MULTIPLE_REGISTERS: {
        if (len < h + 6)
            break;
        int addr = get16(q + h + 1), n = get16(q + h + 3), nb = q[h + 5];
        if (n < 1 || n > 123 || nb != 2 * n || len < h + 6 + nb)
            break;
        if ((rc = apply_write(s, q, addr, n, q + h + 6)) <= 0)
            return rc;
        if (frame_touches_cmd(addr, n))
            kb_emu_measure(s->emu, 0); /* so a monitor sees seq/run echoed; no clock step */
        break;
    }
    case MODBUS_FC_WRITE_SINGLE_REGISTER: {
        if (len < h + 5)
            break;
        if ((rc = apply_write(s, q, get16(q + h + 1), 1, q + h + 3)) <= 0)
            return rc;
        if (frame_touches_cmd(get16(q + h + 1), 1))
            kb_emu_measure(s->emu, 0);
        break;
    }
    case MODBUS_FC_READ_HOLDING_REGISTERS:
    case MODBUS_FC_READ_INPUT_REGISTERS:
        /* A monitor's read: in real time it sees a fresh reading; in lockstep only
         * command exchanges move the frame, so it sees the last one. */
        if (s->clock_mode == KB_CLOCK_REALTIME)
            kb_emu_measure(s->emu, 0);
        break;
    case MODBUS_FC_MASK_WRITE_REGISTER:
        /* would bypass the map's checks */
        return frame_reply_exception(s, q, MODBUS_EXCEPTION_ILLEGAL_FUNCTION);
    default:
        break; /* libmodbus answers (coils and discrete inputs: none, exception 2) */
    }
    sync_map(s);
    if (modbus_reply(s->ctx, q, len, s->map) < 0)
        return -1;
    if (exchange) {
        s->exchanges++;
        if (s->clock_mode == KB_CLOCK_LOCKSTEP && (rc = kb_emu_advance(s->emu, 1.0 / KB_FRAME_RATE_HZ))) {
            kb_err("%s", kb_strerror(rc));
            return -1;
        }
    }
    return 0;
}

static void drop_client(server *s, int i)
{
    frame_client *c = s->clients[i];
    kb_debug("client %lu (%s) on fd %d gone", c->id, c->peer, c->fd);
    close(c->fd);
    s->clients[i] = s->clients[--s->nclients];
    if (s->cur == c)
        s->cur = NULL;
    frame_client_gone(s, c);
}

/* "ADDR:PORT" of a connected socket's peer: what names a client in the log and in
 * --counts, and what a test's own client can learn of itself (its getsockname). */
static void peer_name(int fd, char *out, size_t len)
{
    struct sockaddr_storage sa;
    socklen_t salen = sizeof sa;
    char host[64], port[16];
    if (getpeername(fd, (struct sockaddr *)&sa, &salen) ||
        getnameinfo((struct sockaddr *)&sa, salen, host, sizeof host, port, sizeof port,
                    NI_NUMERICHOST | NI_NUMERICSERV))
        snprintf(out, len, "fd%d", fd);
    else
        snprintf(out, len, "%s:%s", host, port);
}

/* A new TCP client, unless there are too many. */
static void accept_client(server *s)
{
    int fd = modbus_tcp_accept(s->ctx, &s->listen_fd);
    char peer[80];
    frame_client *c;
    if (fd < 0) {
        kb_warn("accept: %s", modbus_strerror(errno));
        return;
    }
    peer_name(fd, peer, sizeof peer);
    if (s->nclients >= s->max_clients || fd >= FD_SETSIZE) {
        kb_warn("refusing a client (%s): %d clients already", peer, s->nclients);
        close(fd);
    } else if (frame_client_new(s, fd, peer, &c)) {
        kb_warn("refusing a client (%s): %s", peer, kb_strerror(KB_ENOMEM));
        close(fd);
    } else {
        int one = 1;
        /* modbus_tcp_accept does not set it (SPEC §9); without it the replies
         * wait for Nagle and every exchange takes tens of ms. */
        if (setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one) < 0)
            kb_warn("TCP_NODELAY: %s", strerror(errno));
        s->clients[s->nclients++] = c;
        kb_debug("client %lu (%s) on fd %d (%d connected)", c->id, peer, fd, s->nclients);
    }
}

/* One request from the pty (--rtu): its one client is never dropped; a garbled frame
 * (bad CRC, cut short) is discarded by libmodbus and the next one is served. A broadcast
 * (unit 0) is ignored: an order to every device on a bus is no command for this one. */
static void serve_rtu_request(server *s)
{
    uint8_t q[MODBUS_RTU_MAX_ADU_LENGTH];
    int len = modbus_receive(s->ctx, q);
    s->cur = s->rtu_client;
    if (len < 0)
        kb_debug("rtu: %s", modbus_strerror(errno));
    else if (len > 0 && q[0] == 0)
        kb_debug("rtu: broadcast ignored");
    else if (len > 0 && handle(s, q, len) < 0)
        kb_warn("rtu: %s", modbus_strerror(errno));
}

static int serve(server *s)
{
    sigset_t block, orig;
    sigemptyset(&block);
    sigaddset(&block, SIGTERM);
    sigaddset(&block, SIGINT);
    /* Signals are blocked except inside pselect, so a stop request cannot slip in
     * between the check and the wait. */
    sigprocmask(SIG_BLOCK, &block, &orig);
    while (!stop_signal) {
        fd_set rd;
        int maxfd = s->listen_fd > s->rtu_fd ? s->listen_fd : s->rtu_fd;
        FD_ZERO(&rd);
        if (s->listen_fd >= 0)
            FD_SET(s->listen_fd, &rd);
        if (s->rtu_fd >= 0)
            FD_SET(s->rtu_fd, &rd);
        for (int i = 0; i < s->nclients; i++) {
            FD_SET(s->clients[i]->fd, &rd);
            if (s->clients[i]->fd > maxfd)
                maxfd = s->clients[i]->fd;
        }
        int n = pselect(maxfd + 1, &rd, NULL, NULL, NULL, &orig);
        if (n < 0) {
            if (errno == EINTR)
                continue;
            kb_err("select: %s", strerror(errno));
            return KB_EXIT_FAIL;
        }
        if (s->rtu_fd >= 0 && FD_ISSET(s->rtu_fd, &rd))
            serve_rtu_request(s);
        if (s->listen_fd >= 0 && FD_ISSET(s->listen_fd, &rd))
            accept_client(s);
        for (int i = 0; i < s->nclients; i++) {
            uint8_t q[MODBUS_TCP_MAX_ADU_LENGTH];
            int fd = s->clients[i]->fd;
            if (!FD_ISSET(fd, &rd))
                continue;
            modbus_set_socket(s->ctx, fd);
            s->cur = s->clients[i];
            int len = modbus_receive(s->ctx, q);
            if (len < 0 || (len > 0 && handle(s, q, len) < 0)) {
                drop_client(s, i);
                i--; /* the last client moved into slot i */
            }
            /* len == 0: a request for another unit id, ignored */
        }
    }
    kb_info("stopping on signal %d after %lu exchanges, %lu bad commands, %lu outside the envelope",
            (int)stop_signal, s->exchanges, s->bad_commands, s->obs.violations);
    for (int i = 0; i < s->nclients; i++)
        if (s->clients[i]->commands)
            frame_client_log(s->clients[i], "still connected");
    if (s->rtu_client && s->rtu_client->commands)
        frame_client_log(s->rtu_client, "on the link");
    return KB_EXIT_OK;
}

/* --counts FILE: what the clients did, one "name value" line each, for the tests: the
 * totals over every client (as before there were client lines), then each client's. */
static int write_counts(const server *s, const char *path)
{
    FILE *f = fopen(path, "w");
    if (!f)
        return -1;
    fprintf(f, "exchanges %lu\nbad_commands %lu\n", s->exchanges, s->bad_commands);
    fprintf(f, "envelope_violations %lu\nmax_command_speed_m_s %.6f\nmax_command_accel_m_s2 %.3f\n",
            s->obs.violations, s->obs.worst_v, s->obs.worst_a);
    frame_clients_write(s, f);
    return fclose(f) == 0 ? 0 : -1;
}

static int parse_listen(const char *arg, char *addr, size_t alen, int *port)
{
    const char *colon = strrchr(arg, ':');
    char *end;
    long p;
    if (!colon || colon == arg || (size_t)(colon - arg) >= alen)
        return -1;
    p = strtol(colon + 1, &end, 10);
    if (*end || end == colon + 1 || p < 0 || p > 65535)
        return -1;
    memcpy(addr, arg, (size_t)(colon - arg));
    addr[colon - arg] = '\0';
    *port = (int)p;
    return 0;
}

/* The long options without a short name. */
enum {
    O_LISTEN = 256,
    O_CLOCK,
    O_WORLD,
    O_CLEAN,
    O_SEED,
    O_READY,
    O_MAXC,
    O_LOG,
    O_GEN,
    O_PLAN,
    O_COUNTS,
    O_ENVA,
    O_ENVV,
    O_IOMAP,
    O_NOFC23,
    O_RTU,
    O_UNIT,
    O_LOCKSTEP
};

/* What the command line asks for. */
typedef struct frame_args {
    const char *world_path, *gen_out, *plan_path, *counts_path, *io_map_path;
    int rtu, unit, no_fc23, listen_given;
    char tty[128]; /* --rtu: the pty slave's path, announced when ready */
    double env_accel, env_speed; /* env_speed 0: the servo's velocity limit */
    char addr[256];
    int port, clock_mode, ready_fd, clean, have_seed, max_clients;
    unsigned long seed;
} frame_args;

/* One numeric or named option into *a: -1 when taken, else the exit code. */
static int parse_option(int c, frame_args *a)
{
    char *end;
    switch (c) {
    case O_LISTEN:
        if (parse_listen(optarg, a->addr, sizeof a->addr, &a->port)) {
            kb_err("--listen %s: expected ADDR:PORT, e.g. 127.0.0.1:1502", optarg);
            return KB_EXIT_USAGE;
        }
        a->listen_given = 1;
        break;
    case O_UNIT:
        a->unit = (int)strtol(optarg, &end, 10);
        if (*end || end == optarg || a->unit < 1 || a->unit > 247) {
            kb_err("--unit %s: expected a slave address 1..247", optarg);
            return KB_EXIT_USAGE;
        }
        break;
    case O_CLOCK:
        if (!strcmp(optarg, "realtime"))
            a->clock_mode = KB_CLOCK_REALTIME;
        else if (!strcmp(optarg, "lockstep"))
            a->clock_mode = KB_CLOCK_LOCKSTEP;
        else {
            kb_err("--clock %s: expected realtime or lockstep", optarg);
            return KB_EXIT_USAGE;
        }
        break;
    case O_SEED:
        errno = 0;
        a->seed = strtoul(optarg, &end, 10);
        if (errno || *end || end == optarg || optarg[0] == '-') {
            kb_err("--seed %s: expected a non-negative integer", optarg);
            return KB_EXIT_USAGE;
        }
        a->have_seed = 1;
        break;
    case O_READY:
        a->ready_fd = (int)strtol(optarg, &end, 10);
        if (*end || end == optarg || a->ready_fd < 0) {
            kb_err("--ready-fd %s: expected a file descriptor number", optarg);
            return KB_EXIT_USAGE;
        }
        break;
    case O_MAXC:
        a->max_clients = (int)strtol(optarg, &end, 10);
        if (*end || a->max_clients < 1 || a->max_clients > 64) {
            kb_err("--max-clients %s: expected 1..64", optarg);
            return KB_EXIT_USAGE;
        }
        break;
    case O_LOG: {
        int l = kb_log_parse_level(optarg);
        if (l < 0) {
            kb_err("--log-level %s: expected error, warn, info or debug", optarg);
            return KB_EXIT_USAGE;
        }
        kb_log_set_level((enum kb_log_level)l);
        break;
    }
    case O_ENVA:
    case O_ENVV: {
        double v = strtod(optarg, &end);
        if (*end || !(v > 0) || !isfinite(v)) {
            kb_err("--envelope-%s '%s': a positive number", c == O_ENVA ? "accel" : "speed", optarg);
            return KB_EXIT_USAGE;
        }
        *(c == O_ENVA ? &a->env_accel : &a->env_speed) = v;
        break;
    }
    }
    return -1;
}

/* Options that exclude each other: -1 when they do not, else the exit code. */
static int check_args(const frame_args *a)
{
    if (a->gen_out && (a->io_map_path || a->rtu || a->no_fc23)) {
        kb_err("--generate records offline: no --io-map, --rtu or --no-fc23");
        return KB_EXIT_USAGE;
    }
    if (a->rtu && a->listen_given) {
        kb_err("--rtu serves a pseudo-terminal: no --listen");
        return KB_EXIT_USAGE;
    }
    /* The native map's lockstep clock is its FC 0x17 exchange (kneebench-registers(7)). */
    if (a->no_fc23 && !a->io_map_path && a->clock_mode == KB_CLOCK_LOCKSTEP) {
        kb_err("--no-fc23 with the native map needs --clock realtime: its lockstep clock "
               "advances on FC 0x17 exchanges (an --io-map frame's on its watchdog)");
        return KB_EXIT_USAGE;
    }
    return -1;
}

/* Options into *a: -1 to go on, else the exit code (help, version, usage error). */
static int parse_args(int argc, char **argv, frame_args *a)
{
    static const struct option opts[] = {
        {"listen", required_argument, 0, O_LISTEN}, {"clock", required_argument, 0, O_CLOCK},
        {"world", required_argument, 0, O_WORLD},   {"clean", no_argument, 0, O_CLEAN},
        {"seed", required_argument, 0, O_SEED},     {"ready-fd", required_argument, 0, O_READY},
        {"max-clients", required_argument, 0, O_MAXC}, {"log-level", required_argument, 0, O_LOG},
        {"generate", required_argument, 0, O_GEN},  {"plan", required_argument, 0, O_PLAN},
        {"counts", required_argument, 0, O_COUNTS},
        {"envelope-accel", required_argument, 0, O_ENVA},
        {"envelope-speed", required_argument, 0, O_ENVV},
        {"io-map", required_argument, 0, O_IOMAP},  {"no-fc23", no_argument, 0, O_NOFC23},
        {"rtu", no_argument, 0, O_RTU},             {"unit", required_argument, 0, O_UNIT},
        {"lockstep", no_argument, 0, O_LOCKSTEP},
        {"help", no_argument, 0, 'h'},              {"version", no_argument, 0, 'V'},
        {0, 0, 0, 0}};
    int c, rc;
    *a = (frame_args){.env_accel = 25.0,
                      .addr = "127.0.0.1",
                      .port = 1502,
                      .clock_mode = KB_CLOCK_REALTIME,
                      .ready_fd = -1,
                      .max_clients = MAX_CLIENTS_DEFAULT,
                      .unit = 1};
    while ((c = getopt_long(argc, argv, "hV", opts, NULL)) != -1) {
        switch (c) {
        case O_WORLD: a->world_path = optarg; break;
        case O_CLEAN: a->clean = 1; break;
        case O_GEN: a->gen_out = optarg; break;
        case O_PLAN: a->plan_path = optarg; break;
        case O_COUNTS: a->counts_path = optarg; break;
        case O_IOMAP: a->io_map_path = optarg; break;
        case O_NOFC23: a->no_fc23 = 1; break;
        case O_RTU: a->rtu = 1; break;
        case O_LOCKSTEP: a->clock_mode = KB_CLOCK_LOCKSTEP; break;
        case 'h': usage(stdout); return KB_EXIT_OK;
        case 'V': kb_cli_version(PROG); return KB_EXIT_OK;
        case O_LISTEN:
        case O_CLOCK:
        case O_SEED:
        case O_READY:
        case O_MAXC:
        case O_LOG:
        case O_ENVA:
        case O_ENVV:
        case O_UNIT:
            if ((rc = parse_option(c, a)) >= 0)
                return rc;
            break;
        default: usage(stderr); return KB_EXIT_USAGE;
        }
    }
    if (optind < argc) {
        kb_err("unexpected argument '%s'", argv[optind]);
        usage(stderr);
        return KB_EXIT_USAGE;
    }
    if (a->world_path && a->clean) {
        kb_err("--world and --clean exclude each other");
        return KB_EXIT_USAGE;
    }
    if (a->plan_path && !a->gen_out) {
        kb_err("--plan only goes with --generate");
        return KB_EXIT_USAGE;
    }
    return check_args(a);
}

/* The world the emulator plays (a file, the clean one or the default): -1 when read,
 * else the exit code; a bad world file is bad data, not a usage error. */
static int read_world(const frame_args *a, kb_world_params *wp)
{
    int rc = a->world_path ? kb_world_params_read(a->world_path, wp)
             : a->clean    ? kb_world_params_clean(wp)
                           : kb_world_params_default(wp);
    if (rc) {
        kb_err("%s", kb_strerror(rc));
        return kb_exit_code(rc) == KB_EXIT_USAGE ? KB_EXIT_DATA : kb_exit_code(rc);
    }
    if (a->have_seed)
        wp->seed = a->seed;
    return -1;
}

/* The drifts' clock the frame chose from its clock mode (kb_world.h, kb_drift_clock),
 * said at start-up, with where a thinning oil reaches its floor on that clock: which
 * time a drift grows with is part of what the frame plays, never silent. */
static void log_drift_clock(const kb_world_params *wp, kb_drift_clock c)
{
    int bench = c == KB_DRIFT_CLOCK_BENCH;
    kb_info("world: drift clock: %s (offset_drift, viscosity_drift grow with %s)", kb_drift_clock_name(c),
            bench ? "the bench's time from the first run's start, through every run and the holds between, "
                    "as diagnose reads the runs' starts"
                  : "the time since each run started, as diagnose reads a lockstep record");
    if (isfinite(kb_world_drift_floor_time(wp)))
        kb_info("world: viscosity_drift beta %g /s is linear for the first %.1f s of %s, then holds the "
                "damping at %.0f %%",
                kb_world_drift_beta(wp), kb_world_drift_floor_time(wp), bench ? "the campaign" : "a run",
                100.0 * KB_WORLD_VISC_FLOOR);
}

/* --generate: the plan's runs recorded offline into a campaign file. The exit code. */
static int generate(const frame_args *a, const kb_world_params *wp)
{
    kb_plan *plan = NULL;
    int rc = a->plan_path ? kb_plan_read(a->plan_path, &plan) : kb_frame_builtin_plan(5, &plan);
    if (rc) {
        kb_err("%s", kb_strerror(rc));
        return kb_exit_code(rc);
    }
    log_drift_clock(wp, KB_DRIFT_CLOCK_RUN); /* kb_frame_generate's frame is in lockstep */
    rc = kb_frame_generate(wp, plan, a->gen_out);
    size_t nruns = plan->nruns;
    kb_plan_free(plan);
    if (rc) {
        kb_err("%s", kb_strerror(rc));
        return kb_exit_code(rc);
    }
    kb_info("wrote %zu runs to %s", nruns, a->gen_out);
    return KB_EXIT_OK;
}

/* Modbus TCP, listening (a->port becomes the port bound when 0 was asked). */
static int open_tcp(frame_args *a, server *s)
{
    s->ctx = modbus_new_tcp(a->addr, a->port);
    if (!s->ctx) {
        kb_err("cannot set up Modbus TCP on %s:%d: %s", a->addr, a->port, modbus_strerror(errno));
        return KB_EXIT_FAIL;
    }
    /* libmodbus 3.1.6's modbus_reply sleeps the response timeout (0.5 s by default)
     * before answering some malformed requests (a wrong quantity, an unknown function),
     * so that a master's half-sent frame is gone before it is flushed. This server
     * answers every client from one loop: one monitor's bad request left the daemon
     * unanswered for 0.5 s and cost it 541 slots of a run. A server never waits for an
     * answer, so the shortest timeout libmodbus accepts; the MBAP length already says
     * where a TCP frame ends. */
    modbus_set_response_timeout(s->ctx, 0, 1);
    s->listen_fd = modbus_tcp_listen(s->ctx, a->max_clients);
    if (s->listen_fd < 0) {
        kb_err("cannot listen on %s:%d: %s", a->addr, a->port, modbus_strerror(errno));
        return KB_EXIT_FAIL;
    }
    struct sockaddr_in sa;
    socklen_t salen = sizeof sa;
    if (getsockname(s->listen_fd, (struct sockaddr *)&sa, &salen) == 0)
        a->port = ntohs(sa.sin_port);
    return -1;
}

/* Modbus RTU on a pseudo-terminal of our own (a->tty: the slave a client opens). The
 * slave is held open so that the master never reads end-of-file between clients; raw
 * mode so that no byte of a frame is taken for a line-editing or signal character (a
 * client's libmodbus sets its own termios on top). Functional only: a pty has no baud
 * rate, so frames arrive at once, never at 115200 bit/s. */
static int open_rtu(frame_args *a, server *s)
{
    struct termios t;
    s->rtu_fd = posix_openpt(O_RDWR | O_NOCTTY);
    if (s->rtu_fd < 0 || grantpt(s->rtu_fd) || unlockpt(s->rtu_fd) ||
        ptsname_r(s->rtu_fd, a->tty, sizeof a->tty)) {
        kb_err("cannot create a pseudo-terminal: %s (is /dev/pts mounted?)", strerror(errno));
        return KB_EXIT_FAIL;
    }
    s->rtu_slave_fd = open(a->tty, O_RDWR | O_NOCTTY);
    if (s->rtu_slave_fd < 0 || tcgetattr(s->rtu_slave_fd, &t)) {
        kb_err("%s: %s", a->tty, strerror(errno));
        return KB_EXIT_FAIL;
    }
    cfmakeraw(&t);
    if (tcsetattr(s->rtu_slave_fd, TCSANOW, &t)) {
        kb_err("%s: raw mode: %s", a->tty, strerror(errno));
        return KB_EXIT_FAIL;
    }
    s->ctx = modbus_new_rtu(a->tty, 115200, 'N', 8, 1);
    if (!s->ctx || modbus_set_slave(s->ctx, a->unit) < 0 || modbus_set_socket(s->ctx, s->rtu_fd) < 0) {
        kb_err("cannot set up Modbus RTU on %s: %s", a->tty, modbus_strerror(errno));
        return KB_EXIT_FAIL;
    }
    modbus_set_response_timeout(s->ctx, 0, 1); /* as for TCP, see open_tcp */
    if (frame_client_new(s, -1, "rtu", &s->rtu_client)) {
        kb_err("%s", kb_strerror(KB_ENOMEM));
        return KB_EXIT_FAIL;
    }
    return -1;
}

/* The emulator, its register tables (the native map or the --io-map's) and its Modbus
 * server (TCP listening, or RTU on a pty): -1 when set up, else the exit code. */
static int open_server(frame_args *a, const kb_world_params *wp, server *s)
{
    int rc;
    memset(s, 0, sizeof *s);
    s->listen_fd = s->rtu_fd = s->rtu_slave_fd = -1;
    s->clock_mode = a->clock_mode;
    s->max_clients = a->max_clients;
    s->no_fc23 = a->no_fc23;
    s->obs.vmax = a->env_speed > 0 ? a->env_speed : wp->servo.velocity_max;
    s->obs.amax = a->env_accel;
    if ((rc = kb_emu_new(wp, a->clock_mode, &s->emu))) {
        kb_err("%s", kb_strerror(rc));
        return kb_exit_code(rc);
    }
    log_drift_clock(wp, kb_world_get_drift_clock(kb_emu_world(s->emu)));
    s->t_last = frame_now_s();
    if (a->io_map_path) {
        if ((rc = frame_io_open(s, a->io_map_path, wp)) >= 0)
            return rc;
    } else if (!(s->map = modbus_mapping_new(0, 0, KB_REG_MAP_SIZE, KB_REG_MAP_SIZE))) {
        kb_err("cannot allocate the register map: %s", modbus_strerror(errno));
        return KB_EXIT_FAIL;
    }
    if ((rc = a->rtu ? open_rtu(a, s) : open_tcp(a, s)) >= 0)
        return rc;
    if (!s->io)
        sync_map(s);
    return -1;
}

static void catch_signals(void)
{
    struct sigaction act;
    memset(&act, 0, sizeof act);
    act.sa_handler = on_signal; /* no SA_RESTART: pselect returns EINTR */
    sigemptyset(&act.sa_mask);
    sigaction(SIGTERM, &act, NULL);
    sigaction(SIGINT, &act, NULL);
    signal(SIGPIPE, SIG_IGN); /* a client vanishing mid-reply is an error return, not death */
}

/* "ready PORT" (TCP) or "ready /dev/pts/N" (--rtu: the path a client opens) to
 * --ready-fd, or to stdout: the starter's readiness signal. */
static void announce_ready(const frame_args *a, const kb_world_params *wp)
{
    char line[160];
    if (a->rtu)
        snprintf(line, sizeof line, "ready %s\n", a->tty);
    else
        snprintf(line, sizeof line, "ready %d\n", a->port);
    if (a->rtu)
        kb_info("serving Modbus RTU, unit %d, on %s, %s clock, seed %lu", a->unit, a->tty,
                a->clock_mode == KB_CLOCK_LOCKSTEP ? "lockstep" : "realtime", wp->seed);
    else
        kb_info("listening on %s:%d, %s clock, seed %lu", a->addr, a->port,
                a->clock_mode == KB_CLOCK_LOCKSTEP ? "lockstep" : "realtime", wp->seed);
    if (a->ready_fd >= 0) {
        int l = (int)strlen(line);
        if (write(a->ready_fd, line, (size_t)l) != l)
            kb_warn("--ready-fd %d: %s", a->ready_fd, strerror(errno));
        close(a->ready_fd);
    } else {
        fputs(line, stdout);
        fflush(stdout);
    }
}

static void close_server(server *s)
{
    for (int i = 0; i < s->nclients; i++) {
        close(s->clients[i]->fd);
        free(s->clients[i]);
    }
    s->nclients = 0;
    frame_clients_free(s);
    if (s->listen_fd >= 0)
        close(s->listen_fd);
    if (s->rtu_fd >= 0)
        close(s->rtu_fd);
    if (s->rtu_slave_fd >= 0)
        close(s->rtu_slave_fd);
    modbus_mapping_free(s->map);
    modbus_free(s->ctx);
    kb_emu_free(s->emu);
}

/* Each step returns -1 to go on, else the exit code (what failed is logged). */
int main(int argc, char **argv)
{
    frame_args a;
    kb_world_params wp;
    server s;
    int rc;

    kb_log_init(PROG, KB_LOG_INFO);
    if ((rc = parse_args(argc, argv, &a)) >= 0 || (rc = read_world(&a, &wp)) >= 0)
        return rc;
    if (a.gen_out)
        return generate(&a, &wp);
    if ((rc = open_server(&a, &wp, &s)) >= 0) {
        close_server(&s); /* what was opened before the failing step */
        return rc;
    }
    catch_signals();
    announce_ready(&a, &wp);
    rc = serve(&s);
    if (a.counts_path && write_counts(&s, a.counts_path) < 0) {
        kb_err("--counts %s: %s", a.counts_path, strerror(errno));
        rc = KB_EXIT_FAIL;
    }
    close_server(&s);
    return rc;
}
