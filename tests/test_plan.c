/* Plan file (kb_plan): write a plan, read it back, every field equal (bitwise for the
 * sample arrays: HDF5 stores IEEE doubles unchanged); run order preserved even when it
 * is not alphabetical; and the reader refuses broken files with a message naming the
 * file, run and dataset. */
#include "kb_error.h"
#include "kb_plan.h"
#include "kb_test.h"

#include <hdf5.h>
#include <stdio.h>
#include <string.h>

static kb_plan *make_plan(void)
{
    kb_plan *p;
    if (kb_plan_new(3, &p))
        return NULL;
    p->geom.ac = 0.031;
    p->geom.ab = 0.149;
    p->floor_deg = 0.5;
    p->hold_s = 0.5;
    p->rate_hz = 361.4;
    p->cycles = 5;
    p->hold_points = 2;
    p->stance_from_pct = 20;
    p->stance_to_pct = 60;
    /* Deliberately not alphabetical: the reader must keep run order, not name order. */
    const char *cad[3] = {"slow", "fast", "normal"};
    int dial[3][2] = {{180, 0}, {0, 90}, {90, 180}};
    for (int r = 0; r < 3; r++) {
        kb_plan_run *run = &p->runs[r];
        snprintf(run->id, sizeof run->id, "F%03dE%03d_%s", dial[r][0], dial[r][1], cad[r]);
        snprintf(run->cadence, sizeof run->cadence, "%s", cad[r]);
        snprintf(run->angles_source, sizeof run->angles_source, "table-%d.csv", r);
        run->dial_flexion = dial[r][0];
        run->dial_extension = dial[r][1];
        run->cycle_period_s = 1.0 + 0.1 * r;
        run->rate_hz = 361.4;
        run->cycles = 5;
        if (kb_plan_run_alloc(run, 100 + 7 * r))
            return NULL;
        for (size_t i = 0; i < run->n; i++) {
            run->time[i] = i / 361.4;
            run->position_cmd[i] = 1e-3 * sin(0.1 * i + r) + 1e-17 * i;
            run->phase[i] = fmod(i / 50.0, 1.0);
            run->cycle[i] = i < 10 ? -1 : (int32_t)(i / 50);
        }
    }
    return p;
}

static int same_run(const kb_plan_run *a, const kb_plan_run *b)
{
    if (strcmp(a->id, b->id) || strcmp(a->cadence, b->cadence) || strcmp(a->angles_source, b->angles_source) ||
        a->dial_flexion != b->dial_flexion || a->dial_extension != b->dial_extension ||
        a->cycle_period_s != b->cycle_period_s || a->rate_hz != b->rate_hz || a->cycles != b->cycles ||
        a->n != b->n)
        return 0;
    return !memcmp(a->time, b->time, a->n * sizeof *a->time) &&
           !memcmp(a->position_cmd, b->position_cmd, a->n * sizeof *a->position_cmd) &&
           !memcmp(a->phase, b->phase, a->n * sizeof *a->phase) &&
           !memcmp(a->cycle, b->cycle, a->n * sizeof *a->cycle);
}

/* Damage a written file with raw HDF5 calls, then expect kb_plan_read to refuse it
 * with a message containing `want`. */
static void expect_refused(const char *path, const char *what, const char *want)
{
    kb_plan *q = NULL;
    int rc = kb_plan_read(path, &q);
    KB_CHECK(rc != KB_OK, "%s: refused", what);
    KB_CHECK(q == NULL, "%s: no plan returned", what);
    KB_CHECK(strstr(kb_strerror(rc), want) != NULL, "%s: message '%s' names '%s'", what, kb_strerror(rc), want);
    KB_CHECK(strstr(kb_strerror(rc), path) != NULL, "%s: message names the file", what);
}

