/* test_dstatus — the pieces of kneebenchd's status socket (kb_dstatus.h) and the file
 * opening of kb_log.h: what a request is, who may talk, which run directory is ours,
 * which log file is opened; then the monitor itself in this process, under umask 000,
 * with clients that send junk or nothing at all; and names with escape sequences in the
 * answer and the log (test_names_inert). tests/status_socket.sh does the same
 * through the real daemon and another uid. */
#define _GNU_SOURCE
#include "kb_dstatus.h"
#include "kb_error.h"
#include "kb_log.h"
#include "kb_test.h"

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

/* ---- requests: one row per case (legend: bytes sent, peer shut down its side, want) */
static const struct {
    const char *bytes;
    size_t n;
    int eof;
    enum kb_ds_req want;
} req_cases[] = {
    {"status\n", 7, 0, KB_DS_REQ_STATUS},
    {"status", 6, 1, KB_DS_REQ_STATUS},         /* no newline, then shutdown */
    {"status", 6, 0, KB_DS_REQ_INCOMPLETE},     /* more may come */
    {"stat", 4, 0, KB_DS_REQ_INCOMPLETE},
    {"status j", 8, 0, KB_DS_REQ_INCOMPLETE},
    {"continue\0", 9, 0, KB_DS_REQ_BAD},        /* no request goes on like this: at once */
    {"statux", 6, 0, KB_DS_REQ_BAD},
    {"status json\n", 12, 0, KB_DS_REQ_JSON},
    {"continue\n", 9, 0, KB_DS_REQ_CONTINUE},
    {"continue", 8, 1, KB_DS_REQ_CONTINUE},
    {"continue\0junk\n", 14, 0, KB_DS_REQ_BAD}, /* a NUL inside */
    {"continue\0junk", 13, 1, KB_DS_REQ_BAD},
    {"continue\nstatus\n", 16, 0, KB_DS_REQ_BAD}, /* a second line */
    {"continue\njunk", 13, 0, KB_DS_REQ_BAD},   /* anything after the newline */
    {"continue \n", 10, 0, KB_DS_REQ_BAD},
    {"Continue\n", 9, 0, KB_DS_REQ_BAD},
    {"cont\n", 5, 0, KB_DS_REQ_BAD},
    {"continuex\n", 10, 0, KB_DS_REQ_BAD},
    {"continue\r\n", 10, 0, KB_DS_REQ_BAD},
    {"\n", 1, 0, KB_DS_REQ_BAD},                /* empty */
    {"", 0, 1, KB_DS_REQ_BAD},
    {"", 0, 0, KB_DS_REQ_INCOMPLETE},
    {"status json status json status json status json status json sta", 63, 0, KB_DS_REQ_BAD},
};

static void test_requests(void)
{
    for (size_t i = 0; i < sizeof req_cases / sizeof req_cases[0]; i++) {
        enum kb_ds_req got = kb_ds_parse_request(req_cases[i].bytes, req_cases[i].n, req_cases[i].eof);
        KB_CHECK(got == req_cases[i].want, "request row %zu (%zu bytes, eof %d): got %d, want %d",
                 i, req_cases[i].n, req_cases[i].eof, got, req_cases[i].want);
    }
}

/* ---- peers: uid, primary gid, supplementary groups; the daemon is uid 1000, group 50 */
static const gid_t g_with50[] = {20, 50}, g_without[] = {20, 24};
static const struct {
    uid_t uid;
    gid_t gid;
    const gid_t *groups;
    size_t ngroups;
    int have_group;
    int want;
} peer_cases[] = {
    {1000, 1000, NULL, 0, 0, 1},      /* the daemon's own user */
    {0, 0, NULL, 0, 0, 1},            /* root */
    {1001, 1001, NULL, 0, 0, 0},      /* another user */
    {65534, 65534, NULL, 0, 0, 0},    /* nobody */
    {1001, 50, NULL, 0, 0, 0},        /* in the group, but no group configured */
    {1001, 50, NULL, 0, 1, 1},        /* primary group is status.group */
    {1001, 1001, g_with50, 2, 1, 1},  /* a supplementary group is */
    {1001, 1001, g_without, 2, 1, 0}, /* neither */
    {1001, 1001, g_with50, 2, 0, 0},
};

static void test_peers(void)
{
    for (size_t i = 0; i < sizeof peer_cases / sizeof peer_cases[0]; i++) {
        kb_ds_peer p = {peer_cases[i].uid, peer_cases[i].gid, peer_cases[i].groups,
                        peer_cases[i].ngroups};
        int got = kb_ds_peer_allowed(&p, 1000, peer_cases[i].have_group, 50);
        KB_CHECK(got == peer_cases[i].want, "peer row %zu (uid %u): got %d, want %d", i,
                 (unsigned)peer_cases[i].uid, got, peer_cases[i].want);
    }
}

