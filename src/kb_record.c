/* Streaming recorder: SPEC §5 layout written while samples arrive, SWMR-readable.
 * The life cycle and why the file is closed and reopened around each run are in
 * kb_record.h. */
#include "kb_record.h"
#include "kb_claim.h"
#include "kb_error.h"
#include "kb_h5.h"
#include "kb_meta.h"

#include <errno.h>
#include <fcntl.h>
#include <hdf5.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#ifndef PACKAGE_VERSION
#define PACKAGE_VERSION "unknown"
#endif

/* Samples per chunk: 1024 samples are 2.8 s at the frame rate, so a flush every 0.25 s
 * rewrites at most one partial chunk per dataset, and a whole run is a few chunks.
 * Chunks are stored shuffled and deflated at rest; smaller ones would compress worse
 * (64 samples: 42 bytes/sample against 33 for 1024; docs/BENCHMARKS.md).
 *
 * While a run records, though, its chunks are by default stored without filters and
 * compressed by the compaction at run end (below). Why: every flush hands HDF5 the
 * partial chunk again, and a filtered chunk is compressed again each time, about 11
 * times over at 0.25 s flushes in real time: three quarters of the writer thread's CPU
 * and 0.26 % of a core at the frame rate, against the daemon's 2 % budget (docs/BENCHMARKS.md).
 * An unfiltered chunk has a fixed size, so HDF5 rewrites it in place and SWMR leaves no
 * old copies behind either. Where flushes are rare (lockstep: a flush covers thousands
 * of samples) each chunk is compressed about once anyway and a compaction per run would
 * cost more than it saves: kb_record_set_compress_live. */
#define KB_REC_CHUNK 1024
/* Samples read and written at once when the compaction compresses a dataset. */
#define KB_REC_COPY_BLOCK 65536
/* Samples buffered in memory before they are handed to HDF5 without a flush. */
#define KB_REC_BUF 4096
/* The longest a recorder waits, at a run's start and end, for the kneebench readers
 * that have the file open to leave before it changes the file under them (kb_claim.h):
 * the frame holds its position meanwhile, and a run end already takes that long to
 * compact in real time. */
#define KB_REC_READERS_WAIT_S 0.5

enum { D_TIME, D_CMD, D_POS, D_FORCE, D_CYCLE, D_PHASE, D_FLAGS, D_HOST, D_N };

static const struct {
    const char *name, *units;
} kb_rec_ds[D_N] = {
    [D_TIME] = {"time", "s"},       [D_CMD] = {"position_cmd", "m"},
    [D_POS] = {"position", "m"},    [D_FORCE] = {"force", "N"},
    [D_CYCLE] = {"cycle", "1"},     [D_PHASE] = {"phase", "1"},
    [D_FLAGS] = {"flags", "1"},     [D_HOST] = {"host_time", "s"},
};

struct kb_recorder {
    char *path;
    kb_claim *claim; /* its own claim when the caller held none (kb_claim_ensure) */
    int lockfd;      /* PATH.lock, for the edit lock that keeps kneebench readers out */
    hid_t file;      /* open between runs too (SWMR writing, on an unchanged file) */
    dev_t dev;
    ino_t ino;           /* the file it writes: a reopen must find this one */
    hid_t ds[D_N];       /* datasets of the current run */
    int in_run, swmr;
    int compress_live;   /* runs' chunks filtered while recording (else at compaction) */
    int raw_pending;     /* a run was stored unfiltered since the last compaction */
    char run_id[KB_RUN_ID_MAX];
    double flush_interval_s;
    hsize_t size_begin;  /* file size when the current run's SWMR writing started */
    hsize_t waste;       /* bytes the file holds beyond its objects (estimate, see compact) */
    uint64_t written;    /* samples handed to HDF5 */
    uint64_t flushed;    /* samples on disk after the last successful flush */
    size_t nbuf;
    kb_sample buf[KB_REC_BUF];
};

static hid_t kb_rec_type(int d)
{
    switch (d) {
    case D_CYCLE: return H5T_NATIVE_INT32;
    case D_FLAGS: return H5T_NATIVE_UINT16;
    default: return H5T_NATIVE_DOUBLE;
    }
}

static hid_t kb_rec_file_type(int d)
{
    switch (d) {
    case D_CYCLE: return H5T_STD_I32LE;
    case D_FLAGS: return H5T_STD_U16LE;
    default: return H5T_IEEE_F64LE;
    }
}

/* The innermost message of HDF5's error stack: for a failed write() it holds the
 * system error ("errno = 28, error message = 'No space left on device'"). */
static herr_t kb_rec_walk(unsigned n, const H5E_error2_t *e, void *data)
{
    char *buf = data;
    (void)n;
    if (!buf[0] && e->desc && e->desc[0]) /* walked upward: the first is the innermost */
        snprintf(buf, 256, "%s", e->desc);
    return 0;
}

static const char *kb_rec_h5msg(char *buf)
{
    int saved = errno;
    buf[0] = '\0';
    H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, kb_rec_walk, buf);
    if (saved == ENOSPC || saved == EFBIG || saved == EDQUOT) {
        size_t l = strlen(buf);
        snprintf(buf + l, 256 - l, "%s(%s)", l ? " " : "", strerror(saved));
    }
    if (!buf[0])
        snprintf(buf, 256, "HDF5 call failed");
    return buf;
}

/* Record an I/O failure naming file, run and step; a full disk (or a file size limit)
 * is named as such, since that is what an operator can act on. */
static int kb_rec_fail(const kb_recorder *r, const char *what)
{
    char m[256], run[KB_RUN_ID_MAX + 8] = "";
    int e = errno;
    kb_rec_h5msg(m);
    if (r->in_run)
        snprintf(run, sizeof run, "run %s: ", r->run_id);
    if (e == ENOSPC || e == EDQUOT || e == EFBIG)
        return kb_error(KB_EIO, "%s: %s%s: disk full or file size limit reached (%s); samples "
                        "flushed before are kept", r->path, run, what, strerror(e));
    return kb_error(KB_EIO, "%s: %s%s: %s", r->path, run, what, m);
}
#define KB_REC_FAIL(r, what) return kb_rec_fail((r), (what))

void kb_record_iso8601(char *buf, size_t len) { kb_h5_now_iso8601(buf, len); }

/* SWMR needs the 1.10 file format (superblock version 3). hdf5_lock 0: without HDF5's
 * own file lock, which the recorder must never take (kb_claim.h: a reader holding the
 * file open, or opening it at that instant, made the reopen at a run boundary fail;
 * the claim keeps other writers out instead). Recovery keeps it (kb_rec_recover). */
static hid_t kb_rec_fapl(int hdf5_lock)
{
    hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    if (fapl >= 0 && (H5Pset_libver_bounds(fapl, H5F_LIBVER_LATEST, H5F_LIBVER_LATEST) < 0 ||
                      (!hdf5_lock && H5Pset_file_locking(fapl, 0, 1) < 0))) {
        H5Pclose(fapl);
        return -1;
    }
    return fapl;
}

