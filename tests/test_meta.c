/* test_meta — kb_meta (specimen/test metadata) and kb_prov (provenance), one row per
 * case in the tables below:
 *  - kb_meta_set: which key goes to which section, which values are refused and why;
 *  - write/read round trip through a real HDF5 file (numbers stay numbers, order kept),
 *    an absent group reads as empty, the physical bounds;
 *  - kb_config_read_meta on a config with specimen/test groups and a bad line;
 *  - kb_prov: the hash changes with one sample and with the run order, not with a
 *    rewrite of the same values; kb_prov_check names a missing run. */
#include <hdf5.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kb_config.h"
#include "kb_error.h"
#include "kb_file.h"
#include "kb_meta.h"
#include "kb_prov.h"
#include "kb_test.h"

static void test_set(void)
{
    /* legend: section given, key, value, expected status, expected section, expected stored value */
    static const struct {
        const char *sec, *key, *value;
        int rc;
        const char *want_sec, *want;
    } rows[] = {
        {NULL, "serial", "SNS-0042", KB_OK, "specimen", "SNS-0042"},
        {"", "operator", "J. Doe", KB_OK, "test", "J. Doe"},
        {NULL, "moving_mass_kg", "0.35", KB_OK, "specimen", "0.34999999999999998"},
        {NULL, "moving_mass_kg", "heavy", KB_EFORMAT, NULL, NULL},
        {NULL, "stroke_m", "inf", KB_EFORMAT, NULL, NULL},
        {"test", "serial", "x", KB_EINVAL, NULL, NULL},      /* a known key in the wrong section */
        {NULL, "humidity_pct", "40", KB_OK, "test", "40"},   /* free key: text */
        {"specimen", "paint", "red", KB_OK, "specimen", "red"},
        {NULL, "9lives", "x", KB_EINVAL, NULL, NULL},        /* must start with a letter */
        {NULL, "a b", "x", KB_EINVAL, NULL, NULL},
        {"lab", "x", "x", KB_EINVAL, NULL, NULL},           /* no such section */
    };
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        kb_meta *m = kb_meta_new();
        int rc = kb_meta_set(m, rows[i].sec, rows[i].key, rows[i].value);
        KB_CHECK(rc == rows[i].rc, "row %zu (%s=%s): status %d, want %d (%s)", i, rows[i].key, rows[i].value, rc,
                 rows[i].rc, kb_strerror(rc));
        if (rc == KB_OK && rows[i].want) {
            const char *v = kb_meta_get(m, rows[i].want_sec, rows[i].key);
            KB_CHECK(v && !strcmp(v, rows[i].want), "row %zu: stored '%s', want '%s'", i, v ? v : "(none)",
                     rows[i].want);
        }
        if (rc)
            KB_CHECK(strstr(kb_strerror(rc), rows[i].key) != NULL, "row %zu: message names the key: %s", i,
                     kb_strerror(rc));
        kb_meta_free(m);
    }
    kb_meta *m = kb_meta_new();
    KB_CHECK(kb_meta_set_kv(m, "specimen.colour=blue") == KB_OK && kb_meta_get(m, "specimen", "colour"),
             "SECTION.KEY=VALUE");
    KB_CHECK(kb_meta_set_kv(m, "a.b=c") == KB_OK && kb_meta_get(m, "test", "a.b"), "a dot inside a free key");
    KB_CHECK(kb_meta_set_kv(m, "novalue") == KB_EINVAL, "no '='");
    kb_meta_free(m);
}

