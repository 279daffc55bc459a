/* scdd plant: the generated dynamics of one robot as a real-time process over LCM.
 *
 * Every tick (absolute deadlines, CLOCK_MONOTONIC) it takes the newest valid command, integrates
 * the elastic model (SCDD exact, RK4, substeps) and publishes the measured state. A command older
 * than the watchdog limit puts it in safe mode (zero torque, flag set) until fresh commands come;
 * commands with NaN/inf or out-of-limit torques, old sequence numbers or stale timestamps are
 * rejected and counted (command_check.h); undecodable messages are counted and ignored. No allocation and no stdio in the tick: messages are encoded into and
 * decoded from static buffers, statistics go to static arrays, printed once at exit.
 *
 * Injected effects (scdd hil --effect): the dynamics is the generated code of the baked description
 * (friction, payload, stiffness, gain, gravity, ripple, geometry in its parameters and code); what
 * the dynamics cannot express is done here, per tick and without allocation:
 *   - encoder calibration: the state's q_a are encoder readings, ROBOT(encoders_from_joints) of the
 *     actuated joints (joint = reading + the description's encoder offset);
 *   - torque delay: the input acts --torque-delay s late (default the description's
 *     RU(TORQUE_DELAY)): the command in effect at every tick goes into a fixed ring buffer and each
 *     substep applies the one of tick floor((t - delay) / period);
 *   - outside the model: --torque-clip L1,..,Ln clips the applied input of each motor at +-L_k,
 *     --vibration K,AMPLITUDE,FREQ,PHASE adds AMPLITUDE sin(2 pi FREQ t + PHASE) to motor K's input.
 * The state's tau_cmd stays the command received (what a logger of the drive's command sees).
 *
 * Built per robot with HIL_HEADER (scdd hilgen), ROBOT_HEADER, ROBOT_PREFIX and ROBOT_UPPER. */
#define _GNU_SOURCE /* sched_setaffinity, CPU_SET */
#include <poll.h>
#include <time.h>

#include "hil_common.h"
#include "hil_udpm.h"
#include "command_check.h"

#define STATUS_SAFE 1      /* watchdog: no fresh command, zero torque */
#define STATUS_REJECTED 2  /* the last command was rejected */
#define STATUS_DYN_ERROR 4 /* the dynamics returned an error: state held */
#define MAX_TICKS (1 << 20)
#define DELAY_RING 4096 /* ticks of command history: torque delay up to DELAY_RING - 2 periods */

static ROBOT(params) p;
static ROBOT(options) o;
static ROBOT(data) d;
static scdd_real q[RU(NQ)], qd[RU(NT)], tau[RU(NAE)], cmd_tau[RU(NA)];
static const int idx_a_pos[RU(NA)] = IDX_A_POS_INIT; /* position of each actuated input in tau */
static const int idx_a_tree[RU(NA)] = IDX_A_TREE_INIT;
static const int idx_axial[RU(NCH)] = IDX_AXIAL_INIT;
static const double gauge_k[RU(NCH)] = GAUGE_K_INIT; /* the gauges' calibration: nominal stiffness */
static scdd_real cmd_ring[DELAY_RING][RU(NA)]; /* the command in effect at each tick (zero in safe mode) */
static scdd_real tau_b[RU(NAE)];
static double clip[RU(NA)]; /* --torque-clip; 0: none */
static int vib_k = -1;      /* --vibration: motor, amplitude, frequency, phase */
static double vib_amp = 0, vib_freq = 0, vib_phase = 0;
/* --sensors SEED,ENCODER_NOISE,TIP_NOISE,GAUGE_NOISE with --encoder-quantum (per actuated joint)
 * and --gauge-offset (per chain): the description's [sensors]; without them the sensors are ideal */
static int sensors_on = 0;
static double enc_noise = 0, tip_noise = 0, gauge_noise = 0;
static double enc_quantum[RU(NA)], gauge_offset[RU(NCH)];
static uint64_t rng_state = 0x9e3779b97f4a7c15ULL;

