/* Shared by the benchmark harnesses: a monotonic clock and the median of repeated timings. */
#ifndef SCDD_HARNESS_COMMON_H
#define SCDD_HARNESS_COMMON_H

#include <stdlib.h>
#include <time.h>

static double now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

#endif