static void test_roundtrip(const char *dir)
{
    char path[512];
    snprintf(path, sizeof path, "%s/test_meta.h5", dir);
    kb_geometry g = kb_geometry_default();
    kb_file *f;
    KB_CHECK(kb_file_create(path, &g, &f) == KB_OK, "create");
    kb_meta *m = kb_meta_new(), *back = NULL;
    double mm, st;
    KB_CHECK(kb_meta_read(kb_file_hid(f), &back) == KB_OK && kb_meta_count(back) == 0, "no /metadata: empty");
    kb_meta_free(back);
    KB_CHECK(kb_meta_physical_bounds(kb_file_hid(f), &mm, &st) == KB_OK && isnan(mm) && isnan(st),
             "no bounds: NaN");
    kb_meta_set(m, NULL, "serial", "A1");
    kb_meta_set(m, NULL, "stroke_m", "0.023");
    kb_meta_set(m, NULL, "moving_mass_kg", "0.35");
    kb_meta_set(m, NULL, "notes", "first <test> & \"quoted\"");
    KB_CHECK(kb_meta_write(kb_file_hid(f), m) == KB_OK, "write");
    KB_CHECK(kb_meta_read(kb_file_hid(f), &back) == KB_OK, "read");
    KB_CHECK(back && kb_meta_count(back) == 4, "4 keys back, got %zu", back ? kb_meta_count(back) : 0);
    KB_CHECK(back && !strcmp(kb_meta_key(back, 0), "serial") && !strcmp(kb_meta_key(back, 1), "stroke_m"),
             "creation order kept");
    KB_CHECK(back && kb_meta_entry_type(back, 1) == KB_META_NUMBER, "a number stays a number");
    KB_CHECK(back && !strcmp(kb_meta_get(back, NULL, "notes"), "first <test> & \"quoted\""), "text as written");
    kb_meta_free(back);
    KB_CHECK(kb_meta_physical_bounds(kb_file_hid(f), &mm, &st) == KB_OK, "bounds");
    KB_CHECK_CLOSE(mm, 0.35, 0, "moving_mass_kg");
    KB_CHECK_CLOSE(st, 0.023, 0, "stroke_m");
    /* the attribute itself, as h5py would see it */
    hid_t gs = H5Gopen2((hid_t)kb_file_hid(f), "metadata/specimen", H5P_DEFAULT);
    double raw = 0;
    hid_t a = H5Aopen(gs, "stroke_m", H5P_DEFAULT);
    H5Aread(a, H5T_NATIVE_DOUBLE, &raw);
    KB_CHECK(H5Tget_class(H5Aget_type(a)) == H5T_FLOAT && raw == 0.023, "stroke_m stored as float64");
    H5Aclose(a);
    H5Gclose(gs);
    kb_meta_free(m);
    kb_file_close(f);
    remove(path);
}

static void test_config(const char *dir)
{
    char path[512];
    snprintf(path, sizeof path, "%s/test_meta.conf", dir);
    FILE *c = fopen(path, "w");
    fputs("rate_hz = 361.4;\nspecimen = {\n  serial = \"S1\";\n  moving_mass_kg = 0.4;\n  count = 3;\n};\n"
          "test = { operator = \"me\"; };\n",
          c);
    fclose(c);
    kb_config cfg;
    kb_config_defaults(&cfg);
    KB_CHECK(kb_config_read(path, &cfg) == KB_OK, "the daemon's config reader accepts the groups: %s",
             kb_strerror(KB_EFORMAT));
    kb_meta *m = kb_meta_new();
    int rc = kb_config_read_meta(path, m);
    KB_CHECK(rc == KB_OK && kb_meta_count(m) == 4, "4 keys from the config (%s)", kb_strerror(rc));
    KB_CHECK(kb_meta_get(m, "specimen", "count") && !strcmp(kb_meta_get(m, "specimen", "count"), "3"),
             "an integer free key as text");
    kb_meta_free(m);
    c = fopen(path, "w");
    fputs("specimen = {\n  serial = \"S1\";\n  stroke_m = \"long\";\n};\n", c);
    fclose(c);
    m = kb_meta_new();
    rc = kb_config_read_meta(path, m);
    KB_CHECK(rc == KB_EFORMAT && strstr(kb_strerror(rc), ":3:") && strstr(kb_strerror(rc), "stroke_m"),
             "a bad value names line 3 and the key: %s", kb_strerror(rc));
    kb_meta_free(m);
    remove(path);
}

