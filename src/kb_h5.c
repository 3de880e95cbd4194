#include "kb_h5.h"
#include "kb_error.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

void kb_h5_quiet(void) { H5Eset_auto2(H5E_DEFAULT, NULL, NULL); }

static herr_t kb_h5_walk(unsigned n, const H5E_error2_t *e, void *data)
{
    /* The stack is walked from the innermost frame: keep the first description. */
    char *buf = data;
    if (!buf[0] && e->desc && e->desc[0])
        snprintf(buf, 256, "%s", e->desc);
    return 0;
}

int kb_h5_fail(int status, const char *fmt, ...)
{
    char msg[768], detail[256] = "";
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, kb_h5_walk, detail);
    H5Eclear2(H5E_DEFAULT);
    if (detail[0])
        return kb_error(status, "%s (HDF5: %s)", msg, detail);
    return kb_error(status, "%s", msg);
}

static int kb_h5_attr_write(hid_t loc, const char *name, hid_t type, const void *value)
{
    hid_t space = H5Screate(H5S_SCALAR), attr;
    herr_t rc;
    if (H5Aexists(loc, name) > 0)
        H5Adelete(loc, name);
    attr = H5Acreate2(loc, name, type, space, H5P_DEFAULT, H5P_DEFAULT);
    H5Sclose(space);
    if (attr < 0)
        return kb_h5_fail(KB_EIO, "cannot create attribute '%s'", name);
    rc = H5Awrite(attr, type, value);
    H5Aclose(attr);
    if (rc < 0)
        return kb_h5_fail(KB_EIO, "cannot write attribute '%s'", name);
    return KB_OK;
}

int kb_h5_attr_set_string(hid_t loc, const char *name, const char *value)
{
    hid_t type = H5Tcopy(H5T_C_S1);
    H5Tset_size(type, H5T_VARIABLE);
    H5Tset_cset(type, H5T_CSET_UTF8);
    int rc = kb_h5_attr_write(loc, name, type, &value);
    H5Tclose(type);
    return rc;
}

int kb_h5_attr_set_int(hid_t loc, const char *name, long long value)
{
    /* Stored as 32-bit: every integer attribute of the format fits, and MATLAB and
     * h5py show int32 as a plain integer. */
    int v = (int)value;
    return kb_h5_attr_write(loc, name, H5T_NATIVE_INT, &v);
}

int kb_h5_attr_set_double(hid_t loc, const char *name, double value)
{
    return kb_h5_attr_write(loc, name, H5T_NATIVE_DOUBLE, &value);
}

int kb_h5_attr_exists(hid_t loc, const char *name) { return H5Aexists(loc, name) > 0; }

static hid_t kb_h5_attr_open(hid_t loc, const char *name, const char *what, int *status)
{
    hid_t attr;
    if (H5Aexists(loc, name) <= 0) {
        *status = kb_error(KB_ENOENT, "%s: attribute '%s' is missing", what, name);
        return -1;
    }
    attr = H5Aopen(loc, name, H5P_DEFAULT);
    if (attr < 0)
        *status = kb_h5_fail(KB_EIO, "%s: cannot open attribute '%s'", what, name);
    return attr;
}

int kb_h5_attr_get_string(hid_t loc, const char *name, char *buf, size_t len, const char *what)
{
    int status = KB_OK;
    hid_t attr = kb_h5_attr_open(loc, name, what, &status);
    if (attr < 0)
        return status;
    hid_t ftype = H5Aget_type(attr);
    hid_t space = H5Aget_space(attr);
    if (H5Tget_class(ftype) != H5T_STRING || H5Sget_simple_extent_npoints(space) != 1) {
        status = kb_error(KB_EFORMAT, "%s: attribute '%s' must be a single string", what, name);
    } else if (H5Tis_variable_str(ftype) > 0) {
        char *s = NULL;
        hid_t mtype = H5Tcopy(H5T_C_S1);
        H5Tset_size(mtype, H5T_VARIABLE);
        H5Tset_cset(mtype, H5Tget_cset(ftype));
        if (H5Aread(attr, mtype, &s) < 0)
            status = kb_h5_fail(KB_EIO, "%s: cannot read attribute '%s'", what, name);
        else {
            snprintf(buf, len, "%s", s ? s : "");
            H5free_memory(s);
        }
        H5Tclose(mtype);
    } else {
        size_t sz = H5Tget_size(ftype);
        char *tmp = calloc(1, sz + 1);
        hid_t mtype = H5Tcopy(H5T_C_S1);
        H5Tset_size(mtype, sz + 1);
        H5Tset_strpad(mtype, H5T_STR_NULLTERM);
        if (!tmp)
            status = kb_error(KB_ENOMEM, "out of memory");
        else if (H5Aread(attr, mtype, tmp) < 0)
            status = kb_h5_fail(KB_EIO, "%s: cannot read attribute '%s'", what, name);
        else
            snprintf(buf, len, "%s", tmp);
        free(tmp);
        H5Tclose(mtype);
    }
    H5Sclose(space);
    H5Tclose(ftype);
    H5Aclose(attr);
    return status;
}

