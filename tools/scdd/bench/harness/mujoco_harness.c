/* Benchmark harness: ns per mj_forward call of a MuJoCo model over a set of states.
 * usage: mujoco_harness MODEL.xml STATES.bin N_STATES CALLS; STATES.bin holds N_STATES rows of
 * (qpos[nq], qvel[nv], ctrl[nu]) doubles. Prints "median min max" ns over 15 repeats. */
#define _POSIX_C_SOURCE 199309L
#include <mujoco/mujoco.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "harness_common.h"

int main(int argc, char **argv)
{
    char err[1000];
    mjModel *m;
    mjData *d;
    double *st, t[15];
    int ns, calls, r, i, k, row;
    FILE *f;
    if (argc != 5) {
        fprintf(stderr, "usage: %s MODEL.xml STATES.bin N_STATES CALLS\n", argv[0]);
        return 2;
    }
    m = mj_loadXML(argv[1], NULL, err, sizeof err);
    if (!m) {
        fprintf(stderr, "mj_loadXML: %s\n", err);
        return 1;
    }
    d = mj_makeData(m);
    ns = atoi(argv[3]);
    calls = atoi(argv[4]);
    row = m->nq + m->nv + m->nu;
    st = (double *)malloc(sizeof(double) * (size_t)(ns * row));
    f = fopen(argv[2], "rb");
    if (!f || (int)fread(st, sizeof(double), (size_t)(ns * row), f) != ns * row) {
        fprintf(stderr, "cannot read %d states from %s\n", ns, argv[2]);
        return 1;
    }
    fclose(f);
    for (r = 0; r < 15; ++r) {
        double t0 = now_ns();
        for (i = 0; i < calls; ++i) {
            const double *s = st + (i % ns) * row;
            for (k = 0; k < m->nq; ++k) d->qpos[k] = s[k];
            for (k = 0; k < m->nv; ++k) d->qvel[k] = s[m->nq + k];
            for (k = 0; k < m->nu; ++k) d->ctrl[k] = s[m->nq + m->nv + k];
            mj_forward(m, d);
        }
        t[r] = (now_ns() - t0) / calls;
    }
    qsort(t, 15, sizeof t[0], cmp_double);
    printf("%.1f %.1f %.1f\n", t[7], t[0], t[14]);
    mj_deleteData(d);
    mj_deleteModel(m);
    free(st);
    return 0;
}
