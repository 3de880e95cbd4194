/* fuzz_h5struct.c — the campaign reader's own checks, on structurally varied but
 * well-formed HDF5 files. fuzz_h5file mutates bytes and so mostly exercises HDF5's
 * parser; this harness instead reads the input as a recipe and builds a valid HDF5 file
 * from it with the HDF5 API: root attributes present, missing or of the wrong type or
 * string kind (fixed / variable length); every draw of 0, and an input used up, takes
 * the right choice, so the empty input is a valid file and each byte is one deviation;
 * /geometry with or without its attributes; up
 * to three runs whose attributes and datasets are each present or missing, of a type
 * drawn from float64, float32, int32, uint16, int8 and string, 1-D or 2-D or scalar, of
 * drawn lengths, with values that may be NaN or infinite, and an optional /runs/<id>
 * that is a dataset instead of a group. Then it reads the file as fuzz_h5file does and
 * checks the same invariants: what the reader accepts is consistent, what it refuses
 * is refused with nothing returned, and no HDF5 id is left open. */
#include "kb_fuzz.h"
#include "kb_recipe.h"

#include "kb_error.h"
#include "kb_file.h"

#include <hdf5.h>
#include <math.h>

static double take_value(src *s)
{
    switch (take(s, 8)) { /* 0 (also: input used up) is an ordinary value */
    case 5: return NAN;
    case 6: return INFINITY;
    case 7: return -1e300;
    default: return (double)(int8_t)take(s, 0) * 0.001 + take(s, 0);
    }
}

/* A dataset of drawn type, shape and values; every draw of 0 (and an input used up)
 * gives the right one: type `good`, 1-D, base_len long, ordinary values. */
static void put_dataset(hid_t loc, const char *name, src *s, size_t base_len, int good)
{
    int t = (int)take(s, 2 * T_N), shape = (int)take(s, 6);
    t = t < T_N ? good : t - T_N;
    size_t len = base_len;
    if (take(s, 6) == 5)
        len = take(s, 40);
    hsize_t dims[2] = {len, 2};
    int rank = shape == 4 ? 0 : shape == 5 ? 2 : 1;
    hid_t sp = rank ? H5Screate_simple(rank, dims, NULL) : H5Screate(H5S_SCALAR);
    hid_t ft = file_type(t);
    hid_t d = H5Dcreate2(loc, name, ft, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    size_t total = rank == 0 ? 1 : rank == 1 ? len : 2 * len;
    if (d >= 0 && total) {
        if (t == T_STR) {
            char *buf = calloc(total, 8);
            if (buf) {
                for (size_t i = 0; i < total; i++)
                    snprintf(buf + 8 * i, 8, "%u", take(s, 0));
                H5Dwrite(d, ft, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf);
                free(buf);
            }
        } else {
            double *v = malloc(total * sizeof *v);
            if (v) {
                int is_time = !strcmp(name, "time") || !strcmp(name, "host_time");
                for (size_t i = 0; i < total; i++)
                    v[i] = is_time && take(s, 8) != 5 ? i / 361.4 /* increasing, as required */
                           : t == T_F64 || t == T_F32 ? take_value(s) : (double)take(s, 0);
                H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v);
                free(v);
            }
        }
    }
    if (d >= 0 && take(s, 3) == 1) { /* units of the wrong type: readers must not care */
        hid_t usp = H5Screate(H5S_SCALAR);
        H5Aclose(H5Acreate2(d, "units", H5T_STD_I32LE, usp, H5P_DEFAULT, H5P_DEFAULT));
        H5Sclose(usp);
    }
    if (d >= 0)
        H5Dclose(d);
    H5Tclose(ft);
    H5Sclose(sp);
}

/* An attribute of kind 'S' (string), 'I' (integer) or 'D' (double). Draw 0 (and an
 * input used up) gives the right kind and value; the others: a fixed-length string, a
 * missing attribute, a drawn integer or double, a 2-vector, a wrong string. */
static void put_attr(hid_t loc, const char *name, int kind, const char *good_str, double good_num, src *s)
{
    int k = (int)take(s, 16);
    if (k >= 8)
        k = 0; /* half the draws keep it right */
    if (k == 2)
        return; /* missing */
    hid_t sp = H5Screate(H5S_SCALAR), a = -1;
    if ((k == 0 && kind == 'S') || k == 1 || k == 6) {
        char buf[32];
        snprintf(buf, sizeof buf, "%s", k == 6 || !good_str ? "x" : good_str);
        hid_t st = H5Tcopy(H5T_C_S1);
        if (k != 1) {
            const char *p = buf;
            H5Tset_size(st, H5T_VARIABLE);
            a = H5Acreate2(loc, name, st, sp, H5P_DEFAULT, H5P_DEFAULT);
            if (a >= 0)
                H5Awrite(a, st, &p);
        } else {
            H5Tset_size(st, strlen(buf) + 1 + take(s, 3));
            a = H5Acreate2(loc, name, st, sp, H5P_DEFAULT, H5P_DEFAULT);
            if (a >= 0)
                H5Awrite(a, st, buf);
        }
        H5Tclose(st);
    } else if ((k == 0 && kind == 'I') || k == 3) {
        int v = k == 0 ? (int)good_num : (int)take(s, 0) - 128;
        a = H5Acreate2(loc, name, H5T_STD_I32LE, sp, H5P_DEFAULT, H5P_DEFAULT);
        if (a >= 0)
            H5Awrite(a, H5T_NATIVE_INT, &v);
    } else if (k == 0 || k == 4 || k == 7) {
        double v = k == 0 ? good_num : k == 7 ? good_num + 0.5 : take_value(s);
        a = H5Acreate2(loc, name, H5T_IEEE_F64LE, sp, H5P_DEFAULT, H5P_DEFAULT);
        if (a >= 0)
            H5Awrite(a, H5T_NATIVE_DOUBLE, &v);
    } else {
        hsize_t two = 2;
        double v[2] = {good_num, good_num};
        H5Sclose(sp);
        sp = H5Screate_simple(1, &two, NULL);
        a = H5Acreate2(loc, name, H5T_IEEE_F64LE, sp, H5P_DEFAULT, H5P_DEFAULT);
        if (a >= 0)
            H5Awrite(a, H5T_NATIVE_DOUBLE, v);
    }
    if (a >= 0)
        H5Aclose(a);
    H5Sclose(sp);
}

