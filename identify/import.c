/* kneebench-import — CSV data measured elsewhere into a campaign file (SPEC §5;
 * kneebench-import(1)).
 *
 * Options apply to the CSV files that follow them, so one call can import several runs
 * with different metadata:
 *   kneebench import -o emps.h5 --cadence normal train.csv --cadence pulses pulses.csv
 */
#include <errno.h>
#include <getopt.h>
#include <hdf5.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "kb_cli.h"
#include "kb_error.h"
#include "kb_file.h"
#include "kb_geometry.h"
#include "kb_log.h"

static void usage(FILE *out)
{
    fprintf(out,
            "usage: kneebench import -o FILE.h5 [RUN OPTIONS] CSV [[RUN OPTIONS] CSV ...]\n"
            "Import CSV data measured elsewhere as runs of a campaign file (created when it does\n"
            "not exist, appended to when it does). CSV: '#' comment lines, a header row naming\n"
            "time_s, position_m, force_N and optionally position_cmd_m; other columns ignored.\n\n"
            "  -o, --out FILE       the campaign file (required)\n"
            "  --replace            create FILE anew even if it exists\n"
            "  --ac M --ab M        geometry of a new file [m] (default 0.030, 0.150)\n"
            "run options (apply to the CSV files after them):\n"
            "  --run ID             run id (default: the CSV's file name without .csv)\n"
            "  --dial-flexion N     flexion dial [deg] (default 0)\n"
            "  --dial-extension N   extension dial [deg] (default 0)\n"
            "  --cadence NAME       cadence (default normal: the cadence identify fits on)\n"
            "  --status S           complete (default), aborted or incomplete\n"
            "  --started ISO        start time (default: now)\n"
            "  --cycle-starts T0,T1,...  gait cycle boundaries [s]: cycle k is [Tk, Tk+1);\n"
            "                       without them the run is one cycle (index 0) throughout\n"
            "  --column NAME=COL    read NAME (time_s, position_m, force_N, position_cmd_m)\n"
            "                       from the CSV column COL\n"
            "  -q, --quiet          only errors;  -h, --help;  --version\n\n"
            "Exit status: 0 ok, 1 failure, 2 usage, 3 malformed CSV or campaign file.\n");
}

enum { COL_T, COL_X, COL_F, COL_XC, NCOL };
static const char *const col_names[NCOL] = {"time_s", "position_m", "force_N", "position_cmd_m"};

typedef struct run_opts {
    char run[KB_RUN_ID_MAX];
    int df, de;
    char cadence[16], status[16], started[40];
    double *starts;
    size_t nstarts;
    char map[NCOL][128];
} run_opts;

typedef struct table {
    size_t n, cap;
    double *c[NCOL];
    int has_cmd;
} table;

static void table_free(table *tb)
{
    for (int k = 0; k < NCOL; k++)
        free(tb->c[k]);
}

/* Strip blanks and the line end; and, for a cell (unquote), one pair of quotes. A whole
 * line is trimmed without unquoting: a header "time_s",...,"force_N" starts and ends
 * with a quote that belongs to its first and last cells. */
static char *trim_q(char *s, int unquote)
{
    while (*s == ' ' || *s == '\t')
        s++;
    size_t l = strlen(s);
    while (l && (s[l - 1] == ' ' || s[l - 1] == '\t' || s[l - 1] == '\r' || s[l - 1] == '\n'))
        s[--l] = '\0';
    if (unquote && l >= 2 && s[0] == '"' && s[l - 1] == '"') {
        s[l - 1] = '\0';
        s++;
    }
    return s;
}

static char *trim(char *s)
{
    return trim_q(s, 1);
}

/* Split at commas in place; returns the number of fields (fields[] gets up to max). */
static int split(char *line, char **fields, int max)
{
    int n = 0;
    char *s = line;
    for (;;) {
        char *c = strchr(s, ',');
        if (c)
            *c = '\0';
        if (n < max)
            fields[n] = trim(s);
        n++;
        if (!c)
            break;
        s = c + 1;
    }
    return n;
}

#define MAXF 256

