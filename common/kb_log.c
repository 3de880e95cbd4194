#include "kb_log.h"

#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "kb_names.h"

static const char *kb_log_prog = "kneebench";
static enum kb_log_level kb_log_lvl = KB_LOG_INFO;
static FILE *kb_log_file;
static char *kb_log_path;
static pthread_mutex_t kb_log_lock = PTHREAD_MUTEX_INITIALIZER;

static const char *const kb_log_names[] = {"error", "warning", "info", "debug"};

void kb_log_init(const char *progname, enum kb_log_level level)
{
    const char *slash = strrchr(progname, '/');
    kb_log_prog = slash ? slash + 1 : progname;
    kb_log_lvl = level;
}

int kb_log_parse_level(const char *s)
{
    if (!strcmp(s, "error")) return KB_LOG_ERROR;
    if (!strcmp(s, "warn") || !strcmp(s, "warning")) return KB_LOG_WARN;
    if (!strcmp(s, "info")) return KB_LOG_INFO;
    if (!strcmp(s, "debug")) return KB_LOG_DEBUG;
    return -1;
}

void kb_log_set_level(enum kb_log_level level) { kb_log_lvl = level; }

int kb_open_regular(const char *path, int flags, mode_t mode)
{
    int fd = open(path, flags | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC, mode);
    if (fd < 0) {
        if (errno == ENXIO) /* a FIFO without a reader, a device without its driver */
            errno = EINVAL;
        return -1;
    }
    struct stat st;
    int bad = fstat(fd, &st) < 0 ? errno : !S_ISREG(st.st_mode) ? EINVAL : 0;
    if (bad) {
        close(fd);
        errno = bad;
        return -1;
    }
    /* O_NONBLOCK only kept open() from waiting for a FIFO's reader. */
    if (!(flags & O_NONBLOCK))
        fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) & ~O_NONBLOCK);
    return fd;
}

const char *kb_open_strerror(int err)
{
    switch (err) {
    case ELOOP: return "a symbolic link: refused (not followed, it could point anywhere)";
    case EINVAL: return "not a regular file: refused";
    default: return strerror(err);
    }
}

int kb_log_open(const char *path)
{
    FILE *f = NULL;
    if (path) {
        int fd = kb_open_regular(path, O_WRONLY | O_APPEND | O_CREAT, 0640);
        if (fd < 0)
            return -1;
        if (!(f = fdopen(fd, "a"))) {
            int e = errno;
            close(fd);
            errno = e;
            return -1;
        }
        setvbuf(f, NULL, _IOLBF, 0);
    }
    pthread_mutex_lock(&kb_log_lock);
    if (kb_log_file)
        fclose(kb_log_file);
    kb_log_file = f;
    free(kb_log_path);
    kb_log_path = path ? strdup(path) : NULL;
    pthread_mutex_unlock(&kb_log_lock);
    return 0;
}

int kb_log_reopen(void)
{
    char *p;
    int rc;
    if (!kb_log_path)
        return 0;
    p = strdup(kb_log_path);
    rc = kb_log_open(p);
    free(p);
    return rc;
}

void kb_log_finish(void) { kb_log_open(NULL); }

/* The message is formatted first and goes out escaped for a terminal (kb_esc_term):
 * run ids, file names and attributes reach it through kb_strerror and the arguments,
 * and neither an escape sequence nor a newline (a forged log line) may pass. */
void kb_log(enum kb_log_level level, const char *fmt, ...)
{
    va_list ap;
    int saved = errno;
    char msg[2048], esc[4096], *big = NULL, *ebig = NULL;
    const char *text = msg, *out_text = esc;
    if (level > kb_log_lvl)
        return;
    va_start(ap, fmt);
    int n = vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (n >= (int)sizeof msg && (big = malloc((size_t)n + 1))) {
        va_start(ap, fmt);
        vsnprintf(big, (size_t)n + 1, fmt, ap);
        va_end(ap);
        text = big;
    }
    if (kb_esc_term(esc, sizeof esc, text) >= sizeof esc && (ebig = kb_esc_dup(kb_esc_term, text)))
        out_text = ebig;
    pthread_mutex_lock(&kb_log_lock);
    FILE *out = kb_log_file ? kb_log_file : stderr;
    if (kb_log_file) {
        char ts[32];
        struct timespec now;
        struct tm tm;
        clock_gettime(CLOCK_REALTIME, &now);
        gmtime_r(&now.tv_sec, &tm);
        strftime(ts, sizeof ts, "%Y-%m-%dT%H:%M:%S", &tm);
        fprintf(out, "%s.%03ldZ ", ts, now.tv_nsec / 1000000L);
    }
    fprintf(out, "%s: %s: %s\n", kb_log_prog, kb_log_names[level], out_text);
    fflush(out);
    pthread_mutex_unlock(&kb_log_lock);
    free(big);
    free(ebig);
    errno = saved;
}

/* Rotating buffers: a printf may show several escaped strings at once. Per thread, so
 * the daemon's threads do not share them; allocated on first use and kept, so a
 * thread that never calls this carries only the pointers. */
#define KB_TTY_SLOTS 8

const char *kb_tty(const char *s)
{
    static _Thread_local char *slot[KB_TTY_SLOTS];
    static _Thread_local size_t cap[KB_TTY_SLOTS];
    static _Thread_local unsigned next;
    unsigned k = next++ % KB_TTY_SLOTS;
    size_t need = kb_esc_term(NULL, 0, s) + 1;
    if (need > cap[k]) {
        char *p = realloc(slot[k], need);
        if (!p)
            return "(out of memory)";
        slot[k] = p;
        cap[k] = need;
    }
    kb_esc_term(slot[k], cap[k], s);
    return slot[k];
}
