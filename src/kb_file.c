/* Campaign file, format version 1 (SPEC §5). The reader checks everything the
 * analysis relies on and names the run and dataset when something is wrong, because
 * files come from the daemon, from import and from other people's scripts. */
#include "kb_file.h"
#include "kb_claim.h"
#include "kb_error.h"
#include "kb_h5.h"
#include "kb_names.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>

#ifndef PACKAGE_VERSION
#define PACKAGE_VERSION "unknown"
#endif

/* One run of the listing, with what the reader rules need before reading it. */
typedef struct kb_file_entry {
    char *name;
    char status[16];   /* "" when the attribute cannot be read (reading the run says why) */
    long long samples; /* entries of 'time'; -1 when it cannot be told */
    int has_samples;   /* some dataset of the run has an entry */
    int ended;         /* its recorder ended it (attribute ended), or recovery did */
} kb_file_entry;

struct kb_file {
    hid_t fid;
    hid_t runs; /* /runs group */
    kb_geometry geom;
    size_t nruns;
    char **names; /* the listing, in recording order (runs left out are not in it) */
    size_t nall;
    kb_file_entry *all; /* every run of /runs, in recording order */
    size_t min_samples; /* kb_file_require_samples: runs not complete and shorter are left out */
    char need[128];     /* ... and what needs them */
    size_t nnotes;
    char **notes; /* one per run left out */
    kb_claim *claim;        /* opened for writing: held until kb_file_close */
    int reading;            /* a live file: the reading lock, held until kb_file_close */
    int live;               /* being recorded when opened: read with SWMR, as it stood */
    kb_claim_holder holder; /* ... by whom */
    char live_note[512];    /* kb_file_live */
    const char *recording;  /* the run being recorded then (a name in all[]), or NULL */
    long long recording_samples;
};

kb_run *kb_run_new(size_t n, int with_host_time)
{
    kb_run *r = calloc(1, sizeof *r);
    size_t m = n ? n : 1;
    if (!r)
        return NULL;
    r->n = n;
    r->time = calloc(m, sizeof(double));
    r->position_cmd = calloc(m, sizeof(double));
    r->position = calloc(m, sizeof(double));
    r->force = calloc(m, sizeof(double));
    r->phase = calloc(m, sizeof(double));
    r->cycle = calloc(m, sizeof(int32_t));
    r->flags = calloc(m, sizeof(uint16_t));
    if (with_host_time)
        r->host_time = calloc(m, sizeof(double));
    if (!r->time || !r->position_cmd || !r->position || !r->force || !r->phase || !r->cycle || !r->flags ||
        (with_host_time && !r->host_time)) {
        kb_run_free(r);
        return NULL;
    }
    snprintf(r->info.status, sizeof r->info.status, "complete");
    r->info.cycles = 1;
    return r;
}

void kb_run_free(kb_run *r)
{
    if (!r)
        return;
    free(r->time);
    free(r->position_cmd);
    free(r->position);
    free(r->force);
    free(r->phase);
    free(r->cycle);
    free(r->flags);
    free(r->host_time);
    free(r);
}

void kb_run_id(char *buf, size_t len, int dial_flexion, int dial_extension, const char *cadence)
{
    snprintf(buf, len, "F%03dE%03d_%s", dial_flexion, dial_extension, cadence);
}

/* The listing and its notes (the names point into f->all). */
static void kb_file_forget_listing(kb_file *f)
{
    for (size_t i = 0; i < f->nnotes; i++)
        free(f->notes[i]);
    free(f->names);
    free(f->notes);
    f->names = f->notes = NULL;
    f->nruns = f->nnotes = 0;
}

static void kb_file_forget_runs(kb_file *f)
{
    kb_file_forget_listing(f);
    for (size_t i = 0; i < f->nall; i++)
        free(f->all[i].name);
    free(f->all);
    f->all = NULL;
    f->nall = 0;
}

static void kb_file_free(kb_file *f)
{
    if (!f)
        return;
    kb_file_forget_runs(f);
    if (f->runs >= 0)
        H5Gclose(f->runs);
    if (f->fid >= 0)
        H5Fclose(f->fid);
    kb_claim_free(f->claim);
    kb_claim_read_unlock(f->reading);
    free(f);
}

