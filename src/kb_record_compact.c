/* Compaction of a campaign file at run end (the why is below): a copy of the file's
 * live objects into a fresh file, renamed over the campaign. Called by the recorder
 * (kb_record.c) between runs. */
#include "kb_h5.h"
#include "kb_record_private.h"
#include "kb_error.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

/* Samples read and written at once when the compaction compresses a dataset. */
#define KB_REC_COPY_BLOCK 65536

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
    return kb_h5_iterate(src, kb_rec_copy_link, &dst) < 0 ? -1 : 0;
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
 * r->file is closed (-1) when it compacted, or tried to: the caller reopens the file by
 * name then (kb_rec_reopen), so that the compaction never calls back into the recorder. */
void kb_rec_compact(kb_recorder *r)
{
    struct stat sb;
    size_t n = strlen(r->path) + sizeof ".compact~";
    char *tmp, *dir, *slash;
    hsize_t size = 0;
    if (H5Fget_filesize(r->file, &size) < 0 || (!r->raw_pending && r->waste * 5 <= size))
        return;
    if (!(tmp = malloc(n)))
        return;
    snprintf(tmp, n, "%s.compact~", r->path);
    struct stat copy;
    if (lstat(r->path, &sb) != 0 || !S_ISREG(sb.st_mode) || sb.st_nlink != 1 ||
        kb_rec_copy_in_child(r, tmp, sb.st_mode) != 0 || stat(tmp, &copy) != 0) {
        unlink(tmp);
        free(tmp);
        return;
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
}
