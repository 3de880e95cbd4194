/* fuzz_h5plan.c — the plan reader's own checks, on structurally varied but well-formed
 * HDF5 files: what fuzz_h5struct is to the campaign reader. fuzz_h5file reaches
 * kb_plan.c only through mutated bytes, which HDF5's parser refuses or crashes on long
 * before most of our refusals (fixed-length run_order strings, a run listed twice, a
 * non-finite sample, rate_hz <= 0) can be met.
 *
 * The input is a recipe. A plan file is built from it with the HDF5 API in the layout
 * kb_plan_write writes (kneebench-file(5), PROFILES FILE: root attributes, /geometry,
 * /plan with its settings and run_order, /runs/<id> with attributes and the datasets
 * time, position_cmd, cycle, phase). Every draw of 0, and an input used up, takes the
 * right choice, so the empty input is a valid two-run plan and each byte is one
 * deviation: an attribute or dataset missing, of the wrong class, string kind, shape
 * (scalar, 2-D, 2-vector, empty dataspace) or length, values NaN / infinite / zero /
 * negative, samples in an external file that is missing (HDF5 then fails the read),
 * run_order entries duplicated, absent, reordered or not a link name, a run that is a
 * dataset, a soft link or missing; the file truncated, not HDF5 or removed.
 *
 * Then it is read both ways a program reads plans: kb_plan_read (kneebench-frame) and
 * kb_plan_read_index + kb_plan_load_run / kb_plan_unload_run per run (kneebenchd),
 * between index and loads the file optionally removed, truncated or rebuilt from the
 * rest of the input (a plan replaced mid-campaign). Invariants:
 *  - a refusal returns nothing; no HDF5 id is left open afterwards (as fuzz_h5file);
 *  - what the recipe made wrong on purpose and the reader must read (a required
 *    attribute missing, of the wrong class, or not one element) is never accepted;
 *  - an accepted plan is consistent: geometry valid, ids non-empty and unique, strings
 *    terminated, rate_hz finite and > 0, the four columns present and n long, samples
 *    finite; and kb_plan_write accepts it and reading that back gives the same plan
 *    (the reader accepts nothing its writer would refuse);
 *  - on an unchanged file both paths agree: the whole read succeeds exactly when the
 *    index and every load do, with the same metadata and the same samples; a load
 *    keeps the index's length, loading twice is a no-op, unloading frees;
 *  - a load from a removed file fails with KB_ENOENT, from a changed one it fails or
 *    matches what the index announced.
 * KB_FUZZ_DEBUG=1 prints why an input is refused. */
#include "kb_fuzz.h"
#include "kb_recipe.h"

#include "kb_error.h"
#include "kb_h5.h"
#include "kb_plan.h"

#include <hdf5.h>
#include <math.h>
#include <string.h>
#include <unistd.h>

/* HDF5 1.10.8 leaks internal objects on some error paths of truncated files (see
 * fuzz_h5file.c): suppressed for this program alone; our ids are checked closed. */
const char *__lsan_default_suppressions(void);
const char *__lsan_default_suppressions(void) { return "leak:libhdf5_serial.so\n"; }

static double take_value(src *s)
{
    switch (take(s, 8)) { /* 0 (also: input used up) is an ordinary value, 0 included */
    case 5: return NAN;
    case 6: return take(s, 2) ? -INFINITY : INFINITY;
    case 7: return -1e300;
    default: return (double)(int8_t)take(s, 0) * 0.001 + take(s, 0);
    }
}

static hid_t vlstr(void)
{
    hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, H5T_VARIABLE);
    H5Tset_cset(t, H5T_CSET_UTF8);
    return t;
}

static void put_units(hid_t d, const char *units)
{
    hid_t t = vlstr(), sp = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2(d, "units", t, sp, H5P_DEFAULT, H5P_DEFAULT);
    if (a >= 0) {
        H5Awrite(a, t, &units);
        H5Aclose(a);
    }
    H5Sclose(sp);
    H5Tclose(t);
}

#define NO_FILE "kb-fuzz-h5plan-no-such-file.raw"

/* A column of drawn type, shape, length and values. Draws of 0 give the right one:
 * type `good`, 1-D contiguous, base_len long, ordinary finite values (`ordinary`(i)).
 * Length KB_H5_MAX_LEN + 1 is created but never written (costs no file space). */
