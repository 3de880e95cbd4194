/* test_record — the streaming recorder (kb_record.h): SPEC §5 layout, SWMR live reading
 * from another process, recovery after a writer crash (also before a run's first flush,
 * read back by the campaign reader), the output claim and the claims of other writers
 * (kb_claim.h), the campaign reader of a live file, and a full disk (a file size
 * limit stands in for it: write() then fails with EFBIG exactly as with ENOSPC). The file
 * is read back with plain HDF5 calls, independent of the code under test. */
#define _GNU_SOURCE /* F_OFD_SETLK: a lock file as an older kneebench held it */
#include "kb_claim.h"
#include "kb_error.h"
#include "kb_h5.h"
#include "kb_record.h"
#include "kb_test.h"

#include <hdf5.h>
#include <stdio.h>
#include <signal.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <fcntl.h>
#include <unistd.h>

static char path[1024];

/* Sample i of a synthetic run: values that differ per column and per sample, with a
 * pseudo-random part so that deflate cannot shrink them to nothing. */
static kb_sample mk(uint64_t i)
{
    kb_sample s;
    uint64_t h = i * 6364136223846793005ULL + 1442695040888963407ULL;
    s.time = i / 361.4;
    s.position_cmd = 0.01 * sin(i * 0.01);
    s.position = s.position_cmd + (double)(h >> 40) * 1e-12;
    s.force = 100.0 * cos(i * 0.02) + (double)(h >> 44);
    s.phase = (i % 400) / 400.0;
    s.host_time = s.time + 1e-6;
    s.cycle = (int32_t)(i / 400) - 1;
    s.flags = (uint16_t)(i % 7 == 0 ? KB_FLAG_LATE : 0);
    return s;
}

static kb_run_info info_for(const char *id)
{
    kb_run_info in;
    memset(&in, 0, sizeof in);
    snprintf(in.id, sizeof in.id, "%s", id);
    in.dial_flexion = 90;
    in.dial_extension = 180;
    snprintf(in.cadence, sizeof in.cadence, "normal");
    in.cycle_period_s = 1.1396;
    in.rate_hz = 361.4;
    in.cycles = 5;
    return in;
}

static void append_range(kb_recorder *r, uint64_t from, uint64_t to)
{
    for (uint64_t i = from; i < to; i++) {
        kb_sample s = mk(i);
        KB_CHECK(kb_record_append(r, &s, 1) == KB_OK, "append %llu", (unsigned long long)i);
    }
}

static long long read_len(hid_t f, const char *run, const char *ds)
{
    char p[256];
    hsize_t n = 0;
    snprintf(p, sizeof p, "/runs/%s/%s", run, ds);
    hid_t d = H5Dopen2(f, p, H5P_DEFAULT);
    if (d < 0)
        return -1;
    hid_t sp = H5Dget_space(d);
    H5Sget_simple_extent_dims(sp, &n, NULL);
    H5Sclose(sp);
    H5Dclose(d);
    return (long long)n;
}

static void read_str(hid_t obj, const char *name, char *out, size_t len)
{
    if (kb_h5_attr_get_string(obj, name, out, len, "test") != KB_OK)
        out[0] = 0;
}

/* The project's checking reader (kb_file.h) accepts the run: every dataset present,
 * typed, of equal length. */
static void check_reader(const char *run, long long n)
{
    kb_file *kf;
    kb_run *kr = NULL;
    int rc = kb_file_open(path, 0, &kf);
    KB_CHECK(rc == KB_OK, "kb_file_open: %s", kb_strerror(rc));
    if (rc != KB_OK)
        return;
    rc = kb_file_read_run(kf, run, &kr);
    KB_CHECK(rc == KB_OK, "kb_file_read_run %s: %s", run, kb_strerror(rc));
    if (rc == KB_OK) {
        KB_CHECK((long long)kr->n == n, "reader sees %zu samples, want %lld", kr->n, n);
        kb_run_free(kr);
    }
    kb_file_close(kf);
}

static long long read_int_attr(hid_t obj, const char *name)
{
    long long v = -999;
    hid_t a = H5Aopen(obj, name, H5P_DEFAULT);
    if (a < 0)
        return v;
    H5Aread(a, H5T_NATIVE_LLONG, &v);
    H5Aclose(a);
    return v;
}

/* Every column of run `run` equals mk(i) for the first n samples. */
static void check_values(hid_t f, const char *run, long long n)
{
    char p[256];
    double *x = malloc(n * sizeof *x);
    int32_t *c = malloc(n * sizeof *c);
    uint16_t *fl = malloc(n * sizeof *fl);
    long long bad = 0;
    const char *dn[] = {"time", "position_cmd", "position", "force", "phase", "host_time"};
    for (int k = 0; k < 6; k++) {
        snprintf(p, sizeof p, "/runs/%s/%s", run, dn[k]);
        hid_t d = H5Dopen2(f, p, H5P_DEFAULT);
        hsize_t cnt = n;
        hid_t ms = H5Screate_simple(1, &cnt, NULL), fs = H5Dget_space(d);
        H5Sselect_hyperslab(fs, H5S_SELECT_SET, (hsize_t[]){0}, NULL, &cnt, NULL);
        KB_CHECK(H5Dread(d, H5T_NATIVE_DOUBLE, ms, fs, H5P_DEFAULT, x) >= 0, "read %s", p);
        for (long long i = 0; i < n; i++) {
            kb_sample s = mk(i);
            double want[] = {s.time, s.position_cmd, s.position, s.force, s.phase, s.host_time};
            if (x[i] != want[k])
                bad++;
        }
        H5Sclose(ms);
        H5Sclose(fs);
        H5Dclose(d);
    }
    snprintf(p, sizeof p, "/runs/%s/cycle", run);
    hid_t d = H5Dopen2(f, p, H5P_DEFAULT);
    hsize_t cnt = n;
    hid_t ms = H5Screate_simple(1, &cnt, NULL), fs = H5Dget_space(d);
    H5Sselect_hyperslab(fs, H5S_SELECT_SET, (hsize_t[]){0}, NULL, &cnt, NULL);
    H5Dread(d, H5T_NATIVE_INT32, ms, fs, H5P_DEFAULT, c);
    H5Dclose(d);
    snprintf(p, sizeof p, "/runs/%s/flags", run);
    d = H5Dopen2(f, p, H5P_DEFAULT);
    H5Dread(d, H5T_NATIVE_UINT16, ms, fs, H5P_DEFAULT, fl);
    H5Dclose(d);
    H5Sclose(ms);
    H5Sclose(fs);
    for (long long i = 0; i < n; i++) {
        kb_sample s = mk(i);
        if (c[i] != s.cycle || fl[i] != s.flags)
            bad++;
    }
    KB_CHECK(bad == 0, "run %s: %lld values differ from what was appended", run, bad);
    free(x);
    free(c);
    free(fl);
}

/* One run of n samples, flushed every `every` samples (90 is the daemon's 0.25 s flush
 * interval at 361.4 Hz in real time; its flushes come every 90-108 samples, so odd
 * sizes are mixed in). */
