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

/* The command line: where the daemon's socket is, and what to ask it. */
typedef struct status_args {
    const char *sock, *rundir, *config;
    int json, cont;
} status_args;

/* Options into *a: -1 to go on, else the exit code (help, version, usage error). */
static int parse_args(int argc, char **argv, status_args *a)
{
    enum { O_SOCK = 256, O_RUNDIR, O_JSON, O_CONT, O_VERSION };
    static const struct option opts[] = {
        {"socket", required_argument, 0, O_SOCK}, {"run-dir", required_argument, 0, O_RUNDIR},
        {"config", required_argument, 0, 'c'}, {"json", no_argument, 0, O_JSON},
        {"continue", no_argument, 0, O_CONT}, {"help", no_argument, 0, 'h'},
        {"version", no_argument, 0, O_VERSION}, {0, 0, 0, 0}};
    int o;

    memset(a, 0, sizeof *a);
    while ((o = getopt_long(argc, argv, "c:h", opts, NULL)) != -1) {
        switch (o) {
        case O_SOCK: a->sock = optarg; break;
        case O_RUNDIR: a->rundir = optarg; break;
        case 'c': a->config = optarg; break;
        case O_JSON: a->json = 1; break;
        case O_CONT: a->cont = 1; break;
        case 'h': usage(stdout); return KB_EXIT_OK;
        case O_VERSION: kb_cli_version("kneebench-status"); return KB_EXIT_OK;
        default: usage(stderr); return KB_EXIT_USAGE;
        }
    }
    if (optind < argc) {
        usage(stderr);
        return KB_EXIT_USAGE;
    }
    return -1;
}

/* The status socket's path into path: --socket as given, else in the run directory
 * (--run-dir, the config's, or the daemon's default), refused when someone else
 * controls that directory. -1 to go on, else the exit code. */
static int socket_path(const status_args *a, char *path, size_t len)
{
    static kb_config cfg;

    if (a->sock) {
        snprintf(path, len, "%s", a->sock);
        return -1;
    }
    kb_config_defaults(&cfg);
    if (geteuid() != 0) /* the daemon's default for non-root users */
        kb_ds_user_run_dir(cfg.run_dir, sizeof cfg.run_dir);
    if (a->config) {
        int rc = kb_config_read(a->config, &cfg);
        if (rc != KB_OK) {
            kb_err("%s", kb_strerror(rc));
            return KB_EXIT_USAGE;
        }
    }
    /* A socket in a directory someone else controls may be theirs, answering for a
     * daemon: not asked (a --socket named outright is the user's choice). */
    const char *dir = a->rundir ? a->rundir : cfg.run_dir;
    int rc = kb_ds_check_run_dir(dir);
    if (rc != KB_OK && rc != KB_ENOENT) {
        kb_err("%s", kb_strerror(rc));
        return KB_EXIT_USAGE;
    }
    snprintf(path, len, "%s/%s", dir, KB_STATUS_SOCKET);
    return -1;
}

/* Sends req to the daemon at path and reads its answer into buf (room for cap - 1
 * bytes, then a NUL), waiting at most 2 s for each part: -1 when it answered, else the
 * exit code (no daemon, no answer, or the daemon refused). */
static int ask_daemon(const char *path, const char *req, char *buf, size_t cap)
{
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
    if (write(fd, req, strlen(req)) != (ssize_t)strlen(req)) {
        kb_err("%s: %s", path, strerror(errno));
        return KB_EXIT_FAIL;
    }
    size_t n = 0;
    struct pollfd p = {.fd = fd, .events = POLLIN};
    while (n < cap - 1 && poll(&p, 1, 2000) == 1) {
        ssize_t r = read(fd, buf + n, cap - 1 - n);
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
    return -1;
}

/* The daemon's answer as it came, each line escaped for the terminal (kb_tty): a
 * socket someone else listens on may send anything. */
static void print_answer(char *buf)
{
    for (char *line = buf, *nl; *line; line = nl ? nl + 1 : line + strlen(line)) {
        nl = strchr(line, '\n');
        if (nl)
            *nl = '\0';
        printf("%s\n", kb_tty(line));
    }
}

int main(int argc, char **argv)
{
    status_args a;
    char path[KB_CONFIG_PATH_MAX + 32], buf[4096];
    int rc;

    kb_log_init("kneebench-status", KB_LOG_INFO);
    if ((rc = parse_args(argc, argv, &a)) >= 0 || (rc = socket_path(&a, path, sizeof path)) >= 0)
        return rc;
    const char *req = a.cont ? "continue\n" : a.json ? "status json\n" : "status\n";
    if ((rc = ask_daemon(path, req, buf, sizeof buf)) >= 0)
        return rc;
    print_answer(buf);
    if (a.cont && strncmp(buf, "ok", 2))
        return KB_EXIT_STOPPED;
    return KB_EXIT_OK;
}
