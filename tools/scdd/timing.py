"""`scdd timing ROBOT`: a quick ns-per-call figure of each direct-dynamics method, from a small C
harness compiled against the generated code (the product's host flags, build.HOST_OPT; one core). The full benchmark against peers
is a separate command."""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from . import codegen, vocabulary
from . import description as _description
from .build import HOST_OPT, INCLUDE, LIB_SOURCES
from .resources import BENCH

HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include "@P@.h"
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "harness_common.h"

int main(int argc, char **argv)
{
    static @P@_params p;
    static @P@_options o;
    static @P@_data d;
    static const scdd_real home[@U@_NQ] = @U@_HOME_Q;
    static const int idx_ae[@U@_NAE] = @U@_IDX_AE_INIT;
    static const int role[@U@_NJ] = @U@_ROLE_INIT;
    scdd_real q[@U@_NQ], qd[@U@_NT], y[@U@_NAE], v[@U@_NAE], tau[@U@_NAE], qdd[@U@_NT];
    const char *names[] = {@NAMES@};
    int n = argc > 1 ? atoi(argv[1]) : 20000, reps = 15, m, r, i, k;
    double t[15];
    @P@_default_params(&p);
    @P@_default_options(&o, 0);
    o.paper_sweeps = argc > 2 ? atoi(argv[2]) : 0;
    for (k = 0; k < @U@_NQ; ++k) q[k] = home[k];
    for (k = 0; k < @U@_NAE; ++k) {
        const int el = role[idx_ae[k]] == 1;
        y[k] = home[idx_ae[k]] + (el ? 1e-6 : 0.01);
        v[k] = el ? 1e-3 : 0.1;
        tau[k] = el ? 0.0 : 0.1;
    }
    if (@P@_assemble(&p, &o, y, v, q, qd, &d) != 0) return 1;
    for (m = 0; m < SCDD_METHOD_COUNT; ++m) {
        if (argc > 3 && m != atoi(argv[3])) continue; /* one method only (heap and instruction counts) */
        for (r = 0; r < reps; ++r) {
            /* counting one method (argv[3]: heap calls, instructions) reads no clock: the vDSO's
             * clock_gettime retries a varying number of times under valgrind */
            double t0 = argc > 3 ? 0.0 : now_ns();
            for (i = 0; i < n; ++i) {
                /* the chapter loop's lagged guess diverges on some robots: time one pass from
                 * a fixed guess */
                for (k = 0; k < @U@_NAE; ++k) d.qdd_guess[k] = 0;
                if (@P@_forward(&p, &o, m, q, qd, tau, qdd, &d) != 0) return 2;
                tau[0] += (scdd_real)1e-15 * qdd[0];
            }
            t[r] = argc > 3 ? 0.0 : (now_ns() - t0) / n;
        }
        qsort(t, reps, sizeof t[0], cmp_double);
        printf("%s %.1f %.1f %.1f\n", names[m], t[reps / 2], t[0], t[reps - 1]);
    }
    return 0;
}
"""


def build_harness(desc, folder: Path, articulated_min=None) -> Path:
    """The timing harness of a robot, compiled into folder (kept for the benchmark's counts);
    ``articulated_min``: as for codegen.generate (None: the generator's choice of chain forms)."""
    P, U = desc.name, desc.name.upper()
    folder = Path(folder)
    codegen.generate(desc, folder / "gen", articulated_min=articulated_min)
    names = ", ".join(f'"{m}"' for m in vocabulary.METHOD_NAMES)  # scdd_method order
    (folder / "harness.c").write_text(HARNESS.replace("@P@", P).replace("@U@", U).replace("@NAMES@", names))
    exe = folder / "harness"
    srcs = [str(s) for s in sorted((folder / "gen").glob("*.c"))] + [str(s) for s in LIB_SOURCES]
    subprocess.run([os.environ.get("CC", "cc"), *HOST_OPT, "-g", "-std=c99", f"-I{INCLUDE}", f"-I{folder / 'gen'}",
                    f"-I{BENCH}", str(folder / "harness.c"), *srcs, "-o", str(exe), "-lm"],
                   check=True)
    return exe


def run(robot="five_bar", sweeps=0, calls=20000, quiet=False, desc=None, exe=None):
    """ns per forward call of each method; ``exe``: a harness already built by build_harness."""
    desc = desc or _description.load(robot)
    with tempfile.TemporaryDirectory() as tmp:
        exe = exe or build_harness(desc, Path(tmp))
        cmd = [str(exe), str(calls), str(sweeps)]
        if shutil.which("taskset"):
            cmd = ["taskset", "-c", "1", *cmd]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"timing harness of {desc.name} failed (exit {proc.returncode})")
        out = proc.stdout
    res = {}
    for ln in out.split("\n"):
        if ln.strip():
            name, med, lo, hi = ln.split()
            res[name] = dict(ns_median=float(med), ns_min=float(lo), ns_max=float(hi))
    if not quiet:
        print(f"scdd timing {desc.name}: ns per forward call, {' '.join(HOST_OPT)}, one core, {calls} calls x 15 repeats "
              f"(chapter loop with k = {sweeps})")
        base = res["lda"]["ns_median"]
        for name, r in res.items():
            print(f"  {name:11s} median {r['ns_median']:8.1f}  min {r['ns_min']:8.1f}  max {r['ns_max']:8.1f}"
                  f"   L-D'A / this = {base / r['ns_median']:.2f}")
    return res