static void put_column(hid_t g, const char *name, src *s, size_t base_len, int good, double (*ordinary)(size_t, size_t))
{
    int t = (int)take(s, 2 * T_N), shape = (int)take(s, 10);
    t = t < T_N ? good : t - T_N;
    size_t len = base_len;
    if (take(s, 8) == 7) {
        len = take(s, 41);
        if (len == 40)
            len = KB_H5_MAX_LEN + 1;
    }
    int rank = shape == 4 || shape == 6 ? 0 : shape == 5 ? 2 : 1;
    hsize_t dims[2] = {len, 2}, maxd[2] = {H5S_UNLIMITED, 2}, chunk[2] = {len ? (len < 4096 ? len : 4096) : 1, 2};
    hid_t sp = shape == 6 ? H5Screate(H5S_NULL)
               : rank ? H5Screate_simple(rank, dims, shape == 7 ? maxd : NULL) : H5Screate(H5S_SCALAR);
    hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
    if (shape == 7) { /* chunked and deflated, as kb_file writes campaign runs */
        H5Pset_chunk(dcpl, 1, chunk);
        H5Pset_deflate(dcpl, 4);
    } else if (shape == 8) /* samples in an external file that is not there: reads fail */
        H5Pset_external(dcpl, NO_FILE, 0, H5F_UNLIMITED);
    hid_t ft = file_type(t);
    hid_t d = H5Dcreate2(g, name, ft, sp, H5P_DEFAULT, dcpl, H5P_DEFAULT);
    size_t total = shape == 6 ? 0 : rank == 0 ? 1 : rank == 1 ? len : 2 * len;
    /* Values: mostly synthetic (no input spent), else one NaN or infinity at a drawn
     * index, else every value drawn. */
    int mode = (int)take(s, 8);
    size_t bad_at = mode == 5 || mode == 6 ? take(s, 0) : (size_t)-1;
    if (d >= 0 && total && len <= KB_H5_MAX_LEN && shape != 8) {
        if (t == T_STR) {
            char *buf = calloc(total, 8);
            if (buf) {
                for (size_t i = 0; i < total; i++)
                    snprintf(buf + 8 * i, 8, "%u", mode == 7 ? take(s, 0) : (unsigned)(i % 10000000));
                H5Dwrite(d, ft, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf);
                free(buf);
            }
        } else {
            double *v = malloc(total * sizeof *v);
            int fl = t == T_F64 || t == T_F32;
            if (v) {
                for (size_t i = 0; i < total; i++) {
                    v[i] = ordinary(i, len);
                    if (mode == 7)
                        v[i] = fl ? take_value(s) : (double)((int)take(s, 0) - 128);
                    else if (fl && (mode == 5 || mode == 6) && i == bad_at % total)
                        v[i] = mode == 5 ? NAN : i % 2 ? -INFINITY : INFINITY;
                    if (!fl) /* integer file types: write what they hold */
                        v[i] = t == T_U16 ? fabs(fmod(v[i], 65536)) : t == T_I8 ? fmod(v[i], 128) : fmod(v[i], 2e9);
                }
                H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v);
                free(v);
            }
        }
    }
    if (d >= 0) {
        put_units(d, "1");
        H5Dclose(d);
    }
    H5Tclose(ft);
    H5Pclose(dcpl);
    H5Sclose(sp);
}

static double o_time(size_t i, size_t n) { return (void)n, i / 361.4; }
static double o_pos(size_t i, size_t n) { return 0.004 * sin(6.283185307179586 * (double)i / (n ? n : 1)); }
static double o_phase(size_t i, size_t n) { return (double)i / (n ? n : 1); }
static double o_cycle(size_t i, size_t n) { return (void)n, i < 4 ? -1 : (double)(i / 8); }

/* What put_attr made, for the oracle: the attribute is right (or only its value
 * changed), missing, not one element of its class, or the string "x". */
enum { A_OK, A_MISSING, A_NOT_ONE, A_X };

/* An attribute of kind 'S' (string), 'I' (integer) or 'D' (double). Draw 0 (and an
 * input used up; also 10..15) gives the right kind and value; the others: a
 * fixed-length string, missing, a drawn integer, a drawn double, a 2-element array of
 * the right kind, a wrong string, the right number + 0.5, an empty (null) dataspace,
 * a 2-element fixed-length string array. */
