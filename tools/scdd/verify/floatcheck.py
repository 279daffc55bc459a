"""Float against double: the single-precision build (what a Cortex-M4F runs) compared with the
double build of the same robot, entry point by entry point on random consistent states, and over
long runs with the default options. Both builds get the same inputs (the states rounded to float
once), so the differences are the float arithmetic alone. Used by the tests and `scdd float`."""
from __future__ import annotations

import numpy as np

from ..runtime.robot import METHODS, StatusError, load
from ..runtime.states import random_inputs, random_state

EPS_FLOAT = float(np.finfo(np.float32).eps)


def rel(a, b) -> float:
    """Norm-wise relative difference ||a - b||_inf / ||b||_inf (b the double reference)."""
    a = np.asarray(a, dtype=float).ravel()
    b = np.asarray(b, dtype=float).ravel()
    nb = np.abs(b).max()
    return float(np.abs(a - b).max() / nb) if nb > 0 else float(np.abs(a).max())


def f32(x):
    """x rounded to float once: an input both builds represent exactly."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def sensitivity(fn, args, rng, n=6, size=1e-6) -> float:
    """Estimated relative condition number of ``fn`` at ``args`` (double): the largest
    ||fn(x + dx) - fn(x)|| / ||fn(x)|| divided by ||dx|| / ||x||, over ``n`` random relative
    perturbations of every argument (entry-wise, of relative size ``size``: above the double
    round-off, small enough to stay linear)."""
    y0 = np.concatenate([np.ravel(v) for v in _tuple(fn(*args))])
    worst = 1.0
    for _ in range(n):
        pert = [np.asarray(a, float) * (1 + size * rng.uniform(-1, 1, np.shape(a))) for a in args]
        y = np.concatenate([np.ravel(v) for v in _tuple(fn(*pert))])
        worst = max(worst, rel(y, y0) / size)
    return worst


def _tuple(v):
    return v if isinstance(v, tuple) else (v,)


def entry_errors(name="five_bar", n_states=10, seed=0, n_ek=1):
    """Float against double for every entry point over ``n_states`` random consistent states.
    Returns {(function, method): dict(error, kappa, bound)}: the largest norm-wise relative error,
    the largest estimated condition number (``sensitivity`` of the double build) and the bound
    8 NT kappa eps_float. Why that bound: every entry point is a fixed sequence of dot products,
    Cholesky or LU solves with partial pivoting and libm calls, each backward stable, so the float
    result is the exact result for data perturbed by at most about n eps_float relative (n the
    length of the longest dot product or system, <= NT), and a perturbation of relative size d
    moves the result by at most kappa d; the factor 8 covers the several stages in a row (chain
    factorization, coupling solve, back-substitution). The closure error h(q) of a state is
    round-off itself, and so is its rate A qd at a consistent state (their relative errors are
    meaningless): their absolute errors are bounded by 8 NT eps_float L and 8 NT eps_float L |qd|
    (L the robot's reach, the size of the summed vectors and of the Jacobians' entries)."""
    from ..generator.codegen import length_scale

    rd, rf = load(name, n_ek=n_ek), load(name, n_ek=n_ek, real="float")
    rng = np.random.default_rng(seed)
    out: dict = {}
    c = 8 * rd.n_v * EPS_FLOAT

    def put(key, fd, args, dbl_fn, cmp=rel):
        err = cmp(fd[0], fd[1])
        kap = sensitivity(dbl_fn, args, rng)
        r = out.setdefault(key, dict(error=0.0, kappa=1.0))
        r["error"] = max(r["error"], err)
        r["kappa"] = max(r["kappa"], kap)
        r["bound"] = c * r["kappa"]

    for _ in range(n_states):
        q, qd = random_state(rd, rng)
        q, qd = f32(q), f32(qd)
        tau = f32(random_inputs(rd, rng))
        for m in METHODS:
            def fwd(q_, qd_, t_, m=m):
                rd.reset()
                return rd.forward(q_, qd_, t_, method=m)
            rf.reset()
            put(("forward", m), (rf.forward(q, qd, tau, method=m), fwd(q, qd, tau)), (q, qd, tau), fwd)
        qdd_ae = f32(rd.forward(q, qd, tau, method="lda")[rd.idx_ae])
        for form in (17, 20):
            def inv(q_, qd_, a_, form=form):
                return rd.inverse(q_, qd_, a_, form)
            put(("inverse", f"({form})"), (rf.inverse(q, qd, qdd_ae, form), inv(q, qd, qdd_ae)),
                (q, qd, qdd_ae), inv)
        put(("jacobian", "G, G+T"), (np.concatenate([np.ravel(x) for x in rf.jacobian(q)]),
                                     np.concatenate([np.ravel(x) for x in rd.jacobian(q)])),
            (q,), rd.jacobian)
        y, v = q[rd.idx_ae], qd[rd.idx_ae]

        def asm(y_, v_):
            return rd.assemble(y_, v_)
        put(("assemble", "q, qd"), (np.concatenate(rf.assemble(y, v)), np.concatenate(asm(y, v))), (y, v), asm)
        put(("energy", ""), (rf.energy(q, qd), rd.energy(q, qd)), (q, qd), rd.energy)
        ef, edf = rf.closure_error(q, qd)
        ed, edd = rd.closure_error(q, qd)
        r = out.setdefault(("closure", "h(q), abs m"), dict(error=0.0, kappa=1.0,
                                                            bound=c * length_scale(rd.desc)))
        r["error"] = max(r["error"], float(np.abs(np.asarray(ef, float) - ed).max()))

        r = out.setdefault(("closure", "A qd, abs m/s"), dict(error=0.0, kappa=1.0, bound=0.0))
        r["error"] = max(r["error"], float(np.abs(np.asarray(edf, float) - edd).max()))
        r["bound"] = max(r["bound"], c * length_scale(rd.desc) * float(np.abs(qd).max()))
        # forward with the float build's default Baumgarte gains for a 1e-5 s step in both builds
        # (forward above has them off): the same model, so the difference is the float round-off
        # of the closure error times beta^2, which the gains' cap holds near 1e-3 m/s^2
        rf.reset().set_baumgarte(("default", 1e-5))
        rd.reset().set_baumgarte((rf.options.baumgarte_alpha, rf.options.baumgarte_beta))

        def fwd_b(q_, qd_, t_):
            return rd.forward(q_, qd_, t_)
        put(("forward", "scdd, float default gains, h = 1e-5 s"), (rf.forward(q, qd, tau), fwd_b(q, qd, tau)), (q, qd, tau), fwd_b)
        for r_ in (rd, rf):
            r_.reset()
    return out


def long_run(name="five_bar", t_end=None, h=None, gains="default", plain_sum=False):
    """The robot's reference move (rigid feedforward, no feedback) to ``t_end`` with RK4 and SCDD
    in both precisions from the same start; the float run's errors against the double run."""
    from .reproduce import MOVES, move_inputs
    from ..runtime.robot import Robot

    mv = MOVES[name]
    h = h or mv["h"]
    rd = load(name)
    n, tau, q0, qd0 = move_inputs(rd, h, t_end)
    q0, qd0, tau = f32(q0), f32(qd0), f32(tau)
    defines = ("SCDD_NO_COMPENSATED_SUM",) if plain_sum else ()
    rf = Robot(rd.desc, real="float", defines=defines)
    out = {}
    for r in (rd, rf):
        if gains == "default":
            r.set_baumgarte(("default", h))
        elif gains == "off":
            r.set_baumgarte(None)
        else:
            r.set_baumgarte((float(gains), float(gains)))
        try:
            _, Q, QD = r.simulate(q0, qd0, tau, h, n, stride=n)
            out[r.real] = (Q[-1].astype(float), QD[-1].astype(float))
        except StatusError as e:
            out[r.real] = e
    gain = float(rf.options.baumgarte_alpha)
    if isinstance(out["float"], Exception):
        return dict(robot=name, steps=n, h=h, gain=gain, failed=str(out["float"]))
    (qd_, vd), (qf, vf) = out["double"], out["float"]
    ia, ie = rd.idx_a, rd.idx_e
    el_err = np.abs(qf[ie] - qd_[ie])
    return dict(robot=name, steps=n, h=h, gain=gain,
                motor_err_rad=float(np.abs(qf[ia] - qd_[ia]).max()),
                elastic_double=float(np.abs(qd_[ie]).max()),
                elastic_err=float(el_err.max()),
                elastic_rel=float((el_err / np.maximum(np.abs(qd_[ie]), 1e-300)).max()),
                closure_float_m=float(np.abs(rd.closure_error(qf)[0]).max()),
                closure_double_m=float(np.abs(rd.closure_error(qd_)[0]).max()))