/* Read the CSV: errors name the file, the line and the column. */
static int read_csv(const char *path, const run_opts *ro, table *tb)
{
    FILE *fp = fopen(path, "r");
    char *line = NULL, *fields[MAXF];
    size_t cap = 0;
    ssize_t len;
    long lineno = 0;
    int idx[NCOL] = {-1, -1, -1, -1}, nh = 0, rc = KB_OK;

    memset(tb, 0, sizeof *tb);
    if (!fp)
        return kb_error(errno == ENOENT ? KB_ENOENT : KB_EIO, "%s: cannot open: %s", path, strerror(errno));
    while ((len = getline(&line, &cap, fp)) != -1) {
        lineno++;
        char *s = trim_q(line, 0);
        if (*s == '#' || *s == '\0')
            continue;
        int nf = split(s, fields, MAXF);
        if (!nh) {
            if (nf > MAXF) {
                rc = kb_error(KB_EFORMAT, "%s:%ld: the header has more than %d columns", path, lineno, MAXF);
                goto out;
            }
            nh = nf;
            for (int k = 0; k < NCOL; k++) {
                const char *want = ro->map[k][0] ? ro->map[k] : col_names[k];
                for (int j = 0; j < nf; j++)
                    if (!strcmp(fields[j], want)) {
                        if (idx[k] >= 0) {
                            rc = kb_error(KB_EFORMAT, "%s:%ld: column '%s' appears twice in the header", path, lineno,
                                          want);
                            goto out;
                        }
                        idx[k] = j;
                    }
                if (idx[k] < 0 && k != COL_XC) {
                    rc = kb_error(KB_EFORMAT,
                                  "%s:%ld: the header has no column '%s' (a CSV needs time_s, position_m, force_N; "
                                  "--column %s=NAME reads it from another column)",
                                  path, lineno, want, col_names[k]);
                    goto out;
                }
            }
            tb->has_cmd = idx[COL_XC] >= 0;
            continue;
        }
        if (nf != nh) {
            rc = kb_error(KB_EFORMAT, "%s:%ld: %d fields, but the header has %d columns", path, lineno, nf, nh);
            goto out;
        }
        if (tb->n == tb->cap) {
            size_t nc = tb->cap ? 2 * tb->cap : 4096;
            for (int k = 0; k < NCOL; k++) {
                double *p = realloc(tb->c[k], sizeof(double) * nc);
                if (!p) {
                    rc = kb_error(KB_ENOMEM, "%s: out of memory at line %ld", path, lineno);
                    goto out;
                }
                tb->c[k] = p;
            }
            tb->cap = nc;
        }
        for (int k = 0; k < NCOL; k++) {
            if (idx[k] < 0)
                continue;
            char *end;
            const char *fv = fields[idx[k]];
            errno = 0;
            double v = strtod(fv, &end);
            if (*fv == '\0' || *end != '\0' || errno == ERANGE || !isfinite(v)) {
                rc = kb_error(KB_EFORMAT, "%s:%ld: column %d (%s): '%s' is not a finite number", path, lineno,
                              idx[k] + 1, col_names[k], fv);
                goto out;
            }
            tb->c[k][tb->n] = v;
        }
        if (tb->n > 0 && !(tb->c[COL_T][tb->n] > tb->c[COL_T][tb->n - 1])) {
            rc = kb_error(KB_EFORMAT, "%s:%ld: column %d (time_s): time %.9g does not increase (previous %.9g)", path,
                          lineno, idx[COL_T] + 1, tb->c[COL_T][tb->n], tb->c[COL_T][tb->n - 1]);
            goto out;
        }
        tb->n++;
    }
    if (ferror(fp))
        rc = kb_error(KB_EIO, "%s: read error at line %ld", path, lineno + 1);
    else if (!nh)
        rc = kb_error(KB_EFORMAT, "%s: no header row (only comments or nothing)", path);
    else if (tb->n < 2)
        rc = kb_error(KB_EFORMAT, "%s: %zu data rows; a run needs at least 2", path, tb->n);
out:
    free(line);
    fclose(fp);
    if (rc)
        table_free(tb);
    return rc;
}

