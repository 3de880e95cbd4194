/* fuzz_import.c — kneebench-import's CSV parser and run builder (identify/import.c:
 * read_csv, import_one) on arbitrary CSV text, writing into a temporary campaign file
 * that is then read back with the checking reader: whatever the importer accepts must
 * be a valid run (finite values, increasing time, a positive finite rate_hz).
 *
 * The parser is static in the program, so this file includes import.c with its main
 * renamed: the harness exercises exactly the code the program runs, with no copy.
 * Seeds: CSV files in the shapes kneebench-import(1) documents (fuzz/corpus/import). */
#define main kb_import_main
#include "../identify/import.c"
#undef main

#include "kb_fuzz.h"

static char h5path[sizeof kb_fuzz_path + 8];

static void h5_cleanup(void)
{
    unlink(h5path);
}

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    kb_fuzz_tmp_init("kb-fuzz-import", ".csv");
    snprintf(h5path, sizeof h5path, "%s.h5", kb_fuzz_path);
    atexit(h5_cleanup);
    H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
    kb_log_set_level(KB_LOG_ERROR);
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (kb_fuzz_tmp_write(data, size) < 0)
        return 0;
    run_opts ro;
    memset(&ro, 0, sizeof ro);
    snprintf(ro.run, sizeof ro.run, "fuzzrun");
    snprintf(ro.cadence, sizeof ro.cadence, "normal");
    snprintf(ro.status, sizeof ro.status, "complete");
    snprintf(ro.started, sizeof ro.started, "2026-01-01T00:00:00Z");

    kb_geometry g = {.ac = 0.030, .ab = 0.150};
    kb_file *f = NULL;
    if (kb_file_create(h5path, &g, &f) != KB_OK)
        return 0;
    int rc = import_one(f, kb_fuzz_path, &ro);
    kb_file_close(f);
    if (rc != KB_OK)
        return 0;
    /* Accepted: the checking reader must accept it too. */
    KB_FUZZ_ASSERT(kb_file_open(h5path, 0, &f) == KB_OK);
    kb_run *r = NULL;
    KB_FUZZ_ASSERT(kb_file_read_run(f, "fuzzrun", &r) == KB_OK);
    KB_FUZZ_ASSERT(r->n >= 2 && isfinite(r->info.rate_hz) && r->info.rate_hz > 0);
    for (size_t i = 1; i < r->n; i++)
        KB_FUZZ_ASSERT(r->time[i] > r->time[i - 1]);
    kb_run_free(r);
    kb_file_close(f);
    return 0;
}
