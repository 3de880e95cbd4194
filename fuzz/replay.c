/* replay.c — plain (non-libFuzzer) driver: runs one harness over its kept inputs.
 *
 * With arguments, each is a file or a directory of inputs. Without, it replays
 * $KB_SRCDIR/fuzz/corpus/NAME and $KB_SRCDIR/fuzz/regressions/NAME, NAME being the
 * harness (KB_FUZZ_NAME, set by fuzz/local.mk). That is what `make check` runs: the
 * corpus keeps coverage honest, the regressions are every crash fuzzing ever found.
 * Fails when it replays no input at all, so a lost corpus cannot pass silently.
 */
#include "kb_fuzz.h"

#include <dirent.h>
#include <errno.h>
#include <string.h>
#include <sys/stat.h>

#ifndef KB_FUZZ_NAME
#error "KB_FUZZ_NAME must name the harness"
#endif
#ifndef KB_SRCDIR
#define KB_SRCDIR "."
#endif

/* Weak: harnesses without an initializer link too. */
__attribute__((weak)) int LLVMFuzzerInitialize(int *argc, char ***argv) { return 0; }

static long replayed;

static int replay_file(const char *path)
{
    FILE *fp = fopen(path, "rb");
    if (!fp) {
        fprintf(stderr, "replay: %s: %s\n", path, strerror(errno));
        return 1;
    }
    size_t cap = 4096, n = 0, got;
    uint8_t *buf = malloc(cap);
    while (buf && (got = fread(buf + n, 1, cap - n, fp)) > 0) {
        n += got;
        if (n == cap) {
            uint8_t *nb = realloc(buf, cap *= 2);
            if (!nb) {
                free(buf);
                buf = NULL;
            } else
                buf = nb;
        }
    }
    fclose(fp);
    if (!buf) {
        fprintf(stderr, "replay: %s: out of memory\n", path);
        return 1;
    }
    /* Copy into an exact-size block so ASan catches reads one past the input. */
    uint8_t *exact = malloc(n ? n : 1);
    if (!exact) {
        free(buf);
        return 1;
    }
    memcpy(exact, buf, n);
    free(buf);
    fprintf(stderr, "replay: %s (%zu bytes)\n", path, n);
    LLVMFuzzerTestOneInput(exact, n);
    free(exact);
    replayed++;
    return 0;
}

static int cmp_str(const void *a, const void *b) { return strcmp(*(char *const *)a, *(char *const *)b); }

/* Directories are replayed in name order so a failure reproduces the same way. */
static int replay_path(const char *path, int must_exist)
{
    struct stat st;
    if (stat(path, &st) < 0) {
        if (!must_exist && errno == ENOENT)
            return 0;
        fprintf(stderr, "replay: %s: %s\n", path, strerror(errno));
        return 1;
    }
    if (!S_ISDIR(st.st_mode))
        return replay_file(path);
    DIR *d = opendir(path);
    if (!d) {
        fprintf(stderr, "replay: %s: %s\n", path, strerror(errno));
        return 1;
    }
    char **names = NULL;
    size_t nn = 0, cap = 0;
    struct dirent *e;
    int rc = 0;
    while ((e = readdir(d))) {
        if (e->d_name[0] == '.' || !strcmp(e->d_name, "README"))
            continue;
        if (nn == cap) {
            char **nw = realloc(names, (cap = cap ? 2 * cap : 64) * sizeof *names);
            if (!nw) {
                rc = 1;
                break;
            }
            names = nw;
        }
        names[nn] = malloc(strlen(path) + strlen(e->d_name) + 2);
        if (!names[nn]) {
            rc = 1;
            break;
        }
        sprintf(names[nn++], "%s/%s", path, e->d_name);
    }
    closedir(d);
    if (names)
        qsort(names, nn, sizeof *names, cmp_str);
    for (size_t i = 0; i < nn; i++) {
        if (!rc)
            rc = replay_file(names[i]);
        free(names[i]);
    }
    free(names);
    return rc;
}

int main(int argc, char **argv)
{
    int rc = 0;
    LLVMFuzzerInitialize(&argc, &argv);
    if (argc > 1) {
        for (int i = 1; i < argc && !rc; i++)
            rc = replay_path(argv[i], 1);
    } else {
        const char *src = getenv("KB_SRCDIR");
        char dir[4096];
        if (!src || !*src)
            src = KB_SRCDIR;
        snprintf(dir, sizeof dir, "%s/fuzz/corpus/%s", src, KB_FUZZ_NAME);
        rc = replay_path(dir, 1);
        snprintf(dir, sizeof dir, "%s/fuzz/regressions/%s", src, KB_FUZZ_NAME);
        if (!rc)
            rc = replay_path(dir, 0);
    }
    printf("replay %s: %ld inputs replayed\n", KB_FUZZ_NAME, replayed);
    if (!rc && replayed == 0) {
        fprintf(stderr, "replay %s: no input replayed (corpus missing?)\n", KB_FUZZ_NAME);
        rc = 1;
    }
    return rc;
}
