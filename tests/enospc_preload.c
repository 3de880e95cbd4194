/* enospc_preload.c — LD_PRELOAD shim that makes the disk "full" for one file on demand,
 * for tests/fault_disk_full.sh. Works unprivileged and the same as root (no tmpfs or
 * loop mount needed, and deterministic: the disk fills exactly when the test says).
 *
 *   KB_ENOSPC_MATCH=SUBSTRING   files whose path contains it are watched (opened with
 *                               open/open64/openat/creat)
 *   KB_ENOSPC_TRIGGER=PATH      once PATH exists, every write to a watched file fails
 *                               with ENOSPC (write, pwrite, pwrite64, writev, pwritev)
 *
 * HDF5's default (sec2) driver writes with pwrite on a descriptor from open(); every
 * other descriptor passes through untouched. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <unistd.h>

#define MAXFD 4096
static unsigned char watched[MAXFD];

static void note(int fd, const char *path)
{
    const char *m = getenv("KB_ENOSPC_MATCH");
    if (fd >= 0 && fd < MAXFD)
        watched[fd] = m && *m && path && strstr(path, m) != NULL;
}

static int full(int fd)
{
    struct stat st;
    const char *t;
    if (fd < 0 || fd >= MAXFD || !watched[fd] || !(t = getenv("KB_ENOSPC_TRIGGER")))
        return 0;
    return stat(t, &st) == 0;
}

#define REAL(name)                                                                \
    static __typeof__(name) *real_##name;                                         \
    if (!real_##name)                                                             \
    real_##name = (__typeof__(name) *)dlsym(RTLD_NEXT, #name)

int open(const char *path, int flags, ...)
{
    REAL(open);
    mode_t mode = 0;
    if (flags & (O_CREAT | O_TMPFILE)) {
        va_list ap;
        va_start(ap, flags);
        mode = va_arg(ap, mode_t);
        va_end(ap);
    }
    int fd = real_open(path, flags, mode);
    note(fd, path);
    return fd;
}

int open64(const char *path, int flags, ...)
{
    REAL(open64);
    mode_t mode = 0;
    if (flags & (O_CREAT | O_TMPFILE)) {
        va_list ap;
        va_start(ap, flags);
        mode = va_arg(ap, mode_t);
        va_end(ap);
    }
    int fd = real_open64(path, flags, mode);
    note(fd, path);
    return fd;
}

int openat(int dirfd, const char *path, int flags, ...)
{
    REAL(openat);
    mode_t mode = 0;
    if (flags & (O_CREAT | O_TMPFILE)) {
        va_list ap;
        va_start(ap, flags);
        mode = va_arg(ap, mode_t);
        va_end(ap);
    }
    int fd = real_openat(dirfd, path, flags, mode);
    note(fd, path);
    return fd;
}

int creat(const char *path, mode_t mode)
{
    return open(path, O_CREAT | O_WRONLY | O_TRUNC, mode);
}

ssize_t write(int fd, const void *buf, size_t n)
{
    REAL(write);
    if (full(fd)) {
        errno = ENOSPC;
        return -1;
    }
    return real_write(fd, buf, n);
}

ssize_t pwrite(int fd, const void *buf, size_t n, off_t off)
{
    REAL(pwrite);
    if (full(fd)) {
        errno = ENOSPC;
        return -1;
    }
    return real_pwrite(fd, buf, n, off);
}

ssize_t pwrite64(int fd, const void *buf, size_t n, off_t off)
{
    REAL(pwrite64);
    if (full(fd)) {
        errno = ENOSPC;
        return -1;
    }
    return real_pwrite64(fd, buf, n, off);
}

ssize_t writev(int fd, const struct iovec *iov, int cnt)
{
    REAL(writev);
    if (full(fd)) {
        errno = ENOSPC;
        return -1;
    }
    return real_writev(fd, iov, cnt);
}

ssize_t pwritev(int fd, const struct iovec *iov, int cnt, off_t off)
{
    REAL(pwritev);
    if (full(fd)) {
        errno = ENOSPC;
        return -1;
    }
    return real_pwritev(fd, iov, cnt, off);
}
