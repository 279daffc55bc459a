"""Safe stepping on the FIVE-BAR: the header's largest stable step (FIVE_BAR_H_MAX_RK4, from the
highest natural frequency over sampled poses) is within a factor 2 below the stability limit
measured by bisection; one RK4 step of 1e-3 s per 1 kHz tick is refused by five_bar_advance at the
first tick, and the plain step says the result left the model instead of a misleading status later;
the period in the advised substeps matches a fine-step reference within 1e-6 m over 1 s."""
import math
import re
import subprocess

import numpy as np
import pytest

from scdd.generator import codegen

from scdd.verify import stepping, validate
from scdd.model import description as D
from scdd.runtime.build import STRICT_FLAGS
from scdd.runtime.robot import ERR_OUTSIDE_MODEL, ERR_STEP_UNSTABLE, Robot, StatusError

DESC = D.load("five_bar")
PERIOD, TICKS = 1e-3, 1000


def _tau(t):
    """A smooth drive on both motors, N m (zero at t = 0, the arm starting at rest)."""
    return 0.3 * np.sin(2 * np.pi * 2 * t), -0.2 * np.sin(2 * np.pi * 3 * t)


@pytest.fixture(scope="module")
def fb():
    return Robot(DESC)


@pytest.fixture(scope="module")
def limits():
    return stepping.step_limits(DESC)


def _grows(r, q0, h, n=3000):
    """Does an undriven, undamped RK4 run from q0 with the springs set moving blow up? Its energy,
    conserved by the dynamics (RK4 loses a little of it where it is stable), more than doubles."""
    qd_ae = np.array([1e-3 if r.desc.joints[g].role == "elastic" else 0.0 for g in r.idx_ae])
    q, qd = r.assemble(q0[r.idx_ae], qd_ae, guess=q0)
    e0 = sum(r.energy(q, qd))
    try:
        _, Q, QD = r.simulate(q, qd, np.zeros(r.n_ae), h, n, stride=n)
        e1 = sum(r.energy(Q[-1], QD[-1]))
    except StatusError:
        return True  # the result left the model (or overflowed): unstable
    return not abs(e1 - e0) <= abs(e0)


def test_the_largest_stable_step_is_within_a_factor_2_of_the_measured_limit(fb, limits):
    r = fb
    validate.no_damping(r)  # the bound is for the undamped modes (damping only widens the region)
    _, q_stiff = stepping.omega_max_over_workspace(r)
    lo, hi = 1e-5, 1e-2  # stable, unstable
    assert not _grows(r, q_stiff, lo) and _grows(r, q_stiff, hi)
    while hi / lo > 1.01:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if _grows(r, q_stiff, mid) else (mid, hi)
    print(f"measured RK4 limit {lo:.4g} s, FIVE_BAR_H_MAX_RK4 {limits['rk4']:.4g} s")
    # safe (below the measured limit) and not more than twice too cautious
    assert lo / 2 <= limits["rk4"] <= lo, (lo, limits["rk4"])


PROGRAM = r'''#include <math.h>
#include <stdio.h>
#include "five_bar.h"
static five_bar_params p; static five_bar_options o; static five_bar_data d;
static void tau_at(double t, scdd_real tau[FIVE_BAR_NAE])
{
    int k;
    for (k = 0; k < FIVE_BAR_NAE; ++k) tau[k] = 0;
    tau[FIVE_BAR_IN_TH_A1] = 0.3 * sin(2 * M_PI * 2 * t);
    tau[FIVE_BAR_IN_TH_A2] = -0.2 * sin(2 * M_PI * 3 * t);
}
static void start(scdd_real q[FIVE_BAR_NQ], scdd_real qd[FIVE_BAR_NT])
{
    static const scdd_real home[FIVE_BAR_NQ] = FIVE_BAR_HOME_Q;
    static const int ae[FIVE_BAR_NAE] = FIVE_BAR_IDX_AE_INIT;
    scdd_real y[FIVE_BAR_NAE], v[FIVE_BAR_NAE] = {0};
    int k;
    for (k = 0; k < FIVE_BAR_NQ; ++k) q[k] = home[k];
    for (k = 0; k < FIVE_BAR_NAE; ++k) y[k] = home[ae[k]];
    if (five_bar_assemble(&p, &o, y, v, q, qd, &d) != SCDD_OK) printf("assemble failed\n");
}
int main(void)
{
    scdd_real q[FIVE_BAR_NQ], qd[FIVE_BAR_NT], q0[FIVE_BAR_NQ], t0[FIVE_BAR_NAE], t1[FIVE_BAR_NAE];
    const double period = 1e-3;
    const int n_sub = (int)ceil(period / FIVE_BAR_H_MAX_RK4);
    int k, n, rc, same = 1;
    five_bar_default_params(&p);
    /* 1: one RK4 step per tick through advance: refused at the first tick, the state untouched */
    five_bar_default_options(&o, period);
    start(q, qd);
    for (k = 0; k < FIVE_BAR_NQ; ++k) q0[k] = q[k];
    tau_at(0, t0); tau_at(period, t1);
    rc = five_bar_advance(&p, &o, SCDD_METHOD_SCDD, SCDD_INTEGRATOR_RK4, period, 1, t0, t1, q, qd, &d);
    for (k = 0; k < FIVE_BAR_NQ; ++k) same &= q[k] == q0[k];
    printf("advance1 %d %d\n", rc, same);
    /* 2: the plain step of 1e-3 s per tick: the first tick that is not OK and its status */
    for (n = 0, rc = 0; n < 1000 && rc == 0; ++n) {
        tau_at(n * period, t0); tau_at((n + 1) * period, t1);
        rc = five_bar_step(&p, &o, SCDD_METHOD_SCDD, SCDD_INTEGRATOR_RK4, period, t0, t1, q, qd, &d);
    }
    printf("step %d %d\n", n - 1, rc);
    /* 3: the advised substeps, every 10th tick's state */
    five_bar_default_options(&o, period / n_sub);
    start(q, qd);
    printf("nsub %d\n", n_sub);
    for (n = 0; n < 1000; ++n) {
        tau_at(n * period, t0); tau_at((n + 1) * period, t1);
        rc = five_bar_advance(&p, &o, SCDD_METHOD_SCDD, SCDD_INTEGRATOR_RK4, period, n_sub, t0, t1, q, qd, &d);
        if (rc != 0) { printf("advance failed at %d: %d\n", n, rc); return 1; }
        if ((n + 1) % 10 == 0) {
            printf("q");
            for (k = 0; k < FIVE_BAR_NQ; ++k) printf(" %a", q[k]);
            printf("\n");
        }
    }
    return 0;
}
'''


