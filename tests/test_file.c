/* Campaign file format (SPEC §5): write/read round trip, run order, and every
 * malformed-file case a reader must refuse with a message naming run and dataset.
 *
 * Also a helper for tests/file_interop.sh: `test_file --write PATH` writes a small
 * campaign for h5py to check; `test_file --read PATH` reads a file h5py wrote. */
#include "kb_error.h"
#include "kb_file.h"
#include "kb_test.h"

#include <hdf5.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static kb_run *make_run(const char *cadence, size_t n)
{
    kb_run *r = kb_run_new(n, 1);
    kb_run_id(r->info.id, sizeof r->info.id, 90, 180, cadence);
    r->info.dial_flexion = 90;
    r->info.dial_extension = 180;
    snprintf(r->info.cadence, sizeof r->info.cadence, "%s", cadence);
    r->info.cycle_period_s = 1.1396;
    r->info.rate_hz = 361.4;
    r->info.cycles = 5;
    for (size_t i = 0; i < n; i++) {
        r->time[i] = i / 361.4;
        r->position_cmd[i] = 1e-3 * sin(i * 0.01);
        r->position[i] = r->position_cmd[i] + 1e-6;
        r->force[i] = 100.0 * cos(i * 0.02);
        r->phase[i] = (i % 100) / 100.0;
        r->cycle[i] = (int32_t)(i / 100) - 1;
        r->flags[i] = (uint16_t)(i % 7 == 0 ? KB_FLAG_LATE : 0);
        r->host_time[i] = 1000.0 + r->time[i];
    }
    return r;
}

static char *tmp_path(const char *name)
{
    static char buf[4][512];
    static int k;
    const char *dir = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
    k = (k + 1) % 4;
    snprintf(buf[k], sizeof buf[k], "%s/%s", dir, name);
    return buf[k];
}

/* Write a good file, then damage one run with raw HDF5 and check the reader's
 * verdict: status and a message naming the run and the dataset or attribute. */
static void check_damage(const char *label, void (*damage)(hid_t g), int want, const char *needle)
{
    char *path = tmp_path("damaged.h5");
    kb_geometry geom = kb_geometry_default();
    kb_file *f;
    kb_run *r = make_run("normal", 50), *back = NULL;
    kb_file_create(path, &geom, &f);
    kb_file_write_run(f, r);
    kb_file_close(f);
    kb_run_free(r);

    hid_t fid = H5Fopen(path, H5F_ACC_RDWR, H5P_DEFAULT);
    hid_t g = H5Gopen2(fid, "runs/F090E180_normal", H5P_DEFAULT);
    damage(g);
    H5Gclose(g);
    H5Fclose(fid);

    int rc = kb_file_open(path, 0, &f);
    KB_CHECK(rc == KB_OK, "%s: open: %s", label, kb_strerror(rc));
    if (rc)
        return;
    rc = kb_file_read_run(f, "F090E180_normal", &back);
    const char *msg = kb_strerror(rc);
    KB_CHECK(rc == want, "%s: status %d want %d (%s)", label, rc, want, msg);
    if (want != KB_OK)
        KB_CHECK(strstr(msg, "F090E180_normal") && strstr(msg, needle), "%s: message names run and '%s': %s",
                 label, needle, msg);
    kb_run_free(back);
    kb_file_close(f);
}

static void replace_f64(hid_t g, const char *name, size_t n, double value)
{
    H5Ldelete(g, name, H5P_DEFAULT);
    hsize_t d[1] = {n};
    hid_t s = H5Screate_simple(1, d, NULL);
    hid_t ds = H5Dcreate2(g, name, H5T_IEEE_F64LE, s, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    double *v = malloc((n ? n : 1) * sizeof *v);
    for (size_t i = 0; i < n; i++) v[i] = i / 361.4;
    if (n > 10) v[10] = value;
    if (n) H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v);
    free(v);
    H5Dclose(ds);
    H5Sclose(s);
}

