/* frame_replay PORT CAMPAIGN.h5 NRUNS — helper of tests/frame_e2e.sh.
 *
 * Replays the first NRUNS runs of a campaign written by `kneebench-frame --generate`
 * through a running `kneebench-frame --clock lockstep` (same world) over Modbus TCP,
 * one FC 0x17 write-and-read exchange per sample exactly as the daemon does, and
 * checks that the frame answers what the generator recorded, bit for bit: measured
 * position, force and run clock. So the generator really steps the frame "exactly as
 * the emulator would", and the network path (register map, ABCD packing, lockstep
 * clock, run switching) is the one the library tests cover. Exit 0 when identical.
 * Also prints the exchange round-trip times (p50, p99, max), which bench/frame.sh
 * reports; the test never judges them. */
#include "kb_error.h"
#include "kb_file.h"
#include "kb_regmap.h"

#include <errno.h>
#include <modbus.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static double now_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return 1e6 * (double)ts.tv_sec + 1e-3 * (double)ts.tv_nsec;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: frame_replay PORT CAMPAIGN.h5 NRUNS\n");
        return 2;
    }
    int port = atoi(argv[1]), nruns = atoi(argv[3]), bad = 0;
    kb_file *f;
    int rc = kb_file_open(argv[2], 0, &f);
    if (rc) {
        fprintf(stderr, "%s\n", kb_strerror(rc));
        return 1;
    }
    modbus_t *ctx = modbus_new_tcp("127.0.0.1", port);
    if (!ctx || modbus_connect(ctx) < 0) {
        fprintf(stderr, "connect to port %d: %s\n", port, modbus_strerror(errno));
        return 1;
    }
    size_t total = 0, cap = 0;
    double *rtt = NULL;
    for (int r = 0; r < nruns && (size_t)r < kb_file_nruns(f); r++) {
        kb_run *run;
        if ((rc = kb_file_read_run(f, kb_file_run_name(f, (size_t)r), &run))) {
            fprintf(stderr, "%s\n", kb_strerror(rc));
            return 1;
        }
        uint16_t dials[2] = {(uint16_t)run->info.dial_flexion, (uint16_t)run->info.dial_extension};
        if (modbus_write_registers(ctx, KB_REG_INFO_BASE + KB_INFO_DIAL_FLEXION, 2, dials) != 2) {
            fprintf(stderr, "write dials: %s\n", modbus_strerror(errno));
            return 1;
        }
        for (size_t i = 0; i < run->n; i++) {
            kb_frame_cmd c = {KB_CTL_ENABLE, (uint16_t)(r + 1), (uint16_t)i, run->position_cmd[i]};
            uint16_t cmd[KB_REG_CMD_COUNT], meas[KB_REG_MEAS_COUNT];
            kb_frame_meas m;
            kb_regmap_pack_cmd(&c, cmd);
            double t0 = now_us();
            int got = modbus_write_and_read_registers(ctx, KB_REG_CMD_BASE, KB_REG_CMD_COUNT, cmd,
                                                      KB_REG_MEAS_BASE, KB_REG_MEAS_COUNT, meas);
            if (total >= cap) {
                cap = cap ? 2 * cap : 4096;
                double *nr = realloc(rtt, cap * sizeof *rtt);
                if (!nr) {
                    fprintf(stderr, "out of memory\n");
                    return 1;
                }
                rtt = nr;
            }
            rtt[total] = now_us() - t0;
            if (got != KB_REG_MEAS_COUNT) {
                fprintf(stderr, "exchange %zu of run %s: %s\n", i, run->info.id, modbus_strerror(errno));
                return 1;
            }
            kb_regmap_unpack_meas(meas, &m);
            if (m.position != run->position[i] || m.force != run->force[i] || m.run_time != run->time[i] ||
                m.seq != (uint16_t)i || m.run != r + 1 || m.run_sample != i) {
                if (bad++ < 5)
                    fprintf(stderr,
                            "run %s sample %zu: frame x=%.9g F=%.9g t=%.9g seq=%u run_sample=%u, "
                            "generator x=%.9g F=%.9g t=%.9g\n",
                            run->info.id, i, m.position, m.force, m.run_time, m.seq, m.run_sample,
                            run->position[i], run->force[i], run->time[i]);
            }
            total++;
        }
        kb_run_free(run);
    }
    modbus_close(ctx);
    modbus_free(ctx);
    kb_file_close(f);
    printf("replayed %zu samples, %d differ\n", total, bad);
    if (total) {
        qsort(rtt, total, sizeof *rtt, cmp_double);
        printf("FC 0x17 round trip: p50 %.0f us, p99 %.0f us, max %.0f us\n", rtt[total / 2],
               rtt[(size_t)(0.99 * (double)(total - 1))], rtt[total - 1]);
    }
    free(rtt);
    return bad || total == 0 ? 1 : 0;
}
