/* kneebench status — ask a running kneebenchd how far it is (kneebench-status(1)), or
 * tell it the operator has set the dials (--continue). Talks to the daemon's status
 * socket (protocol in kb_dstatus.h). */
#include "kb_cli.h"
#include "kb_config.h"
#include "kb_dstatus.h"
#include "kb_error.h"
#include "kb_log.h"

#include <errno.h>
#include <getopt.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

static void usage(FILE *out)
{
    fprintf(out, "usage: kneebench status [--socket PATH | --run-dir DIR | --config FILE] "
                 "[--json] [--continue]\n"
                 "Print the progress of a running kneebenchd; --continue confirms the dials.\n"
                 "Exit: 0 answered, 1 no daemon answers or it refused, 2 usage (or a run directory\n"
                 "that is not ours), 6 --continue while the daemon\n"
                 "is not waiting for the operator.\n");
}

int main(int argc, char **argv)
{
    static kb_config cfg;
    const char *sock = NULL, *rundir = NULL, *config = NULL;
    int json = 0, cont = 0, o;
    enum { O_SOCK = 256, O_RUNDIR, O_JSON, O_CONT, O_VERSION };
    static const struct option opts[] = {
        {"socket", required_argument, 0, O_SOCK}, {"run-dir", required_argument, 0, O_RUNDIR},
        {"config", required_argument, 0, 'c'}, {"json", no_argument, 0, O_JSON},
        {"continue", no_argument, 0, O_CONT}, {"help", no_argument, 0, 'h'},
        {"version", no_argument, 0, O_VERSION}, {0, 0, 0, 0}};
    kb_log_init("kneebench-status", KB_LOG_INFO);
    while ((o = getopt_long(argc, argv, "c:h", opts, NULL)) != -1) {
        switch (o) {
        case O_SOCK: sock = optarg; break;
        case O_RUNDIR: rundir = optarg; break;
        case 'c': config = optarg; break;
        case O_JSON: json = 1; break;
        case O_CONT: cont = 1; break;
        case 'h': usage(stdout); return KB_EXIT_OK;
        case O_VERSION: kb_cli_version("kneebench-status"); return KB_EXIT_OK;
        default: usage(stderr); return KB_EXIT_USAGE;
        }
    }
    if (optind < argc) {
        usage(stderr);
        return KB_EXIT_USAGE;
    }
    char path[KB_CONFIG_PATH_MAX + 32];
    if (sock)
        snprintf(path, sizeof path, "%s", sock);
    else {
        kb_config_defaults(&cfg);
        if (geteuid() != 0) /* the daemon's default for non-root users */
            kb_ds_user_run_dir(cfg.run_dir, sizeof cfg.run_dir);
        if (config) {
            int rc = kb_config_read(config, &cfg);
            if (rc != KB_OK) {
                kb_err("%s", kb_strerror(rc));
                return KB_EXIT_USAGE;
            }
        }
        /* A socket in a directory someone else controls may be theirs, answering for a
         * daemon: not asked (a --socket named outright is the user's choice). */
        const char *dir = rundir ? rundir : cfg.run_dir;
        int rc = kb_ds_check_run_dir(dir);
        if (rc != KB_OK && rc != KB_ENOENT) {
            kb_err("%s", kb_strerror(rc));
            return KB_EXIT_USAGE;
        }
        snprintf(path, sizeof path, "%s/%s", dir, KB_STATUS_SOCKET);
    }
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    if (strlen(path) >= sizeof a.sun_path) {
        kb_err("socket path too long: %s", path);
        return KB_EXIT_USAGE;
    }
    snprintf(a.sun_path, sizeof a.sun_path, "%s", path);
    int fd = socket(AF_UNIX, SOCK_STREAM, 0);
    if (fd < 0 || connect(fd, (struct sockaddr *)&a, sizeof a) < 0) {
        kb_err("no kneebenchd answers at %s: %s", path, strerror(errno));
        return KB_EXIT_FAIL;
    }
    const char *req = cont ? "continue\n" : json ? "status json\n" : "status\n";
    if (write(fd, req, strlen(req)) != (ssize_t)strlen(req)) {
        kb_err("%s: %s", path, strerror(errno));
        return KB_EXIT_FAIL;
    }
    char buf[4096];
    size_t n = 0;
    struct pollfd p = {.fd = fd, .events = POLLIN};
    while (n < sizeof buf - 1 && poll(&p, 1, 2000) == 1) {
        ssize_t r = read(fd, buf + n, sizeof buf - 1 - n);
        if (r <= 0)
            break;
        n += (size_t)r;
    }
    close(fd);
    buf[n] = 0;
    if (!n) {
        kb_err("kneebenchd at %s did not answer", path);
        return KB_EXIT_FAIL;
    }
    if (!strncmp(buf, "error: ", 7)) { /* refused: not ours, or a request it does not know */
        kb_err("kneebenchd at %s: %s", path, strtok(buf + 7, "\n"));
        return KB_EXIT_FAIL;
    }
    /* the daemon's answer as it came, each line escaped for the terminal (kb_tty): a
     * socket someone else listens on may send anything */
    for (char *line = buf, *nl; *line; line = nl ? nl + 1 : line + strlen(line)) {
        nl = strchr(line, '\n');
        if (nl)
            *nl = '\0';
        printf("%s\n", kb_tty(line));
    }
    if (cont && strncmp(buf, "ok", 2))
        return KB_EXIT_STOPPED;
    return KB_EXIT_OK;
}