static int put_attr(hid_t loc, const char *name, int kind, const char *good_str, double good_num, src *s)
{
    int k = (int)take(s, 16);
    if (k >= 10)
        k = 0;
    if (k == 2)
        return A_MISSING;
    int made = k == 5 || k == 8 || k == 9 ? A_NOT_ONE
               : kind == 'S' && (k == 3 || k == 4 || k == 7) ? A_NOT_ONE
               : kind != 'S' && (k == 1 || k == 6) ? A_NOT_ONE
               : kind == 'S' && k == 6 ? A_X : A_OK;
    hsize_t two = 2;
    hid_t sp = k == 5 || k == 9 ? H5Screate_simple(1, &two, NULL) : k == 8 ? H5Screate(H5S_NULL)
                                                                            : H5Screate(H5S_SCALAR);
    hid_t a = -1;
    const char *str = k == 6 || !good_str ? "x" : good_str;
    if (((k == 0 || k == 5 || k == 8) && kind == 'S') || k == 6) {
        const char *v[2] = {str, str};
        hid_t st = vlstr();
        a = H5Acreate2(loc, name, st, sp, H5P_DEFAULT, H5P_DEFAULT);
        if (a >= 0 && k != 8)
            H5Awrite(a, st, v);
        H5Tclose(st);
    } else if (k == 1 || k == 9) {
        char buf[2][64];
        size_t sz = strlen(str) + 1 + take(s, 3);
        snprintf(buf[0], sizeof buf[0], "%s", str);
        snprintf(buf[1], sizeof buf[1], "%s", str);
        hid_t st = H5Tcopy(H5T_C_S1), mt = H5Tcopy(H5T_C_S1);
        H5Tset_size(st, sz);
        H5Tset_size(mt, sizeof buf[0]);
        a = H5Acreate2(loc, name, st, sp, H5P_DEFAULT, H5P_DEFAULT);
        if (a >= 0)
            H5Awrite(a, mt, buf);
        H5Tclose(st);
        H5Tclose(mt);
    } else if ((k == 0 || k == 5 || k == 8) && kind == 'I') {
        int v[2] = {(int)good_num, (int)good_num};
        a = H5Acreate2(loc, name, H5T_STD_I32LE, sp, H5P_DEFAULT, H5P_DEFAULT);
        if (a >= 0 && k != 8)
            H5Awrite(a, H5T_NATIVE_INT, v);
    } else if (k == 3) {
        int v = (int)take(s, 0) - 128;
        a = H5Acreate2(loc, name, H5T_STD_I32LE, sp, H5P_DEFAULT, H5P_DEFAULT);
        if (a >= 0)
            H5Awrite(a, H5T_NATIVE_INT, &v);
    } else { /* k == 0, 5, 8 of kind 'D'; 4; 7 */
        double v[2] = {good_num, good_num};
        if (k == 4)
            v[0] = take_value(s);
        else if (k == 7)
            v[0] = good_num + 0.5;
        a = H5Acreate2(loc, name, k == 4 && take(s, 2) ? H5T_IEEE_F32LE : H5T_IEEE_F64LE, sp, H5P_DEFAULT,
                       H5P_DEFAULT);
        if (a >= 0 && k != 8)
            H5Awrite(a, H5T_NATIVE_DOUBLE, v);
    }
    if (a >= 0)
        H5Aclose(a);
    H5Sclose(sp);
    return made;
}

/* The oracle: deviations the reader must refuse whenever it reads the attribute. */
typedef struct {
    int refuse;     /* in the root, /geometry or /plan: no plan may be accepted */
    int run_bad[3]; /* in run r's group: run r may not be accepted */
} expect;

static int strict(int made) { return made == A_MISSING || made == A_NOT_ONE; }
static int strict_optional(int made) { return made == A_NOT_ONE; } /* read when present */

static const char *const run_ids[3] = {"F000E000_normal", "F090E000_fast", "F180E180_slow"};
static const int run_dials[3][2] = {{0, 0}, {90, 0}, {180, 180}};
static const char *const cadences[3] = {"normal", "fast", "slow"};

