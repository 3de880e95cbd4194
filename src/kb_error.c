/* Thread-local detailed error messages: a library used by a daemon with several
 * threads (acquisition, HTTP) must not let one thread's error overwrite another's. */
#include "kb_error.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

static _Thread_local char kb_errbuf[1024];
static _Thread_local int kb_errstatus;

static const char *kb_generic(int status)
{
    switch (status) {
    case KB_OK: return "success";
    case KB_EINVAL: return "invalid argument";
    case KB_ENOMEM: return "out of memory";
    case KB_EIO: return "input/output error";
    case KB_EFORMAT: return "malformed input";
    case KB_ERANGE: return "value out of range";
    case KB_ENOENT: return "not found";
    case KB_ELINK: return "load frame link failed";
    case KB_ETIMEOUT: return "timed out";
    case KB_ERANK: return "least-squares problem is rank deficient";
    case KB_ENUMERIC: return "numerical failure";
    case KB_EINTERLOCK: return "software interlock tripped";
    case KB_ESTATE: return "operation not valid in this state";
    case KB_EINTR: return "interrupted";
    case KB_EFRAME: return "load frame answered wrongly";
    default: return "unknown error";
    }
}

const char *kb_strerror(int status)
{
    if (status != KB_OK && status == kb_errstatus && kb_errbuf[0])
        return kb_errbuf;
    return kb_generic(status);
}

int kb_error(int status, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(kb_errbuf, sizeof kb_errbuf, fmt, ap);
    va_end(ap);
    kb_errstatus = status;
    return status;
}

int kb_error_prefix(int status, const char *fmt, ...)
{
    char old[sizeof kb_errbuf];
    char pre[256];
    va_list ap;

    if (status != kb_errstatus || !kb_errbuf[0])
        snprintf(old, sizeof old, "%s", kb_generic(status));
    else
        memcpy(old, kb_errbuf, sizeof old);
    va_start(ap, fmt);
    vsnprintf(pre, sizeof pre, fmt, ap);
    va_end(ap);
    snprintf(kb_errbuf, sizeof kb_errbuf, "%s%s", pre, old);
    kb_errstatus = status;
    return status;
}

void kb_error_clear(void)
{
    kb_errbuf[0] = '\0';
    kb_errstatus = KB_OK;
}