def rotating_platform_run(h=5e-6, n_steps=100_000, seed=1):
    """The HEXA from a random consistent state whose platform turns at about 2.5 rad/s, no input,
    default options, in both precisions from the same start: the float run's errors against the
    double run (joints, platform orientation) and its closure error."""
    rd, rf = load("hexa"), load("hexa", real="float")
    q, qd = random_state(rd, np.random.default_rng(seed))
    q, qd = f32(q), f32(qd)
    end = {}
    for r in (rd, rf):
        r.set_baumgarte(("default", h))
        _, Q, _ = r.simulate(q, qd, np.zeros(r.n_ae), h, n_steps, stride=n_steps)
        end[r.real] = Q[-1].astype(float)
        r.set_baumgarte(None)
    a, b = end["float"], end["double"]
    nj = rd.n_j
    return dict(robot="hexa", steps=n_steps, h=h, platform_rate=float(np.linalg.norm(qd[nj + 3:nj + 6])),
                joint_err=float(np.abs(a[:nj] - b[:nj]).max()),
                orientation_err_rad=float(np.linalg.norm(rd.platform_pose_difference(a, b)[3:])),
                closure_float_m=float(np.abs(rd.closure_error(a)[0]).max()))


CANDIDATES = (("Baumgarte 0.05 / h, plain sum (before)", "5000", True),
              ("Baumgarte 0.05 / h, compensated sum", "5000", False),
              ("capped Baumgarte, plain sum", "default", True),
              ("capped Baumgarte, compensated sum (default)", "default", False),
              ("no Baumgarte, plain sum", "off", True),
              ("no Baumgarte, compensated sum", "off", False))