/* splitmix64: the sensors' noise, reproducible from --sensors' seed */
static uint64_t rng_next(void)
{
    uint64_t z = (rng_state += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
}

/* a standard normal draw (Box-Muller, one of the pair) */
static double gauss(void)
{
    const double u1 = ((double)(rng_next() >> 11) + 1.0) * (1.0 / 9007199254740993.0); /* in (0, 1] */
    const double u2 = (double)(rng_next() >> 11) * (1.0 / 9007199254740992.0);
    return sqrt(-2.0 * log(u1)) * cos(2.0 * M_PI * u2);
}

/* an encoder reading as the drive's encoder gives it: white noise of enc_noise quanta, quantized */
static double encoder_reading(double exact, double quantum)
{
    return floor((exact + enc_noise * quantum * gauss()) / quantum + 0.5) * quantum;
}

static MSG(state) st;
static MSG(command) cmd;
static unsigned char out_buf[4096], in_copy[4096], rx_buf[UDPM_MAX + 64];
static udpm_t net;
static int64_t last_cmd_seq = -1, cmd_time_ns = -1;
static long n_rejected = 0, n_decode_err = 0, n_lost_cmd = 0, n_trips = 0, n_accepted = 0, n_misses = 0;
static long n_dyn_err = 0, n_stale = 0;
static int64_t published_utime = 0, stale_us = 20000; /* the newest published state; --watchdog-ms */
static double tau_limit = 50.0;
static int64_t now_ns_v;
static float period_us[MAX_TICKS], compute_us[MAX_TICKS];

static int64_t now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000LL + t.tv_nsec;
}

static void on_command(const unsigned char *data, int size)
{
    int k, rc;
    rc = check_command(data, size, (int)sizeof(in_copy), &cmd, last_cmd_seq,
                       (st.status & STATUS_SAFE) != 0, published_utime, stale_us, tau_limit);
    if (rc == CMD_UNDECODABLE) {
        ++n_decode_err;
        return;
    }
    if (rc != CMD_ACCEPTED) {
        if (rc == CMD_STALE) {
            ++n_stale;
        }
        ++n_rejected;
        st.status |= STATUS_REJECTED;
        return;
    }
    if (last_cmd_seq >= 0 && cmd.seq > last_cmd_seq + 1) {
        n_lost_cmd += (long)(cmd.seq - last_cmd_seq - 1);
    }
    last_cmd_seq = cmd.seq;
    cmd_time_ns = now_ns_v;
    for (k = 0; k < RU(NA); ++k) {
        cmd_tau[k] = cmd.tau[k];
    }
    st.status &= ~STATUS_REJECTED;
    ++n_accepted;
}

static int load_doubles(const char *path, scdd_real *x, int n)
{
    FILE *f = fopen(path, "rb");
    int ok;
    if (!f) {
        return -1;
    }
    ok = (int)fread(x, sizeof(double), (size_t)n, f) == n;
    fclose(f);
    return ok ? 0 : -1;
}

static int cmpf(const void *a, const void *b)
{
    float x = *(const float *)a, y = *(const float *)b;
    return (x > y) - (x < y);
}

static void pct(float *v, long n, const char *name, FILE *f)
{
    if (n <= 0) {
        fprintf(f, "\"%s\": {\"p50\": 0, \"p99\": 0, \"max\": 0}", name);
        return;
    }
    qsort(v, (size_t)n, sizeof v[0], cmpf);
    fprintf(f, "\"%s\": {\"p50\": %.3f, \"p99\": %.3f, \"max\": %.3f}", name, v[n / 2], v[(n * 99) / 100], v[n - 1]);
}

/* parse exactly n comma-separated finite numbers; 0 on success */
static int parse_list(const char *text, double *x, int n)
{
    int k;
    const char *c = text;
    for (k = 0; k < n; ++k) {
        char *end;
        x[k] = strtod(c, &end);
        if (end == c || !isfinite(x[k]) || (k + 1 < n ? *end != ',' : *end != '\0')) {
            return -1;
        }
        c = end + 1;
    }
    return 0;
}

/* an option's n comma-separated numbers, each > 0; 0 on success, else the message and -1 */
static int parse_positive(const char *opt, const char *text, double *x, int n, const char *what)
{
    int k;
    if (parse_list(text, x, n) != 0) {
        fprintf(stderr, "plant: %s wants %d comma-separated %s\n", opt, n, what);
        return -1;
    }
    for (k = 0; k < n; ++k) {
        if (!(x[k] > 0)) {
            fprintf(stderr, "plant: %s %s must be > 0\n", opt, what);
            return -1;
        }
    }
    return 0;
}

/* the applied input at simulated time t (s) of tick `tick`: the delayed command, clipped, plus the
 * vibration; into tau_out (NAE, elastic entries zero) */
static void applied_input(double t, long tick, double rate, double delay, scdd_real *tau_out)
{
    int k;
    long src = (long)floor((t - delay) * rate + 1e-9);
    const scdd_real *c;
    if (src > tick) src = tick;
    if (src < 0) src = 0;
    c = cmd_ring[src % DELAY_RING];
    for (k = 0; k < RU(NAE); ++k) tau_out[k] = 0;
    for (k = 0; k < RU(NA); ++k) {
        double v = c[k];
        if (clip[k] > 0) v = v > clip[k] ? clip[k] : (v < -clip[k] ? -clip[k] : v);
        if (k == vib_k) v += vib_amp * sin(2.0 * M_PI * vib_freq * t + vib_phase);
        tau_out[idx_a_pos[k]] = v;
    }
}

