/* kb_ring.h — single-producer single-consumer ring of samples, lock-free.
 *
 * The acquisition loop is the only producer; one consumer thread (the recorder's
 * writer, or a live view) drains it. Push never blocks and never calls the kernel: when
 * the ring is full it returns 0 and the producer decides (the recorder's ring is sized
 * for minutes, so a full ring means the disk cannot keep up and the run stops; a live
 * view's ring simply drops). Written by hand because C11 atomics make it a dozen lines
 * and no Debian library offers an SPSC ring for plain C structs without locks.
 */
#ifndef KB_RING_H
#define KB_RING_H

#include <stdatomic.h>
#include <stdlib.h>

#include "kb_record.h"

typedef struct kb_ring {
    size_t mask;                 /* capacity - 1 (capacity a power of two) */
    kb_sample *slot;
    _Alignas(64) atomic_size_t head; /* next slot to write (producer) */
    _Alignas(64) atomic_size_t tail; /* next slot to read (consumer) */
} kb_ring;

/* capacity_pow2: log2 of the capacity. 0 on success. */
static inline int kb_ring_init(kb_ring *r, unsigned capacity_pow2)
{
    size_t cap = (size_t)1 << capacity_pow2;
    r->slot = calloc(cap, sizeof *r->slot);
    if (!r->slot)
        return -1;
    r->mask = cap - 1;
    atomic_init(&r->head, 0);
    atomic_init(&r->tail, 0);
    return 0;
}

static inline void kb_ring_destroy(kb_ring *r)
{
    free(r->slot);
    r->slot = NULL;
}

/* Producer: 1 when pushed, 0 when full. */
static inline int kb_ring_push(kb_ring *r, const kb_sample *s)
{
    size_t h = atomic_load_explicit(&r->head, memory_order_relaxed);
    size_t t = atomic_load_explicit(&r->tail, memory_order_acquire);
    if (h - t > r->mask)
        return 0;
    r->slot[h & r->mask] = *s;
    atomic_store_explicit(&r->head, h + 1, memory_order_release);
    return 1;
}

/* Consumer: copy up to max samples out; returns how many. */
static inline size_t kb_ring_pop(kb_ring *r, kb_sample *out, size_t max)
{
    size_t t = atomic_load_explicit(&r->tail, memory_order_relaxed);
    size_t h = atomic_load_explicit(&r->head, memory_order_acquire);
    size_t n = h - t;
    if (n > max)
        n = max;
    for (size_t i = 0; i < n; i++)
        out[i] = r->slot[(t + i) & r->mask];
    atomic_store_explicit(&r->tail, t + n, memory_order_release);
    return n;
}

static inline size_t kb_ring_count(kb_ring *r)
{
    return atomic_load_explicit(&r->head, memory_order_acquire) -
           atomic_load_explicit(&r->tail, memory_order_acquire);
}

#endif
