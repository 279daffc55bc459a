/* The plant's acceptance of one command message (shared with the decoder fuzz driver).
 *
 * A command is taken when it decodes (right size, LCM fingerprint, fields), every torque is finite
 * and within the limit, its sequence number is newer than the last one taken, and it answers a
 * recent state: its utime (the state it answers) is not after the newest published state and not
 * older than stale_us. After safe mode (no fresh command for the watchdog time) a sequence may
 * start again: a restarted controller counts from 0, and a replay of old bytes is still refused
 * by its old timestamp. */
#ifndef SCDD_COMMAND_CHECK_H
#define SCDD_COMMAND_CHECK_H

enum { CMD_ACCEPTED = 0, CMD_UNDECODABLE = 1, CMD_BAD_VALUE = 2, CMD_OLD_SEQ = 3, CMD_STALE = 4 };

static int check_command(const void *data, int size, int cap, MSG(command) *c, int64_t last_seq, int safe_mode,
                         int64_t newest_state_utime, int64_t stale_us, double limit)
{
    int k;
    if (size < 0 || size > cap || MSG(command_decode)(data, 0, size, c) < 0) {
        return CMD_UNDECODABLE;
    }
    for (k = 0; k < (int)(sizeof c->tau / sizeof c->tau[0]); ++k) {
        if (!isfinite(c->tau[k]) || fabs(c->tau[k]) > limit) {
            return CMD_BAD_VALUE;
        }
    }
    if (c->utime > newest_state_utime || c->utime < newest_state_utime - stale_us) {
        return CMD_STALE;
    }
    if (c->seq <= last_seq && !safe_mode) {
        return CMD_OLD_SEQ;
    }
    return CMD_ACCEPTED;
}

#endif
