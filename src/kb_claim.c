/* One writer per campaign file: the claim (kb_claim.h says why a lock file, and why an
 * open file description lock), and kneebenchd's claim of its output (kb_record.h). */
#define _GNU_SOURCE /* F_OFD_SETLK, F_OFD_GETLK, program_invocation_short_name */
#include "kb_claim.h"
#include "kb_error.h"
#include "kb_record.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

struct kb_claim {
    char *path, *lock;
    int fd;      /* the lock file, locked; it names the holder */
    int kind;    /* enum kb_claim_kind */
    int created; /* kb_record_claim created the (empty) campaign file */
    dev_t dev;
    ino_t ino; /* the campaign file as kb_record_claim checked it */
};

static const char *const kb_claim_kinds[] = {"unknown", "record", "write"};

/* The bytes of PATH.lock that are locked (beyond its text: POSIX locks may lie past the
 * end of a file): the claim; the reading lock, shared by kneebench readers of a file
 * being recorded and exclusive while the recorder is out of SWMR writing; and the gate
 * a recorder closes while it waits for the readers to leave, so that no new one comes. */
enum { KB_CLAIM_BYTE = 0, KB_READING_BYTE = 1, KB_GATE_BYTE = 2 };

/* One byte of fd locked (type F_RDLCK, F_WRLCK) or unlocked (F_UNLCK), without waiting. */
static int kb_claim_byte(int fd, int byte, int type)
{
    struct flock fl = {.l_type = (short)type, .l_whence = SEEK_SET, .l_start = byte, .l_len = 1};
    return fcntl(fd, F_OFD_SETLK, &fl);
}

static void kb_claim_nap(double s)
{
    struct timespec ts = {(time_t)s, (long)((s - (double)(time_t)s) * 1e9)};
    while (nanosleep(&ts, &ts) != 0 && errno == EINTR)
        ;
}

/* PATH.lock, allocated (NULL: out of memory): the one name of a campaign file's lock. */
static char *kb_claim_lock_name(const char *path)
{
    char *lock = malloc(strlen(path) + sizeof ".lock");
    if (lock)
        sprintf(lock, "%s.lock", path);
    return lock;
}

/* A path problem the user fixes (exit 2) or a failure of the system (exit 1). */
static int kb_claim_errno_status(int e)
{
    switch (e) {
    case EACCES:
    case EPERM:
    case ENOENT:
    case ENOTDIR:
    case EISDIR:
    case ELOOP:
    case EROFS:
    case ENAMETOOLONG:
    case EEXIST: return KB_EINVAL;
    default: return KB_EIO;
    }
}

/* The holder's line, "PID PROGRAM KIND": only its messages and its readers use it. */
static void kb_claim_write_holder(const kb_claim *c)
{
    char buf[96];
    int n = snprintf(buf, sizeof buf, "%ld %s %s\n", (long)getpid(), program_invocation_short_name,
                     kb_claim_kinds[c->kind]);
    /* Written over the old line, then cut to length: a reader never finds it empty. */
    if (n > 0 && n < (int)sizeof buf && pwrite(c->fd, buf, (size_t)n, 0) == n && ftruncate(c->fd, n) == 0)
        return;
}

static void kb_claim_read_holder(int fd, kb_claim_holder *h)
{
    char buf[128], prog[32] = "", kind[16] = "";
    long pid = 0;
    ssize_t n = pread(fd, buf, sizeof buf - 1, 0);
    memset(h, 0, sizeof *h);
    if (n <= 0)
        return;
    buf[n] = '\0';
    int got = sscanf(buf, "%ld %31s %15s", &pid, prog, kind);
    h->pid = got >= 1 && pid > 0 ? pid : 0;
    if (got >= 2)
        snprintf(h->prog, sizeof h->prog, "%s", prog);
    for (int k = KB_CLAIM_RECORD; got >= 3 && k <= KB_CLAIM_WRITE; k++)
        if (!strcmp(kind, kb_claim_kinds[k]))
            h->kind = k;
}

/* Whether descriptor fd is still the file named lock (its holder may have removed it
 * between our open and our lock). */
static int kb_claim_same_file(int fd, const char *lock)
{
    struct stat a, b;
    return fstat(fd, &a) == 0 && lstat(lock, &b) == 0 && a.st_dev == b.st_dev && a.st_ino == b.st_ino;
}

/* Take LOCK (created when missing): *fd its descriptor, locked; or *fd = -1 and *busy
 * = 1 when another claim holds it (*h: who). A lock file removed or replaced between
 * our open and our lock (its holder ending) is opened again, so two claims never lock
 * two different files of one name. A lock file that cannot be created is KB_EIO, or
 * with path_einval KB_EINVAL where the user fixes the path (kneebenchd's exit 2). */
