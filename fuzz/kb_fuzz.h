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

#endif
