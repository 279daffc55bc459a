"""`scdd reproduce`: the chapter's verification (5.3, Figs. 2-4) on the FIVE-BAR.

A straight line of the tip (FIVE-BAR) or the platform centre (TRIGLIDE, HEXA) from p_A to p_E in
0.3 s with a quintic time law; torques from the rigid model's inverse dynamics, no feedback; the
elastic model simulated to 0.5 s from rest in the static equilibrium of the first torques (the
FIVE-BAR's springs are undeflected there, gravity being out of its plane), by L-D'A, SCDD (exact
form, with and without Baumgarte) and the chapter's SCDD loop with k = 0 (lagged).
"""
from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

from ..model import description as _description
from ..runtime.robot import Robot
from ..runtime.trajectory import MOVES, elastic_state_from_rigid, line, rigid_feedforward, static_equilibrium

H = None  # default: the robot's step above
SAMPLE = 1e-3
# the rigid feedforward is computed every FF_EVERY steps and interpolated linearly in between:
# its error, ~ (FF_EVERY h)^2 / 8 * |tau''|, is below 1e-8 N m for these moves
FF_EVERY = 10

RUNS = (("lda", "lda", None), ("scdd", "scdd", None), ("scdd_baumgarte", "scdd", "default"),
        ("scdd_paper", "scdd_paper", None))


def _segment_distance(P, a, b):
    a, b = np.asarray(a), np.asarray(b)
    d = b - a
    s = np.clip(((P - a) @ d) / (d @ d), 0.0, 1.0)
    return np.linalg.norm(P - (a + np.outer(s, d)), axis=1)


def move_inputs(elastic: Robot, h: float, t_end: float | None = None):
    """The reference move of this robot as inputs of a run of step h to ``t_end`` (default: the
    move's): (n_steps, tau table (n_steps + 1, n_ae), q0, qd0). Torques from the rigid model's
    inverse dynamics (held after the move), the start at rest in the static equilibrium that the
    first sample holds."""
    desc = elastic.desc
    mv = MOVES[desc.name]
    rigid = Robot(desc.rigid())
    n_steps = int(round((t_end or mv["t_end"]) / h))
    t = np.arange(n_steps + 1) * h
    tf = t[::FF_EVERY] if n_steps % FF_EVERY == 0 else np.append(t[::FF_EVERY], t[-1])
    X, Xd, Xdd = line(mv["pA"], mv["pE"], mv["T"], tf)
    guess = rigid.home.copy()
    if desc.platform is not None:
        guess[rigid.n_j:rigid.n_j + 3] = mv["pA"]
    tau_f, states = rigid_feedforward(rigid, X, Xd, Xdd, guess)
    tau = np.array([np.interp(t, tf, tau_f[:, k]) for k in range(tau_f.shape[1])]).T
    # start at rest in the static equilibrium that the first feedforward sample holds: springs
    # undeflected on the FIVE-BAR (gravity out of plane), carrying the weight on the others
    q0 = static_equilibrium(elastic, elastic_state_from_rigid(elastic, states[0][0]), tau[0])
    return n_steps, tau, q0, np.zeros(elastic.n_v)


def run(robot_name="five_bar", out="out/five_bar", h=H, quiet=False):
    desc = _description.load(robot_name)
    if desc.name not in MOVES:
        raise SystemExit(f"scdd reproduce: no reference move for robot {desc.name!r} "
                         f"(have: {', '.join(MOVES)})")
    mv = MOVES[desc.name]
    h = h or mv["h"]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    elastic = Robot(desc)
    say = (lambda msg: None) if quiet else (lambda msg: print(f"scdd: reproduce {desc.name}: {msg}", file=sys.stderr,
                                                                flush=True))
    say("the rigid feedforward")
    t0 = time.perf_counter()
    n_steps, tau, q0, qd0 = move_inputs(elastic, h)
    t_ff = time.perf_counter() - t0
    stride = int(round(SAMPLE / h))
    results = _simulate_runs(elastic, q0, qd0, tau, h, n_steps, stride, say)
    # outputs: F_i is the force c e_i of each chain's axial spring
    rows, summary, axial = _outputs(elastic, results, tau[::stride], mv)
    meta = dict(robot=desc.name, p_A=mv["pA"], p_E=mv["pE"], T_move_s=mv["T"], t_end_s=mv["t_end"],
                step_s=h, integrator="rk4", sample_s=SAMPLE,
                feedforward=f"rigid model, inverse dynamics (17), every {FF_EVERY} steps, linear in between",
                feedforward_wall_s=t_ff, methods=summary)
    n_a, ndim = len(elastic.idx_a), len(mv["pA"])
    with open(out / "reference_move.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "method", *"xyz"[:ndim], *(f"tau_{k + 1}" for k in range(n_a)),
                    *(f"F_{k + 1}" for k in range(len(axial))), "closure_error"])
        w.writerows(rows)
    (out / "summary.json").write_text(json.dumps(meta, indent=1))
    say("the plots")
    _plots(out, results, mv)
    if not quiet:
        _print_summary(desc, mv, h, summary, out)
    return meta