static int kb_claim_lock(const char *path, const char *lock, int path_einval, int *fd, int *busy, kb_claim_holder *h)
{
    *fd = -1;
    *busy = 0;
    memset(h, 0, sizeof *h);
    for (int attempt = 0; attempt < 8; attempt++) {
        int d = open(lock, O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0644);
        if (d < 0)
            return kb_error(path_einval ? kb_claim_errno_status(errno) : KB_EIO,
                            "campaign file %s: cannot create its lock file %s: %s", path, lock, strerror(errno));
        if (kb_claim_byte(d, KB_CLAIM_BYTE, F_WRLCK) != 0) {
            int e = errno;
            if ((e == EAGAIN || e == EACCES) && kb_claim_same_file(d, lock)) {
                kb_claim_read_holder(d, h);
                close(d);
                *busy = 1;
                return KB_OK;
            }
            close(d);
            if (e == EAGAIN || e == EACCES)
                continue; /* its holder ended and removed it: again */
            return kb_error(KB_EIO, "campaign file %s: cannot lock %s: %s", path, lock, strerror(e));
        }
        if (kb_claim_same_file(d, lock)) {
            *fd = d;
            return KB_OK;
        }
        close(d); /* the holder removed it as we opened it: again */
    }
    return kb_error(KB_EIO, "campaign file %s: its lock file %s keeps changing", path, lock);
}

const char *kb_claim_describe(const kb_claim_holder *h, char *buf, unsigned long len)
{
    const char *verb = h->kind == KB_CLAIM_WRITE ? "being written" : "being recorded";
    if (h->pid > 0)
        snprintf(buf, len, "%s by %s, pid %ld", verb, h->prog[0] ? h->prog : "another process", h->pid);
    else
        snprintf(buf, len, "%s by %s", verb, h->prog[0] ? h->prog : "another process");
    return buf;
}

int kb_claim_refuse(const char *path, const kb_claim_holder *h, const char *doing)
{
    char who[96];
    return kb_error(KB_EINVAL,
                    "campaign file %s is %s (it holds %s.lock): not %s; wait until it has finished, "
                    "or give another file",
                    path, kb_claim_describe(h, who, sizeof who), path, doing);
}

int kb_claim_is_ours(const kb_claim_holder *h) { return h->pid == (long)getpid(); }

static kb_claim *kb_claim_new(const char *path, int kind)
{
    kb_claim *c = calloc(1, sizeof *c);
    if (!c)
        return NULL;
    c->fd = -1;
    c->kind = kind;
    if (!(c->path = strdup(path)) || !(c->lock = kb_claim_lock_name(path))) {
        kb_claim_free(c);
        return NULL;
    }
    return c;
}

/* Lock c (kb_claim_new) and name its holder; refused, naming the holder, when another
 * claim holds it. */
static int kb_claim_acquire(kb_claim *c, const char *doing, int path_einval)
{
    kb_claim_holder h;
    int busy, rc = kb_claim_lock(c->path, c->lock, path_einval, &c->fd, &busy, &h);
    if (rc == KB_OK && busy)
        rc = kb_claim_refuse(c->path, &h, doing);
    if (rc == KB_OK)
        kb_claim_write_holder(c);
    return rc;
}

int kb_claim_take(const char *path, int kind, const char *doing, kb_claim **out)
{
    kb_claim *c;
    int rc;
    *out = NULL;
    if (!path || !path[0])
        return kb_error(KB_EINVAL, "no campaign file given");
    if (!(c = kb_claim_new(path, kind)))
        return kb_error(KB_ENOMEM, "out of memory");
    if ((rc = kb_claim_acquire(c, doing ? doing : "writing to it", 0)) != KB_OK) {
        kb_claim_free(c);
        return rc;
    }
    *out = c;
    return KB_OK;
}

int kb_claim_ensure(const char *path, int kind, const char *doing, kb_claim **out)
{
    kb_claim_holder h;
    *out = NULL;
    int held = kb_claim_holder_of(path, &h);
    if (held == 1 && kb_claim_is_ours(&h))
        return KB_OK;
    if (held == 1)
        return kb_claim_refuse(path, &h, doing);
    return kb_claim_take(path, kind, doing, out);
}

void kb_claim_here(kb_claim *c)
{
    if (c && c->fd >= 0)
        kb_claim_write_holder(c);
}

void kb_claim_free(kb_claim *c)
{
    struct stat sb;
    kb_claim_holder h;
    if (!c)
        return;
    if (c->fd >= 0) {
        kb_claim_read_holder(c->fd, &h);
        if (kb_claim_is_ours(&h)) {
            /* An empty file kb_record_claim made and nothing recorded into: not left behind. */
            if (c->created && lstat(c->path, &sb) == 0 && S_ISREG(sb.st_mode) && sb.st_size == 0 &&
                sb.st_dev == c->dev && sb.st_ino == c->ino)
                unlink(c->path);
            unlink(c->lock); /* still locked: a claim that opened it meanwhile sees it gone */
        }
        close(c->fd);
    }
    free(c->lock);
    free(c->path);
    free(c);
}

