/* kb_cli.h — what every kneebench program shares at its command line:
 * exit codes (documented in kneebench(1)), --help/--version, and mapping library
 * status codes to exit codes. */
#ifndef KB_CLI_H
#define KB_CLI_H

#include <stdio.h>

enum kb_exit {
    KB_EXIT_OK = 0,        /* success */
    KB_EXIT_FAIL = 1,      /* the job failed (I/O, numerics, internal) */
    KB_EXIT_USAGE = 2,     /* bad command line or configuration */
    KB_EXIT_DATA = 3,      /* bad input data: malformed table, CSV, HDF5 file */
    KB_EXIT_FRAME = 4,     /* load frame unreachable, lost for good, or answering wrongly */
    KB_EXIT_INTERLOCK = 5, /* a software interlock stopped the run */
    KB_EXIT_STOPPED = 6    /* stopped by a signal (SIGTERM, SIGINT): run marked aborted */
};

/* Exit code for a library status. */
int kb_exit_code(int status);

/* Print "PROGRAM (kneebench) VERSION" to stdout. */
void kb_cli_version(const char *progname);

/* True when argv holds --help or -h (anywhere) — programs print their usage. */
int kb_cli_wants(int argc, char **argv, const char *flag);

/* Find a data file the programs ship (Winter's table, thesis tables): in
 * $KNEEBENCH_DATADIR, then the installed data directory, then SRCSUB of the source tree
 * (so a build tree works without installing). The path found goes to buf; 0 when found,
 * -1 otherwise, and then buf says where it looked ("$KNEEBENCH_DATADIR, DIR, DIR"), for
 * the program's message. */
int kb_cli_datafile(const char *name, const char *srcsub, char *buf, size_t len);

#endif