/* ---- run directories (under umask 000, the worst case) */
static char tmp[512];

static void test_run_dirs(void)
{
    char p[700], q[700];
    struct stat sb;
    umask(0);
    snprintf(p, sizeof p, "%s/rd-new", tmp);
    KB_CHECK(kb_ds_prepare_run_dir(p, NULL) == KB_OK, "new run dir: %s", kb_strerror(KB_EINVAL));
    KB_CHECK(stat(p, &sb) == 0 && (sb.st_mode & 07777) == 0700, "new run dir mode %04o, want 0700",
             (unsigned)(sb.st_mode & 07777));
    KB_CHECK(kb_ds_prepare_run_dir(p, "") == KB_OK, "existing own run dir refused");
    KB_CHECK(kb_ds_check_run_dir(p) == KB_OK, "client refused our own run dir");

    snprintf(q, sizeof q, "%s/rd-open", tmp);
    mkdir(q, 0777);
    int rc = kb_ds_prepare_run_dir(q, NULL);
    KB_CHECK(rc == KB_EINVAL && strstr(kb_strerror(rc), "writable by group or others"),
             "world-writable run dir: %d %s", rc, kb_strerror(rc));
    KB_CHECK(kb_ds_check_run_dir(q) == KB_EINVAL, "client took a world-writable run dir");

    snprintf(q, sizeof q, "%s/rd-link", tmp);
    KB_CHECK(symlink(p, q) == 0, "symlink");
    rc = kb_ds_prepare_run_dir(q, NULL);
    KB_CHECK(rc == KB_EINVAL && strstr(kb_strerror(rc), "symbolic link"), "symlinked run dir: %d %s",
             rc, kb_strerror(rc));
    KB_CHECK(kb_ds_check_run_dir(q) == KB_EINVAL, "client followed a symlinked run dir");

    snprintf(q, sizeof q, "%s/rd-file", tmp);
    close(open(q, O_CREAT | O_WRONLY, 0600));
    rc = kb_ds_prepare_run_dir(q, NULL);
    KB_CHECK(rc == KB_EINVAL && strstr(kb_strerror(rc), "not a directory"), "file as run dir: %d %s",
             rc, kb_strerror(rc));

    snprintf(q, sizeof q, "%s/rd-missing", tmp);
    KB_CHECK(kb_ds_check_run_dir(q) == KB_ENOENT, "client: a missing run dir is KB_ENOENT");
    rc = kb_ds_prepare_run_dir(q, "no-such-group-kb16");
    KB_CHECK(rc == KB_EINVAL && strstr(kb_strerror(rc), "no such group"), "unknown group: %s",
             kb_strerror(rc));

    if (geteuid() == 0) { /* another owner: only root can make one */
        snprintf(q, sizeof q, "%s/rd-nobody", tmp);
        mkdir(q, 0700);
        KB_CHECK(chown(q, 65534, 65534) == 0, "chown nobody");
        rc = kb_ds_prepare_run_dir(q, NULL);
        KB_CHECK(rc == KB_EINVAL && strstr(kb_strerror(rc), "owned by uid 65534"),
                 "run dir of nobody: %d %s", rc, kb_strerror(rc));
    } else
        printf("note: not root, the other-owner row is left to tests/status_socket.sh\n");

    char u[256];
    kb_ds_user_run_dir(u, sizeof u);
    KB_CHECK(u[0] == '/' && strstr(u, "kneebench"), "user run dir %s", u);
}

/* ---- files opened for writing without following links */
static void test_open_regular(void)
{
    char f[700], l[700], fifo[700];
    struct stat sb;
    umask(0);
    snprintf(f, sizeof f, "%s/log", tmp);
    int fd = kb_open_regular(f, O_WRONLY | O_APPEND | O_CREAT, 0640);
    KB_CHECK(fd >= 0 && fstat(fd, &sb) == 0 && (sb.st_mode & 07777) == 0640,
             "new log file mode %04o, want 0640", fd >= 0 ? (unsigned)(sb.st_mode & 07777) : 0);
    KB_CHECK(fd < 0 || (fcntl(fd, F_GETFD) & FD_CLOEXEC), "log fd not close-on-exec");
    KB_CHECK(fd < 0 || !(fcntl(fd, F_GETFL) & O_NONBLOCK), "log fd left non-blocking");
    if (fd >= 0)
        close(fd);
    snprintf(l, sizeof l, "%s/log-link", tmp);
    KB_CHECK(symlink(f, l) == 0, "symlink");
    errno = 0;
    KB_CHECK(kb_open_regular(l, O_WRONLY | O_APPEND | O_CREAT, 0640) < 0 && errno == ELOOP,
             "a symlinked log was opened (errno %d)", errno);
    KB_CHECK(strstr(kb_open_strerror(ELOOP), "symbolic link") != NULL, "ELOOP message");
    KB_CHECK(kb_log_open(l) < 0 && errno == ELOOP, "kb_log_open followed a symlink");
    snprintf(fifo, sizeof fifo, "%s/log-fifo", tmp);
    KB_CHECK(mkfifo(fifo, 0600) == 0, "mkfifo");
    errno = 0;
    KB_CHECK(kb_open_regular(fifo, O_WRONLY | O_APPEND | O_CREAT, 0640) < 0 &&
                 errno == EINVAL,
             "a FIFO was taken as a log (errno %d)", errno); /* and did not block */
    KB_CHECK(kb_log_open(f) == 0, "kb_log_open of a regular file: %s", strerror(errno));
    kb_log_finish();
}