static const char *const run_ids[3] = {"F000E000_normal", "F090E000_fast", "F180E180_slow"};
static const char *const dsets[8] = {"time", "position_cmd", "position", "force", "cycle", "phase", "flags",
                                     "host_time"};

static void build(const char *path, src *s)
{
    hid_t f = H5Fcreate(path, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    if (f < 0)
        return;
    put_attr(f, "format", 'S', "kneebench", 0, s);
    put_attr(f, "format_version", 'I', NULL, 1, s);
    put_attr(f, "created", 'S', "2026-01-01T00:00:00Z", 0, s);
    if (take(s, 16) != 7) {
        hid_t g = H5Gcreate2(f, "geometry", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        put_attr(g, "ac_m", 'D', NULL, 0.030, s);
        put_attr(g, "ab_m", 'D', NULL, 0.150, s);
        H5Gclose(g);
    }
    if (take(s, 16) != 7) {
        hid_t runs = H5Gcreate2(f, "runs", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        int nr = 1 + (int)take(s, 3);
        for (int r = 0; r < nr; r++) {
            if (take(s, 10) == 9) { /* a dataset where a run group should be */
                put_dataset(runs, run_ids[r], s, 3, T_F64);
                continue;
            }
            hid_t g = H5Gcreate2(runs, run_ids[r], H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
            put_attr(g, "dial_flexion", 'I', NULL, 90, s);
            put_attr(g, "dial_extension", 'I', NULL, 0, s);
            put_attr(g, "cadence", 'S', "normal", 0, s);
            put_attr(g, "cycle_period_s", 'D', NULL, 1.1396, s);
            put_attr(g, "rate_hz", 'D', NULL, 361.4, s);
            put_attr(g, "cycles", 'I', NULL, 5, s);
            put_attr(g, "status", 'S', "complete", 0, s);
            put_attr(g, "started", 'S', "2026-01-01T00:00:00Z", 0, s);
            size_t len = 24 + take(s, 30);
            static const int good[8] = {T_F64, T_F64, T_F64, T_F64, T_I32, T_F64, T_U16, T_F64};
            for (int k = 0; k < 8; k++)
                if (take(s, 10) != 9 && (k < 7 || take(s, 2) == 0))
                    put_dataset(g, dsets[k], s, len, good[k]);
            H5Gclose(g);
        }
        H5Gclose(runs);
    }
    H5Fclose(f);
}

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    kb_fuzz_tmp_init("kb-fuzz-h5struct", ".h5");
    H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    src s = {data, size};
    unlink(kb_fuzz_path);
    build(kb_fuzz_path, &s);
    KB_FUZZ_ASSERT(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL) == 0);
    kb_file *f = NULL;
    int rc, dbg = getenv("KB_FUZZ_DEBUG") != NULL; /* why an input is refused */
    if ((rc = kb_file_open(kb_fuzz_path, 0, &f)) != KB_OK) {
        if (dbg)
            fprintf(stderr, "open: %s\n", kb_strerror(rc));
        KB_FUZZ_ASSERT(f == NULL);
    } else {
        kb_geometry g;
        if (kb_file_geometry(f, &g) == KB_OK)
            KB_FUZZ_ASSERT(isfinite(g.ac) && isfinite(g.ab) && g.ac > 0 && g.ab > 0);
        for (size_t i = 0; i < kb_file_nruns(f); i++) {
            kb_run *r = NULL;
            const char *name = kb_file_run_name(f, i);
            KB_FUZZ_ASSERT(name != NULL);
            if ((rc = kb_file_read_run(f, name, &r)) != KB_OK) {
                if (dbg)
                    fprintf(stderr, "read %s: %s\n", name, kb_strerror(rc));
                KB_FUZZ_ASSERT(r == NULL);
                continue;
            }
            if (dbg)
                fprintf(stderr, "read %s: ok, %zu samples\n", name, r->n);
            KB_FUZZ_ASSERT(r->n == 0 || (r->time && r->position_cmd && r->position && r->force && r->phase &&
                                         r->cycle && r->flags));
            KB_FUZZ_ASSERT(isfinite(r->info.rate_hz) && r->info.rate_hz > 0);
            for (size_t k = 0; k < r->n; k++)
                KB_FUZZ_ASSERT(isfinite(r->time[k]) && isfinite(r->position_cmd[k]) && isfinite(r->position[k]) &&
                               isfinite(r->force[k]) && isfinite(r->phase[k]));
            kb_run_free(r);
        }
        kb_file_close(f);
    }
    KB_FUZZ_ASSERT(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL) == 0);
    return 0;
}
