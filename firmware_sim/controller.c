/* scdd example controller: PD on the actuated joints plus the generated rigid inverse dynamics
 * as feedforward, tracking a trajectory table, over LCM. Written like firmware: the control step
 * (on_state) allocates nothing and prints nothing; the table is loaded once at start into static
 * storage. Built per robot with the rigid model's ROBOT_HEADER / ROBOT_PREFIX / ROBOT_UPPER and
 * HIL_HEADER of scdd hilgen. */
#define _GNU_SOURCE /* sched_setaffinity, CPU_SET */
#include <poll.h>

#include "hil_common.h"
#include "hil_udpm.h"

#define MAX_SAMPLES 120000
/* one table row: rigid tree q (NQ), qd (NT), qdd_ae (NAE), desired end effector (3) */
#define ROW (RU(NQ) + RU(NT) + RU(NAE) + 3)

static ROBOT(params) p;
static ROBOT(options) o;
static ROBOT(data) d;
static double table[MAX_SAMPLES * ROW];
static long n_samples = 0;
static double dt = 1e-3, kp = 100.0, kd = 2.0;
static const int idx_a_tree[RU(NA)] = IDX_A_TREE_RIGID_INIT; /* actuated joints in the rigid tree */
static MSG(state) st;
static MSG(command) cmd;
static unsigned char out_buf[4096], rx_buf[UDPM_MAX + 64];
static udpm_t net;
static int64_t last_state_seq = -1;
static long n_lost_states = 0, n_steps = 0, n_id_err = 0, n_decode_err = 0, n_skipped = 0;
static int have_state = 0;
static double err2 = 0;

/* a state in: decoded and kept until the control step; a newer one replaces it (the one it
 * replaces is skipped, counted: answering it would only delay the answer to the newest) */
static void on_state(const unsigned char *data, int size)
{
    if (MSG(state_decode)(data, 0, size, &st) < 0) {
        ++n_decode_err;
        return;
    }
    if (last_state_seq >= 0 && st.seq > last_state_seq + 1) {
        n_lost_states += (long)(st.seq - last_state_seq - 1);
    }
    last_state_seq = st.seq;
    if (have_state) {
        ++n_skipped;
    }
    have_state = 1;
}

/* the control step: the newest state in, one command out */
static void control_step(void)
{
    long i;
    int k;
    const double *row;
    scdd_real tau[RU(NAE)];
    /* the table holds two rows per tick: the desired state at the state's time (PD), and at the
     * middle of the next tick, over which the plant holds this command (feedforward) */
    i = 2 * (long)floor((double)st.utime * 1e-6 / dt + 0.5);
    if (i + 1 >= n_samples) i = n_samples - 2;
    if (i < 0) i = 0;
    row = table + (i + 1) * ROW;
    if (ROBOT(inverse)(&p, &o, 17, row, row + RU(NQ), row + RU(NQ) + RU(NT), tau, &d) != SCDD_OK) {
        ++n_id_err;
        for (k = 0; k < RU(NAE); ++k) tau[k] = 0;
    }
    row = table + i * ROW;
    for (k = 0; k < RU(NA); ++k) {
        const int j = idx_a_tree[k];
        cmd.tau[k] = tau[k] + kp * (row[j] - st.q_a[k]) + kd * (row[RU(NQ) + j] - st.qd_a[k]);
    }
    {
        const double *x = row + RU(NQ) + RU(NT) + RU(NAE);
        double e2 = 0;
        for (k = 0; k < 3; ++k) e2 += (x[k] - st.tip[k]) * (x[k] - st.tip[k]);
        err2 += e2;
    }
    cmd.utime = st.utime;
    cmd.seq = n_steps++;
    {
        int len = MSG(command_encode)(out_buf, 0, (int)sizeof(out_buf), &cmd);
        if (len > 0) udpm_publish(&net, CHANNEL_COMMAND, out_buf, len);
    }
}

int main(int argc, char **argv)
{
    const char *table_file = NULL, *stats_file = "controller_stats.json";
    int i, rt_priority = 0, cpu = -1;
    static char rt_note[512];
    struct pollfd pfd;
    for (i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--table")) table_file = argv[i + 1];
        else if (!strcmp(argv[i], "--dt")) dt = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--kp")) kp = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--kd")) kd = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--stats")) stats_file = argv[i + 1];
        else if (!strcmp(argv[i], "--rt-priority")) rt_priority = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--cpu")) cpu = atoi(argv[i + 1]);
        else {
            fprintf(stderr, "controller: unknown option %s\n", argv[i]);
            return 2;
        }
    }
    if (!table_file) {
        fprintf(stderr, "controller: --table FILE is required\n");
        return 2;
    }
    {
        FILE *f = fopen(table_file, "rb");
        size_t got;
        if (!f) {
            fprintf(stderr, "controller: cannot open %s\n", table_file);
            return 2;
        }
        got = fread(table, sizeof(double), (size_t)MAX_SAMPLES * ROW, f);
        fclose(f);
        n_samples = (long)(got / ROW);
        if (n_samples < 2 || got % ROW) {
            fprintf(stderr, "controller: %s holds %zu doubles, not rows of %d\n", table_file, got, ROW);
            return 2;
        }
    }
    ROBOT(default_params)(&p);
    ROBOT(default_options)(&o, 0);
    if (rt_priority < 0 || rt_priority > 99) {
        fprintf(stderr, "controller: --rt-priority must be in 0..99\n");
        return 2;
    }
    rt_setup(rt_priority, cpu, rt_note, sizeof rt_note);
    printf("controller: %s\n", rt_note);
    fflush(stdout);
    {
        static char err[256];
        if (udpm_open(&net, CHANNEL_STATE, CHANNEL_COMMAND, err, sizeof err) != 0) {
            fprintf(stderr, "controller: %s\n", err);
            return 1;
        }
    }
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    pfd.fd = net.fd;
    pfd.events = POLLIN;
    while (!stop_flag) {
        if (poll(&pfd, 1, 100) <= 0) {
            continue;
        }
        /* everything pending (more than one after a stall): only the newest state is answered */
        for (;;) {
            const unsigned char *payload = NULL;
            const int len = udpm_next(&net, CHANNEL_STATE, rx_buf, (int)sizeof rx_buf, &payload);
            if (len == -1) break;
            if (len >= 0) on_state(payload, len);
        }
        if (have_state) {
            control_step();
            have_state = 0;
        }
    }
    close(net.fd);
    {
        FILE *f = fopen(stats_file, "w");
        if (!f) return 1;
        fprintf(f, "{\"steps\": %ld, \"lost_states\": %ld, \"skipped_states\": %ld, \"inverse_errors\": %ld, \"decode_errors\": %ld, "
                   "\"tracking_error_rms\": %.9g, \"rt\": \"%s\"}\n",
                n_steps, n_lost_states, n_skipped, n_id_err, n_decode_err, n_steps ? sqrt(err2 / n_steps) : 0.0, rt_note);
        fclose(f);
    }
    return 0;
}