/* The inode r->file is (0 when it cannot be told). */
static int kb_rec_identity(const kb_recorder *r, dev_t *dev, ino_t *ino)
{
    void *handle = NULL;
    struct stat sb;
    *dev = 0;
    *ino = 0;
    if (H5Fget_vfd_handle(r->file, H5P_DEFAULT, &handle) < 0 || !handle || fstat(*(int *)handle, &sb) != 0)
        return -1;
    *dev = sb.st_dev;
    *ino = sb.st_ino;
    return 0;
}

/* Open r->path for writing again: it must be the file the recorder wrote (or the
 * compacted copy it renamed there), never one another program put in its place. */
static int kb_rec_reopen(kb_recorder *r)
{
    hid_t fapl = kb_rec_fapl(0);
    dev_t dev;
    ino_t ino;
    if (fapl < 0)
        KB_REC_FAIL(r, "file access property list");
    r->file = H5Fopen(r->path, H5F_ACC_RDWR, fapl);
    H5Pclose(fapl);
    if (r->file < 0)
        KB_REC_FAIL(r, "cannot open for writing (marked open by another writer, or left by a crash: "
                       "run kneebench recover)");
    if (kb_rec_identity(r, &dev, &ino) == 0 && r->ino && (dev != r->dev || ino != r->ino)) {
        H5Fclose(r->file);
        r->file = -1;
        return kb_error(KB_EIO,
                        "%s: replaced by another file while it was being recorded: not writing to "
                        "that one",
                        r->path);
    }
    if (!r->ino)
        kb_rec_identity(r, &r->dev, &r->ino);
    return KB_OK;
}

/* Readers may open the file from here on (SWMR), and see everything written so far.
 * Between runs too: a recorder waits there for the operator, sometimes for hours, and
 * a file open for writing without SWMR refuses every reader. */
static int kb_rec_publish(kb_recorder *r)
{
    if (r->swmr)
        return KB_OK;
    if (H5Fflush(r->file, H5F_SCOPE_LOCAL) < 0)
        KB_REC_FAIL(r, "flush");
    if (H5Fstart_swmr_write(r->file) < 0)
        KB_REC_FAIL(r, "start SWMR writing");
    r->swmr = 1;
    kb_claim_edit_unlock(r->lockfd);
    return KB_OK;
}

/* Groups and attributes may be created and changed from here on: SWMR writing ends
 * only with the file's close (HDF5 1.10), so close and reopen. Readers are refused
 * until kb_rec_publish (kb_file_open waits that out), and the kneebench readers that
 * have the file open are waited for first (kb_claim_edit_lock), since the changes
 * happen in place under them. */
static int kb_rec_edit(kb_recorder *r)
{
    if (!r->swmr && r->file >= 0)
        return KB_OK;
    kb_claim_edit_lock(r->lockfd, KB_REC_READERS_WAIT_S);
    if (r->file >= 0 && H5Fclose(r->file) < 0) {
        r->file = -1;
        KB_REC_FAIL(r, "close after SWMR writing");
    }
    r->file = -1;
    r->swmr = 0;
    return kb_rec_reopen(r);
}

static int kb_rec_create(kb_recorder *r, const kb_geometry *geom)
{
    hid_t fapl = kb_rec_fapl(0), g;
    char now[40];
    int bad = 0;
    if (fapl < 0)
        KB_REC_FAIL(r, "file access property list");
    r->file = H5Fcreate(r->path, H5F_ACC_TRUNC, H5P_DEFAULT, fapl);
    H5Pclose(fapl);
    if (r->file < 0)
        KB_REC_FAIL(r, "cannot create");
    kb_rec_identity(r, &r->dev, &r->ino);
    kb_record_iso8601(now, sizeof now);
    bad |= kb_h5_attr_set_string(r->file, "format", KB_FORMAT_NAME);
    bad |= kb_h5_attr_set_int(r->file, "format_version", KB_FORMAT_VERSION);
    bad |= kb_h5_attr_set_string(r->file, "created", now);
    bad |= kb_h5_attr_set_string(r->file, "software", "kneebench " PACKAGE_VERSION);
    if ((g = H5Gcreate2(r->file, "geometry", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT)) < 0)
        KB_REC_FAIL(r, "create /geometry");
    bad |= kb_h5_attr_set_double(g, "ac_m", geom->ac);
    bad |= kb_h5_attr_set_double(g, "ab_m", geom->ab);
    H5Gclose(g);
    /* Creation order tracked so readers list runs in recording order. */
    hid_t gcpl = H5Pcreate(H5P_GROUP_CREATE);
    H5Pset_link_creation_order(gcpl, H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED);
    g = H5Gcreate2(r->file, "runs", H5P_DEFAULT, gcpl, H5P_DEFAULT);
    H5Pclose(gcpl);
    if (g < 0)
        KB_REC_FAIL(r, "create /runs");
    H5Gclose(g);
    if (bad)
        KB_REC_FAIL(r, "write root attributes");
    if (H5Fflush(r->file, H5F_SCOPE_LOCAL) < 0)
        KB_REC_FAIL(r, "flush");
    return KB_OK;
}

static int kb_rec_check_existing(kb_recorder *r)
{
    char fmt[32];
    if (kb_h5_attr_get_string(r->file, "format", fmt, sizeof fmt, r->path) != KB_OK || strcmp(fmt, KB_FORMAT_NAME))
        return kb_error(KB_EFORMAT, "%s: not a kneebench file (root attribute format "
                                    "missing or not \"%s\")", r->path, KB_FORMAT_NAME);
    if (H5Lexists(r->file, "runs", H5P_DEFAULT) <= 0)
        return kb_error(KB_EFORMAT, "%s: no group /runs", r->path);
    return KB_OK;
}

int kb_record_open(const char *path, const kb_geometry *geom, int create, kb_recorder **out)
{
    kb_recorder *r;
    int rc;
    *out = NULL;
    if (!path || !*path || (create && !geom))
        return kb_error(KB_EINVAL, "kb_record_open: no path or geometry");
    if (!(r = calloc(1, sizeof *r)) || !(r->path = strdup(path))) {
        free(r);
        return kb_error(KB_ENOMEM, "kb_record_open: out of memory");
    }
    r->file = -1;
    r->lockfd = -1;
    for (int d = 0; d < D_N; d++)
        r->ds[d] = -1;
    r->flush_interval_s = 0.25;
    /* Before the file is touched: kneebenchd claimed it already (kb_record_claim); any
     * other program recording takes the claim here. */
    if ((rc = kb_record_hdf5_lock_check()) == KB_OK)
        rc = kb_claim_ensure(path, KB_CLAIM_RECORD, "recording into it", &r->claim);
    if (rc == KB_OK)
        r->lockfd = kb_claim_edit_open(path); /* -1 only if it went: readers then wait nothing */
    H5E_BEGIN_TRY
    {
        if (rc == KB_OK)
            rc = create ? kb_rec_create(r, geom) : kb_rec_reopen(r);
        if (rc == KB_OK && !create)
            rc = kb_rec_check_existing(r);
        if (rc == KB_OK)
            rc = kb_rec_publish(r);
    }
    H5E_END_TRY;
    if (rc != KB_OK) {
        kb_record_free(r);
        return rc;
    }
    *out = r;
    return KB_OK;
}

