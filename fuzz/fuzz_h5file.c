/* fuzz_h5file.c — the HDF5 readers on mutated files.
 *
 * The bytes are written to a temporary file (HDF5 reads files, not buffers, and the
 * readers under test take a path), then read the way every program reads input: the
 * campaign reader (kb_file_open, kb_file_geometry, kb_file_read_run on every run) and
 * the plan reader (kb_plan_read, and kb_plan_read_index + kb_plan_load_run as the
 * daemon reads a plan). Seeds are real files of both kinds (fuzz/corpus/h5file).
 *
 * Invariants checked besides the sanitizers' own: a successful read returns arrays of
 * the length it claims with every value the reader promises finite, a failed one
 * returns nothing, and after close no HDF5 object is left open — a leaked id would
 * keep the file open inside HDF5 and make the next open of that path see stale data.
 */
#include "kb_fuzz.h"

#include "kb_error.h"
#include "kb_file.h"
#include "kb_plan.h"

#include <hdf5.h>
#include <math.h>
#include <string.h>
#include <unistd.h>

static const char *path; /* the one temporary input file (kb_fuzz.h) */

/* LeakSanitizer hook (used only in sanitizer builds): HDF5 1.10.8 leaks internal
 * objects (~128 B) on some error paths of corrupt files, and this harness's corpus is
 * made of such files; the memory is HDF5's own (our ids are all closed: checked after
 * every input). Suppressed for this program alone, not for the whole suite, where a
 * leak reached through HDF5 callbacks into our code must still show. */
const char *__lsan_default_suppressions(void);
const char *__lsan_default_suppressions(void) { return "leak:libhdf5_serial.so\n"; }

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    path = kb_fuzz_tmp_init("kb-fuzz-h5", "");
    H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
    return 0;
}

static void check_campaign(void)
{
    kb_file *f = NULL;
    if (kb_file_open(path, 0, &f) != KB_OK) {
        KB_FUZZ_ASSERT(f == NULL);
        return;
    }
    kb_geometry g;
    if (kb_file_geometry(f, &g) == KB_OK)
        KB_FUZZ_ASSERT(isfinite(g.ac) && isfinite(g.ab));
    size_t nr = kb_file_nruns(f);
    for (size_t i = 0; i < nr; i++) {
        const char *name = kb_file_run_name(f, i);
        KB_FUZZ_ASSERT(name != NULL);
        kb_run *r = NULL;
        if (kb_file_read_run(f, name, &r) != KB_OK) {
            KB_FUZZ_ASSERT(r == NULL);
            continue;
        }
        KB_FUZZ_ASSERT(r != NULL);
        KB_FUZZ_ASSERT(r->n == 0 || (r->time && r->position_cmd && r->position && r->force && r->phase &&
                                     r->cycle && r->flags));
        KB_FUZZ_ASSERT(isfinite(r->info.rate_hz) && r->info.rate_hz > 0);
        KB_FUZZ_ASSERT(memchr(r->info.id, 0, sizeof r->info.id) && memchr(r->info.cadence, 0, sizeof r->info.cadence) &&
                       memchr(r->info.status, 0, sizeof r->info.status) &&
                       memchr(r->info.started, 0, sizeof r->info.started));
        double s = 0;
        unsigned long u = 0;
        for (size_t k = 0; k < r->n; k++) { /* touches every element: ASan sees short arrays */
            s += r->time[k] + r->position_cmd[k] + r->position[k] + r->force[k] + r->phase[k];
            u += (unsigned long)r->cycle[k] + r->flags[k] + (r->host_time ? (unsigned long)(r->host_time[k] != 0) : 0);
        }
        (void)u;
        (void)s;
        for (size_t k = 0; k < r->n; k++)
            KB_FUZZ_ASSERT(isfinite(r->time[k]) && isfinite(r->position[k]) && isfinite(r->force[k]));
        kb_run_free(r);
    }
    kb_file_close(f);
}

static void check_plan(void)
{
    kb_plan *p = NULL;
    if (kb_plan_read(path, &p) != KB_OK) {
        KB_FUZZ_ASSERT(p == NULL);
        return;
    }
    KB_FUZZ_ASSERT(p != NULL);
    KB_FUZZ_ASSERT(p->nruns == 0 || p->runs);
    for (size_t i = 0; i < p->nruns; i++) {
        const kb_plan_run *r = &p->runs[i];
        KB_FUZZ_ASSERT(memchr(r->id, 0, sizeof r->id) && memchr(r->cadence, 0, sizeof r->cadence) &&
                       memchr(r->angles_source, 0, sizeof r->angles_source));
        KB_FUZZ_ASSERT(r->n == 0 || (r->time && r->position_cmd && r->phase && r->cycle));
        long c = 0;
        for (size_t k = 0; k < r->n; k++) {
            KB_FUZZ_ASSERT(isfinite(r->time[k]) && isfinite(r->position_cmd[k]));
            c += r->cycle[k];
        }
        (void)c;
    }
    kb_plan_free(p);
}

/* The daemon's way (kneebenchd): the index first, then each run's samples loaded and
 * unloaded in turn. The same file, so a run that loads must have the length the index
 * announced, with the promised values finite. */
static void check_plan_index(void)
{
    kb_plan *p = NULL;
    if (kb_plan_read_index(path, &p) != KB_OK) {
        KB_FUZZ_ASSERT(p == NULL);
        return;
    }
    KB_FUZZ_ASSERT(p != NULL);
    KB_FUZZ_ASSERT(p->nruns == 0 || p->runs);
    for (size_t i = 0; i < p->nruns; i++) {
        kb_plan_run *r = &p->runs[i];
        KB_FUZZ_ASSERT(r->time == NULL && r->position_cmd == NULL);
        size_t n = r->n;
        if (kb_plan_load_run(p, i) != KB_OK)
            continue;
        KB_FUZZ_ASSERT(r->n == n);
        KB_FUZZ_ASSERT(r->n == 0 || (r->time && r->position_cmd && r->phase && r->cycle));
        for (size_t k = 0; k < r->n; k++)
            KB_FUZZ_ASSERT(isfinite(r->time[k]) && isfinite(r->position_cmd[k]));
        kb_plan_unload_run(p, i);
        KB_FUZZ_ASSERT(r->position_cmd == NULL);
    }
    kb_plan_free(p);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (kb_fuzz_tmp_write(data, size) < 0)
        return 0;
    check_campaign();
    KB_FUZZ_ASSERT(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL) == 0);
    check_plan();
    KB_FUZZ_ASSERT(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL) == 0);
    check_plan_index();
    KB_FUZZ_ASSERT(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL) == 0);
    return 0;
}
