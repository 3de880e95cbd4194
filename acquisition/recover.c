/* kneebench recover — make a campaign file readable again after the daemon crashed
 * (kneebench-recover(1)); the work is kb_record_recover (kb_record.h). */
#include "kb_cli.h"
#include "kb_error.h"
#include "kb_log.h"
#include "kb_record.h"

#include <stdio.h>
#include <string.h>

static void usage(FILE *out)
{
    fprintf(out, "usage: kneebench recover [--quiet] FILE.h5...\n"
                 "Clear the crashed writer's mark keeping every flushed sample, trim each run to\n"
                 "its common length, and mark unfinished runs \"incomplete\".\n"
                 "Exit: 0 recovered (or nothing to do), 1 failure, 2 usage, 3 not a kneebench file.\n");
}

int main(int argc, char **argv)
{
    int quiet = 0, code = KB_EXIT_OK, nfiles = 0;
    kb_log_init(argv[0], KB_LOG_INFO);
    if (kb_cli_wants(argc, argv, "--help") || kb_cli_wants(argc, argv, "-h")) {
        usage(stdout);
        return KB_EXIT_OK;
    }
    if (kb_cli_wants(argc, argv, "--version")) {
        kb_cli_version("kneebench-recover");
        return KB_EXIT_OK;
    }
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--quiet") || !strcmp(argv[i], "-q")) {
            quiet = 1;
            continue;
        }
        if (argv[i][0] == '-') {
            kb_err("unknown option '%s'", argv[i]);
            usage(stderr);
            return KB_EXIT_USAGE;
        }
        kb_recover_report rep;
        int rc = kb_record_recover(argv[i], &rep);
        nfiles++;
        if (rc != KB_OK) {
            kb_err("%s", kb_strerror(rc));
            code = kb_exit_code(rc) == KB_EXIT_USAGE ? KB_EXIT_FAIL : kb_exit_code(rc);
            continue;
        }
        if (!quiet)
            printf("%s: %s; %zu runs, %zu marked incomplete (%llu samples kept), %zu trimmed to "
                   "equal length\n",
                   kb_tty(argv[i]), rep.was_open ? "was left open by a writer, now readable" : "was closed properly",
                   rep.nruns, rep.repaired, (unsigned long long)rep.samples, rep.trimmed);
        if (rep.removed)
            kb_warn("%s: removed %zu run(s) the crash caught before any sample, their metadata "
                    "half written (last: %s)", argv[i], rep.removed, rep.removed_run);
        if (rep.unmarked)
            kb_warn("%s: %zu run(s) could not be marked (the crash cut their metadata; last: "
                    "%s); their data, if any, is readable", argv[i], rep.unmarked, rep.unmarked_run);
    }
    if (!nfiles) {
        usage(stderr);
        return KB_EXIT_USAGE;
    }
    return code;
}