/* --probe S [--probe-work-us W]: the tick loop for S seconds at the same rate, priority and CPU,
 * with W us of busy work after each wake-up (the run's measured work per tick) and no messages:
 * how many periods this host misses (a wake-up later than a period, as the run counts them), and
 * the worst lateness. The launcher refuses a rate that the host cannot hold even so. */
static int probe(double rate, double seconds, double work_us)
{
    const int64_t work = (int64_t)(work_us * 1e3);
    const int64_t period = (int64_t)(1e9 / rate);
    int64_t next = now_ns(), worst = 0;
    const int64_t end = next + (int64_t)(seconds * 1e9);
    long periods = 0, missed = 0;
    while (next < end && !stop_flag) {
        struct timespec ts;
        int64_t late;
        next += period;
        ts.tv_sec = (time_t)(next / 1000000000LL);
        ts.tv_nsec = (long)(next % 1000000000LL);
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) != 0 && !stop_flag) {
        }
        late = now_ns() - next;
        while (now_ns() < next + late + work) {
            /* the tick's work, spun (the run does its substeps here) */
        }
        ++periods;
        if (late > worst) worst = late;
        if (late > period) {
            missed += (long)(late / period);
            periods += (long)(late / period);
            next += (late / period) * period;
        }
    }
    printf("{\"probe_periods\": %ld, \"probe_missed\": %ld, \"probe_worst_us\": %.1f}\n", periods, missed, worst * 1e-3);
    return 0;
}

