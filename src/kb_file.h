/* kb_file.h — the kneebench campaign file, HDF5 format version 2 (SPEC §5, normative, plus /metadata;
 * kneebench-file(5)).
 *
 * Whole-run access: write a run at once (import, tests, generators) and read runs back
 * with every required dataset and attribute checked. Streaming (SWMR) recording is the
 * daemon's (kb_record.h) and produces the same layout.
 */
#ifndef KB_FILE_H
#define KB_FILE_H

#include <stddef.h>
#include <stdint.h>

#include "kb_geometry.h"

#ifdef __cplusplus
extern "C" {
#endif

#define KB_FORMAT_NAME "kneebench"
/* Version 2 adds /metadata (kb_meta.h) and provenance attributes on /models and
 * /diagnoses (kb_prov.h); everything of version 1 is unchanged, so readers take both. */
#define KB_FORMAT_VERSION 2
#define KB_FORMAT_VERSION_MIN 1
#define KB_RUN_ID_MAX 64

/* Flags per sample (dataset "flags"). */
enum { KB_FLAG_LATE = 1u << 0, KB_FLAG_GAP = 1u << 1, KB_FLAG_INTERLOCK = 1u << 2 };

typedef struct kb_run_info {
    char id[KB_RUN_ID_MAX]; /* F%03dE%03d_%s, or any name for imported data */
    int dial_flexion, dial_extension;
    char cadence[16];       /* slow | normal | fast (imported data: as given) */
    double cycle_period_s;
    double rate_hz;
    int cycles;
    char status[16];        /* complete | aborted | incomplete */
    char started[40];       /* ISO 8601 */
} kb_run_info;

typedef struct kb_run {
    kb_run_info info;
    size_t n;
    double *time, *position_cmd, *position, *force, *phase;
    int32_t *cycle;
    uint16_t *flags;
    double *host_time; /* optional: NULL when absent */
} kb_run;

/* Allocate a run of n samples, every array zeroed (host_time when with_host_time). */
kb_run *kb_run_new(size_t n, int with_host_time);
void kb_run_free(kb_run *run);
/* Run id for dial settings and cadence: "F090E000_normal". */
void kb_run_id(char *buf, size_t len, int dial_flexion, int dial_extension, const char *cadence);

typedef struct kb_file kb_file;

/* Create (truncate) a campaign file with the root attributes and /geometry (claimed
 * first: see kb_file_open). */
int kb_file_create(const char *path, const kb_geometry *geom, kb_file **out);
/* Open an existing file; its root attributes are checked. writable: for adding runs.
 *
 * One writer per file (kb_claim.h): kb_file_create and kb_file_open(writable) claim
 * the file first, until kb_file_close, and are refused (KB_EINVAL: "FILE is being
 * recorded by kneebenchd, pid N (it holds FILE.lock): not writing to it ...") while
 * another program records or writes it; the file is not touched then.
 *
 * A reader of a file being recorded (its claim held by a recorder, kb_record.h) reads
 * it live with HDF5 SWMR, as it stands when opened: the runs finished by then, the run
 * in progress left out with a note ("run ID (incomplete) left out: being recorded by
 * kneebenchd, pid N now (M samples so far)"); kb_file_live says so. A recorder lets
 * no reader in for the moments it spends writing a run's start or end and compacting
 * the file: the open waits those out (up to 20 s, then KB_ESTATE). Nothing recorded
 * yet, or a file being written whole by another program: KB_ESTATE, the holder named.
 * The reader takes no lock a writer could trip on. */
int kb_file_open(const char *path, int writable, kb_file **out);
void kb_file_close(kb_file *f);
/* NULL, or for a file being recorded when it was opened the sentence that says so:
 * "FILE is being recorded by kneebenchd, pid N: read as it stood (HDF5 SWMR), 3
 * finished runs; run ID in progress (M samples so far)". */
const char *kb_file_live(const kb_file *f);
/* The run being recorded when the file was opened (NULL: none), and its samples
 * flushed by then. */
const char *kb_file_recording(const kb_file *f, long long *samples);

int kb_file_geometry(const kb_file *f, kb_geometry *geom);
/* Runs in recording order (creation order; name order for files without it), without
 * the runs the reader rule leaves out: a run that did not complete (status aborted or
 * incomplete: a crash before its first flush, then kneebench recover) and holds no
 * sample has nothing to analyse, so it is not listed, and a note says so
 * ("run ID (incomplete) left out: the run is empty (0 samples)") for the program to
 * warn with. A "complete" run without samples stays listed; reading it fails. */
size_t kb_file_nruns(const kb_file *f);
const char *kb_file_run_name(const kb_file *f, size_t i);
size_t kb_file_nnotes(const kb_file *f);
const char *kb_file_note(const kb_file *f, size_t i);
/* A program's own minimum run length (e.g. the velocity estimate's polynomial), the same
 * rule from the runs' metadata, before any run is read: runs that did not complete and
 * have fewer than min samples are left out with a note; a complete run with fewer is
 * refused (KB_EFORMAT, "run ID: N samples; NEED needs at least MIN"). */
int kb_file_require_samples(kb_file *f, size_t min, const char *need);

/* Read a run, checking every required dataset (present, 1-D, right type class, equal
 * lengths, finite where it must be) and attribute; errors name run and dataset. */
int kb_file_read_run(kb_file *f, const char *id, kb_run **out);
/* Write a whole run (group /runs/<id>, all datasets with units, all attributes). */
int kb_file_write_run(kb_file *f, const kb_run *run);

/* For modules that add their own groups (models, diagnoses): the HDF5 file id. */
long long kb_file_hid(const kb_file *f);

#ifdef __cplusplus
}
#endif
#endif