static kb_run *small_run(const char *id, double bump)
{
    kb_run *r = kb_run_new(50, 0);
    snprintf(r->info.id, sizeof r->info.id, "%s", id);
    snprintf(r->info.cadence, sizeof r->info.cadence, "normal");
    snprintf(r->info.started, sizeof r->info.started, "2026-12-16T00:00:00Z");
    r->info.rate_hz = 100;
    r->info.cycle_period_s = 0.5;
    for (size_t i = 0; i < r->n; i++) {
        r->time[i] = i * 0.01;
        r->position[i] = r->position_cmd[i] = 1e-3 * sin((double)i);
        r->force[i] = 10 * cos((double)i) + (i == 7 ? bump : 0);
    }
    return r;
}

static void test_prov(const char *dir)
{
    char path[512], h1[KB_PROV_HEX], h2[KB_PROV_HEX], h3[KB_PROV_HEX], why[256];
    snprintf(path, sizeof path, "%s/test_prov.h5", dir);
    kb_geometry g = kb_geometry_default();
    kb_file *f;
    kb_file_create(path, &g, &f);
    kb_run *a = small_run("a", 0), *b = small_run("b", 0);
    kb_file_write_run(f, a);
    kb_file_write_run(f, b);
    const char *ab[] = {"a", "b"}, *ba[] = {"b", "a"};
    KB_CHECK(kb_prov_hash_runs(f, ab, 2, h1) == KB_OK && strlen(h1) == 64, "hash");
    KB_CHECK(kb_prov_hash_runs(f, ba, 2, h2) == KB_OK && strcmp(h1, h2), "run order matters");
    kb_prov p;
    char *argv[] = {"kneebench-identify", "--save", "my file.h5"};
    KB_CHECK(kb_prov_init(&p, f, ab, 2, 3, argv) == KB_OK, "init");
    KB_CHECK(!strcmp(p.command_line, "kneebench-identify --save 'my file.h5'"), "command line quoted: %s",
             p.command_line);
    KB_CHECK(!strcmp(p.data_runs, "a,b") && !strcmp(p.data_sha256, h1), "runs and hash");
    int same = 0;
    KB_CHECK(kb_prov_check(f, &p, &same, why, sizeof why) == KB_OK && same, "fresh: matches");
    kb_file_close(f);
    /* Rewrite run b with one sample changed. */
    kb_file_create(path, &g, &f);
    kb_run *b2 = small_run("b", 0.5);
    kb_file_write_run(f, a);
    kb_file_write_run(f, b2);
    KB_CHECK(kb_prov_check(f, &p, &same, why, sizeof why) == KB_OK && !same && strstr(why, "changed"),
             "one sample changed: flagged (%s)", why);
    kb_file_close(f);
    /* The same values written again: the same hash. */
    kb_file_create(path, &g, &f);
    kb_file_write_run(f, a);
    kb_file_write_run(f, b);
    KB_CHECK(kb_prov_hash_runs(f, ab, 2, h3) == KB_OK && !strcmp(h1, h3), "same values, same hash");
    kb_file_close(f);
    /* A run gone. */
    kb_file_create(path, &g, &f);
    kb_file_write_run(f, a);
    KB_CHECK(kb_prov_check(f, &p, &same, why, sizeof why) == KB_OK && !same && strstr(why, "run b"),
             "missing run named (%s)", why);
    kb_file_close(f);
    kb_run_free(a);
    kb_run_free(b);
    kb_run_free(b2);
    remove(path);
}

int main(void)
{
    const char *dir = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
    test_set();
    test_roundtrip(dir);
    test_config(dir);
    test_prov(dir);
    return kb_test_done("test_meta");
}