static void record_run(kb_recorder *r, const char *id, uint64_t n, uint64_t every)
{
    kb_run_info in = info_for(id);
    KB_CHECK(kb_record_run_begin(r, &in) == KB_OK, "begin %s: %s", id, kb_strerror(KB_EIO));
    uint64_t i = 0, step = every;
    while (i < n) {
        uint64_t to = i + step < n ? i + step : n;
        append_range(r, i, to);
        KB_CHECK(kb_record_flush(r) == KB_OK, "flush: %s", kb_strerror(KB_EIO));
        i = to;
        step = every + (every > 1 ? (i / every) % 19 : 0); /* 90..108 for every = 90 */
    }
    KB_CHECK(kb_record_run_end(r, "complete", NULL) == KB_OK, "end: %s", kb_strerror(KB_EIO));
}

static void test_layout(void)
{
    kb_recorder *r;
    kb_geometry g = kb_geometry_default();
    kb_record_stats st = {.late_samples = 3, .missed_slots = 2, .gaps = 1, .planned = 2500,
                          .stop_reason = "SIGTERM"};
    kb_run_info a = info_for("F090E180_normal"), b = info_for("F000E000_slow");
    char s[64];

    snprintf(path, sizeof path, "%s/layout.h5", getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp");
    KB_CHECK(kb_record_open(path, &g, 1, &r) == KB_OK, "open: %s", kb_strerror(-3));
    kb_sample s0 = mk(0);
    KB_CHECK(kb_record_append(r, &s0, 1) == KB_ESTATE, "append without a run is refused");
    KB_CHECK(kb_record_run_begin(r, &a) == KB_OK, "begin: %s", kb_strerror(KB_EIO));
    append_range(r, 0, 5000); /* more than the in-memory buffer */
    KB_CHECK(kb_record_appended(r) == 5000, "appended");
    KB_CHECK(kb_record_flush(r) == KB_OK, "flush");
    KB_CHECK(kb_record_flushed(r) == 5000, "flushed %llu", (unsigned long long)kb_record_flushed(r));
    KB_CHECK(kb_record_run_end(r, "complete", NULL) == KB_OK, "end: %s", kb_strerror(KB_EIO));
    KB_CHECK(kb_record_run_begin(r, &a) == KB_ESTATE, "a run id already in the file is refused");
    KB_CHECK(kb_record_run_begin(r, &b) == KB_OK, "second run");
    append_range(r, 0, 10);
    KB_CHECK(kb_record_run_end(r, "bogus", &st) == KB_EINVAL, "unknown status refused");
    KB_CHECK(kb_record_run_end(r, "aborted", &st) == KB_OK, "end aborted");
    KB_CHECK(kb_record_close(r) == KB_OK, "close");

    hid_t f = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    KB_CHECK(f >= 0, "plain (non-SWMR) open after close");
    read_str(f, "format", s, sizeof s);
    KB_CHECK(!strcmp(s, "kneebench"), "format=%s", s);
    KB_CHECK(read_int_attr(f, "format_version") == 2, "format_version");
    hid_t geo = H5Gopen2(f, "geometry", H5P_DEFAULT);
    double ac = 0;
    hid_t at = H5Aopen(geo, "ac_m", H5P_DEFAULT);
    H5Aread(at, H5T_NATIVE_DOUBLE, &ac);
    H5Aclose(at);
    H5Gclose(geo);
    KB_CHECK_CLOSE(ac, 0.030, 0, "geometry ac_m");
    const char *names[] = {"time", "position_cmd", "position", "force", "cycle", "phase", "flags",
                           "host_time"};
    for (int k = 0; k < 8; k++)
        KB_CHECK(read_len(f, "F090E180_normal", names[k]) == 5000, "length of %s", names[k]);
    check_values(f, "F090E180_normal", 5000);
    hid_t run = H5Gopen2(f, "runs/F090E180_normal", H5P_DEFAULT);
    read_str(run, "status", s, sizeof s);
    KB_CHECK(!strcmp(s, "complete"), "status=%s", s);
    read_str(run, "cadence", s, sizeof s);
    KB_CHECK(!strcmp(s, "normal"), "cadence=%s", s);
    KB_CHECK(read_int_attr(run, "dial_extension") == 180, "dial_extension");
    KB_CHECK(read_int_attr(run, "samples") == 5000, "samples attribute");
    H5Gclose(run);
    run = H5Gopen2(f, "runs/F000E000_slow", H5P_DEFAULT);
    read_str(run, "status", s, sizeof s);
    KB_CHECK(!strcmp(s, "aborted"), "status=%s", s);
    read_str(run, "stop_reason", s, sizeof s);
    KB_CHECK(!strcmp(s, "SIGTERM"), "stop_reason=%s", s);
    KB_CHECK(read_int_attr(run, "late_samples") == 3, "late_samples");
    KB_CHECK(read_int_attr(run, "planned_samples") == 2500, "planned_samples");
    H5Gclose(run);
    /* units on every dataset */
    hid_t d = H5Dopen2(f, "runs/F000E000_slow/force", H5P_DEFAULT);
    read_str(d, "units", s, sizeof s);
    KB_CHECK(!strcmp(s, "N"), "force units=%s", s);
    H5Dclose(d);
    H5Fclose(f);
    check_reader("F090E180_normal", 5000);
    check_reader("F000E000_slow", 10);

    kb_recover_report rep;
    KB_CHECK(kb_record_recover(path, &rep) == KB_OK, "recover on a clean file");
    KB_CHECK(rep.nruns == 2 && rep.repaired == 0 && !rep.was_open, "clean file: nothing to repair "
             "(runs %zu repaired %zu open %d)", rep.nruns, rep.repaired, rep.was_open);
}

/* A writer that flushes `flushed` samples, appends more without flushing, then dies
 * (SIGKILL: no atexit, no HDF5 close). A SWMR reader in another process sees the
 * flushed samples while the writer lives. */
static void test_crash(void)
{
    int to_reader[2], from_reader[2], sync_[2];
    const uint64_t flushed = 3000;
    kb_geometry g = kb_geometry_default();
    snprintf(path, sizeof path, "%s/crash.h5", getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp");
    KB_CHECK(pipe(to_reader) == 0 && pipe(from_reader) == 0 && pipe(sync_) == 0, "pipes");

    pid_t w = fork();
    if (w == 0) {
        kb_recorder *r;
        kb_run_info a = info_for("F000E090_fast");
        char c;
        if (kb_record_open(path, &g, 1, &r))
            _exit(2);
        /* a first run flushed every 90 samples: compacted at its end, so the crash
         * below hits a file the compaction has replaced */
        record_run(r, "F090E180_normal", 3000, 90);
        if (kb_record_run_begin(r, &a))
            _exit(2);
        for (uint64_t i = 0; i < flushed; i++) {
            kb_sample s = mk(i);
            kb_record_append(r, &s, 1);
            if (i % 500 == 499 && kb_record_flush(r))
                _exit(3);
        }
        append_range(r, flushed, flushed + 700); /* buffered, never flushed */
        if (write(sync_[1], "f", 1) != 1)
            _exit(4);
        if (read(to_reader[0], &c, 1) != 1) /* wait until the reader has looked */
            _exit(5);
        raise(SIGKILL);
        _exit(6);
    }
    char c;
    KB_CHECK(read(sync_[0], &c, 1) == 1, "writer flushed");
    pid_t rd = fork();
    if (rd == 0) {
        hid_t f = H5Fopen(path, H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, H5P_DEFAULT);
        long long n = f >= 0 ? read_len(f, "F000E090_fast", "force") : -1;
        if (f >= 0)
            H5Fclose(f);
        if (write(from_reader[1], &n, sizeof n) != sizeof n)
            _exit(2);
        _exit(0);
    }
    long long live = -2;
    KB_CHECK(read(from_reader[0], &live, sizeof live) == sizeof live, "reader answered");
    KB_CHECK(live == (long long)flushed, "SWMR reader sees %lld samples while recording, want %llu",
             live, (unsigned long long)flushed);
    int st;
    waitpid(rd, &st, 0);
    KB_CHECK(write(to_reader[1], "k", 1) == 1, "tell writer to die");
    waitpid(w, &st, 0);
    KB_CHECK(WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL, "writer died by SIGKILL");

    hid_t f;
    H5E_BEGIN_TRY { f = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT); }
    H5E_END_TRY;
    KB_CHECK(f < 0, "a crashed SWMR file refuses a plain open before recovery");
    if (f >= 0)
        H5Fclose(f);

    kb_recover_report rep;
    int rc = kb_record_recover(path, &rep);
    KB_CHECK(rc == KB_OK, "recover: %s", kb_strerror(rc));
    KB_CHECK(rep.was_open == 1 && rep.repaired == 1, "report: open %d repaired %zu", rep.was_open,
             rep.repaired);
    KB_CHECK(rep.samples >= flushed, "recovered %llu samples, flushed %llu",
             (unsigned long long)rep.samples, (unsigned long long)flushed);
    f = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    KB_CHECK(f >= 0, "plain open after recovery");
    if (f < 0)
        return;
    long long n = read_len(f, "F000E090_fast", "time");
    KB_CHECK(n >= (long long)flushed, "time has %lld samples, >= %llu flushed", n,
             (unsigned long long)flushed);
    const char *names[] = {"position_cmd", "position", "force", "cycle", "phase", "flags"};
    for (int k = 0; k < 6; k++)
        KB_CHECK(read_len(f, "F000E090_fast", names[k]) == n, "%s has the common length", names[k]);
    check_values(f, "F000E090_fast", n);
    char s[32];
    hid_t run = H5Gopen2(f, "runs/F000E090_fast", H5P_DEFAULT);
    read_str(run, "status", s, sizeof s);
    KB_CHECK(!strcmp(s, "incomplete"), "status after recovery=%s", s);
    KB_CHECK(H5Aexists(run, "recovered") > 0, "recovered attribute");
    H5Gclose(run);
    run = H5Gopen2(f, "runs/F090E180_normal", H5P_DEFAULT);
    read_str(run, "status", s, sizeof s);
    KB_CHECK(!strcmp(s, "complete"), "the run before the crash (compacted): status=%s", s);
    H5Gclose(run);
    KB_CHECK(read_len(f, "F090E180_normal", "force") == 3000, "the run before the crash is whole");
    check_values(f, "F090E180_normal", 3000);
    H5Fclose(f);
    check_reader("F000E090_fast", n);
    check_reader("F090E180_normal", 3000);
}

/* The disk fills during a run: the flush that fails says so, the samples flushed before
 * survive (after recovery), and nothing is silently lost. */
static void test_full_disk(void)
{
    int pp[2];
    kb_geometry g = kb_geometry_default();
    snprintf(path, sizeof path, "%s/full.h5", getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp");
    KB_CHECK(pipe(pp) == 0, "pipe");
    pid_t w = fork();
    if (w == 0) {
        struct rlimit rl;
        kb_recorder *r;
        kb_run_info a = info_for("F180E180_normal");
        uint64_t res[2] = {0, 0};
        int rc = KB_OK;
        char msg[512];
        signal(SIGXFSZ, SIG_IGN);
        getrlimit(RLIMIT_FSIZE, &rl);
        rl.rlim_cur = 200 * 1024;
        setrlimit(RLIMIT_FSIZE, &rl);
        if (kb_record_open(path, &g, 1, &r) || kb_record_run_begin(r, &a))
            _exit(2);
        for (uint64_t i = 0; i < 2000000 && rc == KB_OK; i++) {
            kb_sample s = mk(i);
            rc = kb_record_append(r, &s, 1);
            if (rc == KB_OK && i % 90 == 89)
                rc = kb_record_flush(r);
        }
        snprintf(msg, sizeof msg, "%s", kb_strerror(rc));
        res[0] = (uint64_t)(-rc);
        res[1] = kb_record_flushed(r);
        kb_record_free(r);
        if (write(pp[1], res, sizeof res) != sizeof res || write(pp[1], msg, sizeof msg) != sizeof msg)
            _exit(3);
        _exit(0);
    }
    uint64_t res[2];
    char msg[512] = "";
    KB_CHECK(read(pp[0], res, sizeof res) == sizeof res && read(pp[0], msg, sizeof msg) == sizeof msg,
             "writer reported");
    int st;
    waitpid(w, &st, 0);
    KB_CHECK(-(int)res[0] == KB_EIO, "full disk gives KB_EIO, got %d (%s)", -(int)res[0], msg);
    KB_CHECK(strstr(msg, "disk full") && strstr(msg, "F180E180_normal") && strstr(msg, path),
             "the message names the cause, run and file: %s", msg);
    KB_CHECK(res[1] >= 450, "some samples were flushed before the disk filled: %llu",
             (unsigned long long)res[1]);
    printf("full disk: %s (flushed %llu)\n", msg, (unsigned long long)res[1]);
    kb_recover_report rep;
    int rc = kb_record_recover(path, &rep);
    KB_CHECK(rc == KB_OK, "recover: %s", kb_strerror(rc));
    hid_t f = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    KB_CHECK(f >= 0, "readable after recovery");
    if (f < 0)
        return;
    long long n = read_len(f, "F180E180_normal", "force");
    KB_CHECK(n >= (long long)res[1], "%lld samples kept, %llu were flushed", n,
             (unsigned long long)res[1]);
    check_values(f, "F180E180_normal", (long long)res[1]);
    H5Fclose(f);
}

/* A kneebench file whose runs were never recorded (a plan) is not touched. */
static void test_not_campaign(void)
{
    snprintf(path, sizeof path, "%s/plan-like.h5", getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp");
    hid_t f = H5Fcreate(path, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    kb_h5_attr_set_string(f, "format", "kneebench");
    hid_t g = H5Gcreate2(f, "runs", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    hid_t r = H5Gcreate2(g, "F000E000_slow", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    double x[3] = {0, 1, 2};
    kb_h5_write_1d(r, "position_cmd", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, 3, x, "m", 0);
    H5Gclose(r);
    H5Gclose(g);
    H5Fclose(f);
    kb_recover_report rep;
    int rc = kb_record_recover(path, &rep);
    KB_CHECK(rc == KB_EFORMAT, "a plan-like file is refused: %d %s", rc, kb_strerror(rc));
    f = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    hid_t rg = H5Gopen2(f, "runs/F000E000_slow", H5P_DEFAULT);
    KB_CHECK(H5Aexists(rg, "status") == 0, "no status attribute was added to the plan-like run");
    H5Gclose(rg);
    H5Fclose(f);
}

/* Record nruns runs of n samples each into a new file, flushing every `every` samples,
 * and return the file's size in bytes. */
static long long record_campaign(const char *file, int nruns, uint64_t n, uint64_t every)
{
    kb_recorder *r;
    kb_geometry g = kb_geometry_default();
    static const char *ids[] = {"F090E180_normal", "F000E000_slow", "F180E090_fast"};
    struct stat sb;
    KB_CHECK(kb_record_open(file, &g, 1, &r) == KB_OK, "open %s: %s", file, kb_strerror(KB_EIO));
    for (int k = 0; k < nruns && k < 3; k++)
        record_run(r, ids[k], n, every);
    KB_CHECK(kb_record_close(r) == KB_OK, "close");
    KB_CHECK(stat(file, &sb) == 0, "stat %s", file);
    return (long long)sb.st_size;
}

/* Write amplification (issue 6 d): while SWMR writing lasts, HDF5 leaves every
 * rewritten compressed chunk's old copy in the file, so frequent flushes used to make a
 * campaign 7 times larger (229 bytes/sample against 33). The recorder now compacts the
 * file at run end when a fifth of it is unused; a campaign flushed every 0.25 s must
 * come out within 1.5 times
 * the size of the same samples flushed rarely (one flush per 4096 samples, where
 * nothing is rewritten), and below their uncompressed size (6 doubles, an int32 and a
 * uint16: 54 bytes/sample), which the old 7x cannot. Sizes, not times. */
static void test_write_amplification(void)
{
    const char *tmp = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
    char often[1024], rare[1024];
    const int nruns = 3;
    const uint64_t n = 6000;
    snprintf(often, sizeof often, "%s/often.h5", tmp);
    snprintf(rare, sizeof rare, "%s/rare.h5", tmp);
    long long so = record_campaign(often, nruns, n, 90), sr = record_campaign(rare, nruns, n, 4096);
    double bo = (double)so / (nruns * n), br = (double)sr / (nruns * n);
    printf("# %d runs x %llu samples: %.1f bytes/sample flushed every 90, %.1f every 4096\n", nruns,
           (unsigned long long)n, bo, br);
    KB_CHECK(bo <= 1.5 * br, "flushes every 0.25 s: %.1f bytes/sample, more than 1.5 x %.1f (rare "
             "flushes): write amplification is back", bo, br);
    KB_CHECK(bo < 54.0, "%.1f bytes/sample: more than the uncompressed samples", bo);

    /* what compaction must keep: every run, in recording order, with its values and
     * attributes, and objects other programs added (a model group, a soft link) */
    kb_file *kf;
    KB_CHECK(kb_file_open(often, 0, &kf) == KB_OK, "kb_file_open compacted: %s", kb_strerror(KB_EIO));
    if (kf) {
        KB_CHECK(kb_file_nruns(kf) == 3, "runs after compaction: %zu", kb_file_nruns(kf));
        KB_CHECK(kb_file_nruns(kf) == 3 && !strcmp(kb_file_run_name(kf, 0), "F090E180_normal") &&
                     !strcmp(kb_file_run_name(kf, 1), "F000E000_slow") &&
                     !strcmp(kb_file_run_name(kf, 2), "F180E090_fast"),
                 "runs listed in recording order after compaction");
        kb_file_close(kf);
    }
    hid_t f = H5Fopen(often, H5F_ACC_RDWR, H5P_DEFAULT);
    KB_CHECK(f >= 0, "open compacted file");
    check_values(f, "F180E090_fast", (long long)n);
    hid_t m = H5Gcreate2(f, "models", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    KB_CHECK(m >= 0 && kb_h5_attr_set_string(m, "note", "kept") == KB_OK, "add /models");
    H5Gclose(m);
    KB_CHECK(H5Lcreate_soft("/runs/F000E000_slow", f, "latest", H5P_DEFAULT, H5P_DEFAULT) >= 0, "soft link");
    H5Fclose(f);
    /* a 4th run, into the file reopened, leaves enough behind to be compacted again */
    kb_recorder *r;
    struct stat sb;
    KB_CHECK(kb_record_open(often, NULL, 0, &r) == KB_OK, "reopen to add a run: %s", kb_strerror(KB_EIO));
    record_run(r, "F090E090_slow", n, 90);
    KB_CHECK(kb_record_close(r) == KB_OK, "close");
    KB_CHECK(stat(often, &sb) == 0 && sb.st_size <= 1.5 * br * (nruns + 1) * n,
             "4 runs: %.1f bytes/sample, more than 1.5 x %.1f", (double)sb.st_size / ((nruns + 1) * n), br);
    char s[64] = "";
    f = H5Fopen(often, H5F_ACC_RDONLY, H5P_DEFAULT);
    KB_CHECK(f >= 0, "open after the 4th run");
    read_str(f, "format", s, sizeof s);
    KB_CHECK(!strcmp(s, "kneebench"), "root attribute format kept: %s", s);
    hid_t rg = H5Gopen2(f, "runs/F000E000_slow", H5P_DEFAULT);
    read_str(rg, "cadence", s, sizeof s);
    KB_CHECK(!strcmp(s, "normal") && read_int_attr(rg, "samples") == (long long)n,
             "run attributes kept (cadence %s)", s);
    H5Gclose(rg);
    m = H5Gopen2(f, "models", H5P_DEFAULT);
    s[0] = '\0';
    if (m >= 0)
        read_str(m, "note", s, sizeof s);
    KB_CHECK(m >= 0 && !strcmp(s, "kept"), "/models and its attribute kept");
    if (m >= 0)
        H5Gclose(m);
    KB_CHECK(H5Lexists(f, "latest", H5P_DEFAULT) > 0 && read_len(f, "F000E000_slow", "time") == (long long)n,
             "soft link and data kept");
    KB_CHECK(read_len(f, "F090E090_slow", "force") == (long long)n, "4th run recorded");
    check_values(f, "F090E090_slow", (long long)n);
    H5Fclose(f);
    snprintf(path, sizeof path, "%s", often);
    check_reader("F090E090_slow", (long long)n);

    /* a campaign path that is a symlink stays one (compaction is skipped there) */
    char link[1100];
    snprintf(link, sizeof link, "%s/link.h5", tmp);
    KB_CHECK(symlink(rare, link) == 0, "symlink");
    KB_CHECK(kb_record_open(link, NULL, 0, &r) == KB_OK, "open through a symlink");
    record_run(r, "F090E090_slow", n, 90);
    KB_CHECK(kb_record_close(r) == KB_OK, "close");
    KB_CHECK(lstat(link, &sb) == 0 && S_ISLNK(sb.st_mode), "the symlink is still a symlink");
    snprintf(path, sizeof path, "%s", rare);
    check_reader("F090E090_slow", (long long)n);
}

/* The filters on a run dataset of file fn (a SWMR reader, so it may be recording):
 * how many, and whether deflate is among them; -1 when it cannot be read. */
static int filters_of(const char *fn, const char *run, const char *ds, int *deflate)
{
    char p[256];
    int n = -1;
    *deflate = 0;
    snprintf(p, sizeof p, "/runs/%s/%s", run, ds);
    /* Without HDF5's file lock, as the recorder opened it: HDF5 refuses a second open of
     * a file in one process with another locking setting. */
    hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    H5Pset_file_locking(fapl, 0, 1);
    hid_t f = H5Fopen(fn, H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, fapl), d = -1, dcpl = -1;
    H5Pclose(fapl);
    if (f >= 0 && (d = H5Dopen2(f, p, H5P_DEFAULT)) >= 0 && (dcpl = H5Dget_create_plist(d)) >= 0) {
        n = H5Pget_nfilters(dcpl);
        for (int i = 0; i < n; i++) {
            unsigned flags, cd[8];
            size_t ncd = 8;
            if (H5Pget_filter2(dcpl, (unsigned)i, &flags, &ncd, cd, 0, NULL, NULL) == H5Z_FILTER_DEFLATE)
                *deflate = 1;
        }
    }
    if (dcpl >= 0)
        H5Pclose(dcpl);
    if (d >= 0)
        H5Dclose(d);
    if (f >= 0)
        H5Fclose(f);
    return n;
}

/* Where the compressing happens (kb_record_set_compress_live): by default a run records
 * its chunks without filters (compressing a partial chunk at every 0.25 s flush was
 * three quarters of the writer's CPU) and the compaction at run end compresses them,
 * so the file at rest is shuffled and deflated; with compression live the chunks are
 * deflated while recording and rare flushes leave nothing for a compaction to do (the
 * file is the same inode after run end). Sizes and filters, not times. */
static void test_compression(void)
{
    const char *tmp = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
    const uint64_t n = 6000;
    char fn[1024];
    kb_geometry g = kb_geometry_default();
    kb_recorder *r;
    struct stat before, after;
    int defl, nf;
    for (int live = 0; live <= 1; live++) {
        snprintf(fn, sizeof fn, "%s/compress%d.h5", tmp, live);
        KB_CHECK(kb_record_open(fn, &g, 1, &r) == KB_OK, "open %s: %s", fn, kb_strerror(KB_EIO));
        if (!r)
            return;
        kb_record_set_compress_live(r, live);
        kb_run_info in = info_for("F090E180_normal");
        KB_CHECK(kb_record_run_begin(r, &in) == KB_OK, "begin: %s", kb_strerror(KB_EIO));
        append_range(r, 0, n);
        KB_CHECK(kb_record_flush(r) == KB_OK, "flush: %s", kb_strerror(KB_EIO));
        nf = filters_of(fn, "F090E180_normal", "force", &defl);
        KB_CHECK(live ? nf == 2 && defl : nf == 0,
                 "compress live %d: %d filters (deflate %d) while recording", live, nf, defl);
        KB_CHECK(stat(fn, &before) == 0, "stat");
        KB_CHECK(kb_record_run_end(r, "complete", NULL) == KB_OK, "end: %s", kb_strerror(KB_EIO));
        KB_CHECK(kb_record_close(r) == KB_OK, "close");
        KB_CHECK(stat(fn, &after) == 0, "stat");
        static const char *ds[] = {"time", "position_cmd", "position", "force",
                                   "cycle", "phase", "flags", "host_time"};
        for (size_t d = 0; d < sizeof ds / sizeof *ds; d++) {
            nf = filters_of(fn, "F090E180_normal", ds[d], &defl);
            KB_CHECK(nf == 2 && defl, "compress live %d: %s at rest has %d filters (deflate %d)",
                     live, ds[d], nf, defl);
        }
        KB_CHECK(live ? after.st_ino == before.st_ino : after.st_ino != before.st_ino,
                 "compress live %d: file %s at run end", live,
                 after.st_ino == before.st_ino ? "kept" : "compacted");
        KB_CHECK(after.st_size < 54.0 * n, "compress live %d: %.1f bytes/sample at rest", live,
                 (double)after.st_size / n);
        snprintf(path, sizeof path, "%s", fn);
        check_reader("F090E180_normal", (long long)n);
        hid_t f = H5Fopen(fn, H5F_ACC_RDONLY, H5P_DEFAULT);
        KB_CHECK(f >= 0, "open %s", fn);
        if (f >= 0) {
            check_values(f, "F090E180_normal", (long long)n);
            H5Fclose(f);
        }
    }
}


/* A crash before the first flush of a run (the daemon killed as run 2 began): after
 * recovery the file has that run with 0 samples, status "incomplete". The campaign
 * reader leaves it out with a note and reads every other run (kb_file.h); before, it
 * listed the run and reading it refused the whole file. */
static void test_crash_before_first_flush(void)
{
    kb_geometry g = kb_geometry_default();
    char p[1100];
    snprintf(p, sizeof p, "%s/early.h5", getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp");
    pid_t w = fork();
    if (w == 0) {
        kb_recorder *r;
        kb_run_info b = info_for("F000E000_slow");
        if (kb_record_open(p, &g, 1, &r))
            _exit(2);
        record_run(r, "F090E180_normal", 2000, 500);
        if (kb_record_run_begin(r, &b))
            _exit(3);
        append_range(r, 0, 50); /* buffered, never flushed */
        raise(SIGKILL);
        _exit(4);
    }
    int st;
    waitpid(w, &st, 0);
    KB_CHECK(WIFSIGNALED(st), "writer killed (status %d)", st);
    kb_recover_report rep;
    int rc = kb_record_recover(p, &rep);
    KB_CHECK(rc == KB_OK && rep.nruns == 2, "recover: %s (%zu runs)", kb_strerror(rc), rep.nruns);
    kb_file *f = NULL;
    rc = kb_file_open(p, 0, &f);
    KB_CHECK(rc == KB_OK, "open after recovery: %s", kb_strerror(rc));
    if (rc)
        return;
    KB_CHECK(kb_file_nruns(f) == 1 && !strcmp(kb_file_run_name(f, 0), "F090E180_normal"),
             "listed: the complete run only (%zu runs)", kb_file_nruns(f));
    KB_CHECK(kb_file_nnotes(f) == 1 && strstr(kb_file_note(f, 0), "F000E000_slow (incomplete) left out") &&
                 strstr(kb_file_note(f, 0), "empty"),
             "note: %s", kb_file_nnotes(f) ? kb_file_note(f, 0) : "(none)");
    for (size_t i = 0; i < kb_file_nruns(f); i++) {
        kb_run *run = NULL;
        rc = kb_file_read_run(f, kb_file_run_name(f, i), &run);
        KB_CHECK(rc == KB_OK && run->n == 2000, "read %s: %s", kb_file_run_name(f, i), kb_strerror(rc));
        kb_run_free(run);
    }
    /* A program's minimum (the velocity estimate): the complete run passes, and a
     * minimum above it is bad data, named. */
    KB_CHECK(kb_file_require_samples(f, 9, "the test") == KB_OK, "2000 samples pass a minimum of 9");
    rc = kb_file_require_samples(f, 5000, "the test");
    KB_CHECK(rc == KB_EFORMAT && strstr(kb_strerror(rc), "F090E180_normal") && strstr(kb_strerror(rc), "5000"),
             "a complete run below the minimum: %s", kb_strerror(rc));
    kb_file_close(f);
}

static int exists(const char *p)
{
    struct stat sb;
    return lstat(p, &sb) == 0;
}

static long file_size(const char *p)
{
    struct stat sb;
    return stat(p, &sb) == 0 ? (long)sb.st_size : -1;
}

/* kb_record_claim: one table row per refusal (legend: what the path is, overwrite,
 * a fragment the message must hold), then the lock itself: exclusive, the pid in the
 * message, kept across a fork by the process that goes on, released and removed at
 * the end, a stale lock file no obstacle. */
static void test_claim(void)
{
    const char *tmp = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
    char dir[1024], out[1100], lock[1200], p[1100], q[1100];
    snprintf(dir, sizeof dir, "%s/claim", tmp);
    mkdir(dir, 0755);
    snprintf(out, sizeof out, "%s/camp.h5", dir);
    snprintf(lock, sizeof lock, "%s.lock", out);
    unlink(out);
    unlink(lock);

    /* kinds of path */
    snprintf(p, sizeof p, "%s/full.h5", dir);
    FILE *fp = fopen(p, "w");
    fputs("runs worth keeping", fp);
    fclose(fp);
    snprintf(q, sizeof q, "%s/link.h5", dir);
    unlink(q);
    KB_CHECK(symlink(p, q) == 0, "symlink");
    char hard[1100], sub[1100], nodir[1100];
    snprintf(hard, sizeof hard, "%s/hard.h5", dir);
    unlink(hard);
    KB_CHECK(link(p, hard) == 0, "hard link");
    snprintf(sub, sizeof sub, "%s/sub", dir);
    mkdir(sub, 0755);
    snprintf(nodir, sizeof nodir, "%s/no/such/c.h5", dir);
    static const struct {
        int which; /* 0 the full file, 1 the symlink to it, 2 a directory, 3 a missing directory, 4 hard-linked */
        int overwrite;
        const char *needle;
    } rows[] = {
        {0, 0, "already exists"},
        {1, 1, "symbolic link"},
        {1, 0, "symbolic link"},
        {2, 1, "is a directory"},
        {3, 0, "No such file or directory"},
        {4, 1, "hard link"},
    };
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        const char *paths[] = {p, q, sub, nodir, hard};
        kb_claim *c = NULL;
        int rc = kb_record_claim(paths[rows[i].which], rows[i].overwrite, &c);
        KB_CHECK(rc == KB_EINVAL && !c && strstr(kb_strerror(rc), rows[i].needle),
                 "row %zu (%s, overwrite %d): refused with '%s': %s", i, paths[rows[i].which], rows[i].overwrite,
                 rows[i].needle, kb_strerror(rc));
    }
    KB_CHECK(file_size(p) == 18, "the refused paths left the file alone (%ld bytes)", file_size(p));
    unlink(hard);
    kb_claim *c0 = NULL;
    KB_CHECK(kb_record_claim(p, 1, &c0) == KB_OK, "overwrite claims a lone file: %s", kb_strerror(KB_EINVAL));
    KB_CHECK(file_size(p) == 18, "a claim truncates nothing (%ld bytes)", file_size(p));
    kb_record_claim_free(c0);
    KB_CHECK(exists(p), "the existing file stays after the claim ends");

    /* the lock */
    kb_claim *c = NULL, *c2 = NULL;
    int rc = kb_record_claim(out, 0, &c);
    KB_CHECK(rc == KB_OK && exists(out) && file_size(out) == 0 && exists(lock), "claim a new file: %s",
             kb_strerror(rc));
    for (int ow = 0; ow <= 1; ow++) {
        char want[64];
        snprintf(want, sizeof want, "pid %ld", (long)getpid());
        rc = kb_record_claim(out, ow, &c2);
        KB_CHECK(rc == KB_EINVAL && !c2 && strstr(kb_strerror(rc), "being recorded") && strstr(kb_strerror(rc), want),
                 "second claim (overwrite %d) refused, naming the holder: %s", ow, kb_strerror(rc));
    }
    long pid = 0;
    KB_CHECK(kb_record_being_recorded(out, &pid) == 1 && pid == getpid(), "being recorded by us (%ld)", pid);
    kb_recover_report rep;
    rc = kb_record_recover(out, &rep);
    KB_CHECK(rc == KB_EINVAL && strstr(kb_strerror(rc), "being recorded"), "recover refused: %s", kb_strerror(rc));

    /* detaching: the child goes on holding it, the parent lets go */
    int go[2], said[2];
    KB_CHECK(pipe(go) == 0 && pipe(said) == 0, "pipes");
    pid_t ch = fork();
    if (ch == 0) {
        char x;
        kb_record_claim_here(c);
        if (write(said[1], "h", 1) != 1 || read(go[0], &x, 1) != 1)
            _exit(2);
        kb_record_claim_free(c);
        _exit(0);
    }
    char x;
    KB_CHECK(read(said[0], &x, 1) == 1, "child holds the claim");
    kb_record_claim_free(c); /* the parent, no longer the holder: closes only */
    KB_CHECK(exists(lock) && kb_record_being_recorded(out, &pid) == 1 && pid == ch,
             "after the parent let go the child holds it (pid %ld, child %ld)", pid, (long)ch);
    KB_CHECK(write(go[1], "g", 1) == 1, "tell the child");
    int st;
    waitpid(ch, &st, 0);
    KB_CHECK(WIFEXITED(st) && WEXITSTATUS(st) == 0, "child ended (%d)", st);
    KB_CHECK(!exists(lock) && !exists(out), "the holder removed the lock and the empty file it created");
    KB_CHECK(kb_record_being_recorded(out, &pid) == 0, "nobody records it now");

    /* a holder killed leaves its lock file, unlocked: no obstacle */
    ch = fork();
    if (ch == 0) {
        kb_claim *k = NULL;
        if (kb_record_claim(out, 0, &k) != KB_OK)
            _exit(2);
        raise(SIGKILL);
        _exit(3);
    }
    waitpid(ch, &st, 0);
    KB_CHECK(WIFSIGNALED(st) && exists(lock), "a killed holder left its lock file");
    rc = kb_record_claim(out, 1, &c);
    KB_CHECK(rc == KB_OK, "a stale lock file is taken: %s", kb_strerror(rc));
    kb_record_claim_free(c);
    /* ... and kneebench recover, run after such a crash, removes one */
    int fd = open(lock, O_CREAT | O_WRONLY, 0644);
    KB_CHECK(fd >= 0 && write(fd, "1\n", 2) == 2, "a stale lock file");
    close(fd);
    kb_record_recover(out, &rep); /* the empty file itself is not HDF5: refused after */
    KB_CHECK(!exists(lock), "recover removed the stale lock file");
    close(go[0]), close(go[1]), close(said[0]), close(said[1]);
}

/* One byte over a pipe, each way: the stages of a child writer. */
static void say(int fd, char c) { KB_CHECK(write(fd, &c, 1) == 1, "pipe write"); }
static char hear(int fd)
{
    char c = 0;
    return read(fd, &c, 1) == 1 ? c : 0;
}

/* A file being recorded, read by the campaign reader at each stage of a recorder in
 * another process (kb_file.h): before any run, during run 1 (the run in progress left
 * out with a note, its flushed samples counted), between runs (the finished run read
 * whole: the recorder lets SWMR readers in there too), during run 2, and after the
 * recorder closed it (an ordinary file). At every live stage the reader says who
 * records it, and every writer is refused with the file left as it was. */
static void test_live_reader(void)
{
    const char *tmp = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
    char fn[1000], who[1100];
    int down[2], up[2];
    kb_geometry g = kb_geometry_default();
    snprintf(fn, sizeof fn, "%s/live.h5", tmp);
    unlink(fn);
    KB_CHECK(pipe(down) == 0 && pipe(up) == 0, "pipes");
    pid_t w = fork();
    if (w == 0) {
        kb_recorder *r;
        kb_run_info a = info_for("F090E180_normal"), b = info_for("F000E000_slow");
        if (kb_record_open(fn, &g, 1, &r))
            _exit(2);
        say(up[1], '1'), hear(down[0]);
        if (kb_record_run_begin(r, &a))
            _exit(3);
        append_range(r, 0, 3000);
        if (kb_record_flush(r))
            _exit(4);
        append_range(r, 3000, 3500); /* buffered: not on disk yet */
        say(up[1], '2'), hear(down[0]);
        if (kb_record_run_end(r, "complete", NULL))
            _exit(5);
        say(up[1], '3'), hear(down[0]);
        if (kb_record_run_begin(r, &b))
            _exit(6);
        append_range(r, 0, 100);
        if (kb_record_flush(r))
            _exit(7);
        say(up[1], '4'), hear(down[0]);
        _exit(kb_record_close(r) == KB_OK ? 0 : 8);
    }
    snprintf(who, sizeof who, "%s is being recorded by test_record, pid %ld", fn, (long)w);
    static const struct {
        char stage;
        size_t nruns;         /* finished runs listed */
        const char *progress; /* the run in progress, or NULL */
        long long so_far;     /* its samples flushed */
    } rows[] = {
        {'1', 0, NULL, 0},
        {'2', 0, "F090E180_normal", 3000},
        {'3', 1, NULL, 0},
        {'4', 1, "F000E000_slow", 100},
    };
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        KB_CHECK(hear(up[0]) == rows[i].stage, "recorder reached stage %c", rows[i].stage);
        kb_file *f = NULL, *wf = NULL;
        long long so_far = -1;
        struct stat before, after;
        int rc = kb_file_open(fn, 0, &f);
        KB_CHECK(rc == KB_OK, "stage %c: live read: %s", rows[i].stage, kb_strerror(rc));
        if (rc == KB_OK) {
            const char *now = kb_file_recording(f, &so_far), *live = kb_file_live(f);
            KB_CHECK(live && strstr(live, who), "stage %c: says it is live: %s", rows[i].stage, live ? live : "NULL");
            KB_CHECK(kb_file_nruns(f) == rows[i].nruns, "stage %c: %zu finished runs listed, want %zu", rows[i].stage,
                     kb_file_nruns(f), rows[i].nruns);
            KB_CHECK(rows[i].progress ? now && !strcmp(now, rows[i].progress) && so_far == rows[i].so_far : !now,
                     "stage %c: in progress %s (%lld so far)", rows[i].stage, now ? now : "none", so_far);
            KB_CHECK(!rows[i].progress || (kb_file_nnotes(f) == 1 && strstr(kb_file_note(f, 0), "being recorded by")),
                     "stage %c: the run in progress left out with a note: %s", rows[i].stage,
                     kb_file_nnotes(f) ? kb_file_note(f, 0) : "(none)");
            for (size_t k = 0; k < kb_file_nruns(f); k++) {
                kb_run *run = NULL;
                rc = kb_file_read_run(f, kb_file_run_name(f, k), &run);
                KB_CHECK(rc == KB_OK && run->n == 3500, "stage %c: finished run read whole: %s", rows[i].stage,
                         kb_strerror(rc));
                kb_run_free(run);
            }
            kb_file_close(f);
        }
        /* every writer refused, the file as it was */
        KB_CHECK(stat(fn, &before) == 0, "stat");
        rc = kb_file_open(fn, 1, &wf);
        KB_CHECK(rc == KB_EINVAL && !wf && strstr(kb_strerror(rc), who), "stage %c: open for writing refused: %s",
                 rows[i].stage, kb_strerror(rc));
        rc = kb_file_create(fn, &g, &wf);
        KB_CHECK(rc == KB_EINVAL && !wf && strstr(kb_strerror(rc), who), "stage %c: create refused: %s", rows[i].stage,
                 kb_strerror(rc));
        rc = kb_record_recover(fn, NULL);
        KB_CHECK(rc == KB_EINVAL && strstr(kb_strerror(rc), who), "stage %c: recover refused: %s", rows[i].stage,
                 kb_strerror(rc));
        KB_CHECK(stat(fn, &after) == 0 && after.st_size == before.st_size && after.st_ino == before.st_ino &&
                     after.st_mtime == before.st_mtime,
                 "stage %c: the refused writers left the file alone", rows[i].stage);
        say(down[1], 'g');
    }
    int st;
    waitpid(w, &st, 0);
    KB_CHECK(WIFEXITED(st) && WEXITSTATUS(st) == 0, "recorder ended (%d)", st);
    kb_file *f = NULL;
    int rc = kb_file_open(fn, 0, &f);
    KB_CHECK(rc == KB_OK && !kb_file_live(f) && kb_file_nruns(f) == 2, "closed: an ordinary file, 2 runs: %s",
             kb_strerror(rc));
    kb_file_close(f);
    close(down[0]), close(down[1]), close(up[0]), close(up[1]);
}

/* Claims other than a recorder's (kb_claim.h): a program writing a file whole keeps
 * readers out (it changes the file outside SWMR) and names itself; a lock file of an
 * older kneebench (a pid only) still refuses writers; a dead holder blocks nobody; and
 * HDF5_USE_FILE_LOCKING turned on is refused before a recorder starts. */
static void test_claim_kinds(void)
{
    const char *tmp = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
    char fn[1000], lock[1100], want[1200];
    int down[2], up[2];
    kb_geometry g = kb_geometry_default();
    kb_file *f = NULL;
    snprintf(fn, sizeof fn, "%s/whole.h5", tmp);
    snprintf(lock, sizeof lock, "%s.lock", fn);
    KB_CHECK(kb_file_create(fn, &g, &f) == KB_OK, "create %s", fn);
    kb_file_close(f);
    KB_CHECK(!exists(lock), "kb_file_close ended the claim");
    KB_CHECK(pipe(down) == 0 && pipe(up) == 0, "pipes");
    for (int old = 0; old <= 1; old++) {
        pid_t w = fork();
        if (w == 0) {
            kb_claim *c = NULL;
            if (!old && kb_claim_take(fn, KB_CLAIM_WRITE, NULL, &c) != KB_OK)
                _exit(2);
            if (old) { /* the claim's byte locked, the pid alone in the file (kb_claim.c) */
                struct flock fl = {.l_type = F_WRLCK, .l_whence = SEEK_SET, .l_start = 0, .l_len = 1};
                int d = open(lock, O_RDWR | O_CREAT, 0644);
                if (d < 0 || fcntl(d, F_OFD_SETLK, &fl) != 0 || write(d, "4242\n", 5) != 5)
                    _exit(3);
            }
            say(up[1], 'h'), hear(down[0]);
            kb_claim_free(c);
            _exit(0);
        }
        KB_CHECK(hear(up[0]) == 'h', "holder ready");
        kb_claim_holder h;
        KB_CHECK(kb_claim_holder_of(fn, &h) == 1, "held");
        if (old)
            snprintf(want, sizeof want, "%s is being recorded by another process, pid 4242", fn);
        else
            snprintf(want, sizeof want, "%s is being written by test_record, pid %ld", fn, (long)w);
        /* the reader: kept out of a file being written whole; a holder of unknown kind was
         * a recorder (all an older kneebench claimed with), so the file is read live */
        int rc = kb_file_open(fn, 0, &f);
        if (old)
            KB_CHECK(rc == KB_OK && kb_file_live(f) && strstr(kb_file_live(f), want), "old %d: the reader: %s", old,
                     rc == KB_OK ? kb_file_live(f) : kb_strerror(rc));
        else
            KB_CHECK(rc == KB_ESTATE && strstr(kb_strerror(rc), want), "old %d: the reader: %s", old, kb_strerror(rc));
        if (rc == KB_OK)
            kb_file_close(f);
        f = NULL;
        rc = kb_file_open(fn, 1, &f);
        KB_CHECK(rc == KB_EINVAL && strstr(kb_strerror(rc), want), "old %d: a second writer refused: %s", old,
                 kb_strerror(rc));
        say(down[1], 'g');
        int st;
        waitpid(w, &st, 0);
        KB_CHECK(WIFEXITED(st) && WEXITSTATUS(st) == 0, "holder ended (%d)", st);
    }
    /* the old holder's lock file is left, unlocked: readers and writers go on */
    KB_CHECK(exists(lock), "a lock file left behind");
    KB_CHECK(kb_file_open(fn, 1, &f) == KB_OK && !kb_file_live(f), "a stale lock file blocks nobody: %s",
             kb_strerror(KB_EINVAL));
    kb_file_close(f);
    KB_CHECK(!exists(lock), "the next writer removed it when done");
    setenv("HDF5_USE_FILE_LOCKING", "TRUE", 1);
    kb_claim *c = NULL;
    int rc = kb_record_claim(fn, 1, &c);
    KB_CHECK(rc == KB_EINVAL && strstr(kb_strerror(rc), "HDF5_USE_FILE_LOCKING"), "file locking forced on: %s",
             kb_strerror(rc));
    kb_record_claim_free(c);
    unsetenv("HDF5_USE_FILE_LOCKING");
    close(down[0]), close(down[1]), close(up[0]), close(up[1]);
}

/* The reading lock (kb_claim.h): a reader in it makes the recorder's edit wait, never
 * fail (it goes ahead after its wait); while the recorder edits, or waits to, no reader
 * gets in; a reader's lock keeps no writer from claiming the file. Lock states only, no
 * times: two open file descriptions of one process conflict as two processes would. */
static void test_reading_lock(void)
{
    const char *tmp = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
    char fn[1000], lock[1100];
    kb_claim *c = NULL;
    int e, r1 = -1, r2 = -1;
    snprintf(fn, sizeof fn, "%s/reading.h5", tmp);
    snprintf(lock, sizeof lock, "%s.lock", fn);
    KB_CHECK(kb_claim_take(fn, KB_CLAIM_RECORD, NULL, &c) == KB_OK, "claim");
    KB_CHECK((e = kb_claim_edit_open(fn)) >= 0, "the recorder's descriptor");
    KB_CHECK(kb_claim_read_lock(fn, &r1) == 1 && r1 >= 0, "a reader gets in");
    KB_CHECK(kb_claim_read_lock(fn, &r2) == 1, "and another beside it");
    kb_claim_read_unlock(r2);
    KB_CHECK(kb_claim_edit_lock(e, 0.02) == 0, "a reader that stays: the edit gives up waiting, goes ahead");
    KB_CHECK(kb_claim_read_lock(fn, &r2) == 0 && r2 < 0, "no new reader while the recorder edits");
    kb_claim_edit_unlock(e);
    kb_claim_read_unlock(r1);
    KB_CHECK(kb_claim_edit_lock(e, 0.02) == 1, "no reader: the edit lock at once");
    KB_CHECK(kb_claim_read_lock(fn, &r2) == 0, "readers kept out of the edit");
    kb_claim_edit_unlock(e);
    KB_CHECK(kb_claim_read_lock(fn, &r2) == 1, "let in again after it");
    kb_claim_holder h;
    KB_CHECK(kb_claim_holder_of(fn, &h) == 1 && kb_claim_is_ours(&h) && h.kind == KB_CLAIM_RECORD,
             "readers and edits leave the claim alone");
    close(e);
    kb_claim_free(c); /* its lock file goes; the reader still has the old one open */
    c = NULL;
    int fd = open(lock, O_CREAT | O_WRONLY, 0644); /* a lock file left behind, a reader in it */
    KB_CHECK(fd >= 0, "a lock file");
    close(fd);
    kb_claim_read_unlock(r2);
    KB_CHECK(kb_claim_read_lock(fn, &r1) == 1, "a reader in the left lock file");
    KB_CHECK(kb_claim_take(fn, KB_CLAIM_WRITE, NULL, &c) == KB_OK, "a reader keeps no writer out: %s",
             kb_strerror(KB_EINVAL));
    kb_claim_read_unlock(r1);
    kb_claim_free(c);
}

int main(void)
{
    test_layout();
    test_compression();
    test_write_amplification();
    test_crash();
    test_full_disk();
    test_not_campaign();
    test_crash_before_first_flush();
    test_claim();
    test_live_reader();
    test_claim_kinds();
    test_reading_lock();
    KB_CHECK(kb_record_recover("/nonexistent/x.h5", NULL) != KB_OK, "missing file refused");
    return kb_test_done("test_record");
}