@pytest.fixture(scope="module")
def run(tmp_path_factory, limits):
    d = tmp_path_factory.mktemp("stepping")
    codegen.generate(DESC, d / "fb", standalone=True, methods=["scdd"], step_limits=limits)
    (d / "main.c").write_text(PROGRAM)
    exe = d / "main"
    srcs = [str(d / "fb" / f) for f in ("five_bar.c", "five_bar_kernels.c", "scdd/scdd_core.c", "scdd/scdd_linalg.c")]
    subprocess.run(["cc", "-O2", *STRICT_FLAGS, "-D_DEFAULT_SOURCE", "-I", str(d / "fb"), str(d / "main.c"), *srcs,
                    "-lm", "-o", str(exe)], check=True, capture_output=True, text=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    return out.stdout, (d / "fb" / "five_bar.h").read_text()


def test_one_rk4_step_per_tick_is_refused_at_the_first_tick(run, limits):
    out, h = run
    assert f"#define FIVE_BAR_H_MAX_RK4 SCDD_C({limits['rk4']!r})" in h
    assert limits["rk4"] < PERIOD  # 1 kHz with one RK4 step is above the stable step
    rc, same = map(int, re.search(r"advance1 (-?\d+) (\d)", out).groups())
    assert rc == ERR_STEP_UNSTABLE and same == 1
    # the plain step: the first status that is not OK names the result outside the model (it was
    # SCDD_ERR_NOT_POSITIVE_DEFINITE, "check masses and inertias", after OK ticks with a 1.24 m
    # spring stretch); RK4 at omega_max h = 3.9 multiplies the stiff mode by about 7 per tick, so
    # the deflection passes its bound within one tick of leaving the model's range
    tick, rc = map(int, re.search(r"step (\d+) (-?\d+)", out).groups())
    print(f"plain step of 1e-3 s: status {rc} at tick {tick}")
    assert rc == ERR_OUTSIDE_MODEL, (tick, rc)


def test_the_advised_substeps_match_a_fine_step_reference(run, fb):
    out, _ = run
    r = fb
    n_sub = int(re.search(r"nsub (\d+)", out).group(1))
    got = np.array([[float.fromhex(v) for v in ln.split()[1:]] for ln in out.splitlines() if ln.startswith("q ")])
    assert got.shape == (TICKS // 10, r.n_q)
    # reference: RK4 at 1e-5 s (omega_max h = 0.04, 100 steps per tick), the same piecewise-linear
    # drive (the tick values, linear in between)
    fine = 100
    n = TICKS * fine
    t = np.arange(n + 1) * (PERIOD / fine)
    ticks = np.arange(TICKS + 1) * PERIOD
    a1, a2 = _tau(ticks)
    tau = np.zeros((n + 1, r.n_ae))
    pos = {r.desc.joints[g].name: k for k, g in enumerate(r.idx_ae)}
    tau[:, pos["th_a1"]] = np.interp(t, ticks, a1)
    tau[:, pos["th_a2"]] = np.interp(t, ticks, a2)
    q0, qd0 = r.assemble(r.home[r.idx_ae])
    _, Q, _ = r.simulate(q0, qd0, tau, PERIOD / fine, n, stride=10 * fine)
    err = max(np.linalg.norm(validate.ee_diff(r, a, b)) for a, b in zip(got, Q[1:]))
    moved = max(np.linalg.norm(validate.ee_diff(r, b, Q[0])) for b in Q[1:])
    print(f"n_sub {n_sub}: largest tip difference to the fine reference over 1 s {err:.3g} m (tip moved {moved:.3g} m)")
    assert moved > 1e-3  # the drive moves the arm: the comparison means something
    assert err < 1e-6, err