/* Entries that are not one run's link name: empty, the group itself, the parent, an
 * absolute path, a trailing slash, a path through another run, longer than the 63
 * characters an id holds (truncated on reading), absent. */
static const char *const odd_ids[8] = {"", ".", "..", "/runs/F000E000_normal", "F000E000_normal/",
                                       "F090E000_fast/../F000E000_normal",
                                       "F000E000_normal_xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx",
                                       "F999E999_none"};

/* /plan/run_order: by default a 1-D variable-length UTF-8 string dataset naming the
 * nr runs in order (what kb_plan_write writes). */
static void put_run_order(hid_t plan, src *s, int nr)
{
    int kind = (int)take(s, 16); /* 0..8 right; 9 in an external file that is not there;
                                  * 10 fixed-length; 11 missing; 12 a group; 13 float;
                                  * 14 scalar / 2-D strings; 15 too long */
    size_t n = (size_t)nr;
    if (take(s, 8) == 7)
        n = take(s, 8);
    const char *ids[8];
    for (size_t i = 0; i < n; i++) {
        unsigned e = take(s, 16);
        ids[i] = e < 12 ? run_ids[nr && i < (size_t)nr ? i : i % 3]
                 : e == 12 ? run_ids[take(s, 3)]
                 : e == 13 ? odd_ids[take(s, 8)]
                 : e == 14 ? run_ids[nr ? (i + 1) % (size_t)nr : 0]
                           : (i ? ids[i - 1] : run_ids[0]);
    }
    if (kind == 11)
        return;
    if (kind == 12) {
        hid_t g = H5Gcreate2(plan, "run_order", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        if (g >= 0)
            H5Gclose(g);
        return;
    }
    hsize_t dims[2] = {kind == 15 ? KB_H5_MAX_LEN + 1 : n, 2};
    int rank = kind == 14 ? (take(s, 2) ? 2 : 0) : 1;
    hid_t sp = rank ? H5Screate_simple(rank, dims, NULL) : H5Screate(H5S_SCALAR);
    int fixed = kind == 10 || (kind == 9 && take(s, 2)); /* external: vlen or fixed-length */
    hid_t ft = kind == 13 ? H5Tcopy(H5T_IEEE_F64LE) : fixed ? H5Tcopy(H5T_C_S1) : vlstr();
    hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
    size_t fsz = 0;
    if (kind == 9) {
        if (fixed)
            H5Tset_size(ft, 64);
        H5Pset_external(dcpl, NO_FILE, 0, H5F_UNLIMITED);
    } else if (kind == 10) { /* the longest entry's size, or drawn (shorter truncates) */
        for (size_t i = 0; i < n; i++)
            if (strlen(ids[i]) > fsz)
                fsz = strlen(ids[i]);
        unsigned pad = take(s, 3), d = take(s, 8); /* NULLTERM needs a byte for its NUL */
        fsz = d == 7 ? 1 + take(s, 20) : fsz + (pad == 0) + d;
        H5Tset_size(ft, fsz ? fsz : 1);
        H5Tset_strpad(ft, pad == 0 ? H5T_STR_NULLTERM : pad == 1 ? H5T_STR_NULLPAD : H5T_STR_SPACEPAD);
    }
    hid_t d = H5Dcreate2(plan, "run_order", ft, sp, H5P_DEFAULT, dcpl, H5P_DEFAULT);
    H5Pclose(dcpl);
    if (d >= 0 && kind != 15 && kind != 9) {
        size_t total = rank == 0 ? 1 : rank == 1 ? n : 2 * n;
        if (kind == 13) {
            double v[16] = {0};
            if (total)
                H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v);
        } else if (kind == 10) {
            char buf[16][80];
            hid_t mt = H5Tcopy(H5T_C_S1);
            H5Tset_size(mt, sizeof buf[0]);
            for (size_t i = 0; i < total; i++)
                snprintf(buf[i], sizeof buf[i], "%s", total > n ? run_ids[0] : ids[i]);
            if (total)
                H5Dwrite(d, mt, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf);
            H5Tclose(mt);
        } else if (total) {
            const char *v[16];
            for (size_t i = 0; i < total; i++)
                v[i] = total > n ? run_ids[0] : ids[i];
            H5Dwrite(d, ft, H5S_ALL, H5S_ALL, H5P_DEFAULT, v);
        }
    }
    if (d >= 0) {
        put_units(d, "1");
        H5Dclose(d);
    }
    H5Tclose(ft);
    H5Sclose(sp);
}

