#include "kb_cli.h"
#include "kb_error.h"

#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#ifndef KB_DATADIR
#define KB_DATADIR "/usr/local/share/kneebench"
#endif
#ifndef KB_SRCDIR
#define KB_SRCDIR "."
#endif

#ifndef PACKAGE_VERSION
#define PACKAGE_VERSION "unknown"
#endif

int kb_exit_code(int status)
{
    switch (status) {
    case KB_OK: return KB_EXIT_OK;
    case KB_EINVAL: return KB_EXIT_USAGE;
    case KB_EFORMAT:
    case KB_ERANGE:
    case KB_ENOENT: return KB_EXIT_DATA;
    case KB_ELINK:
    case KB_EFRAME:
    case KB_ETIMEOUT: return KB_EXIT_FRAME;
    case KB_EINTERLOCK: return KB_EXIT_INTERLOCK;
    case KB_EINTR: return KB_EXIT_STOPPED;
    default: return KB_EXIT_FAIL;
    }
}

void kb_cli_version(const char *progname)
{
    const char *slash = strrchr(progname, '/');
    printf("%s (kneebench) %s\n", slash ? slash + 1 : progname, PACKAGE_VERSION);
}

int kb_cli_wants(int argc, char **argv, const char *flag)
{
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--"))
            break;
        if (!strcmp(argv[i], flag))
            return 1;
    }
    return 0;
}

int kb_cli_datafile(const char *name, const char *srcsub, char *buf, size_t len)
{
    char src[1024];
    snprintf(src, sizeof src, "%s/%s", KB_SRCDIR, srcsub);
    const char *dirs[3] = {getenv("KNEEBENCH_DATADIR"), KB_DATADIR, src};
    for (int i = 0; i < 3; i++) {
        if (!dirs[i] || !*dirs[i])
            continue;
        char tmp[4096], *real;
        snprintf(tmp, sizeof tmp, "%s/%s", dirs[i], name);
        if (access(tmp, R_OK) == 0 && (real = realpath(tmp, NULL))) {
            snprintf(buf, len, "%s", real);
            free(real);
            return 0;
        }
    }
    snprintf(buf, len, "$KNEEBENCH_DATADIR, %s, %s", KB_DATADIR, src);
    return -1;
}
