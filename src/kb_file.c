/* Campaign file, format version 1 (SPEC §5). The reader checks everything the
 * analysis relies on and names the run and dataset when something is wrong, because
 * files come from the daemon, from import and from other people's scripts. */
#include "kb_file.h"
#include "kb_error.h"
#include "kb_h5.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef PACKAGE_VERSION
#define PACKAGE_VERSION "unknown"
#endif

struct kb_file {
    hid_t fid;
    hid_t runs; /* /runs group */
    kb_geometry geom;
    size_t nruns;
    char **names; /* in recording order */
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

static void kb_file_free(kb_file *f)
{
    if (!f)
        return;
    for (size_t i = 0; i < f->nruns; i++)
        free(f->names[i]);
    free(f->names);
    if (f->runs >= 0)
        H5Gclose(f->runs);
    if (f->fid >= 0)
        H5Fclose(f->fid);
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

static herr_t kb_file_collect(hid_t g, const char *name, const H5L_info_t *info, void *data)
{
    kb_file *f = data;
    char **nn = realloc(f->names, (f->nruns + 1) * sizeof *nn);
    if (!nn)
        return -1;
    f->names = nn;
    if (!(f->names[f->nruns] = strdup(name)))
        return -1;
    f->nruns++;
    return 0;
}

/* Runs in creation order when the group tracks it (our writers do), otherwise by name
 * (files written by other tools, e.g. h5py without track_order). */
static int kb_file_list_runs(kb_file *f)
{
    hid_t gcpl = H5Gget_create_plist(f->runs);
    unsigned crt = 0;
    H5Pget_link_creation_order(gcpl, &crt);
    H5Pclose(gcpl);
    H5_index_t idx = (crt & H5P_CRT_ORDER_INDEXED) ? H5_INDEX_CRT_ORDER : H5_INDEX_NAME;
    for (size_t i = 0; i < f->nruns; i++)
        free(f->names[i]);
    f->nruns = 0;
    if (H5Literate(f->runs, idx, H5_ITER_INC, NULL, kb_file_collect, f) < 0)
        return kb_h5_fail(KB_EFORMAT, "cannot list the runs in /runs");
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
    f->geom = *geom;
    f->fid = H5Fcreate(path, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    if (f->fid < 0) {
        free(f);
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

int kb_file_open(const char *path, int writable, kb_file **out)
{
    kb_file *f;
    char fmt[64];
    long long ver;
    hid_t g;
    int rc;

    *out = NULL;
    kb_h5_quiet();
    if (H5Fis_hdf5(path) <= 0) {
        FILE *probe = fopen(path, "rb");
        if (!probe)
            return kb_error(KB_ENOENT, "%s: no such file or not readable", path);
        fclose(probe);
        return kb_error(KB_EFORMAT, "%s: not an HDF5 file", path);
    }
    if (!(f = calloc(1, sizeof *f)))
        return kb_error(KB_ENOMEM, "out of memory");
    f->runs = -1;
    f->fid = H5Fopen(path, writable ? H5F_ACC_RDWR : H5F_ACC_RDONLY, H5P_DEFAULT);
    if (f->fid < 0) {
        free(f);
        /* An HDF5 signature but no openable file: truncated, damaged, or a recording
         * that crashed. That is bad input data (exit 3), with the way out named. */
        return kb_h5_fail(KB_EFORMAT,
                          "%s: cannot open: truncated or damaged (a crashed recording? try 'kneebench recover %s')",
                          path, path);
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
    *out = f;
    return KB_OK;
fail:
    kb_error_prefix(rc, "%s: ", path);
    kb_file_free(f);
    return rc;
}

static int kb_check_finite(const double *v, size_t n, const char *what, const char *name)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(v[i]))
            return kb_error(KB_EFORMAT, "%s: dataset '%s' has a non-finite value (%g) at sample %zu", what, name,
                            v[i], i);
    return KB_OK;
}

int kb_file_read_run(kb_file *f, const char *id, kb_run **out)
{
    static const char *const fnames[] = {"time", "position_cmd", "position", "force", "phase"};
    char what[KB_RUN_ID_MAX + 8];
    kb_run *r;
    hid_t g;
    long long iv;
    int rc = KB_OK;
    size_t n0 = 0, n;
    void *data;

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

    /* Attributes. */
    if ((rc = kb_h5_attr_get_int(g, "dial_flexion", &iv, what)))
        goto fail;
    r->info.dial_flexion = (int)iv;
    if ((rc = kb_h5_attr_get_int(g, "dial_extension", &iv, what)))
        goto fail;
    r->info.dial_extension = (int)iv;
    if ((rc = kb_h5_attr_get_int(g, "cycles", &iv, what)))
        goto fail;
    r->info.cycles = (int)iv;
    if ((rc = kb_h5_attr_get_string(g, "cadence", r->info.cadence, sizeof r->info.cadence, what)) ||
        (rc = kb_h5_attr_get_string(g, "status", r->info.status, sizeof r->info.status, what)) ||
        (rc = kb_h5_attr_get_string(g, "started", r->info.started, sizeof r->info.started, what)) ||
        (rc = kb_h5_attr_get_double(g, "cycle_period_s", &r->info.cycle_period_s, what)) ||
        (rc = kb_h5_attr_get_double(g, "rate_hz", &r->info.rate_hz, what)))
        goto fail;
    if (!(r->info.rate_hz > 0) || !isfinite(r->info.rate_hz)) {
        rc = kb_error(KB_EFORMAT, "%s: attribute 'rate_hz' must be positive (it is %g)", what, r->info.rate_hz);
        goto fail;
    }

    /* Datasets: float ones, then the integer ones; all of one length. */
    double **fdst[] = {&r->time, &r->position_cmd, &r->position, &r->force, &r->phase};
    for (int k = 0; k < 5; k++) {
        if ((rc = kb_h5_read_1d(g, fnames[k], H5T_NATIVE_DOUBLE, H5T_FLOAT, &n, &data, what)))
            goto fail;
        *fdst[k] = data;
        if (k == 0)
            n0 = n;
        else if (n != n0) {
            rc = kb_error(KB_EFORMAT, "%s: dataset '%s' has %zu samples but 'time' has %zu", what, fnames[k], n, n0);
            goto fail;
        }
        if ((rc = kb_check_finite(data, n, what, fnames[k])))
            goto fail;
    }
    r->n = n0;
    if ((rc = kb_h5_read_1d(g, "cycle", H5T_NATIVE_INT32, H5T_INTEGER, &n, &data, what)))
        goto fail;
    r->cycle = data;
    if (n != n0) {
        rc = kb_error(KB_EFORMAT, "%s: dataset 'cycle' has %zu samples but 'time' has %zu", what, n, n0);
        goto fail;
    }
    if ((rc = kb_h5_read_1d(g, "flags", H5T_NATIVE_UINT16, H5T_INTEGER, &n, &data, what)))
        goto fail;
    r->flags = data;
    if (n != n0) {
        rc = kb_error(KB_EFORMAT, "%s: dataset 'flags' has %zu samples but 'time' has %zu", what, n, n0);
        goto fail;
    }
    if (H5Lexists(g, "host_time", H5P_DEFAULT) > 0) {
        if ((rc = kb_h5_read_1d(g, "host_time", H5T_NATIVE_DOUBLE, H5T_FLOAT, &n, &data, what)))
            goto fail;
        r->host_time = data;
        if (n != n0) {
            rc = kb_error(KB_EFORMAT, "%s: dataset 'host_time' has %zu samples but 'time' has %zu", what, n, n0);
            goto fail;
        }
    }
    if (n0 == 0) {
        rc = kb_error(KB_EFORMAT, "%s: the run is empty (0 samples)", what);
        goto fail;
    }
    for (size_t i = 1; i < n0; i++)
        if (!(r->time[i] > r->time[i - 1])) {
            rc = kb_error(KB_EFORMAT, "%s: dataset 'time' does not increase at sample %zu", what, i);
            goto fail;
        }
    H5Gclose(g);
    *out = r;
    return KB_OK;
fail:
    H5Gclose(g);
    kb_run_free(r);
    return rc;
}

int kb_file_write_run(kb_file *f, const kb_run *r)
{
    const char *id = r->info.id;
    hid_t g;
    int rc;

    if (!id[0])
        return kb_error(KB_EINVAL, "run without an id");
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