/* A dataset where a group belongs (/plan, /geometry, /runs or one run). */
static void put_stray_dataset(hid_t loc, const char *name)
{
    hsize_t three = 3;
    hid_t sp = H5Screate_simple(1, &three, NULL);
    hid_t d = H5Dcreate2(loc, name, H5T_IEEE_F64LE, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (d >= 0)
        H5Dclose(d);
    H5Sclose(sp);
}

/* A top-level group of the layout, by one draw: a dataset in its place (14), missing
 * (15), or else created (*g, with creation properties gcpl): returns 1 then. */
static int put_group(hid_t f, const char *name, hid_t gcpl, src *s, hid_t *g)
{
    unsigned k = take(s, 16);
    if (k == 14)
        put_stray_dataset(f, name);
    if (k >= 14)
        return 0;
    *g = H5Gcreate2(f, name, H5P_DEFAULT, gcpl, H5P_DEFAULT);
    return 1;
}

static void put_run(hid_t runs, int r, src *s, expect *x)
{
    switch (take(s, 16)) {
    case 12: /* not there at all (run_order still names it) */
        return;
    case 13:
        put_stray_dataset(runs, run_ids[r]);
        return;
    case 14: /* a soft link: to the first run (an alias), or dangling */
        H5Lcreate_soft(r ? "/runs/F000E000_normal" : "/runs/nowhere", runs, run_ids[r], H5P_DEFAULT, H5P_DEFAULT);
        return;
    default:
        break;
    }
    hid_t g = H5Gcreate2(runs, run_ids[r], H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (g < 0)
        return;
    int bad = strict(put_attr(g, "dial_flexion", 'I', NULL, run_dials[r][0], s));
    bad |= strict(put_attr(g, "dial_extension", 'I', NULL, run_dials[r][1], s));
    bad |= strict(put_attr(g, "cadence", 'S', cadences[r], 0, s));
    bad |= strict(put_attr(g, "cycle_period_s", 'D', NULL, 1.1396, s));
    bad |= strict(put_attr(g, "rate_hz", 'D', NULL, 361.4, s));
    bad |= strict(put_attr(g, "cycles", 'I', NULL, 5, s));
    bad |= strict_optional(put_attr(g, "run_index", 'I', NULL, r, s));
    bad |= strict_optional(put_attr(g, "angles_source", 'S', "winter-natural-knee.csv", 0, s));
    x->run_bad[r] = bad;
    size_t len = 24;
    if (take(s, 8) == 7)
        len = take(s, 64);
    static const char *const cols[4] = {"time", "position_cmd", "cycle", "phase"};
    static const int good[4] = {T_F64, T_F64, T_I32, T_F64};
    static double (*const ord[4])(size_t, size_t) = {o_time, o_pos, o_cycle, o_phase};
    for (int k = 0; k < 4; k++)
        if (take(s, 16) != 15)
            put_column(g, cols[k], s, len, good[k], ord[k]);
    H5Gclose(g);
}

static void build(const char *path, src *s, expect *x)
{
    memset(x, 0, sizeof *x);
    hid_t f = H5Fcreate(path, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    if (f < 0)
        return;
    int made = put_attr(f, "format", 'S', "kneebench", 0, s);
    x->refuse |= strict(made) || made == A_X;
    x->refuse |= strict(put_attr(f, "format_version", 'I', NULL, 1, s));
    put_attr(f, "created", 'S', "2026-01-01T00:00:00Z", 0, s);
    put_attr(f, "software", 'S', "kneebench fuzz", 0, s);
    put_attr(f, "content", 'S', "profiles", 0, s);
    hid_t g;
    if (put_group(f, "geometry", H5P_DEFAULT, s, &g)) {
        x->refuse |= strict(put_attr(g, "ac_m", 'D', NULL, 0.030, s));
        x->refuse |= strict(put_attr(g, "ab_m", 'D', NULL, 0.150, s));
        H5Gclose(g);
    }
    static const int nrs[4] = {2, 3, 1, 0};
    int nr = nrs[take(s, 4)];
    if (put_group(f, "plan", H5P_DEFAULT, s, &g)) {
        x->refuse |= strict(put_attr(g, "floor_deg", 'D', NULL, 0.5, s));
        x->refuse |= strict(put_attr(g, "hold_s", 'D', NULL, 0.5, s));
        x->refuse |= strict(put_attr(g, "rate_hz", 'D', NULL, 361.4, s));
        x->refuse |= strict(put_attr(g, "cycles", 'I', NULL, 5, s));
        put_attr(g, "hold_points", 'I', NULL, 2, s); /* optional: a bad one is ignored */
        put_attr(g, "stance_from_pct", 'D', NULL, 20, s);
        put_attr(g, "stance_to_pct", 'D', NULL, 60, s);
        put_attr(g, "nruns", 'I', NULL, nr, s);
        put_run_order(g, s, nr);
        H5Gclose(g);
    }
    /* Link creation order tracked, as kb_plan_write creates /runs. */
    hid_t gcpl = H5Pcreate(H5P_GROUP_CREATE), runs = -1;
    H5Pset_link_creation_order(gcpl, H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED);
    if (put_group(f, "runs", gcpl, s, &runs) && runs >= 0) {
        for (int r = 0; r < nr; r++)
            put_run(runs, r, s, x);
        H5Gclose(runs);
    }
    H5Pclose(gcpl);
    H5Fclose(f);
}

/* After the build: the file as it is, or cut short, or replaced by bytes that are not
 * HDF5, or removed. */
static void spoil(const char *path, unsigned how, src *s)
{
    if (how == 15) {
        FILE *fp = fopen(path, "r+b");
        if (fp) {
            fseek(fp, 0, SEEK_END);
            long size = ftell(fp);
            fclose(fp);
            if (size > 0 && truncate(path, size * (long)take(s, 256) / 256) != 0)
                abort(); /* the harness's own failure, not the reader's */
        }
    } else if (how == 14) {
        FILE *fp = fopen(path, "wb");
        if (fp) {
            fputs("not an HDF5 file\n", fp);
            fclose(fp);
        }
    } else if (how == 13)
        unlink(path);
}

static char rt_path[4200]; /* kb_plan_write's round trip */
static void rt_cleanup(void) { unlink(rt_path); }

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    kb_fuzz_tmp_init("kb-fuzz-h5plan", ".h5");
    snprintf(rt_path, sizeof rt_path, "%s.rt.h5", kb_fuzz_path);
    atexit(rt_cleanup);
    H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
    return 0;
}

static int dbg;

static void say(const char *what, int rc)
{
    if (dbg)
        fprintf(stderr, "%s: %s\n", what, rc == KB_OK ? "ok" : kb_strerror(rc));
}

#define TERMINATED(a) (memchr((a), 0, sizeof(a)) != NULL)

/* What every accepted plan (whole or index) promises. */
static void check_accepted(const kb_plan *p, int samples)
{
    KB_FUZZ_ASSERT(p != NULL);
    KB_FUZZ_ASSERT(kb_geometry_check(&p->geom) == KB_OK);
    KB_FUZZ_ASSERT(p->nruns == 0 || p->runs != NULL);
    KB_FUZZ_ASSERT(samples ? p->source == NULL : p->source != NULL && !strcmp(p->source, kb_fuzz_path));
    for (size_t i = 0; i < p->nruns; i++) {
        const kb_plan_run *r = &p->runs[i];
        KB_FUZZ_ASSERT(TERMINATED(r->id) && TERMINATED(r->cadence) && TERMINATED(r->angles_source));
        KB_FUZZ_ASSERT(r->id[0] != '\0');
        for (size_t j = 0; j < i; j++)
            KB_FUZZ_ASSERT(strcmp(p->runs[j].id, r->id) != 0);
        KB_FUZZ_ASSERT(r->run_index == (int)i);
        KB_FUZZ_ASSERT(isfinite(r->rate_hz) && r->rate_hz > 0);
        KB_FUZZ_ASSERT(r->n <= KB_H5_MAX_LEN);
        if (!samples) {
            KB_FUZZ_ASSERT(!r->time && !r->position_cmd && !r->phase && !r->cycle);
            continue;
        }
        KB_FUZZ_ASSERT(r->time && r->position_cmd && r->phase && r->cycle);
        long c = 0;
        for (size_t k = 0; k < r->n; k++) { /* touches every element: ASan sees short arrays */
            KB_FUZZ_ASSERT(isfinite(r->time[k]) && isfinite(r->position_cmd[k]) && isfinite(r->phase[k]));
            c += r->cycle[k];
        }
        (void)c;
    }
}

/* Nothing the builder made wrong on purpose was accepted. A run is recognised by its
 * id (a soft-linked run reads its target's attributes: not checked). */
static void check_expected(const kb_plan *p, const expect *x)
{
    KB_FUZZ_ASSERT(!x->refuse);
    for (size_t i = 0; i < p->nruns; i++)
        for (int r = 0; r < 3; r++)
            if (!strcmp(p->runs[i].id, run_ids[r]))
                KB_FUZZ_ASSERT(!x->run_bad[r]);
}

/* Everything but the samples is the same in a and b. */
static void check_same_index(const kb_plan *a, const kb_plan *b)
{
    KB_FUZZ_ASSERT(a->nruns == b->nruns);
    KB_FUZZ_ASSERT(!memcmp(&a->geom, &b->geom, sizeof a->geom));
    KB_FUZZ_ASSERT(!memcmp(&a->floor_deg, &b->floor_deg, sizeof a->floor_deg) &&
                   !memcmp(&a->hold_s, &b->hold_s, sizeof a->hold_s) &&
                   !memcmp(&a->rate_hz, &b->rate_hz, sizeof a->rate_hz) && a->cycles == b->cycles &&
                   a->hold_points == b->hold_points &&
                   !memcmp(&a->stance_from_pct, &b->stance_from_pct, sizeof a->stance_from_pct) &&
                   !memcmp(&a->stance_to_pct, &b->stance_to_pct, sizeof a->stance_to_pct));
    for (size_t i = 0; i < a->nruns; i++) {
        const kb_plan_run *x = &a->runs[i], *y = &b->runs[i];
        KB_FUZZ_ASSERT(!strcmp(x->id, y->id) && !strcmp(x->cadence, y->cadence) &&
                       !strcmp(x->angles_source, y->angles_source));
        KB_FUZZ_ASSERT(x->dial_flexion == y->dial_flexion && x->dial_extension == y->dial_extension &&
                       x->cycles == y->cycles && x->run_index == y->run_index && x->n == y->n);
        KB_FUZZ_ASSERT(x->rate_hz == y->rate_hz && !memcmp(&x->cycle_period_s, &y->cycle_period_s, sizeof(double)));
    }
}

static void check_same_samples(const kb_plan_run *x, const kb_plan_run *y)
{
    KB_FUZZ_ASSERT(x->n == y->n);
    KB_FUZZ_ASSERT(!memcmp(x->time, y->time, x->n * sizeof *x->time) &&
                   !memcmp(x->position_cmd, y->position_cmd, x->n * sizeof *x->position_cmd) &&
                   !memcmp(x->phase, y->phase, x->n * sizeof *x->phase) &&
                   !memcmp(x->cycle, y->cycle, x->n * sizeof *x->cycle));
}

/* The reader accepts nothing its writer refuses: write the plan read and read it again. */
static void check_round_trip(const kb_plan *p)
{
    int rc = kb_plan_write(rt_path, p);
    say("round trip: write", rc);
    KB_FUZZ_ASSERT(rc == KB_OK);
    kb_plan *q = NULL;
    rc = kb_plan_read(rt_path, &q);
    say("round trip: read", rc);
    KB_FUZZ_ASSERT(rc == KB_OK);
    check_same_index(p, q);
    for (size_t i = 0; i < p->nruns; i++)
        check_same_samples(&p->runs[i], &q->runs[i]);
    kb_plan_free(q);
    unlink(rt_path);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    src s = {data, size};
    expect x, x2;
    dbg = getenv("KB_FUZZ_DEBUG") != NULL;
    unlink(kb_fuzz_path); /* a new inode for every file (kb_fuzz.h) */
    build(kb_fuzz_path, &s, &x);
    KB_FUZZ_ASSERT(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL) == 0);
    spoil(kb_fuzz_path, take(&s, 16), &s);

    kb_plan *whole = NULL, *index = NULL;
    int rc_w = kb_plan_read(kb_fuzz_path, &whole);
    say("kb_plan_read", rc_w);
    if (rc_w != KB_OK)
        KB_FUZZ_ASSERT(whole == NULL);
    else {
        check_accepted(whole, 1);
        check_expected(whole, &x);
        for (size_t i = 0; i < whole->nruns; i++) { /* a whole plan does not unload */
            const double *t = whole->runs[i].time;
            kb_plan_unload_run(whole, i);
            KB_FUZZ_ASSERT(whole->runs[i].time == t);
            KB_FUZZ_ASSERT(kb_plan_load_run(whole, i) == KB_OK && whole->runs[i].time == t);
        }
    }
    KB_FUZZ_ASSERT(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL) == 0);

    int rc_i = kb_plan_read_index(kb_fuzz_path, &index);
    say("kb_plan_read_index", rc_i);
    int oom = rc_w == KB_ENOMEM || rc_i == KB_ENOMEM;
    if (rc_i != KB_OK) {
        KB_FUZZ_ASSERT(index == NULL);
        KB_FUZZ_ASSERT(rc_w != KB_OK || oom); /* the index checks a subset of the whole read's */
    } else {
        check_accepted(index, 0);
        check_expected(index, &x);
        if (rc_w == KB_OK)
            check_same_index(whole, index);
        /* Between index and loads: 0..4 the same file, 5 removed, 6 cut short, 7 a new
         * file built from the rest of the input (a plan replaced mid-campaign). */
        unsigned then = take(&s, 8);
        if (then == 5)
            unlink(kb_fuzz_path);
        else if (then == 6)
            spoil(kb_fuzz_path, 15, &s);
        else if (then == 7) {
            unlink(kb_fuzz_path);
            build(kb_fuzz_path, &s, &x2);
            KB_FUZZ_ASSERT(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL) == 0);
        }
        int all_loaded = 1;
        for (size_t i = 0; i < index->nruns; i++) {
            kb_plan_run *r = &index->runs[i];
            size_t n = r->n;
            int dflex = r->dial_flexion, dext = r->dial_extension;
            double rate = r->rate_hz;
            int rc = kb_plan_load_run(index, i);
            if (dbg) {
                char what[96];
                snprintf(what, sizeof what, "load %s", r->id);
                say(what, rc);
            }
            KB_FUZZ_ASSERT(r->n == n && r->dial_flexion == dflex && r->dial_extension == dext && r->rate_hz == rate);
            if (then == 5)
                KB_FUZZ_ASSERT(rc == KB_ENOENT);
            if (rc != KB_OK) {
                all_loaded = 0;
                KB_FUZZ_ASSERT(!r->time && !r->position_cmd && !r->phase && !r->cycle);
                /* The same file, read whole without complaint: every run must load. */
                KB_FUZZ_ASSERT(then >= 5 || rc_w != KB_OK || rc == KB_ENOMEM);
                continue;
            }
            KB_FUZZ_ASSERT(r->time && r->position_cmd && r->phase && r->cycle);
            for (size_t k = 0; k < r->n; k++)
                KB_FUZZ_ASSERT(isfinite(r->time[k]) && isfinite(r->position_cmd[k]) && isfinite(r->phase[k]));
            if (then < 5 && rc_w == KB_OK)
                check_same_samples(&whole->runs[i], r);
            const double *t = r->time;
            KB_FUZZ_ASSERT(kb_plan_load_run(index, i) == KB_OK && r->time == t); /* loaded: a no-op */
            kb_plan_unload_run(index, i);
            KB_FUZZ_ASSERT(!r->time && !r->position_cmd && !r->phase && !r->cycle && r->n == n);
        }
        if (then < 5 && rc_w != KB_OK && !oom)
            KB_FUZZ_ASSERT(!all_loaded); /* the whole read refused something a load must refuse */
        kb_plan_free(index);
    }
    KB_FUZZ_ASSERT(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL) == 0);
    if (rc_w == KB_OK) {
        check_round_trip(whole);
        kb_plan_free(whole);
    }
    KB_FUZZ_ASSERT(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL) == 0);
    return 0;
}