int main(void)
{
    const char *tmp = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
    char path[512], bad[512];
    snprintf(path, sizeof path, "%s/plan-test.h5", tmp);

    kb_plan *p = make_plan(), *q = NULL;
    KB_CHECK(p != NULL, "plan built");
    if (!p)
        return kb_test_done("test_plan");
    int rc = kb_plan_write(path, p);
    KB_CHECK(rc == KB_OK, "write: %s", kb_strerror(rc));
    rc = kb_plan_read(path, &q);
    KB_CHECK(rc == KB_OK && q, "read: %s", kb_strerror(rc));
    if (q) {
        KB_CHECK(q->geom.ac == p->geom.ac && q->geom.ab == p->geom.ab, "geometry");
        KB_CHECK(q->floor_deg == p->floor_deg && q->hold_s == p->hold_s && q->rate_hz == p->rate_hz &&
                     q->cycles == p->cycles && q->hold_points == p->hold_points &&
                     q->stance_from_pct == p->stance_from_pct && q->stance_to_pct == p->stance_to_pct,
                 "settings");
        KB_CHECK(q->nruns == p->nruns, "run count %zu", q->nruns);
        for (size_t r = 0; r < q->nruns && r < p->nruns; r++) {
            KB_CHECK(same_run(&p->runs[r], &q->runs[r]), "run %zu (%s) round trip", r, p->runs[r].id);
            KB_CHECK(q->runs[r].run_index == (int)r, "run_index %d", q->runs[r].run_index);
        }
        kb_plan_free(q);
        q = NULL;
    }

    /* The index and one run at a time (kneebenchd's way through a plan). */
    rc = kb_plan_read_index(path, &q);
    KB_CHECK(rc == KB_OK && q, "read index: %s", kb_strerror(rc));
    if (q) {
        KB_CHECK(q->nruns == p->nruns, "index: run count %zu", q->nruns);
        for (size_t r = 0; r < q->nruns && r < p->nruns; r++) {
            KB_CHECK(!q->runs[r].position_cmd && !q->runs[r].time && !q->runs[r].phase &&
                         !q->runs[r].cycle, "index: run %zu has no samples", r);
            KB_CHECK(q->runs[r].n == p->runs[r].n && !strcmp(q->runs[r].id, p->runs[r].id),
                     "index: run %zu is %s with %zu samples", r, q->runs[r].id, q->runs[r].n);
        }
        rc = kb_plan_load_run(q, 1);
        KB_CHECK(rc == KB_OK && same_run(&p->runs[1], &q->runs[1]), "loaded run 1 equals what was "
                 "written: %s", kb_strerror(rc));
        KB_CHECK(kb_plan_load_run(q, 1) == KB_OK, "loading it again is a no-op");
        KB_CHECK(!q->runs[0].position_cmd && !q->runs[2].position_cmd, "the others stay unloaded");
        kb_plan_unload_run(q, 1);
        KB_CHECK(!q->runs[1].position_cmd && q->runs[1].n == p->runs[1].n, "unloaded: no samples, n kept");
        /* The file replaced by one whose run 2 is longer: refused, not silently used. */
        kb_plan_run keep = p->runs[2];
        kb_plan_run_alloc(&p->runs[2], keep.n + 3);
        memcpy(p->runs[2].id, keep.id, sizeof keep.id);
        KB_CHECK(kb_plan_write(path, p) == KB_OK, "rewrite with a longer run 2");
        rc = kb_plan_load_run(q, 2);
        KB_CHECK(rc == KB_EFORMAT && strstr(kb_strerror(rc), "changed since"),
                 "a changed run is refused: %s", kb_strerror(rc));
        KB_CHECK(!q->runs[2].position_cmd, "and not loaded");
        free(p->runs[2].time), free(p->runs[2].position_cmd), free(p->runs[2].phase), free(p->runs[2].cycle);
        p->runs[2] = keep;
        KB_CHECK(kb_plan_write(path, p) == KB_OK, "rewrite as before");
        KB_CHECK(kb_plan_load_run(q, 2) == KB_OK && same_run(&p->runs[2], &q->runs[2]), "run 2 loads");
        remove(path);
        rc = kb_plan_load_run(q, 0);
        KB_CHECK(rc == KB_ENOENT && strstr(kb_strerror(rc), path), "file gone: %s", kb_strerror(rc));
        kb_plan_free(q);
        q = NULL;
        KB_CHECK(kb_plan_write(path, p) == KB_OK, "rewrite");
    }

    /* Bad inputs to the writer. */
    p->geom.ac = 0.2;
    KB_CHECK(kb_plan_write(path, p) == KB_ERANGE, "writer refuses ac >= ab");
    p->geom.ac = 0.031;
    snprintf(bad, sizeof bad, "%s/no/such/dir/plan.h5", tmp);
    rc = kb_plan_write(bad, p);
    KB_CHECK(rc == KB_EIO && strstr(kb_strerror(rc), bad), "unwritable path: %s", kb_strerror(rc));
    snprintf(p->runs[1].id, sizeof p->runs[1].id, "%s", p->runs[0].id);
    KB_CHECK(kb_plan_write(path, p) == KB_EINVAL, "writer refuses duplicate ids");
    snprintf(p->runs[1].id, sizeof p->runs[1].id, "F000E090_fast");

    /* Bad files to the reader. */
    snprintf(bad, sizeof bad, "%s/missing.h5", tmp);
    expect_refused(bad, "missing file", "missing.h5");
    snprintf(bad, sizeof bad, "%s/text.h5", tmp);
    FILE *fp = fopen(bad, "w");
    if (fp) {
        fputs("not hdf5\n", fp);
        fclose(fp);
    }
    expect_refused(bad, "not HDF5", "not an HDF5 file");

    struct {
        const char *obj, *what, *want;
    } damage[] = {
        {"/runs/F000E090_fast/position_cmd", "missing dataset", "run F000E090_fast: dataset position_cmd is missing"},
        {"/plan/run_order", "missing run order", "run_order"},
        {"/runs/F090E180_normal", "missing run", "run F090E180_normal"},
    };
    for (size_t k = 0; k < sizeof damage / sizeof damage[0]; k++) {
        KB_CHECK(kb_plan_write(path, p) == KB_OK, "rewrite");
        hid_t f = H5Fopen(path, H5F_ACC_RDWR, H5P_DEFAULT);
        KB_CHECK(f >= 0 && H5Ldelete(f, damage[k].obj, H5P_DEFAULT) >= 0, "delete %s", damage[k].obj);
        H5Fclose(f);
        expect_refused(path, damage[k].what, damage[k].want);
    }

    /* Unequal lengths: replace phase by a shorter dataset. */
    KB_CHECK(kb_plan_write(path, p) == KB_OK, "rewrite");
    hid_t f = H5Fopen(path, H5F_ACC_RDWR, H5P_DEFAULT);
    H5Ldelete(f, "/runs/F180E000_slow/phase", H5P_DEFAULT);
    hsize_t dim = 5;
    double five[5] = {0};
    hid_t sp = H5Screate_simple(1, &dim, NULL);
    hid_t d = H5Dcreate2(f, "/runs/F180E000_slow/phase", H5T_IEEE_F64LE, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    KB_CHECK(d >= 0 && H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, five) >= 0, "short phase");
    H5Dclose(d);
    H5Sclose(sp);
    H5Fclose(f);
    expect_refused(path, "unequal length", "run F180E000_slow: dataset phase has 5 samples");

    /* A run_order claiming more runs than a plan may hold (entries never written, so
     * the file stays small): refused before anything is allocated for them. */
    KB_CHECK(kb_plan_write(path, p) == KB_OK, "rewrite");
    f = H5Fopen(path, H5F_ACC_RDWR, H5P_DEFAULT);
    H5Ldelete(f, "/plan/run_order", H5P_DEFAULT);
    hsize_t many = KB_PLAN_MAX_RUNS + 1;
    hid_t st = H5Tcopy(H5T_C_S1);
    H5Tset_size(st, 16);
    sp = H5Screate_simple(1, &many, NULL);
    d = H5Dcreate2(f, "/plan/run_order", st, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    KB_CHECK(d >= 0, "run_order of %llu entries", (unsigned long long)many);
    H5Dclose(d);
    H5Sclose(sp);
    H5Tclose(st);
    H5Fclose(f);
    expect_refused(path, "too many runs", "more than the 10000 a plan may hold");
    kb_plan *qi = NULL;
    rc = kb_plan_read_index(path, &qi);
    KB_CHECK(rc == KB_EFORMAT && !qi && strstr(kb_strerror(rc), "more than the 10000"),
             "too many runs, index path: %s", kb_strerror(rc));

    kb_plan_free(p);
    return kb_test_done("test_plan");
}
