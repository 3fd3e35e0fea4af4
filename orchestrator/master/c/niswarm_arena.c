/* niswarm: FMU instance memory from one arena, in the order the instances are made.
 *
 * The FMI 2 allocateMemory/freeMemory callbacks of niswarm's own FMUs (master/_arena.py):
 * while an arena is open on the calling thread (niswarm_arena_begin .. niswarm_arena_end,
 * which the adapter puts around fmi2Instantiate only), niswarm_arena_calloc bumps a
 * pointer through 2 MiB-aligned chunks of anonymous memory (madvise(MADV_HUGEPAGE) when
 * asked: a few TLB entries for thousands of instances), each block 64-byte aligned, zeroed
 * (fresh pages, never reused), right after the previous one: the instances lie in stepping
 * order with nothing between them.  Outside that window (e.g. FMU-state snapshots) it is
 * calloc.  Every block carries a 16-byte header just before it naming its arena (NULL:
 * calloc), so niswarm_arena_free returns a calloc block to free() and counts an arena block
 * out; an arena's chunks are unmapped when its owner has released it and its last block
 * is freed (one reference count: the owner is one reference, so exactly one of the two
 * ends destroys it, whichever thread comes last).  The FMI 2 callbacks take no environment, hence the one thread-local pointer
 * (the open arena), set only inside the window.  No realloc: FMI 2 has none, and only FMUs
 * known to allocate through these callbacks get them (third-party FMUs get libc's).
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>

#define NSW_ARENA_ALIGN 64u
#define NSW_ARENA_HEADER 16u
#define NSW_ARENA_CHUNK ((size_t)2 << 20) /* 2 MiB: one huge page */

typedef struct niswarm_chunk {
    struct niswarm_chunk *next;
    void *map;        /* what mmap returned */
    size_t map_bytes;
    char *start, *end;
} niswarm_chunk;

typedef struct niswarm_arena {
    niswarm_chunk *chunks; /* newest first */
    char *bump, *end;      /* free space of the newest chunk */
    size_t chunk_bytes;
    int huge;              /* ask for huge pages */
    int huge_given;        /* madvise accepted every chunk */
    long refs;             /* blocks not yet freed, + 1 while the owner holds it */
    size_t bytes;          /* bytes handed out */
} niswarm_arena;

typedef struct {
    niswarm_arena *arena; /* NULL: a calloc block starting at the header */
    size_t size;
} niswarm_header;

static _Thread_local niswarm_arena *open_arena;

static void arena_destroy(niswarm_arena *a)
{
    niswarm_chunk *c = a->chunks;
    while (c) {
        niswarm_chunk *next = c->next;
        munmap(c->map, c->map_bytes);
        free(c);
        c = next;
    }
    free(a);
}

/* A chunk of at least `need` usable bytes, 2 MiB aligned, made the newest. */
static int add_chunk(niswarm_arena *a, size_t need)
{
    size_t bytes = a->chunk_bytes;
    if (need > bytes) bytes = (need + NSW_ARENA_CHUNK - 1) / NSW_ARENA_CHUNK * NSW_ARENA_CHUNK;
    niswarm_chunk *c = malloc(sizeof *c);
    if (!c) return -1;
    c->map_bytes = bytes + NSW_ARENA_CHUNK;
    c->map = mmap(NULL, c->map_bytes, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (c->map == MAP_FAILED) {
        free(c);
        return -1;
    }
    uintptr_t at = ((uintptr_t)c->map + NSW_ARENA_CHUNK - 1) & ~(uintptr_t)(NSW_ARENA_CHUNK - 1);
    c->start = (char *)at;
    c->end = c->start + bytes;
#ifdef MADV_HUGEPAGE
    if (a->huge && madvise(c->start, bytes, MADV_HUGEPAGE) != 0) a->huge_given = 0;
#else
    a->huge_given = 0;
#endif
    c->next = a->chunks;
    a->chunks = c;
    a->bump = c->start;
    a->end = c->end;
    return 0;
}

/* A new arena (chunks of chunk_bytes rounded up to 2 MiB; huge: madvise(MADV_HUGEPAGE)),
 * or NULL when out of memory.  The caller owns it until niswarm_arena_release. */
niswarm_arena *niswarm_arena_new(size_t chunk_bytes, int huge)
{
    niswarm_arena *a = calloc(1, sizeof *a);
    if (!a) return NULL;
    if (chunk_bytes < NSW_ARENA_CHUNK) chunk_bytes = NSW_ARENA_CHUNK;
    a->chunk_bytes = (chunk_bytes + NSW_ARENA_CHUNK - 1) / NSW_ARENA_CHUNK * NSW_ARENA_CHUNK;
    a->huge = huge;
    a->huge_given = huge;
    a->refs = 1; /* the owner */
    return a;
}

/* The owner lets go: the chunks go when the last block does (now, if none lives). */
void niswarm_arena_release(niswarm_arena *a)
{
    if (!a) return;
    if (open_arena == a) open_arena = NULL;
    if (__atomic_sub_fetch(&a->refs, 1, __ATOMIC_ACQ_REL) == 0) arena_destroy(a);
}

/* Allocations of this thread come from `a` until niswarm_arena_end. */
void niswarm_arena_begin(niswarm_arena *a) { open_arena = a; }

void niswarm_arena_end(void) { open_arena = NULL; }

/* Whether every chunk took the huge-page advice (1), and the bytes handed out. */
int niswarm_arena_huge(const niswarm_arena *a) { return a->chunks ? a->huge_given : 0; }

size_t niswarm_arena_bytes(const niswarm_arena *a) { return a->bytes; }

/* allocateMemory: n * size zeroed bytes (NULL on overflow or out of memory). */
void *niswarm_arena_calloc(size_t n, size_t size)
{
    if (size && n > (SIZE_MAX - NSW_ARENA_ALIGN - NSW_ARENA_HEADER) / size) return NULL;
    const size_t bytes = n * size;
    niswarm_arena *a = open_arena;
    if (!a) {
        niswarm_header *h = calloc(1, NSW_ARENA_HEADER + bytes);
        if (!h) return NULL;
        h->arena = NULL;
        h->size = bytes;
        return (char *)h + NSW_ARENA_HEADER;
    }
    const size_t need = NSW_ARENA_HEADER + bytes + NSW_ARENA_ALIGN;
    if (!a->chunks || (size_t)(a->end - a->bump) < need) {
        if (add_chunk(a, need)) return NULL;
    }
    uintptr_t user = ((uintptr_t)a->bump + NSW_ARENA_HEADER + NSW_ARENA_ALIGN - 1)
                     & ~(uintptr_t)(NSW_ARENA_ALIGN - 1);
    niswarm_header *h = (niswarm_header *)(user - NSW_ARENA_HEADER);
    h->arena = a;
    h->size = bytes;
    a->bump = (char *)(user + bytes);
    a->bytes += bytes;
    __atomic_add_fetch(&a->refs, 1, __ATOMIC_ACQ_REL);
    return (void *)user;
}

/* freeMemory: a block of niswarm_arena_calloc (NULL: nothing). */
void niswarm_arena_free(void *p)
{
    if (!p) return;
    niswarm_header *h = (niswarm_header *)((char *)p - NSW_ARENA_HEADER);
    niswarm_arena *a = h->arena;
    if (!a) {
        free(h);
        return;
    }
    if (__atomic_sub_fetch(&a->refs, 1, __ATOMIC_ACQ_REL) == 0) arena_destroy(a);
}
