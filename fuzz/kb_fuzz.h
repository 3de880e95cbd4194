/* kb_fuzz.h — the contract between a fuzz harness and its two drivers.
 *
 * Each harness fuzz/fuzz_NAME.c defines LLVMFuzzerTestOneInput (and, optionally,
 * LLVMFuzzerInitialize). `make fuzz` links it with libFuzzer (clang,
 * -fsanitize=fuzzer,address,undefined); `make check` links the same file with
 * fuzz/replay.c, a plain driver that feeds it every file of fuzz/corpus/NAME and
 * fuzz/regressions/NAME, so the suite needs only gcc. A harness reports a bug by
 * crashing (abort on a broken invariant); it never prints on ordinary bad input.
 */
#ifndef KB_FUZZ_H
#define KB_FUZZ_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerInitialize(int *argc, char ***argv);

/* A broken invariant is a bug in the code under test: crash so both drivers see it. */
#define KB_FUZZ_ASSERT(cond)                                                          \
    do {                                                                              \
        if (!(cond)) {                                                                \
            fprintf(stderr, "%s:%d: invariant broken: %s\n", __FILE__, __LINE__, #cond); \
            abort();                                                                  \
        }                                                                             \
    } while (0)

/* Parsers that take a path get the input through one temporary file per process,
 * rewritten for every input (kb_fuzz_tmp_init once, kb_fuzz_tmp_write per input). */
#include <string.h>
#include <unistd.h>

static char kb_fuzz_path[4096];

static void kb_fuzz_tmp_cleanup(void)
{
    if (kb_fuzz_path[0])
        unlink(kb_fuzz_path);
}

static inline const char *kb_fuzz_tmp_init(const char *stem, const char *suffix)
{
    const char *tmp = getenv("TMPDIR");
    snprintf(kb_fuzz_path, sizeof kb_fuzz_path, "%s/%s-XXXXXX%s", tmp && *tmp ? tmp : "/tmp", stem, suffix);
    int fd = mkstemps(kb_fuzz_path, (int)strlen(suffix));
    if (fd < 0) {
        perror("fuzz: mkstemps");
        exit(1);
    }
    close(fd);
    atexit(kb_fuzz_tmp_cleanup);
    return kb_fuzz_path;
}

/* A new inode each time (HDF5 recognises an already-open file by device and inode). */
static inline int kb_fuzz_tmp_write(const uint8_t *data, size_t size)
{
    unlink(kb_fuzz_path);
    FILE *fp = fopen(kb_fuzz_path, "wb");
    if (!fp)
        return -1;
    size_t w = size ? fwrite(data, 1, size, fp) : 0;
    if (fclose(fp) != 0 || w != size)
        return -1;
    return 0;
}

#endif