static int kb_h5_attr_get_num(hid_t loc, const char *name, hid_t mtype, void *value, const char *what)
{
    int status = KB_OK;
    hid_t attr = kb_h5_attr_open(loc, name, what, &status);
    if (attr < 0)
        return status;
    hid_t ftype = H5Aget_type(attr);
    hid_t space = H5Aget_space(attr);
    H5T_class_t cls = H5Tget_class(ftype);
    if ((cls != H5T_INTEGER && cls != H5T_FLOAT) || H5Sget_simple_extent_npoints(space) != 1)
        status = kb_error(KB_EFORMAT, "%s: attribute '%s' must be a single number", what, name);
    else if (H5Aread(attr, mtype, value) < 0)
        status = kb_h5_fail(KB_EFORMAT, "%s: cannot read attribute '%s' as a number", what, name);
    H5Sclose(space);
    H5Tclose(ftype);
    H5Aclose(attr);
    return status;
}

int kb_h5_attr_get_int(hid_t loc, const char *name, long long *value, const char *what)
{
    return kb_h5_attr_get_num(loc, name, H5T_NATIVE_LLONG, value, what);
}

int kb_h5_attr_get_double(hid_t loc, const char *name, double *value, const char *what)
{
    return kb_h5_attr_get_num(loc, name, H5T_NATIVE_DOUBLE, value, what);
}

