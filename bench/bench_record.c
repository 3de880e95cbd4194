/* bench_record.c — HDF5 writing speed through the daemon's recorder (kb_record), so
 * with the production layout: chunks of KB_REC_CHUNK samples, SWMR, written unfiltered
 * and shuffled + deflated (level 4) by the compaction at run end, as in real time.
 *
 * Usage: bench_record FILE.h5 SAMPLES FLUSH_EVERY
 * Appends SAMPLES gait-like samples one at a time (as the daemon's writer thread gets
 * them) in one run, flushing every FLUSH_EVERY samples (90 = the default 0.25 s flush
 * interval at 361.4 Hz), then ends the run. Prints samples per second of CPU-bound
 * writing (wall clock, CLOCK_MONOTONIC) and the file size. Figures only, no verdict. */
#include "kb_error.h"
#include "kb_file.h"
#include "kb_record.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <time.h>

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: bench_record FILE.h5 SAMPLES FLUSH_EVERY\n");
        return 2;
    }
    const char *path = argv[1];
    long n = atol(argv[2]), every = atol(argv[3]);
    if (n <= 0 || every <= 0)
        return 2;
    kb_geometry g = {.ac = 0.030, .ab = 0.150};
    kb_recorder *r;
    int rc = kb_record_open(path, &g, 1, &r);
    if (rc) {
        fprintf(stderr, "bench_record: %s\n", kb_strerror(rc));
        return 1;
    }
    kb_record_set_flush_interval(r, every / 361.4);
    kb_run_info info = {.dial_flexion = 90, .dial_extension = 0, .cycle_period_s = 1.1396,
                        .rate_hz = 361.4, .cycles = 5};
    kb_run_id(info.id, sizeof info.id, 90, 0, "normal");
    snprintf(info.cadence, sizeof info.cadence, "normal");
    kb_record_iso8601(info.started, sizeof info.started);
    double t0 = now();
    if ((rc = kb_record_run_begin(r, &info)))
        goto fail;
    unsigned seed = 1;
    for (long i = 0; i < n; i++) {
        double t = i / 361.4, ph = fmod(t / 1.1396, 1.0);
        seed = seed * 1103515245u + 12345u; /* noise, so deflate sees realistic data */
        double noise = ((seed >> 16) & 0x7fff) / 32768.0 - 0.5;
        kb_sample s = {.time = t, .position_cmd = 0.01 * (1 - cos(2 * M_PI * ph)),
                       .position = 0.01 * (1 - cos(2 * M_PI * ph - 0.05)) + 1e-6 * noise,
                       .force = 300 * sin(2 * M_PI * ph) + 45 * noise, .phase = ph,
                       .host_time = t + 2e-5 * (noise + 0.5), .cycle = (int32_t)(t / 1.1396),
                       .flags = 0};
        if ((rc = kb_record_append(r, &s, 1)))
            goto fail;
        if ((i + 1) % every == 0 && (rc = kb_record_flush(r)))
            goto fail;
    }
    kb_record_stats st = {.planned = (uint64_t)n};
    double te = now();
    if ((rc = kb_record_run_end(r, "complete", &st)) || (rc = kb_record_close(r))) {
        r = NULL;
        goto fail;
    }
    double t1 = now(), dt = t1 - t0;
    struct stat sb;
    stat(path, &sb);
    printf("%ld samples, flush every %ld: %.3f s, %.0f samples/s, %.1f bytes/sample on disk, "
           "run end (with compaction, if any) %.1f ms\n", n, every, dt, n / dt, (double)sb.st_size / n,
           1e3 * (t1 - te));
    return 0;
fail:
    fprintf(stderr, "bench_record: %s\n", kb_strerror(rc));
    if (r)
        kb_record_free(r);
    return 1;
}
