/* The HDF5 settings and messages every part of the recorder uses (kb_record.c,
 * kb_record_compact.c, kb_record_recover.c): how a campaign file is opened, how a run's
 * datasets are stored, what HDF5 said when a call failed. Calls nothing of theirs. */
#include "kb_record_private.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>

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

const char *kb_rec_h5msg(char *buf)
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

/* SWMR needs the 1.10 file format (superblock version 3). hdf5_lock 0: without HDF5's
 * own file lock, which the recorder must never take (kb_claim.h: a reader holding the
 * file open, or opening it at that instant, made the reopen at a run boundary fail;
 * the claim keeps other writers out instead). Recovery keeps it (kb_rec_recover). */
hid_t kb_rec_fapl(int hdf5_lock)
{
    hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    if (fapl >= 0 && (H5Pset_libver_bounds(fapl, H5F_LIBVER_LATEST, H5F_LIBVER_LATEST) < 0 ||
                      (!hdf5_lock && H5Pset_file_locking(fapl, 0, 1) < 0))) {
        H5Pclose(fapl);
        return -1;
    }
    return fapl;
}

/* The creation properties of a run dataset: chunked, and shuffled and deflated when
 * `filtered` (see KB_REC_CHUNK). */
hid_t kb_rec_dcpl(int filtered)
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
