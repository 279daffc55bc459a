/* Shared by plant.c and controller.c: the robot's generated header, the loop's message types
 * (HIL_HEADER from scdd hilgen names them), LCM, and name-pasting macros for the robot prefix. */
#ifndef SCDD_HIL_COMMON_H
#define SCDD_HIL_COMMON_H

#include HIL_HEADER
#include ROBOT_HEADER
#include MSG_STATE_HEADER
#include MSG_COMMAND_HEADER

#include <lcm/lcm.h>
#include <errno.h>
#include <math.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <fcntl.h>
#include <stdint.h>
#include <unistd.h>

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define ROBOT(x) CAT(ROBOT_PREFIX, CAT(_, x)) /* five_bar_params, ... */
#define RU(x) CAT(ROBOT_UPPER, CAT(_, x))    /* FIVE_BAR_NT, ... */
#define MSG(x) CAT(MSG_PREFIX, CAT(_, x))    /* scdd_msgs_five_bar_state, ... */

/* SIGTERM / SIGINT end the main loop; the process then writes its statistics */
static volatile sig_atomic_t stop_flag = 0;
static void on_signal(int s)
{
    (void)s;
    stop_flag = 1;
}

#include "hil_rt.h"

#endif