void kb_file_close(kb_file *f) { kb_file_free(f); }

long long kb_file_hid(const kb_file *f) { return (long long)f->fid; }

int kb_file_geometry(const kb_file *f, kb_geometry *geom)
{
    *geom = f->geom;
    return KB_OK;
}

size_t kb_file_nruns(const kb_file *f) { return f->nruns; }

const char *kb_file_run_name(const kb_file *f, size_t i) { return i < f->nruns ? f->names[i] : NULL; }

size_t kb_file_nnotes(const kb_file *f) { return f->nnotes; }

const char *kb_file_note(const kb_file *f, size_t i) { return i < f->nnotes ? f->notes[i] : NULL; }

static herr_t kb_file_collect(hid_t g, const char *name, const H5L_info_t *info, void *data)
{
    kb_file *f = data;
    kb_file_entry *nn = realloc(f->all, (f->nall + 1) * sizeof *nn);
    if (!nn)
        return -1;
    f->all = nn;
    memset(&f->all[f->nall], 0, sizeof *nn);
    if (!(f->all[f->nall].name = strdup(name)))
        return -1;
    f->nall++;
    return 0;
}

/* What the reader rules need of a run, from its metadata alone (nothing is read): its
 * status, the length 'time' claims, and whether any dataset has an entry. Whatever
 * cannot be told stays unknown; kb_file_read_run then names the problem. */
static void kb_file_survey(kb_file *f, kb_file_entry *e)
{
    static const char *const dsets[] = {"time", "position_cmd", "position", "force", "phase",
                                        "cycle", "flags", "host_time"};
    hid_t g;
    e->samples = -1;
    e->has_samples = 1;
    if (H5Lexists(f->runs, e->name, H5P_DEFAULT) <= 0 || H5Oexists_by_name(f->runs, e->name, H5P_DEFAULT) <= 0 ||
        (g = H5Gopen2(f->runs, e->name, H5P_DEFAULT)) < 0) {
        H5Eclear2(H5E_DEFAULT);
        return;
    }
    /* a status that is not a name is unknown here; reading the run refuses it */
    if (kb_h5_attr_get_string(g, "status", e->status, sizeof e->status, e->name) != KB_OK ||
        kb_name_check(KB_NAME_STATUS, e->status) != KB_OK)
        e->status[0] = '\0';
    kb_error_clear();
    e->ended = kb_h5_attr_exists(g, "ended") || kb_h5_attr_exists(g, "recovered");
    e->has_samples = 0;
    for (size_t k = 0; k < sizeof dsets / sizeof dsets[0]; k++) {
        hid_t ds, space;
        hssize_t np = -1;
        if (H5Lexists(g, dsets[k], H5P_DEFAULT) <= 0 || (ds = H5Dopen2(g, dsets[k], H5P_DEFAULT)) < 0)
            continue;
        if ((space = H5Dget_space(ds)) >= 0) {
            np = H5Sget_simple_extent_npoints(space);
            H5Sclose(space);
        }
        H5Dclose(ds);
        e->has_samples |= np != 0;
        if (k == 0)
            e->samples = np;
    }
    H5Gclose(g);
    H5Eclear2(H5E_DEFAULT);
}

/* The run a recorder is recording as the file was opened: in a live file, one not
 * ended yet ("incomplete" is its status from its start, kb_record.h). Its datasets grow
 * one after another, so they need not even have one length. */
static int kb_file_in_progress(const kb_file *f, const kb_file_entry *e)
{
    return f->live && !strcmp(e->status, "incomplete") && !e->ended;
}

/* The reader rule for a run that holds too little: one that did not complete (aborted,
 * or incomplete after a crash and kneebench recover: the crash came before its first
 * flush) is left out of the listing with a note, since it has nothing to analyse and
 * the other runs are whole; a "complete" run that short stays listed and its reader
 * refuses it (a contradiction: bad data). Empty runs always; shorter than
 * f->min_samples once a program asked (kb_file_require_samples). */
