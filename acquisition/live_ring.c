/* live_ring.c — single-producer broadcast ring with per-slot sequence locks (live_ring.h). */
#include "live_ring.h"

#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>

#include "kb_error.h"

#define SAMPLE_WORDS 6
_Static_assert(sizeof(kb_lring_sample) == SAMPLE_WORDS * sizeof(uint64_t),
               "kb_lring_sample must pack into whole words");
#define STATUS_WORDS ((sizeof(kb_lring_status) + 7) / 8)

typedef struct slot {
    _Atomic uint64_t seq; /* 0 empty; 2k+1 while sample k is written; 2k+2 once written */
    _Atomic uint64_t w[SAMPLE_WORDS];
} slot;

struct kb_lring {
    size_t cap, mask;
    slot *slots;
    _Atomic uint64_t head;          /* samples pushed */
    _Atomic uint64_t status_seq;    /* odd while the status is rewritten */
    _Atomic uint64_t status_w[STATUS_WORDS];
};

int kb_lring_new(size_t capacity, kb_lring **out)
{
    *out = NULL;
    size_t cap = 64;
    while (cap < capacity) {
        if (cap > ((size_t)1 << 40))
            return kb_error(KB_EINVAL, "live ring: capacity %zu too large", capacity);
        cap <<= 1;
    }
    kb_lring *r = calloc(1, sizeof *r);
    if (!r)
        return kb_error(KB_ENOMEM, "live ring: out of memory");
    r->slots = calloc(cap, sizeof *r->slots);
    if (!r->slots) {
        free(r);
        return kb_error(KB_ENOMEM, "live ring: out of memory for %zu samples", cap);
    }
    r->cap = cap;
    r->mask = cap - 1;
    for (size_t i = 0; i < cap; i++) {
        atomic_init(&r->slots[i].seq, 0);
        for (int j = 0; j < SAMPLE_WORDS; j++)
            atomic_init(&r->slots[i].w[j], 0);
    }
    atomic_init(&r->head, 0);
    atomic_init(&r->status_seq, 0);
    kb_lring_status st;
    memset(&st, 0, sizeof st);
    strcpy(st.state, "idle");
    uint64_t w[STATUS_WORDS] = {0};
    memcpy(w, &st, sizeof st);
    for (size_t j = 0; j < STATUS_WORDS; j++)
        atomic_init(&r->status_w[j], w[j]);
    *out = r;
    return KB_OK;
}

void kb_lring_free(kb_lring *r)
{
    if (!r)
        return;
    free(r->slots);
    free(r);
}

size_t kb_lring_capacity(const kb_lring *r) { return r->cap; }

uint64_t kb_lring_head(const kb_lring *r)
{
    return atomic_load_explicit(&((kb_lring *)r)->head, memory_order_acquire);
}

void kb_lring_push(kb_lring *r, const kb_lring_sample *s)
{
    uint64_t k = atomic_load_explicit(&r->head, memory_order_relaxed);
    slot *sl = &r->slots[k & r->mask];
    uint64_t w[SAMPLE_WORDS];
    memcpy(w, s, sizeof w);
    atomic_store_explicit(&sl->seq, 2 * k + 1, memory_order_relaxed);
    atomic_thread_fence(memory_order_release);
    for (int j = 0; j < SAMPLE_WORDS; j++)
        atomic_store_explicit(&sl->w[j], w[j], memory_order_relaxed);
    atomic_store_explicit(&sl->seq, 2 * k + 2, memory_order_release);
    atomic_store_explicit(&r->head, k + 1, memory_order_release);
}

void kb_lring_set_status(kb_lring *r, const kb_lring_status *st)
{
    uint64_t w[STATUS_WORDS] = {0};
    memcpy(w, st, sizeof *st);
    uint64_t s = atomic_load_explicit(&r->status_seq, memory_order_relaxed);
    atomic_store_explicit(&r->status_seq, s + 1, memory_order_relaxed);
    atomic_thread_fence(memory_order_release);
    for (size_t j = 0; j < STATUS_WORDS; j++)
        atomic_store_explicit(&r->status_w[j], w[j], memory_order_relaxed);
    atomic_store_explicit(&r->status_seq, s + 2, memory_order_release);
}

int kb_lring_get_status(const kb_lring *r0, kb_lring_status *st)
{
    kb_lring *r = (kb_lring *)r0;
    uint64_t w[STATUS_WORDS];
    for (int attempt = 0; attempt < 1000; attempt++) {
        uint64_t s1 = atomic_load_explicit(&r->status_seq, memory_order_acquire);
        if (s1 & 1)
            continue;
        for (size_t j = 0; j < STATUS_WORDS; j++)
            w[j] = atomic_load_explicit(&r->status_w[j], memory_order_relaxed);
        atomic_thread_fence(memory_order_acquire);
        if (atomic_load_explicit(&r->status_seq, memory_order_relaxed) == s1) {
            memcpy(st, w, sizeof *st);
            return 0;
        }
    }
    return -1;
}

/* Keep readers this many slots clear of the producer when they must jump ahead, so that
 * a reader that just lost samples does not lose the next ones to the very next push. */
static uint64_t jump_margin(const kb_lring *r) { return r->cap / 8; }

size_t kb_lring_read(const kb_lring *r0, uint64_t *cursor, kb_lring_sample *out, size_t max,
                    uint64_t *dropped)
{
    kb_lring *r = (kb_lring *)r0;
    size_t n = 0;
    uint64_t c = *cursor;
    uint64_t h = atomic_load_explicit(&r->head, memory_order_acquire);
    if (c > h)
        c = h; /* a cursor from the future (never set by us): resynchronise */
    while (n < max && c < h) {
        uint64_t keep = r->cap - jump_margin(r);
        if (h - c > keep) {
            *dropped += h - keep - c;
            c = h - keep;
        }
        slot *sl = &r->slots[c & r->mask];
        uint64_t want = 2 * c + 2;
        uint64_t s1 = atomic_load_explicit(&sl->seq, memory_order_acquire);
        uint64_t w[SAMPLE_WORDS];
        for (int j = 0; j < SAMPLE_WORDS; j++)
            w[j] = atomic_load_explicit(&sl->w[j], memory_order_relaxed);
        atomic_thread_fence(memory_order_acquire);
        uint64_t s2 = atomic_load_explicit(&sl->seq, memory_order_relaxed);
        if (s1 != want || s2 != want) {
            /* Overwritten while we looked (the producer lapped this reader): count it
             * lost and re-evaluate from the producer's current position. */
            *dropped += 1;
            c++;
            h = atomic_load_explicit(&r->head, memory_order_acquire);
            continue;
        }
        memcpy(&out[n++], w, sizeof w);
        c++;
    }
    *cursor = c;
    return n;
}
