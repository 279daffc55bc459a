/* LD_PRELOAD interposer for the benchmark: counts malloc, calloc, realloc and free calls of the
 * whole process and writes the total to the file named by SCDD_MALLOC_COUNT_FILE at exit. The
 * benchmark runs a harness with two call counts and takes the difference per call, so the
 * allocations of setup and teardown cancel. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>

static unsigned long long count = 0;
static void *(*real_malloc)(size_t) = NULL;
static void *(*real_calloc)(size_t, size_t) = NULL;
static void *(*real_realloc)(void *, size_t) = NULL;
static void (*real_free)(void *) = NULL;
/* dlsym itself may calloc before real_calloc is known: serve it from a static buffer */
static char boot[4096];
static size_t boot_used = 0;

static void init(void)
{
    if (!real_malloc) {
        real_malloc = (void *(*)(size_t))dlsym(RTLD_NEXT, "malloc");
        real_calloc = (void *(*)(size_t, size_t))dlsym(RTLD_NEXT, "calloc");
        real_realloc = (void *(*)(void *, size_t))dlsym(RTLD_NEXT, "realloc");
        real_free = (void (*)(void *))dlsym(RTLD_NEXT, "free");
    }
}

void *malloc(size_t n)
{
    init();
    ++count;
    return real_malloc(n);
}

void *calloc(size_t a, size_t b)
{
    if (!real_calloc) {
        void *p = boot + boot_used;
        boot_used += (a * b + 15) & ~(size_t)15;
        return boot_used <= sizeof boot ? p : NULL;
    }
    ++count;
    return real_calloc(a, b);
}

void *realloc(void *p, size_t n)
{
    init();
    ++count;
    return real_realloc(p, n);
}

void free(void *p)
{
    if ((char *)p >= boot && (char *)p < boot + sizeof boot) return;
    init();
    real_free(p);
}

__attribute__((destructor)) static void report(void)
{
    const char *f = getenv("SCDD_MALLOC_COUNT_FILE");
    if (f) {
        FILE *o = fopen(f, "w");
        if (o) {
            fprintf(o, "%llu\n", count);
            fclose(o);
        }
    }
}