static int kb_file_left_out_rule(const kb_file *f, const kb_file_entry *e, char *why, size_t len)
{
    int ended_early = e->status[0] && strcmp(e->status, "complete");
    if (!ended_early)
        return 0;
    if (kb_file_in_progress(f, e)) {
        char who[96];
        snprintf(why, len, "%s now (%lld samples so far)", kb_claim_describe(&f->holder, who, sizeof who),
                 e->samples > 0 ? e->samples : 0);
        return 1;
    }
    if (!e->has_samples) {
        snprintf(why, len, "the run is empty (0 samples)");
        return 1;
    }
    if (e->samples >= 0 && (size_t)e->samples < f->min_samples) {
        snprintf(why, len, "%lld sample%s; %s needs at least %zu", e->samples, e->samples == 1 ? "" : "s",
                 f->need, f->min_samples);
        return 1;
    }
    return 0;
}

static int kb_file_add_note(kb_file *f, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int kb_file_add_note(kb_file *f, const char *fmt, ...)
{
    char buf[512];
    va_list ap;
    char **nn = realloc(f->notes, (f->nnotes + 1) * sizeof *nn);
    if (!nn)
        return -1;
    f->notes = nn;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    if (!(f->notes[f->nnotes] = strdup(buf)))
        return -1;
    f->nnotes++;
    return 0;
}

/* The listing: the surveyed runs the reader rule (as it now stands) does not leave out,
 * a note for each it does. */
static int kb_file_select_runs(kb_file *f)
{
    kb_file_forget_listing(f);
    if (f->nall && !(f->names = calloc(f->nall, sizeof *f->names)))
        return kb_error(KB_ENOMEM, "out of memory");
    f->recording = NULL;
    for (size_t i = 0; i < f->nall; i++) {
        char why[256];
        if (kb_file_in_progress(f, &f->all[i])) {
            f->recording = f->all[i].name;
            f->recording_samples = f->all[i].samples > 0 ? f->all[i].samples : 0;
        }
        if (!kb_file_left_out_rule(f, &f->all[i], why, sizeof why))
            f->names[f->nruns++] = f->all[i].name;
        else if (kb_file_add_note(f, "run %s (%s) left out: %s", f->all[i].name, f->all[i].status, why) < 0)
            return kb_error(KB_ENOMEM, "out of memory");
    }
    return KB_OK;
}

/* Runs in creation order when the group tracks it (our writers do), otherwise by name
 * (files written by other tools, e.g. h5py without track_order), each surveyed once;
 * then the listing. */
static int kb_file_list_runs(kb_file *f)
{
    kb_file_forget_runs(f);
    if (kb_h5_iterate(f->runs, kb_file_collect, f) < 0)
        return kb_h5_fail(KB_EFORMAT, "cannot list the runs in /runs");
    /* Run ids reach generated code, CSV and terminals: one that is not a name is
     * refused before anything uses it (kneebench-file(5), NAMES). */
    for (size_t i = 0; i < f->nall; i++) {
        int rc = kb_name_check(KB_NAME_RUN, f->all[i].name);
        if (rc)
            return kb_error_prefix(rc, "/runs: ");
    }
    for (size_t i = 0; i < f->nall; i++)
        kb_file_survey(f, &f->all[i]);
    return kb_file_select_runs(f);
}

/* A new minimum changes only the rule: the runs surveyed at open (or at the last
 * write) are selected again, not read again. */
int kb_file_require_samples(kb_file *f, size_t min, const char *need)
{
    int rc;
    f->min_samples = min;
    snprintf(f->need, sizeof f->need, "%s", need);
    if ((rc = kb_file_select_runs(f)))
        return rc;
    for (size_t i = 0; i < f->nall; i++) {
        const kb_file_entry *e = &f->all[i];
        if (!strcmp(e->status, "complete") && e->samples > 0 && (size_t)e->samples < min)
            return kb_error(KB_EFORMAT, "run %s: %lld sample%s; %s needs at least %zu", e->name, e->samples,
                            e->samples == 1 ? "" : "s", need, min);
    }
    return KB_OK;
}

int kb_file_create(const char *path, const kb_geometry *geom, kb_file **out)
{
    kb_file *f;
    hid_t g, gcpl;
    char now[40];
    int rc;

    *out = NULL;
    kb_h5_quiet();
    if ((rc = kb_geometry_check(geom)))
        return rc;
    if (!(f = calloc(1, sizeof *f)))
        return kb_error(KB_ENOMEM, "out of memory");
    f->runs = -1;
    f->fid = -1;
    f->reading = -1;
    f->geom = *geom;
    /* Claimed before the truncation: creating a file another program records would
     * empty it under that program (HDF5 truncates before it would notice). */
    if ((rc = kb_claim_ensure(path, KB_CLAIM_WRITE, "replacing it", &f->claim)) != KB_OK) {
        kb_file_free(f);
        return rc;
    }
    f->fid = H5Fcreate(path, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    if (f->fid < 0) {
        kb_file_free(f);
        return kb_h5_fail(KB_EIO, "%s: cannot create file", path);
    }
    kb_h5_now_iso8601(now, sizeof now);
    if ((rc = kb_h5_attr_set_string(f->fid, "format", KB_FORMAT_NAME)) ||
        (rc = kb_h5_attr_set_int(f->fid, "format_version", KB_FORMAT_VERSION)) ||
        (rc = kb_h5_attr_set_string(f->fid, "created", now)) ||
        (rc = kb_h5_attr_set_string(f->fid, "software", "kneebench " PACKAGE_VERSION)))
        goto fail;
    g = H5Gcreate2(f->fid, "geometry", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (g < 0) {
        rc = kb_h5_fail(KB_EIO, "%s: cannot create /geometry", path);
        goto fail;
    }
    rc = kb_h5_attr_set_double(g, "ac_m", geom->ac);
    if (!rc)
        rc = kb_h5_attr_set_double(g, "ab_m", geom->ab);
    H5Gclose(g);
    if (rc)
        goto fail;
    gcpl = H5Pcreate(H5P_GROUP_CREATE);
    H5Pset_link_creation_order(gcpl, H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED);
    f->runs = H5Gcreate2(f->fid, "runs", H5P_DEFAULT, gcpl, H5P_DEFAULT);
    H5Pclose(gcpl);
    if (f->runs < 0) {
        rc = kb_h5_fail(KB_EIO, "%s: cannot create /runs", path);
        goto fail;
    }
    *out = f;
    return KB_OK;
fail:
    kb_error_prefix(rc, "%s: ", path);
    kb_file_free(f);
    return rc;
}

/* HDF5's innermost message for the failure just seen (cleared). */
static herr_t kb_file_walk(unsigned n, const H5E_error2_t *e, void *data)
{
    char *buf = data;
    (void)n;
    if (!buf[0] && e->desc && e->desc[0])
        snprintf(buf, 256, "%s", e->desc);
    return 0;
}

/* Why a file no claim holds could not be opened, in words the user can act on: marked
 * open by a writer that is gone (a crashed recording), held by a program that is not
 * kneebench (HDF5's file lock), or truncated or damaged. */
static int kb_file_open_failed(const char *path)
{
    char m[256] = "";
    H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, kb_file_walk, m);
    H5Eclear2(H5E_DEFAULT);
    if (strstr(m, "unable to lock file"))
        return kb_error(KB_ESTATE,
                        "%s: cannot open: another program has it open (HDF5 file lock: %s); try again "
                        "once it has closed the file",
                        path, m);
    if (strstr(m, "already open for write"))
        return kb_error(KB_EFORMAT,
                        "%s: cannot open: it is marked open by a writer, and no kneebench program "
                        "records it: a crashed recording? try 'kneebench recover %s' (HDF5: %s)",
                        path, path, m);
    /* An HDF5 signature but no openable file: bad input data (exit 3), the way out named. */
    return kb_error(KB_EFORMAT,
                    "%s: cannot open: truncated or damaged (a crashed recording? try 'kneebench "
                    "recover %s') (HDF5: %s)",
                    path, path, m[0] ? m : "no detail");
}

static int kb_file_open_plain(kb_file *f, const char *path, int writable)
{
    if (H5Fis_hdf5(path) <= 0) {
        FILE *probe = fopen(path, "rb");
        H5Eclear2(H5E_DEFAULT);
        if (!probe)
            return kb_error(KB_ENOENT, "%s: no such file or not readable", path);
        fclose(probe);
        return kb_error(KB_EFORMAT, "%s: not an HDF5 file", path);
    }
    f->fid = H5Fopen(path, writable ? H5F_ACC_RDWR : H5F_ACC_RDONLY, H5P_DEFAULT);
    return f->fid < 0 ? kb_file_open_failed(path) : KB_OK;
}

/* How long a reader of a file being recorded waits for its recorder to let readers in
 * again: a recorder leaves SWMR writing only to write the metadata of a run's start or
 * end and to compact the file (kb_record.h), milliseconds to a second. */
#define KB_FILE_LIVE_WAIT_S 20.0

static void kb_file_pause(double s)
{
    struct timespec ts = {0, (long)(s * 1e9)};
    while (nanosleep(&ts, &ts) != 0 && errno == EINTR)
        ;
}

/* The SWMR open of a live file, without HDF5's file lock: the recorder takes none
 * either, and one held here could only get in a writer's way. */
static hid_t kb_file_swmr_open(const char *path)
{
    hid_t fapl = H5Pcreate(H5P_FILE_ACCESS), fid = -1;
    if (fapl >= 0 && H5Pset_file_locking(fapl, 0, 1) >= 0)
        fid = H5Fopen(path, H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, fapl);
    if (fapl >= 0)
        H5Pclose(fapl);
    H5Eclear2(H5E_DEFAULT);
    return fid;
}

/* A file being recorded (f->holder): read with SWMR, as it stands, holding the reading
 * lock until kb_file_close so that the recorder does not change it in place meanwhile
 * (kb_claim.h). A recorder between states keeps readers out for a moment: waited out;
 * a recording that ends meanwhile leaves an ordinary file. */
static int kb_file_open_live(kb_file *f, const char *path)
{
    char who[96];
    struct stat sb;
    kb_claim_describe(&f->holder, who, sizeof who);
    for (double waited = 0, step = 0.002;; waited += step, step = step < 0.05 ? step * 2 : step) {
        if (stat(path, &sb) == 0 && sb.st_size == 0)
            return kb_error(KB_ESTATE, "%s is %s: nothing is recorded in it yet", path, who);
        int got = kb_claim_read_lock(path, &f->reading);
        if (got != 0 && (f->fid = kb_file_swmr_open(path)) >= 0)
            return KB_OK; /* (no lock file to lock, got < 0: read without) */
        kb_claim_read_unlock(f->reading);
        f->reading = -1;
        if (kb_claim_holder_of(path, &f->holder) != 1) {
            f->live = 0; /* the recording ended */
            return kb_file_open_plain(f, path, 0);
        }
        if (waited >= KB_FILE_LIVE_WAIT_S)
            return kb_error(KB_ESTATE, "%s is %s, which has not let readers in for %.0f s: try again", path, who,
                            waited);
        kb_file_pause(step);
    }
}

/* Writers claim the file first (kb_claim.h: refused when another program records or
 * writes it). Readers ask who holds it: a recorder's file is read live, a file being
 * written whole is not read until it is done. */
static int kb_file_h5open(kb_file *f, const char *path, int writable)
{
    char who[96];
    int rc;
    if (writable) {
        if ((rc = kb_claim_ensure(path, KB_CLAIM_WRITE, "writing to it", &f->claim)) != KB_OK)
            return rc;
        return kb_file_open_plain(f, path, 1);
    }
    int held = kb_claim_holder_of(path, &f->holder);
    if (held < 0) { /* FILE.lock unreadable (another user's umask): say so if it matters */
        char why[512], msg[1024];
        snprintf(why, sizeof why, "%s", kb_strerror(held));
        if ((rc = kb_file_open_plain(f, path, 0)) == KB_OK)
            return KB_OK;
        snprintf(msg, sizeof msg, "%s", kb_strerror(rc)); /* kb_error rewrites the buffer it points into */
        return kb_error(rc, "%s (and whether it is being recorded cannot be told: %s)", msg, why);
    }
    if (held == 0 || kb_claim_is_ours(&f->holder))
        return kb_file_open_plain(f, path, 0);
    if (f->holder.kind == KB_CLAIM_WRITE)
        return kb_error(KB_ESTATE,
                        "%s is %s, which changes it outside SWMR: not reading it until that has "
                        "finished; try again then",
                        path, kb_claim_describe(&f->holder, who, sizeof who));
    f->live = 1;
    return kb_file_open_live(f, path);
}

/* The sentence kb_file_live returns. */
static void kb_file_live_note(kb_file *f, const char *path)
{
    char who[96];
    size_t done = f->nruns;
    int n = snprintf(f->live_note, sizeof f->live_note, "%s is %s: read as it stood (HDF5 SWMR), %zu finished run%s",
                     path, kb_claim_describe(&f->holder, who, sizeof who), done, done == 1 ? "" : "s");
    if (f->recording && n > 0 && (size_t)n < sizeof f->live_note)
        snprintf(f->live_note + n, sizeof f->live_note - (size_t)n, "; run %s in progress (%lld samples so far)",
                 f->recording, f->recording_samples);
}

int kb_file_open(const char *path, int writable, kb_file **out)
{
    kb_file *f;
    char fmt[64];
    long long ver;
    hid_t g;
    int rc;

    *out = NULL;
    kb_h5_quiet();
    if (!(f = calloc(1, sizeof *f)))
        return kb_error(KB_ENOMEM, "out of memory");
    f->runs = -1;
    f->fid = -1;
    f->reading = -1;
    if ((rc = kb_file_h5open(f, path, writable)) != KB_OK) {
        kb_file_free(f);
        return rc;
    }
    if ((rc = kb_h5_attr_get_string(f->fid, "format", fmt, sizeof fmt, "file")))
        goto fail;
    if (strcmp(fmt, KB_FORMAT_NAME)) {
        rc = kb_error(KB_EFORMAT, "file: attribute 'format' is '%s', not '%s'", fmt, KB_FORMAT_NAME);
        goto fail;
    }
    if ((rc = kb_h5_attr_get_int(f->fid, "format_version", &ver, "file")))
        goto fail;
    if (ver < KB_FORMAT_VERSION_MIN || ver > KB_FORMAT_VERSION) {
        rc = kb_error(KB_EFORMAT, "file: format_version %lld is not supported (this reader knows %d to %d)", ver,
                      KB_FORMAT_VERSION_MIN, KB_FORMAT_VERSION);
        goto fail;
    }
    if (H5Lexists(f->fid, "geometry", H5P_DEFAULT) <= 0) {
        rc = kb_error(KB_ENOENT, "file: group /geometry is missing");
        goto fail;
    }
    g = H5Gopen2(f->fid, "geometry", H5P_DEFAULT);
    rc = kb_h5_attr_get_double(g, "ac_m", &f->geom.ac, "/geometry");
    if (!rc)
        rc = kb_h5_attr_get_double(g, "ab_m", &f->geom.ab, "/geometry");
    H5Gclose(g);
    if (rc || (rc = kb_geometry_check(&f->geom)))
        goto fail;
    if (H5Lexists(f->fid, "runs", H5P_DEFAULT) <= 0) {
        rc = kb_error(KB_ENOENT, "file: group /runs is missing");
        goto fail;
    }
    f->runs = H5Gopen2(f->fid, "runs", H5P_DEFAULT);
    if (f->runs < 0) {
        rc = kb_h5_fail(KB_EFORMAT, "file: /runs is not a group");
        goto fail;
    }
    if ((rc = kb_file_list_runs(f)))
        goto fail;
    if (f->live)
        kb_file_live_note(f, path);
    *out = f;
    return KB_OK;
fail:
    kb_error_prefix(rc, "%s: ", path);
    kb_file_free(f);
    return rc;
}

const char *kb_file_live(const kb_file *f) { return f->live ? f->live_note : NULL; }

const char *kb_file_recording(const kb_file *f, long long *samples)
{
    if (samples)
        *samples = f->recording ? f->recording_samples : 0;
    return f->recording;
}

static int kb_check_finite(const double *v, size_t n, const char *what, const char *name)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(v[i]))
            return kb_error(KB_EFORMAT, "%s: dataset '%s' has a non-finite value (%g) at sample %zu", what, name,
                            v[i], i);
    return KB_OK;
}