/* ---- the monitor in this process */
static int connect_to(const char *path)
{
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    if (strlen(path) >= sizeof a.sun_path)
        return -1;
    memcpy(a.sun_path, path, strlen(path) + 1);
    int fd = socket(AF_UNIX, SOCK_STREAM, 0);
    if (fd >= 0 && connect(fd, (struct sockaddr *)&a, sizeof a) < 0) {
        close(fd);
        return -1;
    }
    return fd;
}

/* Send bytes, read the answer until EOF (bounded by 3 s: the monitor's own deadline is 2 s). */
static int ask(const char *path, const char *bytes, size_t n, char *ans, size_t cap)
{
    int fd = connect_to(path);
    size_t got = 0;
    if (fd < 0)
        return -1;
    if (n && write(fd, bytes, n) != (ssize_t)n) {
        close(fd);
        return -1;
    }
    struct pollfd p = {.fd = fd, .events = POLLIN};
    while (got < cap - 1 && poll(&p, 1, 3000) == 1) {
        ssize_t r = read(fd, ans + got, cap - 1 - got);
        if (r <= 0)
            break;
        got += (size_t)r;
    }
    ans[got] = 0;
    close(fd);
    return (int)got;
}

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

static void test_monitor(void)
{
    static kb_dstatus st;
    static const char *ids[] = {"F000E000_normal"};
    char sock[700], ans[4096];
    struct stat sb;
    st.nruns = 1;
    st.run_ids = ids;
    st.progress_interval_s = 3600;
    atomic_store(&st.run_index, 0);
    atomic_store(&st.state, KB_DS_RECORDING);
    snprintf(sock, sizeof sock, "%s/rd-new/kneebenchd.sock", tmp);
    if (strlen(sock) >= sizeof ((struct sockaddr_un *)0)->sun_path) {
        printf("FAIL: TMPDIR too long for a UNIX socket path: %s\n", sock);
        exit(1);
    }
    umask(0);
    KB_CHECK(kb_dstatus_start(&st, sock) == 0, "monitor did not start");
    KB_CHECK(stat(sock, &sb) == 0 && (sb.st_mode & 0777) == 0600,
             "socket mode %04o under umask 000, want 0600", (unsigned)(sb.st_mode & 0777));

    /* A second monitor on the same socket is refused, and the first keeps its socket. */
    static kb_dstatus st2;
    KB_CHECK(ask(sock, "status\n", 7, ans, sizeof ans) > 0, "no answer before the second start");

    /* Eight clients that connect and send nothing; the operator is answered beside them. */
    int idle[8];
    for (int i = 0; i < 8; i++)
        idle[i] = connect_to(sock);
    double t0 = now_s();
    int n = ask(sock, "status\n", 7, ans, sizeof ans);
    double dt = now_s() - t0;
    KB_CHECK(n > 0 && strstr(ans, "state: recording") && strstr(ans, "F000E000_normal"),
             "status beside 8 idle clients: '%s'", ans);
    KB_CHECK(dt < 1.5, "status beside 8 idle clients took %.3f s (they are served at once)", dt);
    for (int i = 0; i < 8; i++)
        if (idle[i] >= 0)
            close(idle[i]);

    n = ask(sock, "continue\0junk\n", 14, ans, sizeof ans);
    KB_CHECK(n > 0 && !strncmp(ans, "error:", 6), "continue\\0junk answered '%s'", ans);
    atomic_store(&st.state, KB_DS_OPERATOR);
    n = ask(sock, "continue\0junk", 13, ans, sizeof ans);
    KB_CHECK(n > 0 && !strncmp(ans, "error:", 6) && !atomic_load(&st.continue_request),
             "continue\\0junk while waiting: '%s', continue_request %d", ans,
             atomic_load(&st.continue_request));
    n = ask(sock, "continue\n", 9, ans, sizeof ans);
    KB_CHECK(n > 0 && !strcmp(ans, "ok\n") && atomic_load(&st.continue_request),
             "continue while waiting: '%s'", ans);
    n = ask(sock, "status json\n", 12, ans, sizeof ans);
    KB_CHECK(n > 0 && ans[0] == '{' && strstr(ans, "\"state\":\"waiting-for-operator\""),
             "status json: '%s'", ans);
    /* A client that connects and never sends is dropped at its deadline (2 s), unanswered. */
    t0 = now_s();
    n = ask(sock, "", 0, ans, sizeof ans);
    dt = now_s() - t0;
    KB_CHECK(n == 0 && dt > 1.5 && dt < 2.9, "silent client: %d bytes after %.2f s", n, dt);

    KB_CHECK(kb_dstatus_start(&st2, sock) < 0, "a second monitor took over a live socket");
    KB_CHECK(ask(sock, "status\n", 7, ans, sizeof ans) > 0, "the first monitor lost its socket");
    kb_dstatus_stop(&st);
    KB_CHECK(lstat(sock, &sb) < 0 && errno == ENOENT, "socket left after stop");
    /* A stale socket (no daemon) is replaced. */
    int fd = socket(AF_UNIX, SOCK_STREAM, 0);
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    memcpy(a.sun_path, sock, strlen(sock) + 1);
    KB_CHECK(bind(fd, (struct sockaddr *)&a, sizeof a) == 0, "stale socket");
    close(fd);
    memset(&st2, 0, sizeof st2);
    st2.progress_interval_s = 3600;
    KB_CHECK(kb_dstatus_start(&st2, sock) == 0, "a stale socket was not replaced");
    kb_dstatus_stop(&st2);
}

