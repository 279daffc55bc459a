"""The float build (what a Cortex-M4F runs, -DSCDD_USE_FLOAT) against the double build: every entry
point on random consistent states, the default stabilization rule, and 1e5-step runs. Both builds
get the same inputs (rounded to float once), so the differences are float arithmetic alone; the
bounds are derived in scdd.verify.floatcheck.entry_errors (8 NT kappa eps_float, kappa estimated from the
double build) and stated again below where they are not."""
import math

import numpy as np
import pytest

import scdd
from scdd.verify import floatcheck as fc
from scdd.generator.codegen import length_scale
from scdd.runtime.states import random_state

ROBOTS = ["five_bar", "triglide", "hexa"]


@pytest.mark.parametrize("name", ROBOTS)
def test_entry_points_within_derived_bounds(name):
    out = fc.entry_errors(name, n_states=6, seed=11)
    lines = [f"{name}: {k[0]} {k[1]}: float vs double {v['error']:.2e} (kappa {v['kappa']:.3g}, "
             f"bound {v['bound']:.2e})" for k, v in out.items()]
    print("\n".join(lines))
    for (fn, what), v in out.items():
        assert v["error"] <= v["bound"], f"{fn} {what}: {v}"
        if fn == "forward":
            # the acceptance figure of the float build: every method within 1e-3 of double
            assert v["error"] <= 1e-3, f"{fn} {what}: {v}"


def test_default_gains_follow_the_precision_rule():
    """Default Baumgarte gains: w = min(0.05 / h, sqrt(1e-3 m/s^2 / (eps L))), computed here from
    the rule, not read back from the C; in double the cap never binds at these steps."""
    for name in ROBOTS:
        L = length_scale(scdd.load(name).desc)
        for real, eps in (("double", np.finfo(np.float64).eps), ("float", np.finfo(np.float32).eps)):
            r = scdd.load(name, real=real)
            for h in (1e-4, 1e-5, 1e-6):
                r.set_baumgarte(("default", h))
                w = min(0.05 / h, math.sqrt(1e-3 / (eps * L)))
                assert r.options.baumgarte_alpha == pytest.approx(w, rel=1e-6)
                assert r.options.baumgarte_beta == pytest.approx(w, rel=1e-6)
            if real == "double":
                assert r.options.baumgarte_alpha == pytest.approx(0.05 / 1e-6, rel=1e-12)
            r.set_baumgarte(None)


def test_float_assemble_reaches_the_round_off_floor():
    """The float closure solve stops at 4 eps L, or at its round-off floor up to 16 eps L; checked
    in double arithmetic on the float result. A float configuration cannot close better than the
    rounding of its coordinates (eps |q| times lever arms up to L), so 16 eps L plus that
    quantization, 2 eps L again, is the bound."""
    for name in ROBOTS:
        rd, rf = scdd.load(name), scdd.load(name, real="float")
        L = length_scale(rd.desc)
        eps = float(np.finfo(np.float32).eps)
        rng = np.random.default_rng(5)
        for _ in range(5):
            q, qd = random_state(rd, rng)
            qf, _ = rf.assemble(q[rd.idx_ae], qd[rd.idx_ae])
            err = np.abs(rd.closure_error(qf.astype(float))[0]).max()
            assert err <= 18 * eps * L, (name, err, 18 * eps * L)


@pytest.mark.parametrize("name", ROBOTS)
def test_long_run_float_tracks_double(name):
    """1e5 RK4 steps (SCDD, default options) of the reference move, held after it: float within
    the acceptance figures of the float build. Why they are reachable: with compensated
    summation the state carries no accumulated rounding, so the trajectories differ by the
    float error of the accelerations (about 1e-6 relative, test above) integrated over the run,
    ~1e-6 * |qdd| t^2 / 2 ~ 1e-5 rad at 10 rad/s^2 over 1 s at most; the closure is held by the
    capped Baumgarte gains near its round-off, ~eps L = 1e-7 m."""
    h = {"hexa": 5e-6}.get(name, 1e-5)
    r = fc.long_run(name, t_end=1e5 * h, h=h)
    print(r)
    assert r["steps"] == 100_000
    assert "failed" not in r
    assert r["motor_err_rad"] <= 5e-5
    assert r["elastic_err"] <= max(0.2 * r["elastic_double"], 2e-9)
    assert r["closure_float_m"] <= 1e-6