static int kb_check_increasing(const double *t, size_t n, const char *what)
{
    for (size_t i = 1; i < n; i++)
        if (!(t[i] > t[i - 1]))
            return kb_error(KB_EFORMAT, "%s: dataset 'time' does not increase at sample %zu", what, i);
    return KB_OK;
}

/* The attributes of run group g into r->info, checked (names, a positive rate). */
static int read_run_info(hid_t g, kb_run *r, const char *what)
{
    long long iv;
    int rc;

    if ((rc = kb_h5_attr_get_int(g, "dial_flexion", &iv, what)))
        return rc;
    r->info.dial_flexion = (int)iv;
    if ((rc = kb_h5_attr_get_int(g, "dial_extension", &iv, what)))
        return rc;
    r->info.dial_extension = (int)iv;
    if ((rc = kb_h5_attr_get_int(g, "cycles", &iv, what)))
        return rc;
    r->info.cycles = (int)iv;
    if ((rc = kb_h5_attr_get_string(g, "cadence", r->info.cadence, sizeof r->info.cadence, what)) ||
        (rc = kb_h5_attr_get_string(g, "status", r->info.status, sizeof r->info.status, what)) ||
        (rc = kb_h5_attr_get_string(g, "started", r->info.started, sizeof r->info.started, what)) ||
        (rc = kb_h5_attr_get_double(g, "cycle_period_s", &r->info.cycle_period_s, what)) ||
        (rc = kb_h5_attr_get_double(g, "rate_hz", &r->info.rate_hz, what)))
        return rc;
    if ((rc = kb_name_check(KB_NAME_CADENCE, r->info.cadence)) || (rc = kb_name_check(KB_NAME_STATUS, r->info.status)))
        return kb_error_prefix(rc, "%s: ", what);
    if (!(r->info.rate_hz > 0) || !isfinite(r->info.rate_hz))
        return kb_error(KB_EFORMAT, "%s: attribute 'rate_hz' must be positive (it is %g)", what, r->info.rate_hz);
    return KB_OK;
}