int kb_claim_holder_of(const char *path, kb_claim_holder *h)
{
    struct flock fl = {.l_type = F_WRLCK, .l_whence = SEEK_SET, .l_start = KB_CLAIM_BYTE, .l_len = 1};
    char *lock = kb_claim_lock_name(path);
    int fd, rc = 0;
    memset(h, 0, sizeof *h);
    if (!lock)
        return kb_error(KB_ENOMEM, "out of memory");
    /* Read-only and never locked: readers need no write permission, and take nothing. */
    if ((fd = open(lock, O_RDONLY | O_CLOEXEC | O_NOFOLLOW)) < 0) {
        rc = errno == ENOENT
                 ? 0
                 : kb_error(KB_EIO, "campaign file %s: cannot read its lock file %s: %s", path, lock, strerror(errno));
    } else if (fcntl(fd, F_OFD_GETLK, &fl) != 0) {
        rc = kb_error(KB_EIO, "campaign file %s: cannot test its lock file %s: %s", path, lock, strerror(errno));
    } else if (fl.l_type != F_UNLCK) {
        kb_claim_read_holder(fd, h);
        rc = 1;
    }
    if (fd >= 0)
        close(fd);
    free(lock);
    return rc;
}

/* ---- readers of a file being recorded, and the recorder's edits (kb_claim.h) ---- */

int kb_claim_read_lock(const char *path, int *fd)
{
    char *lock = kb_claim_lock_name(path);
    int d, rc = 0;
    *fd = -1;
    if (!lock)
        return kb_error(KB_ENOMEM, "out of memory");
    if ((d = open(lock, O_RDONLY | O_CLOEXEC | O_NOFOLLOW)) < 0) {
        rc = errno == ENOENT
                 ? 0
                 : kb_error(KB_EIO, "campaign file %s: cannot read its lock file %s: %s", path, lock, strerror(errno));
        free(lock);
        return rc;
    }
    free(lock);
    /* Through the gate (shut while the recorder waits or edits), then the reading lock,
     * then the gate left open behind us. */
    if (kb_claim_byte(d, KB_GATE_BYTE, F_RDLCK) == 0) {
        if (kb_claim_byte(d, KB_READING_BYTE, F_RDLCK) == 0)
            rc = 1;
        kb_claim_byte(d, KB_GATE_BYTE, F_UNLCK);
    }
    if (rc == 1)
        *fd = d;
    else
        close(d);
    return rc;
}

void kb_claim_read_unlock(int fd)
{
    if (fd >= 0)
        close(fd); /* the lock goes with the open file description */
}

int kb_claim_edit_open(const char *path)
{
    char *lock = kb_claim_lock_name(path);
    int d = lock ? open(lock, O_RDWR | O_CLOEXEC | O_NOFOLLOW) : -1;
    free(lock);
    return d;
}

int kb_claim_edit_lock(int fd, double wait_s)
{
    double waited = 0, step = 0.0002;
    int gate = 0;
    if (fd < 0)
        return 0;
    for (;; waited += step, step = step < 0.005 ? step * 2 : step) {
        if (!gate)
            gate = kb_claim_byte(fd, KB_GATE_BYTE, F_WRLCK) == 0;
        if (gate && kb_claim_byte(fd, KB_READING_BYTE, F_WRLCK) == 0)
            return 1;
        if (waited >= wait_s)
            return 0; /* a reader that stays: the edit goes ahead without it */
        kb_claim_nap(step);
    }
}

void kb_claim_edit_unlock(int fd)
{
    if (fd < 0)
        return;
    kb_claim_byte(fd, KB_READING_BYTE, F_UNLCK);
    kb_claim_byte(fd, KB_GATE_BYTE, F_UNLCK);
}

/* ---- kneebenchd's claim of its output (kb_record.h) ---- */

/* The directory the campaign file goes into: present, a directory, writable. */
static int kb_claim_check_dir(const char *path)
{
    char *dir = strdup(path), *slash;
    struct stat sb;
    int rc = KB_OK;
    if (!dir)
        return kb_error(KB_ENOMEM, "out of memory");
    slash = strrchr(dir, '/');
    if (!slash)
        snprintf(dir, strlen(dir) + 1, ".");
    else
        slash[slash == dir ? 1 : 0] = '\0';
    if (stat(dir, &sb) != 0)
        rc = kb_error(kb_claim_errno_status(errno), "campaign file %s: its directory %s: %s", path, dir,
                      strerror(errno));
    else if (!S_ISDIR(sb.st_mode))
        rc = kb_error(KB_EINVAL, "campaign file %s: %s is not a directory", path, dir);
    else if (access(dir, W_OK | X_OK) != 0)
        rc = kb_error(kb_claim_errno_status(errno),
                      "campaign file %s: cannot write in its directory %s: %s "
                      "(the recorder creates the file and its compacted copy there)",
                      path, dir, strerror(errno));
    free(dir);
    return rc;
}