static void dmg_missing_force(hid_t g) { H5Ldelete(g, "force", H5P_DEFAULT); }
static void dmg_short_force(hid_t g) { replace_f64(g, "force", 49, 0); }
static void dmg_nan_force(hid_t g) { replace_f64(g, "force", 50, NAN); }
static void dmg_empty(hid_t g)
{
    static const char *const names[] = {"time", "position_cmd", "position", "force", "phase"};
    for (int k = 0; k < 5; k++) replace_f64(g, names[k], 0, 0);
    const char *ints[] = {"cycle", "flags"};
    for (int k = 0; k < 2; k++) {
        H5Ldelete(g, ints[k], H5P_DEFAULT);
        hsize_t d[1] = {0};
        hid_t s = H5Screate_simple(1, d, NULL);
        H5Dclose(H5Dcreate2(g, ints[k], H5T_STD_I32LE, s, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT));
        H5Sclose(s);
    }
    H5Ldelete(g, "host_time", H5P_DEFAULT);
}
static void dmg_string_force(hid_t g)
{
    H5Ldelete(g, "force", H5P_DEFAULT);
    hsize_t d[1] = {50};
    hid_t s = H5Screate_simple(1, d, NULL);
    hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, 8);
    H5Dclose(H5Dcreate2(g, "force", t, s, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT));
    H5Tclose(t);
    H5Sclose(s);
}
static void dmg_int_time(hid_t g)
{
    H5Ldelete(g, "time", H5P_DEFAULT);
    hsize_t d[1] = {50};
    hid_t s = H5Screate_simple(1, d, NULL);
    H5Dclose(H5Dcreate2(g, "time", H5T_STD_I32LE, s, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT));
    H5Sclose(s);
}
static void dmg_2d_position(hid_t g)
{
    H5Ldelete(g, "position", H5P_DEFAULT);
    hsize_t d[2] = {25, 2};
    hid_t s = H5Screate_simple(2, d, NULL);
    H5Dclose(H5Dcreate2(g, "position", H5T_IEEE_F64LE, s, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT));
    H5Sclose(s);
}
static void dmg_no_cadence(hid_t g) { H5Adelete(g, "cadence"); }
static void dmg_string_rate(hid_t g)
{
    H5Adelete(g, "rate_hz");
    hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, 6);
    hid_t s = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2(g, "rate_hz", t, s, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, t, "361.4");
    H5Aclose(a);
    H5Sclose(s);
    H5Tclose(t);
}
/* A fixed-length string attribute (MATLAB and older tools write these) must be read. */
static void dmg_fixed_cadence(hid_t g)
{
    H5Adelete(g, "cadence");
    hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, 6);
    H5Tset_strpad(t, H5T_STR_NULLPAD);
    hid_t s = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2(g, "cadence", t, s, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, t, "normal");
    H5Aclose(a);
    H5Sclose(s);
    H5Tclose(t);
}

/* A cadence that clears the screen and retitles the window (issue 20): not a name. */
static void dmg_osc_cadence(hid_t g)
{
    H5Adelete(g, "cadence");
    hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, H5T_VARIABLE);
    hid_t s = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2(g, "cadence", t, s, H5P_DEFAULT, H5P_DEFAULT);
    const char *v = "slow\x1b]0;pwned\x07";
    H5Awrite(a, t, &v);
    H5Aclose(a);
    H5Sclose(s);
    H5Tclose(t);
}

/* The writer refuses what its reader would (kb_names.h): legend: run id, cadence, want. */
static void test_write_names(void)
{
    static const struct {
        const char *id, *cadence;
        int want;
    } rows[] = {
        {"O-ring_5bar_a", "normal", KB_OK}, {"a,b", "normal", KB_EFORMAT}, {"-x", "normal", KB_EFORMAT},
        {"x\x1b[2J", "normal", KB_EFORMAT}, {"ok", "a b", KB_EFORMAT},     {"ok2", "", KB_EFORMAT},
    };
    kb_geometry geom = kb_geometry_default();
    kb_file *f = NULL;
    int rc = kb_file_create(tmp_path("names.h5"), &geom, &f);
    KB_CHECK(rc == KB_OK, "create: %s", kb_strerror(rc));
    for (size_t i = 0; f && i < sizeof rows / sizeof rows[0]; i++) {
        kb_run *r = make_run("normal", 10);
        snprintf(r->info.id, sizeof r->info.id, "%s", rows[i].id);
        snprintf(r->info.cadence, sizeof r->info.cadence, "%s", rows[i].cadence);
        rc = kb_file_write_run(f, r);
        KB_CHECK(rc == rows[i].want, "write run %zu: status %d, want %d (%s)", i, rc, rows[i].want, kb_strerror(rc));
        kb_run_free(r);
    }
    KB_CHECK(f && kb_file_nruns(f) == 1, "only the good run was written");
    kb_file_close(f);
}