def test_compensated_sum_is_what_keeps_float_on_track():
    """The FIVE-BAR run of the issue's measurement (20000 steps of 1e-5 s) with the plain sum and
    the same gains loses the motor angle's increments (h qd is near the float resolution of q):
    the compensated run must be at least 10 times closer to double."""
    plain = fc.long_run("five_bar", t_end=0.2, plain_sum=True)
    comp = fc.long_run("five_bar", t_end=0.2)
    print(plain, comp, sep="\n")
    assert comp["motor_err_rad"] * 10 <= plain["motor_err_rad"]


def test_issue_state_20000_steps():
    """The measurement that found the float build wrong: the FIVE-BAR from
    assemble([2.1, 0, 0.98, 0], [0.3, 0, -0.2, 0]) under the constant inputs [0.5, 0, -0.3, 0],
    20000 RK4 steps of 1e-5 s with the default options, float against double (both from the
    float-rounded start). Before: motor 2.7e-4 rad off, elongation of the wrong sign and 15 times
    too large, closure 9e-7 m."""
    rd, rf = scdd.load("five_bar"), scdd.load("five_bar", real="float")
    q0, qd0 = rd.assemble([2.1, 0, 0.98, 0], [0.3, 0, -0.2, 0])
    q0, qd0 = fc.f32(q0), fc.f32(qd0)
    end = {}
    for r in (rd, rf):
        r.set_baumgarte(("default", 1e-5))
        _, Q, _ = r.simulate(q0, qd0, [0.5, 0, -0.3, 0], 1e-5, 20000, stride=20000)
        end[r.real] = Q[-1].astype(float)
        r.set_baumgarte(None)
    qd_, qf = end["double"], end["float"]
    print(qd_[rd.idx_e], qf[rd.idx_e])
    assert np.abs(qf[rd.idx_a] - qd_[rd.idx_a]).max() <= 5e-5
    el = np.abs(qf[rd.idx_e] - qd_[rd.idx_e])
    assert (el <= np.maximum(0.2 * np.abs(qd_[rd.idx_e]), 2e-9)).all()
    assert np.abs(rd.closure_error(qf)[0]).max() <= 1e-6


def test_rotating_platform_float():
    """The HEXA with its platform turning at 2.5 rad/s (no input, default options), 1e5 RK4 steps of
    5e-6 s in both precisions: the orientation is summed with compensation and renormalized only
    when it has left the unit sphere by more than its round-off, so float follows double as the
    joints do, and the closure stays near its round-off. (A per-step renormalization or a plain
    sum of the quaternion lost one rounding per step: 1.2e-6 m of closure error here.)"""
    r = fc.rotating_platform_run()
    print(r)
    assert r["platform_rate"] > 2.0
    assert r["joint_err"] <= 5e-5
    assert r["orientation_err_rad"] <= 5e-5
    assert r["closure_float_m"] <= 1e-6


def test_float_assemble_refuses_a_pose_outside_the_workspace():
    """Elbows 1.09 um farther apart than the forearms reach: no closed pose exists. Near that fold
    the Newton error stalls without reaching round-off; the float solve must not take the stall for
    its round-off floor (its steps are far above round-off), like the double solve."""
    q_ae = [3.113352060317993, -0.0003228012938052416, 1.1192200183868408, 0.00046459463192149997]
    for real in ("double", "float"):
        r = scdd.load("five_bar", real=real)
        with pytest.raises(scdd.StatusError) as e:
            r.assemble(q_ae)
        assert e.value.code == scdd.runtime.robot.ERR_CLOSURE, real


def test_compensation_state_is_clean_after_lda_and_reset():
    """An L-D'A step re-solves the dependent coordinates: no compensation of theirs may carry into
    the next tree step; reset() starts the compensated sum clean."""
    r = scdd.load("five_bar", real="float")
    q, qd = r.assemble([2.1, 0, 0.98, 0], [0.3, 0, -0.2, 0])
    tau = np.array([0.5, 0, -0.3, 0])
    _, Q, QD = r.simulate(q, qd, tau, 1e-5, 3, method="scdd", stride=3)
    _, Q, QD = r.simulate(Q[-1], QD[-1], tau, 1e-5, 1, method="lda", stride=1)
    comp = np.array([r.data.q_comp[k] for k in range(r.n_q)])
    assert (comp[r.idx_d] == 0).all()
    r.reset()
    assert all(r.data.q_comp[k] == 0 and r.data.q_last[k] == 0 for k in range(r.n_q))
    assert all(r.data.qd_comp[k] == 0 and r.data.qd_last[k] == 0 for k in range(r.n_v))