/* Reads integer dataset NAME of g into *dst (NULL when it cannot be read; to be freed by
 * the caller also on error), which must have n0 samples like 'time'. */
static int read_run_ints(hid_t g, const char *name, hid_t mtype, size_t n0, void **dst, const char *what)
{
    size_t n;
    void *data;
    int rc;

    *dst = NULL;
    if ((rc = kb_h5_read_1d(g, name, mtype, H5T_INTEGER, &n, &data, what)))
        return rc;
    *dst = data;
    if (n != n0)
        return kb_error(KB_EFORMAT, "%s: dataset '%s' has %zu samples but 'time' has %zu", what, name, n, n0);
    return KB_OK;
}

/* The datasets of run group g into r: the float ones, then the integer ones, then the
 * optional host_time; all of one length, not zero. */
static int read_run_data(hid_t g, kb_run *r, const char *what)
{
    static const char *const fnames[] = {"time", "position_cmd", "position", "force", "phase"};
    double **fdst[] = {&r->time, &r->position_cmd, &r->position, &r->force, &r->phase};
    size_t n0 = 0, n;
    void *data;
    int rc;

    for (int k = 0; k < 5; k++) {
        if ((rc = kb_h5_read_1d(g, fnames[k], H5T_NATIVE_DOUBLE, H5T_FLOAT, &n, &data, what)))
            return rc;
        *fdst[k] = data;
        if (k > 0 && n != n0)
            return kb_error(KB_EFORMAT, "%s: dataset '%s' has %zu samples but 'time' has %zu", what, fnames[k], n, n0);
        if ((rc = kb_check_finite(data, n, what, fnames[k])))
            return rc;
        /* Time before the rest is read: filler behind a claimed length ends here. */
        if (k == 0 && (rc = kb_check_increasing(r->time, n, what)))
            return rc;
        if (k == 0)
            n0 = n;
    }
    r->n = n0;
    rc = read_run_ints(g, "cycle", H5T_NATIVE_INT32, n0, &data, what);
    r->cycle = data;
    if (rc)
        return rc;
    rc = read_run_ints(g, "flags", H5T_NATIVE_UINT16, n0, &data, what);
    r->flags = data;
    if (rc)
        return rc;
    if (H5Lexists(g, "host_time", H5P_DEFAULT) > 0) {
        if ((rc = kb_h5_read_1d(g, "host_time", H5T_NATIVE_DOUBLE, H5T_FLOAT, &n, &data, what)))
            return rc;
        r->host_time = data;
        if (n != n0)
            return kb_error(KB_EFORMAT, "%s: dataset 'host_time' has %zu samples but 'time' has %zu", what, n, n0);
    }
    if (n0 == 0)
        return kb_error(KB_EFORMAT, "%s: the run is empty (0 samples)", what);
    return KB_OK;
}

