/* kb_log.h — logging for the programs (never used by the library).
 *
 * Messages go to stderr, or to a log file (the daemon; reopened on SIGHUP), with a
 * level filter. Format: "PROGRAM: LEVEL: message", and a UTC timestamp when logging
 * to a file.
 */
#ifndef KB_LOG_H
#define KB_LOG_H

enum kb_log_level { KB_LOG_ERROR = 0, KB_LOG_WARN, KB_LOG_INFO, KB_LOG_DEBUG };

void kb_log_init(const char *progname, enum kb_log_level level);
/* Parse "error", "warn", "info", "debug"; -1 when unknown. */
int kb_log_parse_level(const char *s);
void kb_log_set_level(enum kb_log_level level);
/* Log to a file instead of stderr (NULL: back to stderr). 0 on success, -1 with errno. */
int kb_log_open(const char *path);
/* Reopen the current log file (after rotation; SIGHUP). */
int kb_log_reopen(void);
void kb_log_finish(void);

void kb_log(enum kb_log_level level, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
#define kb_err(...) kb_log(KB_LOG_ERROR, __VA_ARGS__)
#define kb_warn(...) kb_log(KB_LOG_WARN, __VA_ARGS__)
#define kb_info(...) kb_log(KB_LOG_INFO, __VA_ARGS__)
#define kb_debug(...) kb_log(KB_LOG_DEBUG, __VA_ARGS__)

#endif
