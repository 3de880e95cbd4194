/* kb_error.h — status codes and error text for the kneebench library.
 *
 * Every library routine that can fail returns an int status: KB_OK (0) on success,
 * a negative KB_E* code otherwise. The library never prints and never exits. The
 * routine that fails records a detailed, human-readable message (naming the file,
 * line, run or dataset concerned) for the calling thread; kb_strerror(status) returns
 * that message when it belongs to that status, or the generic text of the code.
 */
#ifndef KB_ERROR_H
#define KB_ERROR_H

#ifdef __cplusplus
extern "C" {
#endif

enum kb_status {
    KB_OK = 0,
    KB_EINVAL = -1,      /* invalid argument or setting */
    KB_ENOMEM = -2,      /* out of memory */
    KB_EIO = -3,         /* file or device input/output failed (includes disk full) */
    KB_EFORMAT = -4,     /* malformed input: file, table, config, message */
    KB_ERANGE = -5,      /* value outside its allowed range */
    KB_ENOENT = -6,      /* something required does not exist (file, run, dataset) */
    KB_ELINK = -7,       /* the link to the load frame failed */
    KB_ETIMEOUT = -8,    /* an operation did not complete in time */
    KB_ERANK = -9,       /* least-squares problem is rank deficient */
    KB_ENUMERIC = -10,   /* numerical failure (NaN, no convergence) */
    KB_EINTERLOCK = -11, /* a software interlock tripped */
    KB_ESTATE = -12,     /* operation not valid in the current state */
    KB_EINTR = -13,      /* interrupted by a signal or a stop request */
    KB_EFRAME = -14      /* the frame answered, but wrongly: a Modbus exception, a reply
                            that belongs to no command, an implausible measurement. A
                            fault of the frame, not of the plan or the configuration */
};

/* Text for a status: this thread's detailed message if the last error recorded had
 * this status, otherwise the generic description of the code. Never NULL. */
const char *kb_strerror(int status);

/* Record a detailed message for this thread and return status (for use in
 * `return kb_error(KB_EFORMAT, "%s:%d: ...", file, line);`). */
int kb_error(int status, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* Prefix this thread's detailed message with context ("run F000E000_normal: ");
 * returns status unchanged. */
int kb_error_prefix(int status, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* Forget this thread's detailed message. */
void kb_error_clear(void);

#ifdef __cplusplus
}
#endif
#endif
