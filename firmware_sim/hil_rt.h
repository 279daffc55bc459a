/* The real-time setup of every loop process (plant, controller, logger): robot-independent, so
 * that the logger, which knows no robot, shares it. */
#ifndef SCDD_HIL_RT_H
#define SCDD_HIL_RT_H

#include <errno.h>
#include <fcntl.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>
#include <unistd.h>

/* Real-time setup of a loop process, as cyclictest and ros2_control do it: memory locked
 * (mlockall, no page fault in the loop), the stack prefaulted, pinned to one CPU, SCHED_FIFO at
 * the given priority (its role: plant above controller above logger). priority 0: stay SCHED_OTHER;
 * cpu < 0: no pinning. What was granted, or why not, goes into note (and the stats file). */
#define RT_PREFAULT_STACK (256 * 1024)
static void rt_prefault_stack(void)
{
    volatile unsigned char buf[RT_PREFAULT_STACK];
    size_t i;
    for (i = 0; i < sizeof buf; i += 4096) {
        buf[i] = 0;
    }
}

static void rt_setup(int priority, int cpu, char *note, size_t n)
{
    char sched[160] = "SCHED_OTHER", pin[64] = "no CPU pinning", mem[64] = "memory locked";
    char idle[96] = "CPU idle states as they are";
    if (priority > 0) {
        /* as cyclictest: a 0 us latency request keeps the CPUs out of deep idle states (their
         * exit latency would add to every wake-up) for as long as the file stays open */
        static int dma_fd = -1;
        const int32_t zero = 0;
        if (dma_fd < 0) {
            dma_fd = open("/dev/cpu_dma_latency", O_RDWR);
        }
        if (dma_fd >= 0 && write(dma_fd, &zero, sizeof zero) == (ssize_t)sizeof zero) {
            snprintf(idle, sizeof idle, "CPU idle latency 0 us");
        } else {
            snprintf(idle, sizeof idle, "CPU idle latency not set (%s)", strerror(errno));
        }
    }
    if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
        snprintf(mem, sizeof mem, "memory not locked (%s)", strerror(errno));
    }
    rt_prefault_stack();
    if (cpu >= 0) {
        cpu_set_t set;
        CPU_ZERO(&set);
        CPU_SET(cpu, &set);
        if (sched_setaffinity(0, sizeof set, &set) == 0) {
            snprintf(pin, sizeof pin, "CPU %d", cpu);
        } else {
            snprintf(pin, sizeof pin, "CPU %d refused (%s)", cpu, strerror(errno));
        }
    }
    if (priority > 0) {
        struct sched_param sp;
        memset(&sp, 0, sizeof sp);
        sp.sched_priority = priority;
        if (sched_setscheduler(0, SCHED_FIFO, &sp) == 0) {
            snprintf(sched, sizeof sched, "SCHED_FIFO %d", priority);
        } else {
            snprintf(sched, sizeof sched, "SCHED_FIFO %d refused (%s: needs root, CAP_SYS_NICE or an rtprio "
                     "limit): SCHED_OTHER", priority, strerror(errno));
        }
    }
    snprintf(note, n, "%s, %s, %s, %s", sched, pin, mem, idle);
}

#endif