def _simulate_runs(elastic, q0, qd0, tau, h, n_steps, stride, say):
    """label -> (t, q, qd, wall time, failure or None) of every run of RUNS from (q0, qd0) under ``tau``."""
    from ..runtime.robot import StatusError

    results = {}
    for label, method, bg in RUNS:
        say(f"simulating {label} ({n_steps} steps of {h:g} s)")
        elastic.set_baumgarte(None if bg is None else ("default", h))
        elastic.options.paper_sweeps = 0
        for k in range(elastic.n_ae):
            elastic.data.qdd_guess[k] = 0.0
        t1 = time.perf_counter()
        try:
            ts, Q, QD = elastic.simulate(q0, qd0, tau, h, n_steps, method=method, stride=stride)
            failed = None
        except StatusError as e:
            # the run stopped (the chapter's lagged loop diverges on the platform robots):
            # keep what it simulated up to the last record before the failing step
            failed = str(e)
            done = int(str(e).split("at step ")[1].split(":")[0])
            for k in range(elastic.n_ae):
                elastic.data.qdd_guess[k] = 0.0
            ts, Q, QD = elastic.simulate(q0, qd0, tau[:done + 1], h, done, method=method, stride=stride)
        wall = time.perf_counter() - t1
        results[label] = dict(t=ts, q=Q, qd=QD, wall=wall, failed=failed)
    elastic.set_baumgarte(None)
    return results


def _outputs(elastic, results, tau_s, mv):
    """(CSV rows, summary per run, the axial springs' joints): each run's tips, spring forces and
    closure error (added to its entry of ``results``), and its differences to L-D'A."""
    desc = elastic.desc
    rows, summary = [], {}
    axial = [k for k in elastic.idx_e if elastic.desc.joints[k].type == "prismatic"]
    stiff = np.array([elastic.params.stiffness[k] for k in axial])
    ndim = len(mv["pA"])
    for label, r in results.items():
        Q = r["q"]
        if desc.platform is None:
            tips = np.array([elastic.chain(0, "kinematics", q[elastic.slices[0]])["tip"][:ndim] for q in Q])
        else:
            tips = Q[:, elastic.n_j:elastic.n_j + 3]
        F = Q[:, axial] * stiff
        cerr = np.array([np.linalg.norm(elastic.closure_error(q)[0]) for q in Q])
        dev = _segment_distance(tips, mv["pA"], mv["pE"])
        r.update(tips=tips, F=F, cerr=cerr)
        for k in range(len(Q)):
            rows.append([f"{r['t'][k]:.6f}", label, *(f"{v:.12g}" for v in tips[k]),
                         *(f"{v:.12g}" for v in tau_s[k]), *(f"{v:.12g}" for v in F[k]), f"{cerr[k]:.6e}"])
        summary[label] = dict(max_line_deviation_m=float(dev.max()), failed=r["failed"],
                              simulated_to_s=float(r["t"][-1]),
                              peak_abs_F_N=[float(v) for v in np.abs(F).max(axis=0)],
                              max_closure_error_m=float(cerr.max()),
                              final_closure_error_m=float(cerr[-1]),
                              sim_wall_s=r["wall"])
    ref = results["lda"]
    for label, r in results.items():
        m = len(r["tips"])
        summary[label]["max_tip_difference_to_lda_m"] = float(np.abs(r["tips"] - ref["tips"][:m]).max())
        summary[label]["max_F_difference_to_lda_N"] = float(np.abs(r["F"] - ref["F"][:m]).max())
    return rows, summary, axial


def _print_summary(desc, mv, h, summary, out):
    """The table of the runs on stdout."""
    print(f"scdd reproduce {desc.name}: straight line {mv['pA']} -> {mv['pE']} in {mv['T']} s, "
          f"rigid feedforward, elastic model to {mv['t_end']} s, RK4 h = {h:g} s")
    print(f"{'method':16s} {'line dev [m]':>13s} {'peak F1 [N]':>12s} {'peak F2 [N]':>12s} "
          f"{'max closure [m]':>16s} {'tip vs lda [m]':>15s} {'wall [s]':>9s}")
    for label, s in summary.items():
        print(f"{label:16s} {s['max_line_deviation_m']:13.3e} {s['peak_abs_F_N'][0]:12.2f} "
              f"{s['peak_abs_F_N'][1]:12.2f} {s['max_closure_error_m']:16.3e} "
              f"{s['max_tip_difference_to_lda_m']:15.3e} {s['sim_wall_s']:9.3f}")
        if s["failed"]:
            print(f"{'':16s} stopped at t = {s['simulated_to_s']:.4f} s: {s['failed']}")
    print(f"wrote {out / 'reference_move.csv'}, {out / 'summary.json'} and fig2-4 PNGs in {out}")


def _plots(out: Path, results, mv):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = {"lda": ("k", "-"), "scdd": ("tab:blue", "--"), "scdd_baumgarte": ("tab:green", ":"),
              "scdd_paper": ("tab:red", "-.")}
    fig, ax = plt.subplots(figsize=(6, 5))
    for label, r in results.items():
        c, ls = styles[label]
        ax.plot(r["tips"][:, 0], r["tips"][:, 1], color=c, ls=ls, label=label)
    ax.plot(*zip(mv["pA"], mv["pE"]), "o", color="0.5", label="p_A, p_E")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Fig. 2: tip path, straight line p_A -> p_E (rigid feedforward)")
    ax.axis("equal")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fig2_trajectory.png", dpi=110)
    plt.close(fig)

    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for k, ax in enumerate(axs):
        for label, r in results.items():
            c, ls = styles[label]
            ax.plot(r["t"], r["F"][:, k], color=c, ls=ls, label=label)
        ax.set_ylabel(f"F_{k + 1} [N] ({'left' if k == 0 else 'right'} arm)")
    axs[0].set_title("Fig. 3: spring forces in the upper arms")
    axs[-1].set_xlabel("t [s]")
    axs[0].legend(ncol=2)
    fig.tight_layout()
    fig.savefig(out / "fig3_forces.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    for label, r in results.items():
        c, ls = styles[label]
        ax.semilogy(r["t"], np.maximum(r["cerr"], 1e-18), color=c, ls=ls, label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance between the chains' tips [m]")
    ax.set_title("Fig. 4: closure error (numerical drift)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fig4_closure.png", dpi=110)
    plt.close(fig)
