/* live_assets.h — the live view's web files, embedded in kneebenchd at build time
 * (acquisition/web/embed.sh writes live_assets.c from acquisition/web/), so the daemon
 * needs no file at run time and always serves the page it was built with. */
#ifndef KB_LIVE_ASSETS_H
#define KB_LIVE_ASSETS_H

#include <stddef.h>

typedef struct kb_live_asset {
    const char *path;          /* URL path, "/index.html" */
    const char *type;          /* Content-Type */
    const unsigned char *data;
    size_t size;
} kb_live_asset;

/* Ends with an entry whose path is NULL. */
extern const kb_live_asset kb_live_assets[];

#endif