void kb_record_set_flush_interval(kb_recorder *r, double s) { r->flush_interval_s = s; }

/* Before the first run: the file leaves SWMR writing for it (kb_rec_edit). */
int kb_record_write_meta(kb_recorder *r, const struct kb_meta *m)
{
    int rc;
    if (r->in_run)
        return kb_error(KB_ESTATE, "%s: metadata only before the first run", r->path);
    H5E_BEGIN_TRY
    {
        if ((rc = kb_rec_edit(r)) == KB_OK && (rc = kb_meta_write((long long)r->file, m)) == KB_OK)
            rc = kb_rec_publish(r);
    }
    H5E_END_TRY;
    return rc;
}

void kb_record_set_compress_live(kb_recorder *r, int on) { r->compress_live = on != 0; }

/* The creation properties of a run dataset: chunked, and shuffled and deflated when
 * `filtered` (see KB_REC_CHUNK). */
static hid_t kb_rec_dcpl(int filtered)
{
    hsize_t chunk = KB_REC_CHUNK;
    hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
    if (dcpl >= 0 && (H5Pset_chunk(dcpl, 1, &chunk) < 0 ||
                      (filtered && (H5Pset_shuffle(dcpl) < 0 || H5Pset_deflate(dcpl, 4) < 0)))) {
        H5Pclose(dcpl);
        return -1;
    }
    return dcpl;
}

static int kb_rec_make_ds(kb_recorder *r, hid_t g, int d)
{
    hsize_t dim0 = 0, maxd = H5S_UNLIMITED;
    hid_t sp = H5Screate_simple(1, &dim0, &maxd), dcpl = kb_rec_dcpl(r->compress_live);
    int rc = -1;
    if (sp >= 0 && dcpl >= 0) {
        r->ds[d] = H5Dcreate2(g, kb_rec_ds[d].name, kb_rec_file_type(d), sp, H5P_DEFAULT, dcpl,
                              H5P_DEFAULT);
        if (r->ds[d] >= 0 && kb_h5_attr_set_string(r->ds[d], "units", kb_rec_ds[d].units) == 0)
            rc = 0;
    }
    if (sp >= 0)
        H5Sclose(sp);
    if (dcpl >= 0)
        H5Pclose(dcpl);
    return rc;
}

