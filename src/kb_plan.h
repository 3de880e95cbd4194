/* kb_plan.h — the test plan file written by `kneebench profile` (profiles.h5) and read
 * by the acquisition daemon: 27 displacement profiles in run order, the geometry and
 * every setting used. Layout: kneebench-file(5), section PROFILES FILE. */
#ifndef KB_PLAN_H
#define KB_PLAN_H

#include <stddef.h>
#include <stdint.h>

#include "kb_geometry.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct kb_plan_run {
    char id[64];            /* F%03dE%03d_%s */
    int dial_flexion, dial_extension;
    char cadence[16];
    double cycle_period_s, rate_hz;
    int cycles;
    size_t n;
    double *time;           /* s, from run start, i / rate_hz */
    double *position_cmd;   /* m */
    double *phase;          /* 0..1 */
    int32_t *cycle;         /* -1 in the holds */
    /* Extensions (zero/empty when a file does not hold them): */
    int run_index;          /* position in run order, 0-based */
    char angles_source[256]; /* angle table the profile came from */
} kb_plan_run;

/* The most runs a plan may hold. A campaign is 9 dial settings x 3 cadences = 27 runs;
 * the bound is there so that a damaged file claiming millions of run_order entries is
 * refused before the reader allocates for them (about 0.5 kB a run). */
#define KB_PLAN_MAX_RUNS 10000

typedef struct kb_plan {
    kb_geometry geom;
    double floor_deg, hold_s, rate_hz;
    int cycles;
    size_t nruns;
    kb_plan_run *runs;      /* in run order */
    /* Extensions (zero when a file does not hold them): the rest of the settings. */
    int hold_points;                 /* stance hold spans table points i-h .. i+h */
    double stance_from_pct, stance_to_pct; /* window searched for the stance minimum */
    char *source;                    /* kb_plan_read_index: the file runs load from */
} kb_plan;

/* Allocate an empty plan of nruns runs (all arrays NULL) / the arrays of one run
 * (n samples, zeroed). Both return KB_ENOMEM on failure. */
int kb_plan_new(size_t nruns, kb_plan **out);
int kb_plan_run_alloc(kb_plan_run *run, size_t n);

/* Write the whole plan (truncating path); read it back with every required dataset
 * and attribute checked (errors name the file, run and dataset). Runs come back in
 * run order (the /plan/run_order dataset). */
int kb_plan_write(const char *path, const kb_plan *plan);
int kb_plan_read(const char *path, kb_plan **out);
void kb_plan_free(kb_plan *plan);

/* A plan without its samples: kb_plan_read_index reads and checks everything but the
 * runs' sample arrays (NULL; n is set), kb_plan_load_run reads one run's (checked as
 * kb_plan_read does; KB_EFORMAT if the run changed in the file since, KB_ENOENT if the
 * file is gone), kb_plan_unload_run frees them again. For a program that goes through
 * the runs one at a time (kneebenchd): its memory then does not grow with the plan
 * (an hour of samples is 37 MB of arrays). Loading a loaded run is a no-op; unloading
 * a plan read whole (kb_plan_read) is one too. */
int kb_plan_read_index(const char *path, kb_plan **out);
int kb_plan_load_run(kb_plan *plan, size_t i);
void kb_plan_unload_run(kb_plan *plan, size_t i);

#ifdef __cplusplus
}
#endif
#endif
