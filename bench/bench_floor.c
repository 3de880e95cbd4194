/* bench_floor.c — what the daemon's acquisition design costs on this machine with none of
 * the daemon in it: the floor its CPU figure is to be read against.
 *
 * Usage: bench_floor SECONDS
 *
 * SPEC §6 fixes the design: one Modbus write-and-read exchange per sample, paced at
 * 361.4 Hz on absolute CLOCK_MONOTONIC deadlines, and kneebenchd runs its loop at
 * SCHED_FIFO when it may. This program does exactly the system calls of kneebenchd's
 * loop (exchange_paced) and nothing else: send a 29-byte request (the size of the
 * daemon's FC 0x17 command) on a loopback TCP connection, sleep to the next deadline,
 * read the 53-byte answer that is waiting by then. The peer is a forked process blocked
 * in recv that answers each request at once, the least any server does (the emulator
 * does more, in its own process). So the difference between kneebenchd's acquisition
 * thread and this figure is what the daemon's own code costs; this figure is the
 * machine's price of a wake-up, a loopback send that wakes the peer, and a receive.
 *
 * Prints the CPU of the pacing thread (CLOCK_THREAD_CPUTIME_ID) per sample and as % of
 * one core, at SCHED_FIFO 50 when permitted (as the daemon) and at normal priority.
 * Figures only, no verdict. */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <math.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#define RATE 361.4
enum { REQ = 29, ANS = 53 };

static double clock_s(clockid_t id)
{
    struct timespec t;
    clock_gettime(id, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

/* The peer: answer each request with ANS bytes until the connection closes. */
static void serve(int l)
{
    char b[256] = {0};
    int one = 1, s = accept(l, NULL, NULL);
    if (s < 0)
        _exit(1);
    setsockopt(s, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    while (recv(s, b, sizeof b, 0) > 0)
        if (send(s, b, ANS, MSG_NOSIGNAL) != ANS)
            break;
    _exit(0);
}

/* n paced exchanges on connection c; returns thread CPU seconds, sets *wall. */
static double paced(int c, long n, double *wall)
{
    char b[256] = {0};
    struct timespec t0, d;
    double c0 = clock_s(CLOCK_THREAD_CPUTIME_ID), w0 = clock_s(CLOCK_MONOTONIC);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long k = 0; k < n; k++) {
        if (send(c, b, REQ, MSG_NOSIGNAL) != REQ)
            return -1;
        long long ns = llround((double)(k + 1) * 1e9 / RATE);
        d.tv_sec = t0.tv_sec + ns / 1000000000LL;
        d.tv_nsec = t0.tv_nsec + ns % 1000000000LL;
        if (d.tv_nsec >= 1000000000L) {
            d.tv_sec++;
            d.tv_nsec -= 1000000000L;
        }
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &d, NULL);
        if (recv(c, b, ANS, MSG_WAITALL) != ANS)
            return -1;
    }
    *wall = clock_s(CLOCK_MONOTONIC) - w0;
    return clock_s(CLOCK_THREAD_CPUTIME_ID) - c0;
}

int main(int argc, char **argv)
{
    double secs = argc == 2 ? atof(argv[1]) : 0;
    if (secs <= 0) {
        fprintf(stderr, "usage: bench_floor SECONDS\n");
        return 2;
    }
    long n = (long)(secs * RATE / 2);
    struct sockaddr_in a = {.sin_family = AF_INET, .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
    socklen_t al = sizeof a;
    int one = 1, l = socket(AF_INET, SOCK_STREAM, 0), c;
    if (l < 0 || bind(l, (struct sockaddr *)&a, al) < 0 || listen(l, 1) < 0 ||
        getsockname(l, (struct sockaddr *)&a, &al) < 0) {
        perror("bench_floor: loopback listen");
        return 1;
    }
    pid_t pid = fork();
    if (pid < 0) {
        perror("bench_floor: fork");
        return 1;
    }
    if (pid == 0)
        serve(l);
    close(l);
    if ((c = socket(AF_INET, SOCK_STREAM, 0)) < 0 || connect(c, (struct sockaddr *)&a, al) < 0) {
        perror("bench_floor: connect");
        kill(pid, SIGKILL);
        return 1;
    }
    setsockopt(c, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    int rc = 0;
    for (int fifo = 1; fifo >= 0; fifo--) {
        struct sched_param sp = {.sched_priority = fifo ? 50 : 0};
        if (sched_setscheduler(0, fifo ? SCHED_FIFO : SCHED_OTHER, &sp) != 0) {
            printf("floor at SCHED_FIFO 50: not permitted here\n");
            continue;
        }
        double wall = 0, cpu = paced(c, n, &wall);
        if (cpu < 0) {
            fprintf(stderr, "bench_floor: the loopback peer stopped answering\n");
            rc = 1;
            break;
        }
        printf("floor at %s: %ld paced exchanges in %.1f s, %.1f us of CPU per sample, "
               "%.2f %% of one core\n", fifo ? "SCHED_FIFO 50" : "normal priority", n, wall,
               1e6 * cpu / n, 100.0 * cpu / wall);
    }
    close(c);
    waitpid(pid, NULL, 0);
    return rc;
}