static int cmp_d(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static int import_one(kb_file *f, const char *path, const run_opts *ro)
{
    table tb;
    int rc = read_csv(path, ro, &tb);
    if (rc)
        return rc;
    kb_run *run = kb_run_new(tb.n, 0);
    double *d = malloc(sizeof(double) * (tb.n - 1));
    if (!run || !d) {
        free(d);
        kb_run_free(run);
        table_free(&tb);
        return kb_error(KB_ENOMEM, "out of memory");
    }
    kb_run_info *ri = &run->info;
    if (ro->run[0]) {
        snprintf(ri->id, sizeof ri->id, "%.*s", (int)sizeof ri->id - 1, ro->run);
    } else {
        const char *b = strrchr(path, '/');
        b = b ? b + 1 : path;
        snprintf(ri->id, sizeof ri->id, "%s", b);
        char *dot = strrchr(ri->id, '.');
        if (dot && !strcmp(dot, ".csv"))
            *dot = '\0';
        for (char *c = ri->id; *c; c++)
            if (*c == '/' || *c == ' ')
                *c = '_';
    }
    ri->dial_flexion = ro->df;
    ri->dial_extension = ro->de;
    snprintf(ri->cadence, sizeof ri->cadence, "%s", ro->cadence);
    snprintf(ri->status, sizeof ri->status, "%s", ro->status);
    if (ro->started[0]) {
        snprintf(ri->started, sizeof ri->started, "%s", ro->started);
    } else {
        time_t now = time(NULL);
        struct tm tm;
        gmtime_r(&now, &tm);
        strftime(ri->started, sizeof ri->started, "%Y-%m-%dT%H:%M:%SZ", &tm);
    }
    /* rate_hz from the time column: the median interval, robust to gaps. */
    for (size_t i = 0; i + 1 < tb.n; i++)
        d[i] = tb.c[COL_T][i + 1] - tb.c[COL_T][i];
    qsort(d, tb.n - 1, sizeof *d, cmp_d);
    ri->rate_hz = 1.0 / d[(tb.n - 2) / 2];
    /* Times printed with a few decimals (0.001000) give 1/median a rounding tail:
     * keep 9 significant digits. */
    {
        char buf[64];
        snprintf(buf, sizeof buf, "%.9g", ri->rate_hz);
        ri->rate_hz = strtod(buf, NULL);
    }
    free(d);
    double t0 = tb.c[COL_T][0];
    for (size_t i = 0; i < tb.n; i++) {
        run->time[i] = tb.c[COL_T][i] - t0; /* time from run start (SPEC §5) */
        run->position[i] = tb.c[COL_X][i];
        run->force[i] = tb.c[COL_F][i];
        run->position_cmd[i] = tb.has_cmd ? tb.c[COL_XC][i] : tb.c[COL_X][i];
        run->flags[i] = 0;
    }
    if (ro->nstarts >= 2) {
        ri->cycles = (int)(ro->nstarts - 1);
        ri->cycle_period_s = (ro->starts[ro->nstarts - 1] - ro->starts[0]) / (double)(ro->nstarts - 1);
        for (size_t i = 0; i < tb.n; i++) {
            double t = tb.c[COL_T][i];
            run->cycle[i] = -1;
            run->phase[i] = 0;
            for (size_t k = 0; k + 1 < ro->nstarts; k++)
                if (t >= ro->starts[k] && t < ro->starts[k + 1]) {
                    run->cycle[i] = (int32_t)k;
                    run->phase[i] = (t - ro->starts[k]) / (ro->starts[k + 1] - ro->starts[k]);
                    break;
                }
        }
    } else {
        double dur = run->time[tb.n - 1];
        ri->cycles = 1;
        ri->cycle_period_s = dur;
        for (size_t i = 0; i < tb.n; i++) {
            run->cycle[i] = 0;
            run->phase[i] = dur > 0 ? run->time[i] / dur : 0;
        }
    }
    rc = kb_file_write_run(f, run);
    if (rc == KB_OK) {
        /* Where the run came from: an extra attribute (readers ignore what they do not know). */
        char gpath[KB_RUN_ID_MAX + 8];
        snprintf(gpath, sizeof gpath, "/runs/%s", ri->id);
        hid_t g = H5Gopen2((hid_t)kb_file_hid(f), gpath, H5P_DEFAULT);
        if (g >= 0) {
            hid_t st = H5Tcopy(H5T_C_S1), sp = H5Screate(H5S_SCALAR), a;
            H5Tset_size(st, H5T_VARIABLE);
            H5Tset_cset(st, H5T_CSET_UTF8);
            a = H5Acreate2(g, "imported_from", st, sp, H5P_DEFAULT, H5P_DEFAULT);
            if (a >= 0) {
                H5Awrite(a, st, &path);
                H5Aclose(a);
            }
            H5Sclose(sp);
            H5Tclose(st);
            H5Gclose(g);
        }
        kb_info("%s -> run %s: %zu samples at %.6g Hz, %d cycle(s), cadence %s, dials F%dE%d%s", path, ri->id, tb.n,
                ri->rate_hz, ri->cycles, ri->cadence, ri->dial_flexion, ri->dial_extension,
                tb.has_cmd ? "" : " (no position_cmd_m: position_cmd = position)");
    } else {
        kb_error_prefix(rc, "%s: ", path);
    }
    kb_run_free(run);
    table_free(&tb);
    return rc;
}

static int parse_int(const char *s, int *out)
{
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (errno || end == s || *end || v < -100000 || v > 100000)
        return -1;
    *out = (int)v;
    return 0;
}

static int parse_pos(const char *s, double *out)
{
    char *end;
    errno = 0;
    *out = strtod(s, &end);
    return errno || end == s || *end || !(*out > 0) || !isfinite(*out) ? -1 : 0;
}

static int parse_starts(const char *s, run_opts *ro)
{
    char *copy = strdup(s), *tok, *save = NULL;
    size_t n = 0;
    if (!copy)
        return -1;
    free(ro->starts);
    ro->starts = malloc(sizeof(double) * (strlen(s) / 2 + 2));
    if (!ro->starts) {
        free(copy);
        return -1;
    }
    for (tok = strtok_r(copy, ",", &save); tok; tok = strtok_r(NULL, ",", &save)) {
        char *end;
        double v = strtod(tok, &end);
        if (end == tok || *end || !isfinite(v) || (n && !(v > ro->starts[n - 1]))) {
            free(copy);
            return -1;
        }
        ro->starts[n++] = v;
    }
    free(copy);
    ro->nstarts = n;
    return n >= 2 ? 0 : -1;
}

int main(int argc, char **argv)
{
    static const struct option lo[] = {{"out", required_argument, 0, 'o'},
                                       {"replace", no_argument, 0, 'R'},
                                       {"ac", required_argument, 0, 1},
                                       {"ab", required_argument, 0, 2},
                                       {"run", required_argument, 0, 3},
                                       {"dial-flexion", required_argument, 0, 4},
                                       {"dial-extension", required_argument, 0, 5},
                                       {"cadence", required_argument, 0, 6},
                                       {"status", required_argument, 0, 7},
                                       {"started", required_argument, 0, 8},
                                       {"cycle-starts", required_argument, 0, 9},
                                       {"column", required_argument, 0, 10},
                                       {"quiet", no_argument, 0, 'q'},
                                       {"help", no_argument, 0, 'h'},
                                       {"version", no_argument, 0, 'V'},
                                       {0, 0, 0, 0}};
    run_opts ro;
    const char *out = NULL, *csvs[256];
    run_opts per[256];
    size_t ncsv = 0;
    int replace = 0, opt, rc = KB_OK;
    kb_geometry g = kb_geometry_default();

    kb_log_init(argv[0], KB_LOG_INFO);
    memset(&ro, 0, sizeof ro);
    snprintf(ro.cadence, sizeof ro.cadence, "normal");
    snprintf(ro.status, sizeof ro.status, "complete");
    /* "+": stop at each CSV so the options before it are its run options. */
    for (;;) {
        while ((opt = getopt_long(argc, argv, "+o:qh", lo, NULL)) != -1) {
            switch (opt) {
            case 'o': out = optarg; break;
            case 'R': replace = 1; break;
            case 1:
            case 2:
                if (parse_pos(optarg, opt == 1 ? &g.ac : &g.ab)) {
                    kb_err("--%s: '%s' is not a positive length in metres", opt == 1 ? "ac" : "ab", optarg);
                    return KB_EXIT_USAGE;
                }
                break;
            case 3:
                if (!*optarg || strchr(optarg, '/') || strlen(optarg) >= KB_RUN_ID_MAX) {
                    kb_err("--run: '%s' is not a run id (non-empty, no '/', < %d characters)", optarg, KB_RUN_ID_MAX);
                    return KB_EXIT_USAGE;
                }
                snprintf(ro.run, sizeof ro.run, "%s", optarg);
                break;
            case 4:
            case 5:
                if (parse_int(optarg, opt == 4 ? &ro.df : &ro.de)) {
                    kb_err("--%s: '%s' is not an integer (degrees)", lo[opt + 1].name, optarg);
                    return KB_EXIT_USAGE;
                }
                break;
            case 6:
                if (!*optarg || strlen(optarg) >= sizeof ro.cadence) {
                    kb_err("--cadence: '%s' must be 1..%zu characters", optarg, sizeof ro.cadence - 1);
                    return KB_EXIT_USAGE;
                }
                snprintf(ro.cadence, sizeof ro.cadence, "%s", optarg);
                break;
            case 7:
                if (strcmp(optarg, "complete") && strcmp(optarg, "aborted") && strcmp(optarg, "incomplete")) {
                    kb_err("--status: '%s' is not complete, aborted or incomplete", optarg);
                    return KB_EXIT_USAGE;
                }
                snprintf(ro.status, sizeof ro.status, "%s", optarg);
                break;
            case 8: snprintf(ro.started, sizeof ro.started, "%s", optarg); break;
            case 9:
                if (parse_starts(optarg, &ro)) {
                    kb_err("--cycle-starts: '%s' is not two or more increasing times in seconds", optarg);
                    return KB_EXIT_USAGE;
                }
                break;
            case 10: {
                const char *eq = strchr(optarg, '=');
                int k;
                for (k = 0; k < NCOL; k++)
                    if (eq && (size_t)(eq - optarg) == strlen(col_names[k]) && !strncmp(optarg, col_names[k], eq - optarg))
                        break;
                if (!eq || k == NCOL || !eq[1] || strlen(eq + 1) >= sizeof ro.map[0]) {
                    kb_err("--column: '%s' is not NAME=COLUMN with NAME one of time_s, position_m, force_N, "
                           "position_cmd_m",
                           optarg);
                    return KB_EXIT_USAGE;
                }
                snprintf(ro.map[k], sizeof ro.map[k], "%s", eq + 1);
                break;
            }
            case 'q': kb_log_set_level(KB_LOG_ERROR); break;
            case 'h': usage(stdout); return KB_EXIT_OK;
            case 'V': kb_cli_version(argv[0]); return KB_EXIT_OK;
            default: usage(stderr); return KB_EXIT_USAGE;
            }
        }
        if (optind >= argc)
            break;
        if (ncsv == sizeof csvs / sizeof csvs[0]) {
            kb_err("too many CSV files (at most %zu per call)", ncsv);
            return KB_EXIT_USAGE;
        }
        csvs[ncsv] = argv[optind++];
        per[ncsv] = ro;
        if (ro.nstarts) { /* each run keeps its own copy of the boundaries */
            per[ncsv].starts = malloc(sizeof(double) * ro.nstarts);
            if (!per[ncsv].starts)
                return KB_EXIT_FAIL;
            memcpy(per[ncsv].starts, ro.starts, sizeof(double) * ro.nstarts);
        }
        ro.run[0] = '\0'; /* a run id names one run only */
        ncsv++;
    }
    free(ro.starts);
    if (!out || ncsv == 0) {
        kb_err(!out ? "no campaign file given (-o FILE.h5)" : "no CSV file given");
        usage(stderr);
        return KB_EXIT_USAGE;
    }
    if ((rc = kb_geometry_check(&g)) != KB_OK) {
        kb_err("%s", kb_strerror(rc));
        return KB_EXIT_USAGE;
    }
    kb_file *f = NULL;
    if (!replace && access(out, F_OK) == 0)
        rc = kb_file_open(out, 1, &f);
    else
        rc = kb_file_create(out, &g, &f);
    if (rc) {
        kb_err("%s", kb_strerror(rc));
        return kb_exit_code(rc);
    }
    for (size_t i = 0; i < ncsv && rc == KB_OK; i++) {
        rc = import_one(f, csvs[i], &per[i]);
        if (rc)
            kb_err("%s", kb_strerror(rc));
    }
    for (size_t i = 0; i < ncsv; i++)
        free(per[i].starts);
    kb_file_close(f);
    return kb_exit_code(rc);
}