int kb_h5_write_1d(hid_t loc, const char *name, hid_t memtype, hid_t filetype, size_t n,
                   const void *data, const char *units, int compress)
{
    hsize_t dims[1] = {n}, chunk[1] = {n < 4096 ? (n ? n : 1) : 4096};
    hid_t space = H5Screate_simple(1, dims, NULL);
    hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
    hid_t ds;
    int status = KB_OK;

    if (compress && n > 0) {
        H5Pset_chunk(dcpl, 1, chunk);
        H5Pset_shuffle(dcpl);
        H5Pset_deflate(dcpl, 4);
    }
    ds = H5Dcreate2(loc, name, filetype, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
    H5Pclose(dcpl);
    H5Sclose(space);
    if (ds < 0)
        return kb_h5_fail(KB_EIO, "cannot create dataset '%s'", name);
    if (n > 0 && H5Dwrite(ds, memtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
        status = kb_h5_fail(KB_EIO, "cannot write dataset '%s'", name);
    if (status == KB_OK && units)
        status = kb_h5_attr_set_string(ds, "units", units);
    H5Dclose(ds);
    return status;
}

/* Whether the file holds the n entries a 1-D dataset claims, asked before allocating
 * for them: the extent is one number in the file, and a damaged or hostile file can set
 * it to anything (a 3.7 MB campaign claiming 99 999 999 samples made identify allocate
 * 5.3 GB and spend 25 s before refusing it). HDF5 reads whatever the file does not
 * store as the fill value, so the claim is compared with what is stored:
 *  - contiguous data is stored uncompressed: n entries need n * size bytes, which a
 *    file smaller than that cannot hold (data in external files is not checked here);
 *  - chunked data may be compressed, so its bytes say little (deflate packs a run of
 *    zeros 1000:1), but every chunk a writer wrote is allocated, and chunks never
 *    written (the fill value) are not: the extent needs ceil(n / chunk) chunks. Our
 *    recorder, compaction, kb_file_write_run and h5py all write every chunk they cover;
 *  - compact data lives in the object header (at most 64 kB): nothing to check. */
static int kb_h5_check_stored(hid_t ds, hsize_t n, const char *what, const char *name)
{
    hid_t dcpl = H5Dget_create_plist(ds), ftype = H5Dget_type(ds), file = H5Iget_file_id(ds);
    hsize_t chunk[1] = {0}, filesize = 0, nchunks = 0, need;
    size_t esize = H5Tget_size(ftype);
    int status = KB_OK;

    if (dcpl < 0 || ftype < 0 || file < 0 || H5Fget_filesize(file, &filesize) < 0) {
        status = kb_h5_fail(KB_EFORMAT, "%s: cannot inspect dataset '%s'", what, name);
    } else if (n == 0) {
        /* nothing claimed */
    } else if (H5Pget_layout(dcpl) == H5D_CONTIGUOUS && H5Pget_external_count(dcpl) == 0) {
        if (esize == 0 || n > filesize / esize)
            status = kb_error(KB_EFORMAT, "%s: dataset '%s' claims %llu entries of %zu bytes, more than the "
                              "whole file holds (%llu bytes): damaged file", what, name,
                              (unsigned long long)n, esize, (unsigned long long)filesize);
    } else if (H5Pget_layout(dcpl) == H5D_CHUNKED) {
        if (H5Pget_chunk(dcpl, 1, chunk) != 1 || chunk[0] == 0) {
            status = kb_h5_fail(KB_EFORMAT, "%s: dataset '%s': cannot read its chunk size", what, name);
        } else {
            hid_t space = H5Dget_space(ds);
            /* H5S_ALL is mishandled by H5Dget_num_chunks in 1.10 (its documentation):
             * the dataset's own dataspace counts every stored chunk. */
            herr_t hr = H5Dget_num_chunks(ds, space, &nchunks);
            H5Sclose(space);
            need = n / chunk[0] + (n % chunk[0] != 0);
            if (hr < 0)
                status = kb_h5_fail(KB_EFORMAT, "%s: dataset '%s': cannot count its chunks", what, name);
            else if (nchunks < need)
                status = kb_error(KB_EFORMAT, "%s: dataset '%s' claims %llu entries, but only %llu of the %llu "
                                  "chunks of %llu entries they need are stored (the rest were never written): "
                                  "damaged file", what, name, (unsigned long long)n,
                                  (unsigned long long)nchunks, (unsigned long long)need,
                                  (unsigned long long)chunk[0]);
        }
    }
    if (file >= 0)
        H5Fclose(file);
    if (ftype >= 0)
        H5Tclose(ftype);
    if (dcpl >= 0)
        H5Pclose(dcpl);
    return status;
}

int kb_h5_read_1d(hid_t loc, const char *name, hid_t memtype, H5T_class_t want, size_t *n,
                  void **data, const char *what)
{
    hid_t ds, space, ftype;
    int status = KB_OK;
    *data = NULL;
    if (H5Lexists(loc, name, H5P_DEFAULT) <= 0)
        return kb_error(KB_ENOENT, "%s: dataset '%s' is missing", what, name);
    ds = H5Dopen2(loc, name, H5P_DEFAULT);
    if (ds < 0)
        return kb_h5_fail(KB_EFORMAT, "%s: '%s' is not a dataset", what, name);
    space = H5Dget_space(ds);
    ftype = H5Dget_type(ds);
    if (H5Sget_simple_extent_ndims(space) != 1) {
        status = kb_error(KB_EFORMAT, "%s: dataset '%s' must be 1-D (it has %d dimensions)", what, name,
                          H5Sget_simple_extent_ndims(space));
    } else if (H5Tget_class(ftype) != want) {
        status = kb_error(KB_EFORMAT, "%s: dataset '%s' has the wrong type (want %s)", what, name,
                          want == H5T_FLOAT ? "floating point" : "integer");
    } else {
        hsize_t dims[1];
        H5Sget_simple_extent_dims(space, dims, NULL);
        *n = dims[0];
        if (dims[0] > KB_H5_MAX_LEN)
            status = kb_error(KB_EFORMAT, "%s: dataset '%s' claims %llu entries (more than %llu): "
                              "damaged file", what, name, (unsigned long long)dims[0], KB_H5_MAX_LEN);
        else
            status = kb_h5_check_stored(ds, dims[0], what, name); /* before allocating */
        if (!status && !(*data = malloc(dims[0] ? dims[0] * H5Tget_size(memtype) : 1)))
            status = kb_error(KB_ENOMEM, "%s: out of memory reading '%s'", what, name);
        else if (!status && dims[0] && H5Dread(ds, memtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, *data) < 0)
            status = kb_h5_fail(KB_EFORMAT, "%s: cannot read dataset '%s'", what, name);
    }
    H5Tclose(ftype);
    H5Sclose(space);
    H5Dclose(ds);
    if (status) {
        free(*data);
        *data = NULL;
    }
    return status;
}

void kb_h5_now_iso8601(char *buf, size_t len)
{
    time_t now = time(NULL);
    struct tm tm;
    gmtime_r(&now, &tm);
    strftime(buf, len, "%Y-%m-%dT%H:%M:%SZ", &tm);
}

herr_t kb_h5_iterate(hid_t g, H5L_iterate_t op, void *data)
{
    hsize_t idx = 0;
    unsigned crt = 0;
    hid_t gcpl = H5Gget_create_plist(g);
    if (gcpl >= 0) {
        H5Pget_link_creation_order(gcpl, &crt);
        H5Pclose(gcpl);
    }
    return H5Literate(g, (crt & H5P_CRT_ORDER_INDEXED) ? H5_INDEX_CRT_ORDER : H5_INDEX_NAME, H5_ITER_INC, &idx,
                      op, data);
}