def report(robots=("five_bar", "triglide", "hexa"), n_states=10) -> tuple[str, dict]:
    """Markdown tables (and their figures): the stabilization candidates on the FIVE-BAR, the
    1e5-step runs and every entry point, float against double."""
    figures = {"candidates": [], "long_runs": [], "entries": []}
    md = ["# Float against double", "",
          "Written by `scdd float` (the float build, `-DSCDD_USE_FLOAT`, against the double build of the "
          "same robot on the same inputs, on the host).", "",
          "## Stabilization candidates (FIVE-BAR, reference move, 20000 RK4 steps of 1e-5 s, SCDD)", "",
          "| candidate | gain w, 1/s | motor angle error, rad | arm elongation error, m | closure error (float), m |",
          "|---|---|---|---|---|"]
    for label, gains, plain in CANDIDATES:
        r = long_run("five_bar", t_end=0.2, gains=gains, plain_sum=plain)
        figures["candidates"].append(dict(candidate=label, **r))
        md.append(f"| {label} | {r['gain']:.4g} | {r['motor_err_rad']:.2e} | {r['elastic_err']:.2e} "
                  f"(of {r['elastic_double']:.2e}) | {r['closure_float_m']:.2e} |")
    md += ["", "## 1e5 RK4 steps with the default options (reference move, then held)", "",
           "| robot | h, s | gain w, 1/s | motor error, rad | elastic error, m (double's largest) | closure (float), m |",
           "|---|---|---|---|---|---|"]
    for name in robots:
        h = {"hexa": 5e-6}.get(name, 1e-5)
        r = long_run(name, t_end=1e5 * h, h=h)
        figures["long_runs"].append(r)
        md.append(f"| {name} | {h:g} | {r['gain']:.4g} | {r['motor_err_rad']:.2e} | {r['elastic_err']:.2e} "
                  f"({r['elastic_double']:.2e}) | {r['closure_float_m']:.2e} |")
    r = rotating_platform_run()
    figures["rotating_platform"] = r
    md += ["", f"HEXA with its platform turning at {r['platform_rate']:.2f} rad/s (no input), {r['steps']} steps of "
           f"{r['h']:g} s: joints {r['joint_err']:.2e}, orientation {r['orientation_err_rad']:.2e} rad, "
           f"closure (float) {r['closure_float_m']:.2e} m."]
    md += ["", f"## Entry points ({n_states} random consistent states per robot)", "",
           "Max norm-wise relative error float vs double; kappa the estimated condition number "
           "(double build), bound 8 NT kappa eps_float (closure rows: absolute).", "",
           "| robot | function | method / output | float vs double | kappa | bound |", "|---|---|---|---|---|---|"]
    for name in robots:
        for (fn, what), v in entry_errors(name, n_states=n_states).items():
            figures["entries"].append(dict(robot=name, function=fn, method=what, **v))
            md.append(f"| {name} | {fn} | {what} | {v['error']:.2e} | {v['kappa']:.3g} | {v['bound']:.2e} |")
    return "\n".join(md) + "\n", figures