static int kb_rec_begin(kb_recorder *r, const kb_run_info *info)
{
    hid_t runs, g;
    char now[40];
    int bad = 0;
    if (kb_rec_edit(r) != KB_OK)
        return KB_EIO;
    if ((runs = H5Gopen2(r->file, "runs", H5P_DEFAULT)) < 0)
        KB_REC_FAIL(r, "open /runs");
    if (H5Lexists(runs, info->id, H5P_DEFAULT) > 0) {
        H5Gclose(runs);
        kb_rec_publish(r); /* nothing changed: readers welcome again */
        return kb_error(KB_ESTATE, "%s: run %s is already in the file", r->path, info->id);
    }
    g = H5Gcreate2(runs, info->id, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    H5Gclose(runs);
    if (g < 0)
        KB_REC_FAIL(r, "create run group");
    snprintf(r->run_id, sizeof r->run_id, "%s", info->id);
    r->in_run = 1;
    if (info->started[0])
        snprintf(now, sizeof now, "%s", info->started);
    else
        kb_record_iso8601(now, sizeof now);
    bad |= kb_h5_attr_set_int(g, "dial_flexion", info->dial_flexion);
    bad |= kb_h5_attr_set_int(g, "dial_extension", info->dial_extension);
    bad |= kb_h5_attr_set_string(g, "cadence", info->cadence);
    bad |= kb_h5_attr_set_double(g, "cycle_period_s", info->cycle_period_s);
    bad |= kb_h5_attr_set_double(g, "rate_hz", info->rate_hz);
    bad |= kb_h5_attr_set_int(g, "cycles", info->cycles);
    bad |= kb_h5_attr_set_string(g, "status", "incomplete");
    bad |= kb_h5_attr_set_string(g, "started", now);
    bad |= kb_h5_attr_set_double(g, "flush_interval_s", r->flush_interval_s);
    for (int d = 0; d < D_N && !bad; d++)
        bad |= kb_rec_make_ds(r, g, d);
    H5Gclose(g);
    if (bad)
        KB_REC_FAIL(r, "create attributes and datasets");
    if (kb_rec_publish(r) != KB_OK)
        return KB_EIO;
    if (!r->compress_live)
        r->raw_pending = 1;
    r->written = r->flushed = 0;
    if (H5Fget_filesize(r->file, &r->size_begin) < 0)
        r->size_begin = 0;
    r->nbuf = 0;
    return KB_OK;
}

int kb_record_run_begin(kb_recorder *r, const kb_run_info *info)
{
    int rc;
    if (r->in_run)
        return kb_error(KB_ESTATE, "%s: run %s is still open", r->path, r->run_id);
    if (!info->id[0])
        return kb_error(KB_EINVAL, "%s: run without an id", r->path);
    H5E_BEGIN_TRY { rc = kb_rec_begin(r, info); }
    H5E_END_TRY;
    return rc;
}

/* Hand the buffered samples to HDF5: extend each dataset and write the new rows. */
static int kb_rec_write(kb_recorder *r)
{
    hsize_t start = r->written, count = r->nbuf, newlen = r->written + r->nbuf;
    void *col = NULL;
    if (!r->nbuf)
        return KB_OK;
    if (!(col = malloc(r->nbuf * sizeof(double))))
        return kb_error(KB_ENOMEM, "%s: out of memory", r->path);
    for (int d = 0; d < D_N; d++) {
        for (size_t i = 0; i < r->nbuf; i++) {
            const kb_sample *s = &r->buf[i];
            switch (d) {
            case D_TIME: ((double *)col)[i] = s->time; break;
            case D_CMD: ((double *)col)[i] = s->position_cmd; break;
            case D_POS: ((double *)col)[i] = s->position; break;
            case D_FORCE: ((double *)col)[i] = s->force; break;
            case D_PHASE: ((double *)col)[i] = s->phase; break;
            case D_HOST: ((double *)col)[i] = s->host_time; break;
            case D_CYCLE: ((int32_t *)col)[i] = s->cycle; break;
            case D_FLAGS: ((uint16_t *)col)[i] = s->flags; break;
            }
        }
        hid_t fs = -1, ms = -1;
        int ok = H5Dset_extent(r->ds[d], &newlen) >= 0 && (fs = H5Dget_space(r->ds[d])) >= 0 &&
                 H5Sselect_hyperslab(fs, H5S_SELECT_SET, &start, NULL, &count, NULL) >= 0 &&
                 (ms = H5Screate_simple(1, &count, NULL)) >= 0 &&
                 H5Dwrite(r->ds[d], kb_rec_type(d), ms, fs, H5P_DEFAULT, col) >= 0;
        if (fs >= 0)
            H5Sclose(fs);
        if (ms >= 0)
            H5Sclose(ms);
        if (!ok) {
            free(col);
            KB_REC_FAIL(r, kb_rec_ds[d].name);
        }
    }
    free(col);
    r->written = newlen;
    r->nbuf = 0;
    return KB_OK;
}

int kb_record_append(kb_recorder *r, const kb_sample *s, size_t n)
{
    int rc = KB_OK;
    if (!r->in_run)
        return kb_error(KB_ESTATE, "%s: append without a run", r->path);
    while (n > 0) {
        size_t take = KB_REC_BUF - r->nbuf;
        if (take > n)
            take = n;
        memcpy(&r->buf[r->nbuf], s, take * sizeof *s);
        r->nbuf += take;
        s += take;
        n -= take;
        if (r->nbuf == KB_REC_BUF) {
            H5E_BEGIN_TRY { rc = kb_rec_write(r); }
            H5E_END_TRY;
            if (rc != KB_OK)
                return rc;
        }
    }
    return KB_OK;
}

int kb_record_flush(kb_recorder *r)
{
    int rc;
    if (!r->in_run)
        return KB_OK;
    H5E_BEGIN_TRY
    {
        rc = kb_rec_write(r);
        if (rc == KB_OK) {
            errno = 0;
            if (H5Fflush(r->file, H5F_SCOPE_LOCAL) < 0) {
                char m[256];
                int e = errno;
                kb_rec_h5msg(m);
                rc = kb_error(KB_EIO, "%s: run %s: flush failed: %s; the %llu samples flushed "
                              "before are kept (run kneebench recover)", r->path, r->run_id,
                              (e == ENOSPC || e == EDQUOT || e == EFBIG)
                                  ? "disk full or file size limit reached" : m,
                              (unsigned long long)r->flushed);
            } else
                r->flushed = r->written;
        }
    }
    H5E_END_TRY;
    return rc;
}

uint64_t kb_record_flushed(const kb_recorder *r) { return r->flushed; }
uint64_t kb_record_appended(const kb_recorder *r) { return r->written + r->nbuf; }

/* The samples handed over are written first, so the last n are all in the dataset: one
 * read-modify-write of their flags (SWMR allows raw data to change; only metadata may
 * not). */
int kb_record_flag_last(kb_recorder *r, uint64_t n, uint16_t bits)
{
    int rc;
    if (!r->in_run)
        return kb_error(KB_ESTATE, "%s: flag without a run", r->path);
    H5E_BEGIN_TRY { rc = kb_rec_write(r); }
    H5E_END_TRY;
    if (rc != KB_OK || n == 0)
        return rc;
    hsize_t count = n < r->written ? n : r->written, start = r->written - count;
    uint16_t *f = malloc(count * sizeof *f);
    hid_t fs = -1, ms = -1;
    if (!f)
        return kb_error(KB_ENOMEM, "%s: out of memory", r->path);
    int ok = 0;
    H5E_BEGIN_TRY
    {
        ok = (fs = H5Dget_space(r->ds[D_FLAGS])) >= 0 &&
             H5Sselect_hyperslab(fs, H5S_SELECT_SET, &start, NULL, &count, NULL) >= 0 &&
             (ms = H5Screate_simple(1, &count, NULL)) >= 0 &&
             H5Dread(r->ds[D_FLAGS], H5T_NATIVE_UINT16, ms, fs, H5P_DEFAULT, f) >= 0;
        for (hsize_t i = 0; ok && i < count; i++)
            f[i] |= bits;
        ok = ok && H5Dwrite(r->ds[D_FLAGS], H5T_NATIVE_UINT16, ms, fs, H5P_DEFAULT, f) >= 0;
    }
    H5E_END_TRY;
    if (fs >= 0)
        H5Sclose(fs);
    if (ms >= 0)
        H5Sclose(ms);
    free(f);
    if (!ok)
        KB_REC_FAIL(r, "flags");
    return KB_OK;
}

static void kb_rec_close_ds(kb_recorder *r)
{
    for (int d = 0; d < D_N; d++) {
        if (r->ds[d] >= 0)
            H5Dclose(r->ds[d]);
        r->ds[d] = -1;
    }
}

/* ---- compaction at run end ----
 *
 * Two jobs: compress the runs recorded unfiltered (KB_REC_CHUNK says why they are),
 * and drop the chunk copies SWMR leaves behind in runs compressed while recording.
 * The second, why: while SWMR writing lasts, HDF5 never frees the old copy of a compressed chunk it
 * rewrites (a reader may still be following the old address; H5Dchunk.c, H5Dearray.c:
 * "only free ... if not doing SWMR writes"), so every 0.25 s flush leaves the partial
 * 1024-sample chunk of each dataset behind as space no free-space manager knows of:
 * 229 bytes/sample on disk instead of 33 (docs/BENCHMARKS.md). File-space strategies
 * and persistent free space cannot help (the space is never freed), and neither can
 * rewriting a run inside the same file. What does: copying the file's objects into a
 * fresh file (H5Ocopy copies only the live chunks, compressed as they are, and the
 * unfiltered run datasets are compressed on the way; done in a child process, see
 * kb_rec_copy_in_child), syncing it and renaming it over the
 * campaign. The rename is atomic, so at every instant the
 * campaign path holds either the old file or the complete new one: a crash at any point
 * loses nothing (a left-over "<file>.compact~" is overwritten by the next compaction).
 * Cost: one copy of the campaign (2 MB for 27 runs: tens of ms with the syncs; 34 MB
 * for the hour-long soak's) and the compression of one run, at the end of each run
 * recorded unfiltered or that leaves enough behind (kb_rec_compact says when).
 *
 * Anything unusual (a symlink or hard-linked path, a root object other than groups,
 * datasets and soft links, an attribute type other than numbers and strings, a full
 * disk) leaves the file as it is: compaction only saves space, it never risks data. */

/* Copy one attribute (numbers and strings; vlen strings converted and freed). */
static herr_t kb_rec_copy_attr(hid_t loc, const char *name, const H5A_info_t *ai, void *op)
{
    hid_t dst = *(hid_t *)op, a, ft = -1, mt = -1, sp = -1, b = -1;
    herr_t rc = -1;
    void *buf = NULL;
    (void)ai;
    if ((a = H5Aopen(loc, name, H5P_DEFAULT)) < 0)
        return -1;
    if ((ft = H5Aget_type(a)) < 0 || (sp = H5Aget_space(a)) < 0)
        goto out;
    H5T_class_t c = H5Tget_class(ft);
    if (c != H5T_INTEGER && c != H5T_FLOAT && c != H5T_STRING)
        goto out;
    if ((mt = H5Tget_native_type(ft, H5T_DIR_DEFAULT)) < 0)
        goto out;
    hssize_t n = H5Sget_simple_extent_npoints(sp);
    size_t sz = H5Tget_size(mt);
    if (n < 0 || !sz || !(buf = calloc((size_t)n ? (size_t)n : 1, sz)))
        goto out;
    if (H5Aread(a, mt, buf) < 0)
        goto out;
    int vl = c == H5T_STRING && H5Tis_variable_str(mt) > 0;
    if ((b = H5Acreate2(dst, name, ft, sp, H5P_DEFAULT, H5P_DEFAULT)) >= 0 && H5Awrite(b, mt, buf) >= 0)
        rc = 0;
    if (vl)
        H5Dvlen_reclaim(mt, sp, H5P_DEFAULT, buf);
out:
    free(buf);
    if (b >= 0)
        H5Aclose(b);
    if (mt >= 0)
        H5Tclose(mt);
    if (ft >= 0)
        H5Tclose(ft);
    if (sp >= 0)
        H5Sclose(sp);
    H5Aclose(a);
    return rc;
}

/* Copy the attributes of src onto dst. */
static int kb_rec_copy_attrs(hid_t src, hid_t dst)
{
    hsize_t idx = 0;
    return H5Aiterate2(src, H5_INDEX_NAME, H5_ITER_INC, &idx, kb_rec_copy_attr, &dst) < 0 ? -1 : 0;
}

static herr_t kb_rec_copy_link(hid_t loc, const char *name, const H5L_info_t *li, void *op);

/* Copy the links of group src into group dst, in creation order where it is tracked
 * (so readers list runs in recording order in the copy too). */
static int kb_rec_copy_links(hid_t src, hid_t dst)
{
    hsize_t idx = 0;
    unsigned crt = 0;
    hid_t gcpl = H5Gget_create_plist(src);
    if (gcpl >= 0) {
        H5Pget_link_creation_order(gcpl, &crt);
        H5Pclose(gcpl);
    }
    return H5Literate(src, (crt & H5P_CRT_ORDER_INDEXED) ? H5_INDEX_CRT_ORDER : H5_INDEX_NAME,
                      H5_ITER_INC, &idx, kb_rec_copy_link, &dst) < 0 ? -1 : 0;
}

/* A group creation property list with only the link creation order of group src:
 * passing H5Gget_create_plist's list itself to H5Gcreate2 in another file gives a group
 * HDF5 1.10.8 cannot open again once it holds links in dense storage (checksum error
 * in its fractal heap), so only what matters is carried over. */
static hid_t kb_rec_gcpl(hid_t src)
{
    unsigned crt = 0;
    hid_t from = H5Gget_create_plist(src), gcpl;
    if (from < 0)
        return -1;
    int ok = H5Pget_link_creation_order(from, &crt) >= 0;
    H5Pclose(from);
    if (!ok || (gcpl = H5Pcreate(H5P_GROUP_CREATE)) < 0)
        return -1;
    if (crt && H5Pset_link_creation_order(gcpl, crt) < 0) {
        H5Pclose(gcpl);
        return -1;
    }
    return gcpl;
}

/* A dataset as the recorder writes it while a run records (kb_rec_dcpl(0)): 1-D,
 * numbers, chunked, no filters. Anything else other programs put in the file is
 * copied as it is. */
static int kb_rec_is_raw(hid_t ds)
{
    hid_t dcpl = H5Dget_create_plist(ds), sp = H5Dget_space(ds), ft = H5Dget_type(ds);
    H5T_class_t c = ft >= 0 ? H5Tget_class(ft) : H5T_NO_CLASS;
    int raw = dcpl >= 0 && sp >= 0 && (c == H5T_INTEGER || c == H5T_FLOAT) &&
              H5Pget_layout(dcpl) == H5D_CHUNKED && H5Pget_nfilters(dcpl) == 0 &&
              H5Sget_simple_extent_ndims(sp) == 1;
    if (dcpl >= 0)
        H5Pclose(dcpl);
    if (sp >= 0)
        H5Sclose(sp);
    if (ft >= 0)
        H5Tclose(ft);
    return raw;
}

/* Copy the 1-D dataset src into dst as `name`, stored as at rest (kb_rec_dcpl(1)),
 * KB_REC_COPY_BLOCK samples at a time so memory stays bounded for any run length. */
static int kb_rec_copy_filtered(hid_t src, hid_t dst, const char *name)
{
    hid_t ft = H5Dget_type(src), mt = -1, sp = H5Dget_space(src), dsp = -1, dcpl = -1, d = -1;
    hsize_t n = 0, maxd = H5S_UNLIMITED;
    void *buf = NULL;
    int ok = ft >= 0 && sp >= 0 && (mt = H5Tget_native_type(ft, H5T_DIR_DEFAULT)) >= 0 &&
             H5Sget_simple_extent_dims(sp, &n, NULL) == 1 &&
             (buf = malloc(KB_REC_COPY_BLOCK * H5Tget_size(mt))) != NULL &&
             (dsp = H5Screate_simple(1, &n, &maxd)) >= 0 && (dcpl = kb_rec_dcpl(1)) >= 0 &&
             (d = H5Dcreate2(dst, name, ft, dsp, H5P_DEFAULT, dcpl, H5P_DEFAULT)) >= 0;
    for (hsize_t at = 0; ok && at < n; at += KB_REC_COPY_BLOCK) {
        hsize_t cnt = n - at < KB_REC_COPY_BLOCK ? n - at : KB_REC_COPY_BLOCK;
        hid_t ms = H5Screate_simple(1, &cnt, NULL);
        ok = ms >= 0 && H5Sselect_hyperslab(sp, H5S_SELECT_SET, &at, NULL, &cnt, NULL) >= 0 &&
             H5Sselect_hyperslab(dsp, H5S_SELECT_SET, &at, NULL, &cnt, NULL) >= 0 &&
             H5Dread(src, mt, ms, sp, H5P_DEFAULT, buf) >= 0 &&
             H5Dwrite(d, mt, ms, dsp, H5P_DEFAULT, buf) >= 0;
        if (ms >= 0)
            H5Sclose(ms);
    }
    free(buf);
    if (d >= 0)
        H5Dclose(d);
    if (dcpl >= 0)
        H5Pclose(dcpl);
    if (dsp >= 0)
        H5Sclose(dsp);
    if (sp >= 0)
        H5Sclose(sp);
    if (mt >= 0)
        H5Tclose(mt);
    if (ft >= 0)
        H5Tclose(ft);
    return ok ? 0 : -1;
}

/* Copy one dataset or named datatype: a dataset the recorder stored unfiltered is
 * compressed now, anything else copied with H5Ocopy (the live chunks, as stored). The
 * attributes by hand (see kb_rec_copy_link). */
static int kb_rec_copy_object(hid_t loc, const char *name, hid_t dst)
{
    hid_t s = H5Oopen(loc, name, H5P_DEFAULT), d = -1, ocpl = -1;
    int ok = 0;
    if (s < 0)
        return -1;
    if (H5Iget_type(s) == H5I_DATASET && kb_rec_is_raw(s))
        ok = kb_rec_copy_filtered(s, dst, name) == 0;
    else
        ok = (ocpl = H5Pcreate(H5P_OBJECT_COPY)) >= 0 &&
             H5Pset_copy_object(ocpl, H5O_COPY_WITHOUT_ATTR_FLAG) >= 0 &&
             H5Ocopy(loc, name, dst, name, ocpl, H5P_DEFAULT) >= 0;
    ok = ok && (d = H5Oopen(dst, name, H5P_DEFAULT)) >= 0 && kb_rec_copy_attrs(s, d) == 0;
    if (ocpl >= 0)
        H5Pclose(ocpl);
    if (d >= 0)
        H5Oclose(d);
    H5Oclose(s);
    return ok ? 0 : -1;
}

/* Copy one link: groups recreated with their link creation order, datasets and named
 * datatypes by kb_rec_copy_object, soft links as soft links. The
 * attributes are copied by us, not by H5Ocopy: HDF5 1.10's H5Ocopy crashes on the
 * variable-length string attributes of a group in dense attribute storage (a run has
 * more than 8 attributes; HDFGroup/hdf5 issue 2414, fixed in 1.14.4). */
static herr_t kb_rec_copy_link(hid_t loc, const char *name, const H5L_info_t *li, void *op)
{
    hid_t dst = *(hid_t *)op, s = -1, d = -1, gcpl = -1;
    H5O_info_t oi;
    int ok = 0;
    if (li->type == H5L_TYPE_SOFT) {
        char target[1024];
        if (li->u.val_size > sizeof target || H5Lget_val(loc, name, target, sizeof target, H5P_DEFAULT) < 0)
            return -1;
        return H5Lcreate_soft(target, dst, name, H5P_DEFAULT, H5P_DEFAULT) < 0 ? -1 : 0;
    }
    if (li->type != H5L_TYPE_HARD || H5Oget_info_by_name(loc, name, &oi, H5P_DEFAULT) < 0)
        return -1;
    if (oi.type == H5O_TYPE_GROUP) {
        ok = (s = H5Gopen2(loc, name, H5P_DEFAULT)) >= 0 && (gcpl = kb_rec_gcpl(s)) >= 0 &&
             (d = H5Gcreate2(dst, name, H5P_DEFAULT, gcpl, H5P_DEFAULT)) >= 0 &&
             kb_rec_copy_attrs(s, d) == 0 && kb_rec_copy_links(s, d) == 0;
    } else if (oi.type == H5O_TYPE_DATASET || oi.type == H5O_TYPE_NAMED_DATATYPE) {
        ok = kb_rec_copy_object(loc, name, dst) == 0;
    }
    if (gcpl >= 0)
        H5Pclose(gcpl);
    if (s >= 0)
        H5Oclose(s);
    if (d >= 0)
        H5Oclose(d);
    return ok ? 0 : -1;
}

/* Write the compact copy of r->file to tmp and make it durable (in the child process
 * of kb_rec_copy_in_child). */
static int kb_rec_copy_to(kb_recorder *r, const char *tmp, mode_t mode)
{
    hid_t fapl = kb_rec_fapl(0), dst;
    int ok, fd;
    if (fapl < 0)
        return -1;
    dst = H5Fcreate(tmp, H5F_ACC_TRUNC, H5P_DEFAULT, fapl);
    H5Pclose(fapl);
    if (dst < 0)
        return -1;
    ok = kb_rec_copy_attrs(r->file, dst) == 0 && kb_rec_copy_links(r->file, dst) == 0;
    if (H5Fclose(dst) < 0)
        ok = 0;
    if (!ok || (fd = open(tmp, O_RDWR)) < 0)
        return -1;
    ok = fchmod(fd, mode & 07777) == 0 && fsync(fd) == 0;
    if (close(fd) != 0)
        ok = 0;
    return ok ? 0 : -1;
}

/* Run kb_rec_copy_to in a child process. Why: when H5Fclose fails on a full disk,
 * HDF5 1.10 keeps the file open inside the library for good (its descriptor, and the
 * space of the copy we unlink, held until exit, where HDF5 then reports an "infinite
 * loop closing library"). A child that fails takes all of that with it, and the
 * recorder's own file is not touched. Only this thread runs in the child; it uses HDF5
 * (read-only on r->file, whose descriptor it shares: pread, no offsets) and ends with
 * _exit, so no atexit handler of the caller's runs there and HDF5 never flushes the
 * inherited handle. Returns 0 when the child wrote and synced the copy. */
static int kb_rec_copy_in_child(kb_recorder *r, const char *tmp, mode_t mode)
{
    int st;
    pid_t pid = fork();
    if (pid < 0)
        return -1;
    if (pid == 0)
        _exit(kb_rec_copy_to(r, tmp, mode) == 0 ? 0 : 1);
    while (waitpid(pid, &st, 0) < 0)
        if (errno != EINTR)
            return -1; /* SIGCHLD ignored by the caller: no status, so no rename */
    return WIFEXITED(st) && WEXITSTATUS(st) == 0 ? 0 : -1;
}

/* Called between runs with r->file open (not SWMR) and flushed. Compacts when a run
 * was stored unfiltered since the last compaction (every run by default, see
 * KB_REC_CHUNK: the copy compresses it), or when the runs recorded since the file was
 * opened (or last compacted) left more than a fifth of it unused (runs compressed while
 * recording: each flush leaves the old copy of a rewritten compressed chunk behind; in
 * lockstep, where a flush covers thousands of samples, rarely, which spares the copy
 * there). So the file stays within 1.25 times its compacted size.
 * Returns KB_OK whether or not it compacted; an error only when the campaign file
 * cannot be reopened. */
static int kb_rec_compact(kb_recorder *r)
{
    struct stat sb;
    size_t n = strlen(r->path) + sizeof ".compact~";
    char *tmp, *dir, *slash;
    int rc = KB_OK;
    hsize_t size = 0;
    if (H5Fget_filesize(r->file, &size) < 0 || (!r->raw_pending && r->waste * 5 <= size))
        return KB_OK;
    if (!(tmp = malloc(n)))
        return KB_OK;
    snprintf(tmp, n, "%s.compact~", r->path);
    struct stat copy;
    if (lstat(r->path, &sb) != 0 || !S_ISREG(sb.st_mode) || sb.st_nlink != 1 ||
        kb_rec_copy_in_child(r, tmp, sb.st_mode) != 0 || stat(tmp, &copy) != 0) {
        unlink(tmp);
        free(tmp);
        return KB_OK;
    }
    /* Closed before the rename, and reopened by name after it: from here on the
     * recorder writes the copy. A reader still holding the old file keeps reading it,
     * complete and no longer changing; one that opens after the rename finds the copy. */
    H5Fclose(r->file);
    r->file = -1;
    if (rename(tmp, r->path) != 0)
        unlink(tmp);
    else {
        r->dev = copy.st_dev;
        r->ino = copy.st_ino;
        r->waste = 0;
        r->raw_pending = 0;
        if ((dir = strdup(r->path))) {
            /* the rename itself durable: sync the directory */
            slash = strrchr(dir, '/');
            if (slash)
                slash[slash == dir ? 1 : 0] = '\0';
            int fd = open(slash ? dir : ".", O_RDONLY | O_DIRECTORY);
            if (fd >= 0) {
                fsync(fd);
                close(fd);
            }
            free(dir);
        }
    }
    free(tmp);
    rc = kb_rec_reopen(r);
    return rc;
}

static int kb_rec_end(kb_recorder *r, const char *status, const kb_record_stats *st)
{
    char path[KB_RUN_ID_MAX + 8], now[40];
    hid_t g;
    int bad = 0;
    /* What this run left behind: the file's growth during SWMR writing beyond the
     * chunks its datasets hold now (the rest is old chunk copies, plus a little chunk
     * index metadata). */
    hsize_t size_end = 0, live = 0;
    if (r->size_begin && H5Fget_filesize(r->file, &size_end) >= 0) {
        for (int d = 0; d < D_N; d++)
            live += H5Dget_storage_size(r->ds[d]);
        if (size_end > r->size_begin + live)
            r->waste += size_end - r->size_begin - live;
    }
    kb_rec_close_ds(r);
    /* Only out of SWMR writing may attributes change. */
    if (kb_rec_edit(r) != KB_OK)
        return KB_EIO;
    snprintf(path, sizeof path, "runs/%s", r->run_id);
    if ((g = H5Gopen2(r->file, path, H5P_DEFAULT)) < 0)
        KB_REC_FAIL(r, "reopen run group");
    kb_record_iso8601(now, sizeof now);
    bad |= kb_h5_attr_set_string(g, "status", status);
    bad |= kb_h5_attr_set_string(g, "ended", now);
    bad |= kb_h5_attr_set_int(g, "samples", (long long)r->flushed);
    if (st) {
        bad |= kb_h5_attr_set_int(g, "late_samples", (long long)st->late_samples);
        bad |= kb_h5_attr_set_int(g, "missed_slots", (long long)st->missed_slots);
        bad |= kb_h5_attr_set_int(g, "gaps", (long long)st->gaps);
        bad |= kb_h5_attr_set_int(g, "planned_samples", (long long)st->planned);
        if (st->stop_reason)
            bad |= kb_h5_attr_set_string(g, "stop_reason", st->stop_reason);
    }
    H5Gclose(g);
    if (bad)
        KB_REC_FAIL(r, "write final run attributes");
    if (H5Fflush(r->file, H5F_SCOPE_LOCAL) < 0)
        KB_REC_FAIL(r, "flush");
    if (kb_rec_compact(r) != KB_OK)
        return KB_EIO;
    return kb_rec_publish(r);
}

int kb_record_run_end(kb_recorder *r, const char *status, const kb_record_stats *st)
{
    int rc;
    if (!r->in_run)
        return kb_error(KB_ESTATE, "%s: no run to end", r->path);
    if (strcmp(status, "complete") && strcmp(status, "aborted") && strcmp(status, "incomplete"))
        return kb_error(KB_EINVAL, "%s: run status \"%s\" is not complete|aborted|incomplete",
                        r->path, status);
    rc = kb_record_flush(r);
    if (rc != KB_OK)
        return rc;
    H5E_BEGIN_TRY { rc = kb_rec_end(r, status, st); }
    H5E_END_TRY;
    r->in_run = 0;
    return rc;
}

int kb_record_close(kb_recorder *r)
{
    int rc = KB_OK;
    if (!r)
        return KB_OK;
    if (r->in_run)
        rc = kb_record_run_end(r, "incomplete", NULL);
    if (r->file >= 0) {
        herr_t e;
        H5E_BEGIN_TRY { e = H5Fclose(r->file); }
        H5E_END_TRY;
        r->file = -1;
        if (e < 0 && rc == KB_OK)
            rc = kb_error(KB_EIO, "%s: close failed", r->path);
    }
    kb_record_free(r);
    return rc;
}

void kb_record_free(kb_recorder *r)
{
    if (!r)
        return;
    H5E_BEGIN_TRY
    {
        kb_rec_close_ds(r);
        if (r->file >= 0)
            H5Fclose(r->file);
    }
    H5E_END_TRY;
    if (r->lockfd >= 0)
        close(r->lockfd);
    kb_claim_free(r->claim);
    free(r->path);
    free(r);
}

/* ---- recovery ---- */

#define KB_CONFIG_DANGLING 32
struct kb_rec_iter {
    hid_t runs;
    kb_recover_report *rep;
    int rc;
    const char *path;
    size_t groups; /* every group under /runs, recorded or not */
    haddr_t file_size;
    size_t ndangling;
    char dangling[KB_CONFIG_DANGLING][KB_RUN_ID_MAX]; /* links to headers never written */
};

static herr_t kb_rec_fix_run(hid_t runs, const char *name, const H5L_info_t *info, void *data)
{
    struct kb_rec_iter *it = data;
    hsize_t len[D_N], minlen = (hsize_t)-1;
    int have[D_N] = {0}, unequal = 0;
    char status[32];
    hid_t g;
    H5O_info_t oi;
    (void)info;
    /* A link whose object header lies past the end of the file: the crash came while
     * the run's metadata was being written (before any sample). Remove it afterwards. */
    if (H5Oget_info_by_name(runs, name, &oi, H5P_DEFAULT) < 0 || oi.addr >= it->file_size) {
        if (it->ndangling < KB_CONFIG_DANGLING)
            snprintf(it->dangling[it->ndangling++], KB_RUN_ID_MAX, "%s", name);
        return 0;
    }
    if (oi.type != H5O_TYPE_GROUP || (g = H5Gopen2(runs, name, H5P_DEFAULT)) < 0)
        return 0; /* not a group: ignore what we do not know */
    it->groups++;
    if (H5Lexists(g, "force", H5P_DEFAULT) <= 0 || H5Lexists(g, "time", H5P_DEFAULT) <= 0) {
        H5Gclose(g); /* not a recorded run (a plan's profile, say): leave it alone */
        return 0;
    }
    it->rep->nruns++;
    for (int d = 0; d < D_N; d++) {
        if (H5Lexists(g, kb_rec_ds[d].name, H5P_DEFAULT) <= 0)
            continue;
        hid_t ds = H5Dopen2(g, kb_rec_ds[d].name, H5P_DEFAULT), sp;
        if (ds < 0)
            continue;
        if ((sp = H5Dget_space(ds)) >= 0 && H5Sget_simple_extent_ndims(sp) == 1) {
            H5Sget_simple_extent_dims(sp, &len[d], NULL);
            have[d] = 1;
            if (len[d] < minlen) {
                if (minlen != (hsize_t)-1)
                    unequal = 1;
                minlen = len[d];
            } else if (len[d] > minlen)
                unequal = 1;
        }
        if (sp >= 0)
            H5Sclose(sp);
        H5Dclose(ds);
    }
    if (kb_h5_attr_get_string(g, "status", status, sizeof status, name) != KB_OK)
        status[0] = '\0';
    int final = !strcmp(status, "complete") || !strcmp(status, "aborted");
    if (unequal) {
        for (int d = 0; d < D_N; d++) {
            if (!have[d] || len[d] == minlen)
                continue;
            hid_t ds = H5Dopen2(g, kb_rec_ds[d].name, H5P_DEFAULT);
            if (ds < 0 || H5Dset_extent(ds, &minlen) < 0) {
                it->rc = kb_error(KB_EIO, "%s: run %s dataset %s: cannot trim to %llu samples",
                                  it->path, name, kb_rec_ds[d].name, (unsigned long long)minlen);
                if (ds >= 0)
                    H5Dclose(ds);
                H5Gclose(g);
                return -1;
            }
            H5Dclose(ds);
        }
        it->rep->trimmed++;
    }
    if (!final) {
        char now[40];
        kb_record_iso8601(now, sizeof now);
        int arc;
        if ((arc = kb_h5_attr_set_string(g, "status", "incomplete")) < 0 ||
            (arc = kb_h5_attr_set_string(g, "recovered", now)) < 0 ||
            (arc = kb_h5_attr_set_int(g, "samples", minlen == (hsize_t)-1 ? 0 : (long long)minlen)) < 0) {
            /* The crash cut this run's object header (a full disk while its metadata
             * was written): its data stays readable, it just cannot be marked. Go on
             * with the other runs. */
            (void)arc;
            if (minlen == 0 || minlen == (hsize_t)-1) {
                /* nothing recorded in it: drop the half-written run */
                if (it->ndangling < KB_CONFIG_DANGLING)
                    snprintf(it->dangling[it->ndangling++], KB_RUN_ID_MAX, "%s", name);
                it->rep->nruns--;
            } else {
                snprintf(it->rep->unmarked_run, sizeof it->rep->unmarked_run, "%s", name);
                it->rep->unmarked++;
            }
            H5Gclose(g);
            return 0;
        }
        it->rep->repaired++;
        it->rep->samples += minlen == (hsize_t)-1 ? 0 : minlen;
    }
    H5Gclose(g);
    return 0;
}

/* h5clear's private file-access properties (H5Fprivate.h names, set through the public
 * H5Pset as h5clear does): clear the superblock's status_flags, skip the EOA/EOF check
 * that refuses a crashed file, and drop the free-space manager addresses that may point
 * past the stale EOA. H5Fincrement_filesize(fid, 0) then sets EOA = max(EOA, EOF), so
 * nothing beyond the old EOA (the chunks flushed by SWMR) is truncated on close. */
static int kb_rec_recover(const char *path, kb_recover_report *rep)
{
    hid_t fapl = kb_rec_fapl(1), fid, runs;
    hbool_t yes = 1;
    struct kb_rec_iter it = {.rep = rep, .rc = KB_OK, .path = path};
    char fmt[32];
    if (fapl < 0)
        return kb_error(KB_EIO, "%s: file access property list", path);
    if (access(path, F_OK) != 0) {
        H5Pclose(fapl);
        return kb_error(KB_ENOENT, "%s: no such file", path);
    }
    struct stat sb;
    if (stat(path, &sb) == 0)
        it.file_size = (haddr_t)sb.st_size;
    if (H5Fis_hdf5(path) <= 0) {
        H5Pclose(fapl);
        return kb_error(KB_EFORMAT, "%s: not an HDF5 file", path);
    }
    /* Without the fix-up the file refuses a plain open when a writer left it marked. */
    fid = H5Fopen(path, H5F_ACC_RDONLY, fapl);
    if (fid >= 0)
        H5Fclose(fid);
    else
        rep->was_open = 1;
    if (H5Pset(fapl, "clear_status_flags", &yes) < 0 || H5Pset(fapl, "skip_eof_check", &yes) < 0 ||
        H5Pset(fapl, "null_fsm_addr", &yes) < 0) {
        H5Pclose(fapl);
        return kb_error(KB_EIO, "%s: this HDF5 library lacks h5clear's recovery properties", path);
    }
    fid = H5Fopen(path, H5F_ACC_RDWR, fapl);
    H5Pclose(fapl);
    if (fid < 0) {
        char m[256];
        kb_rec_h5msg(m);
        return kb_error(KB_EIO, "%s: cannot open for recovery (is a writer still running?): %s",
                        path, m);
    }
    if (H5Fincrement_filesize(fid, 0) < 0) {
        H5Fclose(fid);
        return kb_error(KB_EIO, "%s: cannot set the end of allocation to the file size", path);
    }
    if (kb_h5_attr_get_string(fid, "format", fmt, sizeof fmt, path) != KB_OK || strcmp(fmt, KB_FORMAT_NAME)) {
        H5Fclose(fid);
        return kb_error(KB_EFORMAT, "%s: not a kneebench file", path);
    }
    if ((runs = H5Gopen2(fid, "runs", H5P_DEFAULT)) >= 0) {
        it.runs = runs;
        hsize_t idx = 0;
        unsigned crt = 0;
        hid_t gcpl = H5Gget_create_plist(runs);
        if (gcpl >= 0) {
            H5Pget_link_creation_order(gcpl, &crt);
            H5Pclose(gcpl);
        }
        H5Literate(runs, (crt & H5P_CRT_ORDER_INDEXED) ? H5_INDEX_CRT_ORDER : H5_INDEX_NAME,
                    H5_ITER_INC, &idx, kb_rec_fix_run, &it);
        for (size_t i = 0; i < it.ndangling; i++) {
            if (H5Ldelete(runs, it.dangling[i], H5P_DEFAULT) >= 0) {
                snprintf(rep->removed_run, sizeof rep->removed_run, "%s", it.dangling[i]);
                rep->removed++;
            }
        }
        H5Gclose(runs);
    }
    if (it.rc == KB_OK && rep->nruns == 0 && it.groups > 0)
        it.rc = kb_error(KB_EFORMAT, "%s: no recorded runs: not a campaign file", path);
    if (H5Fclose(fid) < 0 && it.rc == KB_OK)
        it.rc = kb_error(KB_EIO, "%s: close after recovery failed", path);
    return it.rc;
}

int kb_record_recover(const char *path, kb_recover_report *rep)
{
    kb_recover_report dummy;
    kb_claim *claim = NULL;
    int rc;
    if (!rep)
        rep = &dummy;
    memset(rep, 0, sizeof *rep);
    if (access(path, F_OK) != 0)
        return kb_error(KB_ENOENT, "%s: no such file", path);
    /* Recovery rewrites the superblock and trims datasets: under a claim, like any
     * writer, so that it never runs beside a live recorder (clearing the writer's mark
     * under it would corrupt the file) and no recorder starts on the file meanwhile. */
    if ((rc = kb_claim_take(path, KB_CLAIM_WRITE, "recovering it while its writer runs", &claim)) != KB_OK)
        return rc;
    H5E_BEGIN_TRY { rc = kb_rec_recover(path, rep); }
    H5E_END_TRY;
    kb_claim_free(claim);
    return rc;
}
