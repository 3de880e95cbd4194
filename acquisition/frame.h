/* frame.h — parts of kneebench-frame shared between its server (frame.c), its coupler
 * personality (frame_io.c, --io-map), what those two share (frame_observe.c) and its
 * campaign generator (frame_gen.c). */
#ifndef KB_FRAME_PROG_H
#define KB_FRAME_PROG_H

#include "kb_iomap.h"
#include "kb_plan.h"
#include "kb_world.h"

#include <modbus.h>
#include <stdint.h>
#include <stdio.h>
#include <sys/select.h>

/* The small stand-in plan used when --generate has no --plan. */
int kb_frame_builtin_plan(int cycles, kb_plan **out);
/* Record every run of the plan through a lockstep kb_emu into a SPEC §5 file. */
int kb_frame_generate(const kb_world_params *wp, const kb_plan *plan, const char *out_path);

/* One client connection as the observers see it: the RTU link is one; a TCP connection
 * from its accept to its close is one. Its counts outlive the connection (--counts). */
typedef struct frame_client {
    unsigned long id;           /* the order of connection, from 1 */
    char peer[80];              /* the client's ADDR:PORT ("rtu" for the pty) */
    int fd;                     /* TCP: its socket while connected */
    unsigned long commands;     /* its writes that touched the command block */
    unsigned long bad_commands; /* of them non-finite or outside the stroke */
    unsigned long violations;   /* its ENABLE commands outside the envelope */
    double worst_v, worst_a;    /* the worst it commanded, m/s and m/s^2 */
} frame_client;

/* The server: the emulated frame, its Modbus context and what its clients did. */
typedef struct frame_server {
    kb_emu *emu;
    int clock_mode;
    double t_last; /* real time: CLOCK_MONOTONIC at the last advance */
    modbus_t *ctx;
    modbus_mapping_t *map;
    int listen_fd;                /* TCP; -1 with --rtu */
    int rtu_fd, rtu_slave_fd;     /* --rtu: the pty's master (served), its slave held open */
    int no_fc23;                  /* --no-fc23: FC 0x17 answered with exception 1 */
    frame_client *clients[FD_SETSIZE]; /* TCP: the connected ones */
    int nclients, max_clients;
    frame_client *cur;          /* whose request is being handled (the observers charge it;
                                   NULL: anon, as for a harness that calls handle()) */
    frame_client anon;          /* charged when cur is NULL */
    frame_client *rtu_client;   /* --rtu: the link's one client */
    frame_client **gone;        /* closed connections that commanded, in order (--counts) */
    size_t ngone, gone_cap;
    unsigned long connections;  /* clients accepted so far: the next one's id - 1 */
    unsigned long exchanges;
    unsigned long bad_commands; /* position_cmd or safe_position writes non-finite or
                                   outside the stroke (count_bad_command); all clients */
    struct observer {           /* the command envelope seen from the frame (observe_envelope) */
        double vmax, amax;      /* m/s (the servo's limit), m/s^2 (--envelope-accel) */
        double x1, x2;          /* the frame's last two ENABLE commands, whoever wrote them */
        int n;                  /* of them in a row (0: the servo holds or is in SAFE) */
        unsigned long writer;   /* the id of the client that wrote x1 */
        double worst_v, worst_a;
        unsigned long violations; /* all clients */
    } obs;
    /* --io-map: the frame presented as the coupler the map describes (frame_io.c) */
    int io;
    kb_iomap iomap;
    struct frame_io_state {
        uint16_t watchdog;      /* the counter's last value */
        int pending;            /* lockstep: a period to complete at the next change */
        int enable;             /* the enable level last written (its rise clears) */
        uint16_t native[6];     /* the native command block last given to kb_emu */
    } io_st;
} frame_server;

/* frame_observe.c, for frame.c and frame_io.c: */
/* CLOCK_MONOTONIC in seconds. */
double frame_now_s(void);
/* Whether a write of registers [addr, addr+n) touches the command block. */
int frame_touches_cmd(int addr, int n);
int frame_reply_exception(frame_server *s, const uint8_t *q, int code);
/* Bring a real-time frame up to now (no-op in lockstep). */
int frame_catch_up(frame_server *s);
/* The issue-16 and issue-20 observers, on a write of native registers [addr, addr+n). */
void frame_count_bad_command(frame_server *s, int addr, int n, const uint16_t *vals);
void frame_observe_envelope(frame_server *s, int addr, int n, const uint16_t *vals);
/* The client to charge for the request being handled. */
frame_client *frame_who(frame_server *s);
/* A new client's record (*out; the id is the next in order), peer its ADDR:PORT; or gone
 * (closed, kept for --counts when it commanded, else freed); the log line of its counts. */
int frame_client_new(frame_server *s, int fd, const char *peer, frame_client **out);
void frame_client_gone(frame_server *s, frame_client *c);
void frame_client_log(const frame_client *c, const char *when);
/* --counts: the per-client lines (client.N.*), every client that commanded, in order. */
void frame_clients_write(const frame_server *s, FILE *f);
/* Free every client record (at exit). */
void frame_clients_free(frame_server *s);

/* frame_io.c: read the map, size the tables after it (s->map), fill the inputs. -1 when
 * set up, else the exit code (what failed is logged). */
int frame_io_open(frame_server *s, const char *path, const kb_world_params *wp);
/* One request in --io-map mode: -1 drops the client. */
int frame_io_handle(frame_server *s, const uint8_t *q, int len);

#endif