static int write_mode(const char *path)
{
    kb_geometry geom = {0.031, 0.152};
    kb_file *f;
    int rc = kb_file_create(path, &geom, &f);
    if (rc) { fprintf(stderr, "%s\n", kb_strerror(rc)); return 1; }
    const char *cad[] = {"slow", "normal", "fast"};
    for (int k = 0; k < 3; k++) {
        kb_run *r = make_run(cad[k], 200 + 10 * k);
        if ((rc = kb_file_write_run(f, r))) { fprintf(stderr, "%s\n", kb_strerror(rc)); return 1; }
        kb_run_free(r);
    }
    kb_file_close(f);
    return 0;
}

/* Print what we read from a file another tool wrote, for the script to compare. */
static int read_mode(const char *path)
{
    kb_file *f;
    int rc = kb_file_open(path, 0, &f);
    if (rc) { printf("error: %s\n", kb_strerror(rc)); return 3; }
    kb_geometry g;
    kb_file_geometry(f, &g);
    printf("geometry %.6g %.6g\n", g.ac, g.ab);
    for (size_t i = 0; i < kb_file_nruns(f); i++) {
        kb_run *r;
        rc = kb_file_read_run(f, kb_file_run_name(f, i), &r);
        if (rc) { printf("error: %s\n", kb_strerror(rc)); kb_file_close(f); return 3; }
        double fs = 0;
        for (size_t k = 0; k < r->n; k++) fs += r->force[k];
        printf("run %s n=%zu F=%d E=%d cadence=%s status=%s cycles=%d rate=%.6g sumF=%.9g\n", r->info.id, r->n,
               r->info.dial_flexion, r->info.dial_extension, r->info.cadence, r->info.status, r->info.cycles,
               r->info.rate_hz, fs);
        kb_run_free(r);
    }
    kb_file_close(f);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc == 3 && !strcmp(argv[1], "--write")) return write_mode(argv[2]);
    if (argc == 3 && !strcmp(argv[1], "--read")) return read_mode(argv[2]);

    char *path = tmp_path("campaign.h5");
    kb_geometry geom = kb_geometry_default();
    kb_file *f;
    int rc = kb_file_create(path, &geom, &f);
    KB_CHECK(rc == KB_OK, "create: %s", kb_strerror(rc));
    /* Written in an order that is not alphabetical: the reader must keep it. */
    const char *cad[] = {"slow", "normal", "fast"};
    kb_run *runs[3];
    for (int k = 0; k < 3; k++) {
        runs[k] = make_run(cad[k], 300 + k);
        rc = kb_file_write_run(f, runs[k]);
        KB_CHECK(rc == KB_OK, "write %s: %s", cad[k], kb_strerror(rc));
    }
    KB_CHECK(kb_file_write_run(f, runs[0]) == KB_EINVAL, "duplicate run refused");
    kb_file_close(f);

    rc = kb_file_open(path, 0, &f);
    KB_CHECK(rc == KB_OK, "open: %s", kb_strerror(rc));
    kb_geometry g2;
    kb_file_geometry(f, &g2);
    KB_CHECK_CLOSE(g2.ac, geom.ac, 0, "geometry ac");
    KB_CHECK_CLOSE(g2.ab, geom.ab, 0, "geometry ab");
    KB_CHECK(kb_file_nruns(f) == 3, "3 runs (%zu)", kb_file_nruns(f));
    for (int k = 0; k < 3 && k < (int)kb_file_nruns(f); k++) {
        KB_CHECK(!strcmp(kb_file_run_name(f, k), runs[k]->info.id), "run order %d: %s", k, kb_file_run_name(f, k));
        kb_run *b;
        rc = kb_file_read_run(f, runs[k]->info.id, &b);
        KB_CHECK(rc == KB_OK, "read: %s", kb_strerror(rc));
        if (rc) continue;
        KB_CHECK(b->n == runs[k]->n, "length");
        int same = !memcmp(b->force, runs[k]->force, b->n * sizeof(double)) &&
                   !memcmp(b->position, runs[k]->position, b->n * sizeof(double)) &&
                   !memcmp(b->cycle, runs[k]->cycle, b->n * sizeof(int32_t)) &&
                   !memcmp(b->flags, runs[k]->flags, b->n * sizeof(uint16_t)) && b->host_time &&
                   !memcmp(b->host_time, runs[k]->host_time, b->n * sizeof(double));
        KB_CHECK(same, "datasets round trip bit-exact");
        KB_CHECK(b->info.dial_flexion == 90 && b->info.dial_extension == 180 && b->info.cycles == 5,
                 "integer attributes");
        KB_CHECK(!strcmp(b->info.cadence, cad[k]) && !strcmp(b->info.status, "complete"), "string attributes");
        KB_CHECK_CLOSE(b->info.rate_hz, 361.4, 0, "rate");
        kb_run_free(b);
    }
    kb_run *none;
    rc = kb_file_read_run(f, "F000E000_normal", &none);
    KB_CHECK(rc == KB_ENOENT && strstr(kb_strerror(rc), "F000E000_normal"), "missing run: %s", kb_strerror(rc));
    kb_file_close(f);
    for (int k = 0; k < 3; k++) kb_run_free(runs[k]);

    check_damage("missing dataset", dmg_missing_force, KB_ENOENT, "force");
    check_damage("unequal length", dmg_short_force, KB_EFORMAT, "force");
    check_damage("NaN", dmg_nan_force, KB_EFORMAT, "force");
    check_damage("empty run", dmg_empty, KB_EFORMAT, "empty");
    check_damage("string dataset", dmg_string_force, KB_EFORMAT, "force");
    check_damage("integer time", dmg_int_time, KB_EFORMAT, "time");
    check_damage("2-D dataset", dmg_2d_position, KB_EFORMAT, "position");
    check_damage("missing attribute", dmg_no_cadence, KB_ENOENT, "cadence");
    check_damage("string number", dmg_string_rate, KB_EFORMAT, "rate_hz");
    check_damage("fixed-length string is fine", dmg_fixed_cadence, KB_OK, "");
    check_damage("cadence with escape sequences", dmg_osc_cadence, KB_EFORMAT, "'\\x1b' at position 5");
    test_write_names();

    /* Not a campaign file at all. */
    char *junk = tmp_path("junk.h5");
    FILE *j = fopen(junk, "w");
    fputs("time,force\n1,2\n", j);
    fclose(j);
    rc = kb_file_open(junk, 0, &f);
    KB_CHECK(rc == KB_EFORMAT && strstr(kb_strerror(rc), "not an HDF5 file"), "junk: %s", kb_strerror(rc));
    rc = kb_file_open(tmp_path("does-not-exist.h5"), 0, &f);
    KB_CHECK(rc == KB_ENOENT, "missing file: %s", kb_strerror(rc));
    hid_t fid = H5Fcreate(junk, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    H5Fclose(fid);
    rc = kb_file_open(junk, 0, &f);
    KB_CHECK(rc == KB_ENOENT && strstr(kb_strerror(rc), "format"), "HDF5 but not ours: %s", kb_strerror(rc));
    /* A campaign cut in half (a copy interrupted, a disk that filled): bad input data. */
    {
        FILE *in = fopen(tmp_path("campaign.h5"), "rb"), *out = fopen(junk, "wb");
        char buf[65536];
        KB_CHECK(in && out, "test files open");
        if (!in || !out)
            return kb_test_done("test_file");
        fseek(in, 0, SEEK_END);
        long half = ftell(in) / 2;
        fseek(in, 0, SEEK_SET);
        for (long left = half; left > 0;) {
            size_t k = fread(buf, 1, left < (long)sizeof buf ? (size_t)left : sizeof buf, in);
            if (!k) break;
            fwrite(buf, 1, k, out);
            left -= (long)k;
        }
        fclose(in);
        fclose(out);
        rc = kb_file_open(junk, 0, &f);
        KB_CHECK(rc == KB_EFORMAT && strstr(kb_strerror(rc), "truncated"), "truncated file: %s", kb_strerror(rc));
    }
    kb_geometry bad = {0.2, 0.1};
    rc = kb_file_create(junk, &bad, &f);
    KB_CHECK(rc == KB_ERANGE, "bad geometry refused");
    rc = kb_file_create("/proc/kneebench/x.h5", &geom, &f);
    KB_CHECK(rc == KB_EIO && strstr(kb_strerror(rc), "/proc/kneebench/x.h5"), "unwritable: %s", kb_strerror(rc));
    return kb_test_done("test_file");
}
