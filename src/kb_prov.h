/* kb_prov.h — provenance of what is derived from a campaign file: /models, /diagnoses,
 * reports (kneebench-file(5), PROVENANCE).
 *
 * A derived result records the SHA-256 of the run data it used, the runs, the software
 * version and git commit it was built from, the command line, the time, the switch
 * constants and the velocity method; kneebench info recomputes the hash and says when
 * the data changed since. Stored as attributes provenance_* on the result's group, so
 * h5py and MATLAB read it like the rest.
 *
 * The hash (sha256 through nettle, which the build already links through GnuTLS for
 * libmicrohttpd; its development package comes with libmicrohttpd-dev): for each run in
 * the order listed, its id and a NUL, the sample count as 8 bytes little-endian, then
 * time, position_cmd, position, force as IEEE float64 little-endian, cycle as int32 LE
 * and flags as uint16 LE — every required dataset, so any change to the data is seen,
 * and the same value on any machine.
 */
#ifndef KB_PROV_H
#define KB_PROV_H

#include <stddef.h>

#include "kb_file.h"
#include "kb_model.h"

#ifdef __cplusplus
extern "C" {
#endif

#define KB_PROV_HEX 65

typedef struct kb_prov {
    char data_sha256[KB_PROV_HEX];
    char data_runs[8192];      /* comma-separated run ids, in hashing order */
    char software[64];         /* "kneebench 0.1.0" */
    char git_commit[64];       /* at configure time; "unknown" outside a git checkout */
    char command_line[4096];   /* shell-quoted */
    char created[40];          /* ISO 8601 UTC */
    int has_switches;
    kb_switch_params sw;
    char switch_preset[32];
    char velocity_method[128];
} kb_prov;

/* SHA-256 (hex) of the listed runs' data, see above. Errors name the run. */
int kb_prov_hash_runs(kb_file *f, const char *const *runs, size_t nruns, char hex[KB_PROV_HEX]);
/* The same over runs already read (kb_file_read_run, unchanged): no second read. */
void kb_prov_hash_read(const kb_run *const *runs, size_t nruns, char hex[KB_PROV_HEX]);
/* The same over a comma-separated list. */
int kb_prov_hash_list(kb_file *f, const char *runs_csv, char hex[KB_PROV_HEX]);

/* Fill p for a result computed now from these runs by the program argv: hash, runs,
 * software, commit, command line, time. Switches and velocity method are the caller's
 * (kb_prov_set_method). */
int kb_prov_init(kb_prov *p, kb_file *f, const char *const *runs, size_t nruns, int argc, char *const *argv);
/* The same for a result computed from these runs as read (their ids, their data). */
int kb_prov_init_read(kb_prov *p, const kb_run *const *runs, size_t nruns, int argc, char *const *argv);
void kb_prov_set_method(kb_prov *p, const kb_switch_params *sw, const char *preset, const char *velocity_method);

/* Write p as attributes provenance_* on the group at path (e.g. "/models/4phase"). */
int kb_prov_write(kb_file *f, const char *path, const kb_prov *p);
/* Read them back; *present = 0 (and KB_OK) when the group has none. */
int kb_prov_read(kb_file *f, const char *path, kb_prov *p, int *present);

/* Does the data still match? *same = 1 when the runs hash as recorded; otherwise why
 * says what changed ("run F000E000_normal is no longer in the file", "the data of the
 * runs changed: sha256 ... now ..."). */
int kb_prov_check(kb_file *f, const kb_prov *p, int *same, char *why, size_t len);

/* The build's version and commit ("kneebench 0.1.0", "1a2b3c4d5e6f"). */
const char *kb_prov_software(void);
const char *kb_prov_commit(void);

#ifdef __cplusplus
}
#endif
#endif