/* The campaign file itself, under the lock: never through a symbolic link, a regular
 * file or nothing, an existing one replaced only when asked (and not when it has other
 * names: replacing it would change those too), writable. Nothing is truncated here: the
 * recorder creates the file anew once the frame is there. */
static int kb_claim_check_file(kb_claim *c, int overwrite)
{
    struct stat sb;
    int fd;
    if (lstat(c->path, &sb) != 0) {
        if (errno != ENOENT)
            return kb_error(kb_claim_errno_status(errno), "campaign file %s: %s", c->path, strerror(errno));
        fd = open(c->path, O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0644);
        if (fd < 0)
            return kb_error(kb_claim_errno_status(errno), "campaign file %s: cannot create it: %s", c->path,
                            strerror(errno));
        c->created = 1;
    } else if (S_ISLNK(sb.st_mode)) {
        char to[512] = "";
        ssize_t n = readlink(c->path, to, sizeof to - 1);
        to[n > 0 ? n : 0] = '\0';
        return kb_error(KB_EINVAL,
                        "campaign file %s is a symbolic link (to %s): not writing through it; give "
                        "the path of the file itself",
                        c->path, to);
    } else if (S_ISDIR(sb.st_mode)) {
        return kb_error(KB_EINVAL, "campaign file %s is a directory", c->path);
    } else if (!S_ISREG(sb.st_mode)) {
        return kb_error(KB_EINVAL, "campaign file %s is not a regular file", c->path);
    } else if (sb.st_size > 0 && !overwrite) {
        return kb_error(KB_EINVAL,
                        "campaign file %s already exists; not overwriting it (its runs would be "
                        "lost): give another file with -o/--out (or output in the configuration), move it "
                        "away, or pass --overwrite to replace it",
                        c->path);
    } else if (sb.st_size > 0 && sb.st_nlink > 1) {
        return kb_error(KB_EINVAL,
                        "campaign file %s has %lu other hard links: replacing it would replace "
                        "them too; remove the other names or give another file",
                        c->path, (unsigned long)sb.st_nlink - 1);
    } else if ((fd = open(c->path, O_WRONLY | O_NOFOLLOW | O_CLOEXEC)) < 0) {
        return kb_error(kb_claim_errno_status(errno), "campaign file %s: cannot write to it: %s", c->path,
                        strerror(errno));
    }
    if (fstat(fd, &sb) == 0)
        c->dev = sb.st_dev, c->ino = sb.st_ino;
    close(fd);
    return KB_OK;
}

int kb_record_hdf5_lock_check(void)
{
    const char *v = getenv("HDF5_USE_FILE_LOCKING");
    if (!v || !strcmp(v, "FALSE") || !strcmp(v, "0"))
        return KB_OK;
    return kb_error(KB_EINVAL,
                    "HDF5_USE_FILE_LOCKING=%s in the environment would make HDF5 lock the campaign "
                    "file for the recorder, and any reader holding it open at a run boundary would then stop "
                    "the recording: unset it (the recorder's claim keeps other writers out)",
                    v);
}

int kb_record_claim(const char *path, int overwrite, kb_claim **out)
{
    kb_claim *c;
    int rc;
    *out = NULL;
    if (!path || !path[0])
        return kb_error(KB_EINVAL, "no campaign file given");
    if ((rc = kb_record_hdf5_lock_check()) != KB_OK)
        return rc;
    if (!(c = kb_claim_new(path, KB_CLAIM_RECORD)))
        return kb_error(KB_ENOMEM, "out of memory");
    if ((rc = kb_claim_check_dir(path)) || (rc = kb_claim_acquire(c, "writing to it (its runs would be lost)", 1)) ||
        (rc = kb_claim_check_file(c, overwrite))) {
        kb_claim_free(c);
        return rc;
    }
    *out = c;
    return KB_OK;
}

void kb_record_claim_here(kb_claim *c) { kb_claim_here(c); }

void kb_record_claim_free(kb_claim *c) { kb_claim_free(c); }

int kb_record_being_recorded(const char *path, long *pid)
{
    kb_claim_holder h;
    int rc = kb_claim_holder_of(path, &h);
    if (pid)
        *pid = h.pid;
    return rc;
}
