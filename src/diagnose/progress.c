/* progress.c — the engine's progress messages to the caller's callback (the library
 * never prints). A leaf: every step of the engine may report, and it calls nothing
 * of theirs. */
#include <stdarg.h>
#include <stdio.h>

#include "internal.h"

void kbd_progress(ctx *c, const char *fmt, ...)
{
    va_list ap;
    if (!c->opt->progress)
        return;
    va_start(ap, fmt);
    vsnprintf(c->msg, sizeof c->msg, fmt, ap);
    va_end(ap);
    c->opt->progress(c->opt->progress_ctx, c->msg);
}