int kb_file_read_run(kb_file *f, const char *id, kb_run **out)
{
    char what[KB_RUN_ID_MAX + 8];
    kb_run *r;
    hid_t g;
    int rc;

    *out = NULL;
    snprintf(what, sizeof what, "run %s", id);
    if (H5Lexists(f->runs, id, H5P_DEFAULT) <= 0)
        return kb_error(KB_ENOENT, "run %s is not in the file", id);
    if ((g = H5Gopen2(f->runs, id, H5P_DEFAULT)) < 0)
        return kb_h5_fail(KB_EFORMAT, "%s: not a group", what);
    if (!(r = calloc(1, sizeof *r))) {
        H5Gclose(g);
        return kb_error(KB_ENOMEM, "out of memory");
    }
    snprintf(r->info.id, sizeof r->info.id, "%s", id);
    if ((rc = read_run_info(g, r, what)) || (rc = read_run_data(g, r, what))) {
        H5Gclose(g);
        kb_run_free(r);
        return rc;
    }
    H5Gclose(g);
    *out = r;
    return KB_OK;
}

int kb_file_write_run(kb_file *f, const kb_run *r)
{
    const char *id = r->info.id;
    hid_t g;
    int rc;

    int rc0;
    if (!id[0])
        return kb_error(KB_EINVAL, "run without an id");
    if ((rc0 = kb_name_check(KB_NAME_RUN, id)) || (rc0 = kb_name_check(KB_NAME_CADENCE, r->info.cadence)) ||
        (r->info.status[0] && (rc0 = kb_name_check(KB_NAME_STATUS, r->info.status))))
        return rc0;
    if (H5Lexists(f->runs, id, H5P_DEFAULT) > 0)
        return kb_error(KB_EINVAL, "run %s is already in the file", id);
    g = H5Gcreate2(f->runs, id, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (g < 0)
        return kb_h5_fail(KB_EIO, "run %s: cannot create group", id);
    char started[40];
    if (r->info.started[0])
        snprintf(started, sizeof started, "%s", r->info.started);
    else
        kb_h5_now_iso8601(started, sizeof started);
    if ((rc = kb_h5_attr_set_int(g, "dial_flexion", r->info.dial_flexion)) ||
        (rc = kb_h5_attr_set_int(g, "dial_extension", r->info.dial_extension)) ||
        (rc = kb_h5_attr_set_string(g, "cadence", r->info.cadence)) ||
        (rc = kb_h5_attr_set_double(g, "cycle_period_s", r->info.cycle_period_s)) ||
        (rc = kb_h5_attr_set_double(g, "rate_hz", r->info.rate_hz)) ||
        (rc = kb_h5_attr_set_int(g, "cycles", r->info.cycles)) ||
        (rc = kb_h5_attr_set_string(g, "status", r->info.status[0] ? r->info.status : "complete")) ||
        (rc = kb_h5_attr_set_string(g, "started", started)) ||
        (rc = kb_h5_write_1d(g, "time", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, r->n, r->time, "s", 1)) ||
        (rc = kb_h5_write_1d(g, "position_cmd", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, r->n, r->position_cmd, "m", 1)) ||
        (rc = kb_h5_write_1d(g, "position", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, r->n, r->position, "m", 1)) ||
        (rc = kb_h5_write_1d(g, "force", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, r->n, r->force, "N", 1)) ||
        (rc = kb_h5_write_1d(g, "cycle", H5T_NATIVE_INT32, H5T_STD_I32LE, r->n, r->cycle, "1", 1)) ||
        (rc = kb_h5_write_1d(g, "phase", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, r->n, r->phase, "1", 1)) ||
        (rc = kb_h5_write_1d(g, "flags", H5T_NATIVE_UINT16, H5T_STD_U16LE, r->n, r->flags, "1", 1)) ||
        (r->host_time &&
         (rc = kb_h5_write_1d(g, "host_time", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, r->n, r->host_time, "s", 1)))) {
        H5Gclose(g);
        return kb_error_prefix(rc, "run %s: ", id);
    }
    H5Gclose(g);
    if (H5Fflush(f->fid, H5F_SCOPE_GLOBAL) < 0)
        return kb_h5_fail(KB_EIO, "run %s: cannot flush the file", id);
    return kb_file_list_runs(f);
}