int main(int argc, char **argv)
{
    double rate = 1000.0, watchdog_ms = 20.0, max_seconds = 3600.0, delay = RU(TORQUE_DELAY);
    double probe_s = 0, probe_work_us = 0;
    int substeps = 10, k, s, i, rt_priority = 0, cpu = -1;
    static char rt_note[512];
    const char *q0_file = NULL, *stats_file = "plant_stats.json";
    int64_t period, next, prev = 0, end_ns;
    long tick = 0;
    for (i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--rate")) rate = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--substeps")) substeps = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--watchdog-ms")) watchdog_ms = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--tau-limit")) tau_limit = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--q0")) q0_file = argv[i + 1];
        else if (!strcmp(argv[i], "--stats")) stats_file = argv[i + 1];
        else if (!strcmp(argv[i], "--rt-priority")) rt_priority = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--cpu")) cpu = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--max-seconds")) max_seconds = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--torque-delay")) delay = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--probe")) probe_s = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--probe-work-us")) probe_work_us = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--torque-clip")) {
            if (parse_positive(argv[i], argv[i + 1], clip, RU(NA), "limits") != 0) return 2;
        } else if (!strcmp(argv[i], "--sensors")) {
            double v[4];
            if (parse_list(argv[i + 1], v, 4) != 0 || v[0] < 0 || v[0] != floor(v[0]) || v[1] < 0 || v[2] < 0 ||
                v[3] < 0) {
                fprintf(stderr, "plant: --sensors wants SEED,ENCODER_NOISE,TIP_NOISE,GAUGE_NOISE (seed an integer >= 0, "
                                "noises >= 0)\n");
                return 2;
            }
            sensors_on = 1;
            rng_state += (uint64_t)v[0] * 0x2545f4914f6cdd1dULL;
            enc_noise = v[1];
            tip_noise = v[2];
            gauge_noise = v[3];
        } else if (!strcmp(argv[i], "--encoder-quantum")) {
            if (parse_positive(argv[i], argv[i + 1], enc_quantum, RU(NA), "quanta") != 0) return 2;
        } else if (!strcmp(argv[i], "--gauge-offset")) {
            if (parse_list(argv[i + 1], gauge_offset, RU(NCH)) != 0) {
                fprintf(stderr, "plant: --gauge-offset wants %d comma-separated offsets (N)\n", RU(NCH));
                return 2;
            }
        } else if (!strcmp(argv[i], "--vibration")) {
            double v[4];
            if (parse_list(argv[i + 1], v, 4) != 0 || v[0] < 0 || v[0] >= RU(NA) || v[0] != floor(v[0]) ||
                v[1] < 0 || !(v[2] > 0)) {
                fprintf(stderr, "plant: --vibration wants MOTOR,AMPLITUDE,FREQ,PHASE (motor 0..%d, amplitude >= 0, "
                                "frequency > 0)\n", RU(NA) - 1);
                return 2;
            }
            vib_k = (int)v[0];
            vib_amp = v[1];
            vib_freq = v[2];
            vib_phase = v[3];
        } else {
            fprintf(stderr, "plant: unknown option %s\n", argv[i]);
            return 2;
        }
    }
    for (k = 0; sensors_on && k < RU(NA); ++k) {
        if (!(enc_quantum[k] > 0)) {
            fprintf(stderr, "plant: --sensors needs --encoder-quantum (one quantum > 0 per actuated joint)\n");
            return 2;
        }
    }
    if (!(rate > 0) || rate > 20000 || substeps < 1) {
        fprintf(stderr, "plant: rate must be in (0, 20000] Hz and substeps >= 1\n");
        return 2;
    }
    if (!(delay >= 0) || delay * rate > DELAY_RING - 2) {
        fprintf(stderr, "plant: --torque-delay must be in [0, %d periods]\n", DELAY_RING - 2);
        return 2;
    }
    if (!(max_seconds > 0) || rt_priority < 0 || rt_priority > 99) {
        fprintf(stderr, "plant: --max-seconds must be > 0 and --rt-priority in 0..99\n");
        return 2;
    }
    rt_setup(rt_priority, cpu, rt_note, sizeof rt_note);
    if (probe_s > 0) {
        signal(SIGTERM, on_signal);
        if (!(probe_work_us >= 0) || probe_work_us * rate > 1e6) {
            fprintf(stderr, "plant: --probe-work-us must be in [0, one period]\n");
            return 2;
        }
        return probe(rate, probe_s < 10 ? probe_s : 10, probe_work_us);
    }
    printf("plant: %s\n", rt_note);
    fflush(stdout);
    stale_us = (int64_t)(watchdog_ms * 1e3);
    ROBOT(default_params)(&p);
    ROBOT(default_options)(&o, 1.0 / (rate * substeps));
    {
        static const scdd_real home[RU(NQ)] = RU(HOME_Q);
        for (k = 0; k < RU(NQ); ++k) q[k] = home[k];
    }
    if (q0_file && load_doubles(q0_file, q, RU(NQ)) != 0) {
        fprintf(stderr, "plant: cannot read %d doubles from %s\n", RU(NQ), q0_file);
        return 2;
    }
    for (k = 0; k < RU(NT); ++k) qd[k] = 0;
    for (k = 0; k < RU(NAE); ++k) tau[k] = 0;
    {
        static char err[256];
        if (udpm_open(&net, CHANNEL_COMMAND, CHANNEL_STATE, err, sizeof err) != 0) {
            fprintf(stderr, "plant: %s\n", err);
            return 1;
        }
    }
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    period = (int64_t)(1e9 / rate);
    next = now_ns();
    /* a limit of its own: the plant ends even if nobody stops it (--max-seconds) */
    end_ns = next + (int64_t)(max_seconds * 1e9);
    while (!stop_flag && next < end_ns) {
        struct timespec ts;
        int64_t start, late;
        next += period;
        ts.tv_sec = (time_t)(next / 1000000000LL);
        ts.tv_nsec = (long)(next % 1000000000LL);
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) != 0 && !stop_flag) {
        }
        start = now_ns();
        now_ns_v = start;
        late = start - next;
        if (late > period) {
            /* the process was held up past the next deadline: count the deadlines missed and
             * realign, instead of catching up with a burst of back-to-back ticks (simulated
             * time is the tick count, so the plant runs slower than real time meanwhile) */
            const int64_t missed = late / period;
            n_misses += (long)missed;
            next += missed * period;
        }
        if (tick > 0 && tick < MAX_TICKS) {
            period_us[tick - 1] = (float)((start - prev) * 1e-3);
        }
        prev = start;
        /* newest commands: drain the socket without blocking (in order; the newest valid one wins) */
        for (;;) {
            const unsigned char *payload = NULL;
            const int len = udpm_next(&net, CHANNEL_COMMAND, rx_buf, (int)sizeof rx_buf, &payload);
            if (len == -1) break;
            if (len >= 0) on_command(payload, len);
        }
        /* watchdog */
        if (cmd_time_ns < 0 || start - cmd_time_ns > (int64_t)(watchdog_ms * 1e6)) {
            if (!(st.status & STATUS_SAFE) && cmd_time_ns >= 0) {
                ++n_trips;
            }
            st.status |= STATUS_SAFE;
            for (k = 0; k < RU(NA); ++k) cmd_ring[tick % DELAY_RING][k] = 0;
        } else {
            st.status &= ~STATUS_SAFE;
            for (k = 0; k < RU(NA); ++k) cmd_ring[tick % DELAY_RING][k] = cmd_tau[k];
        }
        for (s = 0; s < substeps; ++s) {
            /* the input at the substep's ends; the end of the last one still belongs to this tick */
            const double t0 = (double)tick / rate, hs = 1.0 / (rate * substeps);
            applied_input(t0 + s * hs, tick, rate, delay, tau);
            applied_input(t0 + (s + 1 < substeps ? s + 1 : substeps - 1e-6) * hs, tick, rate, delay, tau_b);
            if (ROBOT(step)(&p, &o, SCDD_METHOD_SCDD, SCDD_INTEGRATOR_RK4, hs, tau, tau_b,
                            q, qd, &d) != SCDD_OK) {
                st.status |= STATUS_DYN_ERROR;
                ++n_dyn_err;
                break;
            }
        }
        /* the measured state, stamped with the simulated time (ticks x period): after a late
         * tick the loop catches up, and the controller must see the plant's own time */
        st.utime = (int64_t)((double)(tick + 1) * 1e6 / rate);
        st.seq = tick;
        {
            /* the encoders: readings of the actuated joints (the description's calibration) */
            scdd_real qa[RU(NA)], enc[RU(NA)];
            for (k = 0; k < RU(NA); ++k) qa[k] = q[idx_a_tree[k]];
            if (ROBOT(encoders_from_joints)(qa, enc) != SCDD_OK) st.status |= STATUS_DYN_ERROR;
            for (k = 0; k < RU(NA); ++k) st.q_a[k] = sensors_on ? encoder_reading(enc[k], enc_quantum[k]) : enc[k];
        }
        for (k = 0; k < RU(NA); ++k) {
            st.qd_a[k] = qd[idx_a_tree[k]];
            st.tau_cmd[k] = (st.status & STATUS_SAFE) ? 0.0 : cmd_tau[k];
        }
        st.cmd_seq = last_cmd_seq;
        {
            scdd_real e[RU(NC)], ed[RU(NC)], nrm = 0;
            ROBOT(closure)(&p, q, qd, e, ed, &d);
            for (k = 0; k < RU(NC); ++k) nrm += e[k] * e[k];
            st.closure_error = sqrt(nrm);
        }
