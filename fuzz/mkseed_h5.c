/* mkseed_h5.c — writes the seed files of the h5file harness: a small campaign file
 * (two runs, one with host_time, chunked + compressed as kb_file_write_run writes
 * them) and a small plan file, both through the real writers, so the seeds have the
 * exact layout the readers meet in production, only with few samples (mutations then
 * hit structure rather than bulk data). Usage: mkseed_h5 DIR. Run by fuzz/run-fuzz
 * --seeds; the outputs are kept in fuzz/corpus/h5file. */
#include "kb_error.h"
#include "kb_file.h"
#include "kb_plan.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

static int campaign(const char *path)
{
    kb_geometry g = {.ac = 0.031, .ab = 0.149};
    kb_file *f;
    int rc = kb_file_create(path, &g, &f);
    for (int k = 0; k < 2 && !rc; k++) {
        kb_run *r = kb_run_new(24, k == 1);
        if (!r)
            return KB_ENOMEM;
        kb_run_id(r->info.id, sizeof r->info.id, 90 * k, 0, k ? "fast" : "normal");
        r->info.dial_flexion = 90 * k;
        snprintf(r->info.cadence, sizeof r->info.cadence, "%s", k ? "fast" : "normal");
        snprintf(r->info.status, sizeof r->info.status, "complete");
        snprintf(r->info.started, sizeof r->info.started, "2026-01-01T00:00:00Z");
        r->info.cycle_period_s = 1.1;
        r->info.rate_hz = 361.4;
        r->info.cycles = 1;
        for (size_t i = 0; i < r->n; i++) {
            r->time[i] = i / 361.4;
            r->position_cmd[i] = r->position[i] = 1e-3 * sin(0.3 * i);
            r->force[i] = 100 * cos(0.3 * i);
            r->phase[i] = i / 24.0;
            r->flags[i] = i == 5 ? KB_FLAG_LATE : 0;
            if (r->host_time)
                r->host_time[i] = 1000 + i / 361.4;
        }
        rc = kb_file_write_run(f, r);
        kb_run_free(r);
    }
    kb_file_close(f);
    return rc;
}

static int plan(const char *path)
{
    kb_plan *p;
    int rc = kb_plan_new(2, &p);
    if (rc)
        return rc;
    p->geom.ac = 0.031;
    p->geom.ab = 0.149;
    p->floor_deg = 0.5;
    p->hold_s = 0.5;
    p->rate_hz = 361.4;
    p->cycles = 1;
    for (int k = 0; k < 2 && !rc; k++) {
        kb_plan_run *r = &p->runs[k];
        kb_run_id(r->id, sizeof r->id, 0, 90 * k, "normal");
        snprintf(r->cadence, sizeof r->cadence, "normal");
        r->dial_extension = 90 * k;
        r->cycle_period_s = 1.1;
        r->rate_hz = 361.4;
        r->cycles = 1;
        if ((rc = kb_plan_run_alloc(r, 16)))
            break;
        for (size_t i = 0; i < r->n; i++) {
            r->time[i] = i / 361.4;
            r->position_cmd[i] = 1e-3 * sin(0.3 * i);
            r->phase[i] = i / 16.0;
            r->cycle[i] = i < 2 ? -1 : 0;
        }
    }
    if (!rc)
        rc = kb_plan_write(path, p);
    kb_plan_free(p);
    return rc;
}

int main(int argc, char **argv)
{
    char path[4096];
    if (argc != 2) {
        fprintf(stderr, "usage: mkseed_h5 DIR\n");
        return 2;
    }
    snprintf(path, sizeof path, "%s/campaign.h5", argv[1]);
    int rc;
    if ((rc = campaign(path))) {
        fprintf(stderr, "mkseed_h5: %s\n", kb_strerror(rc));
        return 1;
    }
    snprintf(path, sizeof path, "%s/profiles.h5", argv[1]);
    if ((rc = plan(path))) {
        fprintf(stderr, "mkseed_h5: %s\n", kb_strerror(rc));
        return 1;
    }
    return 0;
}
