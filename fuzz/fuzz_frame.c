/* fuzz_frame.c — kneebench-frame's Modbus request path: libmodbus's modbus_receive
 * framing of a TCP byte stream and the emulator's handle() (map checks, writes into
 * the emulated frame, measure, modbus_reply, lockstep advance), on arbitrary bytes.
 *
 * The input is the byte stream one client sends: written into one end of a socket
 * pair, whose other end is the server's client socket; requests are received and
 * handled one after another until the stream ends, as serve() does, so sequences
 * (write command, then exchange, then bad write) are reached. Each input gets a fresh
 * emulator (lockstep clock: deterministic). Replies are drained and must be
 * well-formed Modbus TCP frames (MBAP length consistent with what was sent).
 *
 * handle() is static in the program: this file includes frame.c with its main
 * renamed, so the harness runs exactly the server's code with no copy.
 * Seeds: the exchanges the daemon makes (FC 0x17 command+readout, FC 0x10 control
 * writes, FC 0x03/0x04 monitor reads) and a few exceptions (fuzz/corpus/frame). */
#define main kb_frame_main
#include "../acquisition/frame.c"
#undef main

#include "kb_fuzz.h"

#include <fcntl.h>

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    kb_log_set_level(KB_LOG_ERROR);
    signal(SIGPIPE, SIG_IGN);
    return 0;
}

/* Read what the server sent; every frame must carry a length that fits. */
static void drain(int fd)
{
    uint8_t buf[65536];
    ssize_t n;
    while ((n = recv(fd, buf, sizeof buf, MSG_DONTWAIT)) > 0) {
        ssize_t off = 0;
        while (off + 7 <= n) {
            int l = (buf[off + 4] << 8) | buf[off + 5];
            KB_FUZZ_ASSERT(l >= 2 && l <= MODBUS_TCP_MAX_ADU_LENGTH - 6);
            off += 6 + l;
        }
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    int sv[2];
    if (size > 1 << 16 || socketpair(AF_UNIX, SOCK_STREAM, 0, sv) < 0)
        return 0;
    /* The whole stream must fit the socket buffer before the server reads it. */
    int big = 1 << 20;
    setsockopt(sv[1], SOL_SOCKET, SO_SNDBUF, &big, sizeof big);
    setsockopt(sv[0], SOL_SOCKET, SO_RCVBUF, &big, sizeof big);
    if (size && send(sv[1], data, size, MSG_NOSIGNAL) != (ssize_t)size) {
        close(sv[0]), close(sv[1]);
        return 0;
    }
    shutdown(sv[1], SHUT_WR);

    server s;
    memset(&s, 0, sizeof s);
    s.clock_mode = KB_CLOCK_LOCKSTEP;
    s.max_clients = 1;
    kb_world_params wp;
    KB_FUZZ_ASSERT(kb_world_params_clean(&wp) == KB_OK);
    KB_FUZZ_ASSERT(kb_emu_new(&wp, s.clock_mode, &s.emu) == KB_OK);
    s.ctx = modbus_new_tcp("127.0.0.1", 1502);
    s.map = modbus_mapping_new(0, 0, KB_REG_MAP_SIZE, KB_REG_MAP_SIZE);
    KB_FUZZ_ASSERT(s.ctx && s.map);
    sync_map(&s);
    modbus_set_socket(s.ctx, sv[0]);
    /* libmodbus 3.1.6 sleeps the response timeout (0.5 s) before answering a bad request
     * with an exception (then flushes the input): shortened so fuzzing is not 2 inputs a
     * second. Only the length of that sleep changes. */
    modbus_set_response_timeout(s.ctx, 0, 1000);

    uint8_t q[MODBUS_TCP_MAX_ADU_LENGTH];
    for (int k = 0; k < 4096; k++) { /* a stream of < 64 kB holds fewer requests */
        int len = modbus_receive(s.ctx, q);
        if (len < 0)
            break; /* end of stream or a framing error: serve() drops the client */
        KB_FUZZ_ASSERT(len <= MODBUS_TCP_MAX_ADU_LENGTH);
        if (len > 0 && handle(&s, q, len) < 0)
            break;
        drain(sv[1]);
    }
    drain(sv[1]);
    /* The frame's registers stay a readable map after whatever was written. */
    const uint16_t *r = kb_emu_regs(s.emu);
    KB_FUZZ_ASSERT(r != NULL);
    modbus_free(s.ctx); /* does not close the socket set with modbus_set_socket */
    modbus_mapping_free(s.map);
    kb_emu_free(s.emu);
    close(sv[0]);
    close(sv[1]);
    return 0;
}