#if RU(DX) > 0
        for (k = 0; k < 3; ++k) st.tip[k] = q[RU(NJ) + k];
#else
        for (k = 0; k < 3; ++k) st.tip[k] = d.tip[0][k];
#endif
        for (k = 0; k < RU(NCH); ++k) st.arm_force[k] = gauge_k[k] * q[idx_axial[k]];
        if (sensors_on) {
            for (k = 0; k < 3; ++k) st.tip[k] += tip_noise * gauss();
            for (k = 0; k < RU(NCH); ++k) st.arm_force[k] += gauge_offset[k] + gauge_noise * gauss();
        }
        st.compute_us = (double)(now_ns() - start) * 1e-3;
        if (tick < MAX_TICKS) compute_us[tick] = (float)st.compute_us;
        {
            int len = MSG(state_encode)(out_buf, 0, (int)sizeof(out_buf), &st);
            if (len > 0) udpm_publish(&net, CHANNEL_STATE, out_buf, len);
            published_utime = st.utime;
        }
        ++tick;
    }
    close(net.fd);
    {
        FILE *f = fopen(stats_file, "w");
        long n = tick < MAX_TICKS ? tick : MAX_TICKS;
        if (!f) return 1;
        fprintf(f, "{\"ticks\": %ld, \"deadline_misses\": %ld, \"rejected_commands\": %ld, "
                   "\"decode_errors\": %ld, \"lost_commands\": %ld, \"watchdog_trips\": %ld, "
                   "\"accepted_commands\": %ld, \"dynamics_errors\": %ld, \"stale_commands\": %ld, "
                   "\"rate_hz\": %.3f, \"substeps\": %d, \"rt\": \"%s\", ",
                tick, n_misses, n_rejected, n_decode_err, n_lost_cmd, n_trips, n_accepted, n_dyn_err, n_stale, rate,
                substeps, rt_note);
        for (k = 0; k < n - 1; ++k) period_us[k] = (float)fabs(period_us[k] - 1e6 / rate);
        pct(period_us, n > 1 ? n - 1 : 0, "period_jitter_us", f);
        fprintf(f, ", ");
        pct(compute_us, n, "compute_us", f);
        fprintf(f, "}\n");
        fclose(f);
    }
    return 0;
}
