/* Recovery of a campaign file a crashed writer left marked open (kneebench recover):
 * the superblock cleared as h5clear does, each run trimmed to what was flushed. */
#include "kb_record_private.h"
#include "kb_error.h"
#include "kb_h5.h"

#include <hdf5.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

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
        kb_h5_iterate(runs, kb_rec_fix_run, &it);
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

