/* kb_log.h — logging for the programs (never used by the library).
 *
 * Messages go to stderr, or to a log file (the daemon; reopened on SIGHUP), with a
 * level filter. Format: "PROGRAM: LEVEL: message", and a UTC timestamp when logging
 * to a file. The message is escaped for a terminal (kb_esc_term): one line, no
 * control characters, whatever names and attributes it holds.
 */
#ifndef KB_LOG_H
#define KB_LOG_H

#include <sys/types.h>

enum kb_log_level { KB_LOG_ERROR = 0, KB_LOG_WARN, KB_LOG_INFO, KB_LOG_DEBUG };

void kb_log_init(const char *progname, enum kb_log_level level);
/* Parse "error", "warn", "info", "debug"; -1 when unknown. */
int kb_log_parse_level(const char *s);
void kb_log_set_level(enum kb_log_level level);
/* Log to a file instead of stderr (NULL: back to stderr). The file is opened with
 * kb_open_regular (appending, created 0640): a symbolic link or anything but a regular
 * file is refused. 0 on success, -1 with errno (kb_open_strerror says what it means). */
int kb_log_open(const char *path);
/* Reopen the current log file (after rotation; SIGHUP). */
int kb_log_reopen(void);

/* Open PATH (open(2) flags and creation mode) as a regular file without following a
 * symbolic link in its last component (O_NOFOLLOW) and without blocking on a FIFO or a
 * device: a file in a directory another user could write to (a run directory in /tmp)
 * must not redirect the daemon's writes. Close-on-exec. Returns the fd, or -1 with errno
 * ELOOP (a symbolic link), EINVAL (not a regular file) or open's own. */
int kb_open_regular(const char *path, int flags, mode_t mode);
/* errno after kb_open_regular, as a message ("a symbolic link: refused ..."). */
const char *kb_open_strerror(int err);
void kb_log_finish(void);

void kb_log(enum kb_log_level level, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* s escaped for a terminal (kb_esc_term, kb_names.h), for printing what came from a
 * file or the command line to stdout. The text is in one of 8 buffers of this thread
 * that the following calls reuse in turn: up to 8 may appear in one printf. */
const char *kb_tty(const char *s);

#define kb_err(...) kb_log(KB_LOG_ERROR, __VA_ARGS__)
#define kb_warn(...) kb_log(KB_LOG_WARN, __VA_ARGS__)
#define kb_info(...) kb_log(KB_LOG_INFO, __VA_ARGS__)
#define kb_debug(...) kb_log(KB_LOG_DEBUG, __VA_ARGS__)

#endif