/* No control byte but the line ends in s: what reaches a terminal or a log. */
static int text_inert(const char *s)
{
    for (const unsigned char *p = (const unsigned char *)s; *p; p++)
        if ((*p < 0x20 && *p != '\n') || *p == 0x7f || (*p == 0xc2 && p[1] >= 0x80 && p[1] <= 0x9f))
            return 0;
    return 1;
}

/* Names are data (issue 20): a run id, an output path and a frame address with line
 * breaks and escape sequences neither forge a key of the status answer nor reach the
 * terminal raw; a log message is one line with its controls shown as \xNN. */
static void test_names_inert(void)
{
    static const char *const ids[] = {"F000E000_normal\nstate: done\x1b[2J"};
    static kb_dstatus st;
    memset(&st, 0, sizeof st);
    st.nruns = 1;
    st.run_ids = ids;
    atomic_store(&st.run_index, 0);
    snprintf(st.output, sizeof st.output, "/tmp/c.h5\nstate: done\x1b]0;pwned\x07");
    snprintf(st.frame, sizeof st.frame,
             "127.0.0.1:502\rstate: done\xc2\x9b"
             "2J");
    char *out = kb_dstatus_format(&st, 0);
    KB_CHECK(out != NULL, "status text");
    if (out) {
        int states = 0;
        for (const char *l = out; l; l = strchr(l, '\n') ? strchr(l, '\n') + 1 : NULL)
            states += !strncmp(l, "state:", 6);
        KB_CHECK(states == 1, "one state line, not %d: the names forged none", states);
        KB_CHECK(text_inert(out), "no raw control byte in the status answer");
        KB_CHECK(strstr(out, "output: /tmp/c.h5\\x0astate: done\\x1b]0;pwned\\x07\n") != NULL,
                 "the output path shown escaped: %s", out);
    }
    free(out);

    char path[600], line[1024];
    snprintf(path, sizeof path, "%s/names.log", tmp);
    KB_CHECK(kb_log_open(path) == 0, "log file %s", path);
    kb_err("run %s refused", "x\x1b[2J\nkneebenchd: error: forged");
    kb_log_open(NULL);
    FILE *fp = fopen(path, "r");
    int lines = 0, inert = 1;
    while (fp && fgets(line, sizeof line, fp)) {
        lines++;
        inert &= text_inert(line);
        KB_CHECK(strstr(line, "run x\\x1b[2J\\x0akneebenchd: error: forged refused") != NULL, "logged: %s", line);
    }
    if (fp)
        fclose(fp);
    KB_CHECK(lines == 1 && inert, "the message is one inert line (%d lines)", lines);
}

int main(void)
{
    const char *t = getenv("TMPDIR");
    snprintf(tmp, sizeof tmp, "%s/test_dstatus.XXXXXX", t && *t ? t : "/tmp");
    if (!mkdtemp(tmp)) {
        perror("mkdtemp");
        return 1;
    }
    kb_log_init("test_dstatus", KB_LOG_WARN);
    test_requests();
    test_peers();
    test_run_dirs();
    test_open_regular();
    test_monitor();
    test_names_inert();
    return kb_test_done("test_dstatus");
}
