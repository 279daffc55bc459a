"""The `scdd` command line."""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .generator import codegen
from .model import description as _description
from . import outputs


def _robot_name_or_file(robot):
    """The argument of `scdd gen`: a reference robot's name wins over an existing path of that
    name unless the path is a file (`scdd gen hexa` in a folder holding a `hexa/` folder is the
    reference HEXA; `./hexa` or `hexa.toml` name a file)."""
    p = Path(robot)
    if not p.is_file() and p.suffix != ".toml" and len(p.parts) == 1 \
            and (_description.ROBOTS_DIR / f"{robot}.toml").is_file():
        return _description.ROBOTS_DIR / f"{robot}.toml"
    return robot


def _gen(a):
    if a.rigid and a.n_ek != 1:
        print(f"scdd gen: --rigid locks the elastic joints, --n-ek {a.n_ek} adds some: give one of them",
              file=sys.stderr)
        return 2
    desc = _description.load(_robot_name_or_file(a.robot))
    if a.rigid:
        desc = desc.rigid()
    if a.n_ek != 1:
        desc = desc.with_elastic_dof(a.n_ek)
    try:
        methods = None if a.methods is None else [m.strip() for m in a.methods.split(",") if m.strip()]
        codegen.check_methods(methods)
    except ValueError as e:
        print(f"scdd gen: --{e}", file=sys.stderr)
        return 2
    if a.prefix is not None:
        problem = _description.c_name_problem(a.prefix)
        if problem:
            print(f"scdd gen: --prefix {problem}", file=sys.stderr)
            return 2
    limits = None
    if not a.no_step_limits:
        from .verify import stepping

        limits = stepping.step_limits(desc)
    m = codegen.generate(desc, a.out, prefix=a.prefix, standalone=a.standalone, methods=methods,
                         batch_blocks=a.batch_blocks, force=a.force, step_limits=limits)
    print(f"scdd gen: {desc.source} -> {a.out} ({', '.join(m['sources'])} and {m['prefix']}.h; "
          f"CMakeLists.txt, Makefile, example/{m['prefix']}_example.c, test/{m['prefix']}_consistency.c)")
    if a.standalone:
        print(f"standalone: the core in {a.out}/scdd/ (the same files in every robot's folder: build it once); "
              f"build with: make -C {a.out} check, or cmake -S {a.out} -B {a.out}/build")
    if a.rigid or a.n_ek != 1:
        how = "--rigid: the rigid model" if a.rigid else f"--n-ek {a.n_ek}: the model with {a.n_ek} elastic " \
            "coordinates per chain,"
        print(f"{how} {desc.name}: symbols {m['prefix']}_*, macros {m['prefix'].upper()}_*"
              + ("" if a.prefix else " (--prefix names them otherwise)"))
    if limits is not None:
        U = m["prefix"].upper()
        print(f"largest stable step: {U}_H_MAX_RK4 = {limits['rk4']:.3g} s, {U}_H_MAX_SEMI_IMPLICIT_EULER = "
              f"{limits['semi_implicit_euler']:.3g} s (omega_max {limits['omega_max']:.4g} rad/s)")
    print("sizes: " + ", ".join(f"{k}={v}" for k, v in m["sizes"].items()))


def _reproduce(a):
    from .verify import reproduce

    reproduce.run(a.robot, a.out, h=a.step)


def _timing(a):
    from .bench import timing

    timing.run(a.robot, sweeps=a.sweeps, calls=a.calls)


def _embedded(a):
    from .verify import embedded

    desc = _description.load(a.robot)
    if not (a.timeout > 0 and math.isfinite(a.timeout)):
        print(f"scdd embedded: --timeout must be a positive number of seconds, got {a.timeout}", file=sys.stderr)
        return 2
    if a.run:
        from .verify import target_run

        try:
            target_run.check_tools()
        except target_run.TargetError as e:
            print(f"scdd embedded: {e}", file=sys.stderr)
            return 1
    elif not embedded.have_cross():
        print("scdd embedded: arm-none-eabi-gcc not found: install the Debian packages gcc-arm-none-eabi and "
              "libnewlib-arm-none-eabi (scripts/setup.sh does)", file=sys.stderr)
        return 1
    print(f"scdd embedded {desc.name}: Cortex-M4F ({' '.join(embedded.CORTEX_M4F)}), -O2")
    static = embedded.report(desc)
    configurations = static.pop("configurations")
    for label, c in configurations.items():
        print(f"  configuration {label} ({', '.join(c['methods'])}): code float {c['float']['code']} B / double "
              f"{c['double']['code']} B, {desc.name}_data float {c['float']['data_struct']} B / double "
              f"{c['double']['data_struct']} B")
    for prec, r in static.items():
        print(f"  {prec:6s}: code {r['text']} B, data {r['data']} B, bss {r['bss']} B, "
              f"heap/stdio symbols: {r['forbidden'] or 'none'}, recursion: {r['recursion'] or 'none'}")
        for e, v in r["stack"].items():
            print(f"          worst stack {desc.name}_{e}: {v} B")
    out = {"robot": desc.name, "static": static, "configurations": configurations}
    if a.run:
        try:
            rep = target_run.report(desc, static=static, timeout_s=a.timeout)
        except target_run.TargetError as e:
            print(f"scdd embedded: {e}", file=sys.stderr)
            return 1
        out = {**rep, "static": static, "configurations": configurations}
        cal = rep["calibration"]
        worst = max(abs(c["relative_error"]) for k, c in cal.items() if k != "trace_check")
        trace = cal.get("trace_check")
        print(f"run on {rep['target']}: calibration error {worst:.1e} (known loop)"
              + (f", instruction trace {trace['difference']:+.0f} instructions" if trace else ""))
        print(f"  {'real':6s} {'function':8s} {'method':9s} {'rel. error':>10s} {'instructions':>12s} "
              f"{'us@168MHz':>9s} {'stack B':>7s} {'static B':>8s}")
        for c in rep["cases"]:
            print(f"  {c['real']:6s} {c['function']:8s} {c['method']:9s} {c['max_rel_error_vs_host_double']:10.2e} "
                  f"{c['instructions_per_call']:12d} {c['us_at_168mhz_estimate']:9.1f} {c['stack_bytes']:7d} "
                  f"{c.get('static_stack_bytes', 0):8d}")
        for what, pr in rep.get("profile", {}).items():
            fp = ", ".join(f"{k} {v:.0f}" for k, v in sorted(pr["fp"].items()))
            top = ", ".join(f"{k} {v:.0f}" for k, v in list(pr["functions"].items())[:6])
            print(f"  float {what} traced: {pr['instructions_per_call']:.0f} instructions, {pr['flops_per_call']:.0f} "
                  f"flops ({fp}; a fused multiply-add is 2), {pr['instructions_per_flop']:.2f} instructions per flop, "
                  f"libm calls {pr['libm_calls'] or 'none'}; by function: {top}")
    if a.json:
        outputs.write_file(a.json, json.dumps(out, indent=1))
        print(f"JSON: {a.json}")
    return 0


def _complexity(a):
    from .bench import complexity

    complexity.run(out=a.out, time_it=not a.no_time)


def _hil(a):
    from .loop import hil

    inject = []
    if a.kill_controller_at is not None:
        inject.append(("kill_controller", a.kill_controller_at))
    if a.stall_plant_at is not None:
        inject.append(("stall_plant", a.stall_plant_at))
    try:
        effects = a.effect or []
        if a.param and not effects:
            raise hil.HilError("--param without --effect")
        params = hil.parse_params(a.param, effects, _description.load(a.robot))
        hil.run(a.robot, duration=a.duration, out=a.out, rate=a.rate, trajectory=a.trajectory,
                watchdog_ms=a.watchdog_ms, inject=inject, rt_priority=a.rt_priority, cpu=a.cpu, force=a.force,
                effects=effects, params=params, seed=a.seed, miss_budget="auto" if a.miss_budget is None else a.miss_budget,
                controller=a.controller, ideal_sensors=a.ideal_sensors)
    except hil.HilError as e:
        print(f"scdd hil: {e}", file=sys.stderr)
        # 2: refused before it ran (the rate cannot hold, an argument it cannot run with); 3: ran, over its
        # budget; 1: failed or stopped
        return 2 if isinstance(e, (hil.HilRefused, hil.HilUsageError)) else 3 if isinstance(e, hil.HilBudgetError) else 1
    return 0


def _hilgen(a):
    from .loop import hil

    hil.write_sources(_description.load(a.robot), a.out, force=a.force)
    print(f"scdd hilgen: {a.out}")


def _log2csv(a):
    from .errors import HilError, MeasuredDataError
    from .logs import columns
    from .logs.lcmlog import check_is_log

    if Path(a.out).resolve() == Path(a.log).resolve():
        print(f"scdd log2csv: the output {a.out} is the log itself: give another -o", file=sys.stderr)
        return 2
    try:
        check_is_log(a.log)
        robot = columns.config_robot(a.log) if a.robot is None else a.robot
    except (HilError, MeasuredDataError) as e:  # bad input: the log, its hil_config.json
        print(f"scdd log2csv: {e}", file=sys.stderr)
        return 2
    try:
        n = columns.log2csv(a.log, a.out, robot)
    except (HilError, MeasuredDataError) as e:
        print(f"scdd log2csv: {e}", file=sys.stderr)
        return 1
    print(f"scdd log2csv: {n} states -> {a.out}")
    return 0


def _export(a):
    from .verify import peers

    desc = _description.load(a.robot)
    if a.n_ek != 1:
        desc = desc.with_elastic_dof(a.n_ek)
    from pathlib import Path

    outputs.write_file(a.mjcf, peers.mjcf(desc), make_parents=False)
    print(f"scdd export: {desc.name} -> {a.mjcf} (MuJoCo XML; python -m mujoco.viewer --mjcf {a.mjcf})")


def _progress(msg):
    """A progress line of long work, to stderr (stdout keeps the results)."""
    print(f"scdd: {msg}", file=sys.stderr, flush=True)


def _import(a):
    from .model import importer

    src, out = Path(a.model), Path(a.out)
    urdf_only = {"--closure": a.closure, "--active": a.active, "--elastic": a.elastic,
                 "--rotor-inertia": a.rotor_inertia, "--home": a.home, "--gravity": a.gravity}
    kind = src.suffix.lower()
    if kind not in (".xml", ".mjcf", ".urdf"):
        print(f"scdd import: {src}: unknown kind of file {src.suffix!r}; allowed: .xml or .mjcf (MuJoCo), .urdf",
              file=sys.stderr)
        return 2
    if out.exists() and not a.force:
        print(f"scdd import: {out} exists; --force replaces it", file=sys.stderr)
        return 2
    try:
        if kind == ".urdf":
            text = importer.urdf_to_toml(src, closure=a.closure, active=a.active, elastic=a.elastic,
                                         rotor_inertia=a.rotor_inertia, home=a.home, gravity=a.gravity,
                                         name=a.name, plane=a.plane)
        else:
            given = [k for k, v in urdf_only.items() if v is not None]
            if given:
                print(f"scdd import: {', '.join(given)}: only for URDF files (MuJoCo XML has the closure, springs, "
                      "rotor inertias, home pose and gravity in it)", file=sys.stderr)
                return 2
            text = importer.mjcf_to_toml(src, name=a.name, plane=a.plane)
    except importer.ImportModelError as e:
        print(f"scdd import: {e}", file=sys.stderr)
        return 2
    outputs.write_file(out, text, force=a.force, make_parents=False)
    desc = _description.load(str(out))
    print(f"scdd import: {src} -> {out} ({desc.name}: {len(desc.chains)} chains, {desc.n_j} joints, "
          f"closure {desc.closure.type}; check it with: scdd check {out})")
    return 0


def _bench(a):
    from .bench import benchmark

    if a.batch:
        b = benchmark.batch(n=a.states, progress=_progress)
        if a.json:
            outputs.write_file(a.json, json.dumps(b, indent=1))
        return
    cases = benchmark.CASES
    if a.cases:
        cases = [(c.split(":")[0], int(c.split(":")[1]) if ":" in c else 1) for c in a.cases.split(",")]
    benchmark.run(out=a.out, calls=a.calls, cases=cases, json_out=a.json, with_embedded=not a.no_embedded,
                  progress=_progress)
    print(Path(a.out).read_text())


def _float(a):
    from .verify import floatcheck

    md, figures = floatcheck.report()
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(md)
    if a.json:
        outputs.write_file(a.json, json.dumps(figures, indent=1, default=float))
    print(md)


def _check(a):
    desc = _description.load(a.robot)
    print(json.dumps({"robot": desc.name, "joints": [j.name for j in desc.joints], "n_j": desc.n_j,
                      "n_q": desc.n_q, "n_v": desc.n_v, "n_ae": len(desc.idx_ae), "n_c": desc.n_c}, indent=1))


def _validate(a):
    from .verify import validate

    rep = validate.run(a.robot, states=a.states, n_ek=a.n_ek, seed=a.seed, steps=a.steps,
                       drift_steps=a.drift_steps, peers=not a.no_peers, progress=_progress)
    print(rep.table())
    if a.json:
        outputs.write_file(a.json, json.dumps(rep.as_dict(), indent=1))
        print(f"JSON: {a.json}")
    return 0 if rep.ok else 1


def _diagnose(a):
    from .analysis import diagnose

    r = diagnose.diagnose(a.robot, a.data, out=a.out, plots=not a.no_plots)
    if r["effect"] in diagnose.STOPPED:  # nothing named, no extended.toml: a documented exit code
        print(f"scdd diagnose: {r['message']}", file=sys.stderr)
        return diagnose.EXIT_CODES[r["effect"]]
    return 0


def _effects_all():
    from .analysis.effects import ALL

    return ALL


def _synth(a):
    from .analysis import effects, measured, synth
    from . import outputs

    names = [e for e in a.effect if e != "none"] or ["none"]
    m, truth = synth.synth(a.robot, effects.parse_params(names, a.param), seed=a.seed, duration=a.duration,
                           noise_scale=a.noise_scale, excitation_scale=a.excitation_scale)
    measured.write_csv(a.out, m)
    tp = Path(a.out).with_suffix(".truth.json")
    outputs.write_text(tp, json.dumps(truth, indent=1))
    print(f"scdd synth: {len(m)} samples of {truth['robot']} with hidden effect(s) {'+'.join(names)} -> {a.out} "
          f"(truth in {tp})")


def _fuzz(a):
    from .verify import reliability

    rep = reliability.fuzz(short=not a.long, seed=a.seed, quiet=False, out=a.out)
    print(f"scdd fuzz: no crash, no sanitizer report, no broken contract in {rep['seconds']:.0f} s"
          + (f" (report: {a.out})" if a.out else ""))


def _longrun(a):
    from .verify import reliability

    res = []
    for r in a.robots.split(","):
        _progress(f"longrun {r}: {a.steps} RK4 steps")
        x = reliability.long_run(r, a.steps)
        res.append(x)
        print(f"scdd longrun {r}: {a.steps} RK4 steps of h = {x['h']:g} s with Baumgarte ({x['seconds']:.0f} s): "
              f"closure error {x['closure_error_final']:.2e} m (max {x['closure_error_max']:.2e}), energy drift "
              f"{x['relative_energy_drift']:+.2e} of the kinetic energy {x['kinetic0']:.3g} J")
    if a.out:
        outputs.write_file(a.out, json.dumps(res, indent=1))


def _number(kind, low, strict):
    """An argparse type: a finite number (int or float) above ``low`` (or at least ``low``)."""
    def conv(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a{'n integer' if kind is int else ' number'}: {text!r}") from None
        if not math.isfinite(v) or (v <= low if strict else v < low):
            raise argparse.ArgumentTypeError(f"must be a finite number {'>' if strict else '>='} {low:g}, got {text!r}")
        return v
    conv.__name__ = kind.__name__
    return conv


_pos_float, _nonneg_float = _number(float, 0.0, True), _number(float, 0.0, False)
_pos_int, _nonneg_int = _number(int, 0, True), _number(int, 0, False)


def _fraction(text):
    """An argparse type: a number in [0, 1]."""
    v = _nonneg_float(text)
    if v > 1:
        raise argparse.ArgumentTypeError(f"must be a fraction in [0, 1], got {text!r}")
    return v


def _add_gen(sub):
    """Subcommands: the code generator."""
    g = sub.add_parser("gen", help="generate the C code of a robot")
    g.add_argument("robot", help="a name in robots/ or a path to a .toml description (a reference robot's name "
                   "is the reference robot even where a folder of that name exists; a file of that name is the file)")
    g.add_argument("-o", "--out", required=True, help="output folder")
    g.add_argument("--prefix", help="symbol prefix (default: the robot's name; with --rigid NAME_rigid)")
    g.add_argument("--rigid", action="store_true", help="lock the elastic joints (rigid model, named NAME_rigid: "
                   "symbols NAME_rigid_*, unless --prefix)")
    g.add_argument("--n-ek", type=_pos_int, default=1, help="elastic coordinates per chain (descriptions with "
                   "bending tables), as validate and export; the model is named NAME_nN (symbols NAME_nN_*, "
                   "unless --prefix)")
    g.add_argument("--methods", help="direct-dynamics methods to generate, comma-separated from scdd, paper, lda, "
                   "kkt (default all); the data struct holds only their scratch (e.g. --methods scdd for a firmware)")
    g.add_argument("--standalone", action="store_true",
                   help="also copy the core into scdd/ (scdd.h, scdd_core.c, scdd_linalg.c): a folder that "
                   "builds on its own, to drop into a firmware")
    g.add_argument("--batch-blocks", action="store_true",
                   help="forward_batch runs SCDD on blocks of 4 states that a vectorizing compiler (x86, -O3 "
                   "-march=native -fno-math-errno) spreads across them; more code, for hosts (default: state by state)")
    g.add_argument("--no-step-limits", action="store_true", help="leave the largest-stable-step macros "
                   "(<ROBOT>_H_MAX_*) at 0, not computed: no host build of the robot (their computation compiles "
                   "and runs it with the host's cc); <robot>_advance then checks no step size")
    g.add_argument("--force", action="store_true", help="replace the files of an earlier run in --out (a folder "
                   "of another robot or prefix is refused even so)")
    g.set_defaults(fn=_gen)


def _add_runs(sub):
    """Subcommands: the chapter's verification, quick timing, the Cortex-M4F figures and the chapter's tables."""
    r = sub.add_parser("reproduce", help="the chapter's verification move (Figs. 2-4)")
    r.add_argument("robot", nargs="?", default="five_bar", help="a name in robots/ or a path to a .toml description")
    r.add_argument("--out", default="out/five_bar", help="folder for the CSV, summary.json and plots")
    r.add_argument("--step", type=_pos_float, default=None, help="RK4 step, s (default: the robot's, see scdd/verify/reproduce.py)")
    r.set_defaults(fn=_reproduce)
    t = sub.add_parser("timing", help="quick ns per call of each direct-dynamics method")
    t.add_argument("robot", nargs="?", default="five_bar", help="a name in robots/ or a path to a .toml description")
    t.add_argument("--sweeps", type=_nonneg_int, default=0, help="chapter loop sweeps k")
    t.add_argument("--calls", type=_pos_int, default=20000, help="calls per method")
    t.set_defaults(fn=_timing)
    e = sub.add_parser("embedded", help="Cortex-M4F code size, stack use and rule checks")
    e.add_argument("robot", nargs="?", default="five_bar", help="a name in robots/ or a path to a .toml description")
    e.add_argument("--run", action="store_true",
                   help="also run forward, inverse and RK4 steps on an emulated Cortex-M4F (QEMU mps2-an386): "
                   "errors against the host's double run, instructions per call, measured stack")
    e.add_argument("--json", help="write the figures as JSON to this file")
    e.add_argument("--timeout", type=float, default=120.0, help="limit of one emulator run, s (with --run)")
    e.set_defaults(fn=_embedded)
    x = sub.add_parser("complexity", help="the chapter's Tables 1 and 2, measured")
    x.add_argument("--out", default="docs/complexity.md", help="markdown file (and .json beside it)")
    x.add_argument("--no-time", action="store_true", help="operation counts only, no timing runs")
    x.set_defaults(fn=_complexity)


def _add_loop(sub):
    """Subcommands: the real-time loop and its logs."""
    h = sub.add_parser("hil", help="the simulated real-time loop: plant and controller over LCM")
    h.add_argument("robot", nargs="?", default="five_bar", help="a name in robots/ or a path to a .toml description")
    h.add_argument("--duration", type=_pos_float, default=5.0, help="s")
    h.add_argument("--out", default="out/hil", help="folder for run.lcmlog, metrics.json and the plot")
    h.add_argument("--rate", type=_pos_float, default=1000.0, help="plant and controller rate, Hz (up to 10000)")
    h.add_argument("--trajectory", default=None, choices=["reference", "sines", "multisine"],
                   help="the reference move of scdd reproduce, sines about its middle (excitation), or synth's multisine "
                   "excitation about the home pose (any robot, drawn with --seed); default: the reference move where the "
                   "robot has one (the reference robots), else multisine")
    h.add_argument("--controller", default="scdd", choices=["scdd", "external"],
                   help="scdd: the loop's PD + feedforward process; external: plant-only, no controller is started and "
                   "one's own drives the plant over LCM (docs/loop.md), in this process's network namespace, which must "
                   "hold nothing but lo")
    h.add_argument("--ideal-sensors", action="store_true",
                   help="exact encoders, tip and gauges; default: as the description's [sensors] say (quantized noisy "
                   "encoders, noisy tip and gauges, gauge offsets; defaults a typical drive's), in truth.json")
    h.add_argument("--watchdog-ms", type=_pos_float, default=20.0, help="command age that trips safe mode")
    h.add_argument("--kill-controller-at", type=_nonneg_float, default=None, help="fault injection, s")
    h.add_argument("--stall-plant-at", type=_nonneg_float, default=None,
                   help="fault injection, s: the plant held up for 50 ms (SIGSTOP, SIGCONT), as a stalled host would")
    h.add_argument("--rt-priority", type=int, default=80,
                   help="SCHED_FIFO priority of the plant (controller 10 below, logger 20 below), where permitted; "
                   "0: all SCHED_OTHER (default 80)")
    h.add_argument("--force", action="store_true", help="replace the log of an earlier run in --out")
    h.add_argument("--cpu", type=int, default=None,
                   help="CPU of the plant (default: the last one; the controller takes another one where there is one; "
                   "-1: no pinning)")
    h.add_argument("--effect", action="append",
                   help="inject an effect into the plant (repeatable; scdd.analysis.effects: the menu's are baked into its "
                   "dynamics, torque_limit and vibration are plant options); the controller stays nominal and the "
                   "truth goes to OUT/truth.json")
    h.add_argument("--param", action="append",
                   help="[EFFECT.]NAME=VALUE[,VALUE...] of an effect (else drawn with --seed); with several "
                   "--effect qualify it, e.g. payload.mass=0.5")
    h.add_argument("--seed", type=_nonneg_int, default=0, help="seed of the effects' drawn parameters")
    h.add_argument("--miss-budget", type=_fraction, default=None,
                   help="fraction of the periods the run may miss (default 0.001; not checked with a fault injection "
                   "or --rt-priority 0 unless given); beyond it, or when a state or command is lost, the run exits 3 "
                   "with the figures (metrics.json: budget). Exit 2: the rate cannot hold (refused before the run); "
                   "1: the loop failed or was stopped")
    h.set_defaults(fn=_hil)
    hg = sub.add_parser("hilgen", help="the loop's LCM types and configuration header for a robot")
    hg.add_argument("robot", help="a name in robots/ or a path to a .toml description")
    hg.add_argument("-o", "--out", required=True, help="output folder")
    hg.add_argument("--force", action="store_true", help="replace the files of an earlier run in --out")
    hg.set_defaults(fn=_hilgen)
    lg = sub.add_parser("log2csv", help="a run's LCM log as the measured-data CSV")
    lg.add_argument("log", help="the run.lcmlog of scdd hil")
    lg.add_argument("-o", "--out", required=True, help="the CSV file to write")
    lg.add_argument("--robot", default=None, help="default: from hil_config.json beside the log")
    lg.set_defaults(fn=_log2csv)


def _add_model_files(sub):
    """Subcommands: descriptions to and from MuJoCo XML and URDF."""
    ex = sub.add_parser("export", help="the robot for a peer: MuJoCo XML")
    ex.add_argument("robot", help="a name in robots/ or a path to a .toml description")
    ex.add_argument("--mjcf", required=True, help="output file")
    ex.add_argument("--n-ek", type=_pos_int, default=1, help="elastic coordinates per chain")
    ex.set_defaults(fn=_export)
    im = sub.add_parser("import", help="a description (.toml) from MuJoCo XML or URDF: the reverse of export")
    im.add_argument("model", help="a MuJoCo XML file (.xml, .mjcf) or a URDF file (.urdf)")
    im.add_argument("-o", "--out", required=True, help="the description file to write (.toml)")
    im.add_argument("--force", action="store_true", help="replace --out if it exists")
    im.add_argument("--name", help="the robot's name (a C identifier; default: the model's name, else the file's stem)")
    im.add_argument("--plane", choices=["xy", "yz", "xz"],
                    help="plane of a point2d closure (default: normal to the revolute axes)")
    im.add_argument("--closure", help="URDF: TYPE:TIP,TIP[,...], TYPE point2d or point3d, the links at the chains' "
                    "tips whose origins meet (the first is the reference chain), e.g. point2d:left,right")
    im.add_argument("--active", help="URDF: the driven joints, comma-separated (default: those of the "
                    "<transmission>s)")
    im.add_argument("--elastic", help="URDF: the springs, JOINT=STIFFNESS[:DAMPING],... (N/m or N m/rad; damping "
                    "default: the joint's <dynamics damping>)")
    im.add_argument("--rotor-inertia", help="URDF: JOINT=VALUE,... reflected rotor inertia (kg m^2 or kg; default 0)")
    im.add_argument("--home", help="URDF: the home pose, one number per joint, chain by chain (default zeros; "
                    "--home=-0.1,... when it starts with a minus)")
    im.add_argument("--gravity", help="URDF: X,Y,Z in m/s^2 (default 0,0,-9.81)")
    im.set_defaults(fn=_import)


def _add_bench_and_data(sub):
    """Subcommands: the benchmarks; measured data: the diagnosis and synthetic data."""
    b = sub.add_parser("bench", help="ns, heap calls and instructions per call: the generated methods against "
                       "Pinocchio and MuJoCo, and Cortex-M4F figures (writes docs/benchmarks.md and .json)")
    b.add_argument("--out", default="docs/benchmarks.md", help="markdown file")
    b.add_argument("--json", help="also write the figures as JSON to this file")
    b.add_argument("--cases", help="ROBOT:N_EK,... instead of the default set (e.g. five_bar:1,hexa:1)")
    b.add_argument("--no-embedded", action="store_true", help="leave out the Cortex-M4F figures")
    b.add_argument("--calls", type=_pos_int, default=20000, help="calls per timing run")
    b.add_argument("--batch", action="store_true", help="only the batched forward figure: ns per state over "
                   "--states FIVE-BAR states, Python loop against one batched call, C loop against forward_batch")
    b.add_argument("--states", type=_pos_int, default=10_000, help="states of the --batch figure")
    b.set_defaults(fn=_bench)
    dg = sub.add_parser("diagnose", help="what the model gets wrong on measured data, the cause, the extended model "
                        "and the gain on held-out data")
    dg.add_argument("robot", help="a name in robots/ or a path to a .toml description")
    dg.add_argument("data", help="measured data: a CSV (t, tau_i, q_i[, x, y[, z]][, F_i]) or an LCM log of scdd hil")
    dg.add_argument("--out", required=True, help="folder for diagnosis.json, extended.toml, report.txt, plots")
    dg.add_argument("--no-plots", action="store_true", help="skip the three PNG plots (faster)")
    dg.set_defaults(fn=_diagnose)
    sy = sub.add_parser("synth", help="measured data with a hidden effect (PD + feedforward tracking, sensor model)")
    sy.add_argument("robot", help="a name in robots/ or a path to a .toml description")
    sy.add_argument("--effect", required=True, action="append",
                    help="a hidden effect, repeat for several: none, " + ", ".join(_effects_all()[1:]))
    sy.add_argument("--param", action="append", help="[EFFECT.]NAME=VALUE[,VALUE...] of an effect (else drawn at "
                    "random), e.g. payload.mass=0.5 or encoder_offset.joint=th_a2")
    sy.add_argument("--seed", type=_nonneg_int, default=0, help="seed of the drawn parameters and the sensor noise")
    sy.add_argument("--duration", type=_pos_float, default=8.0, help="s")
    sy.add_argument("--noise-scale", type=_nonneg_float, default=1.0, help="multiplies every sensor noise")
    sy.add_argument("--excitation-scale", type=_pos_float, default=1.0, help="multiplies the trajectory's amplitude")
    sy.add_argument("-o", "--out", required=True, help="CSV file (the truth goes to FILE.truth.json)")
    sy.set_defaults(fn=_synth)


def _add_checks(sub):
    """Subcommands: the long and numerical checks."""
    fz = sub.add_parser("fuzz", help="sanitizer builds and fuzzing: descriptions, loop messages, dynamics entries")
    fz.add_argument("--long", action="store_true", help="the long run (about 30 min) instead of the test budget")
    fz.add_argument("--seed", type=_nonneg_int, default=1, help="seed of the mutations (runs are reproducible)")
    fz.add_argument("--out", help="JSON report")
    fz.set_defaults(fn=_fuzz)
    lr = sub.add_parser("longrun", help="closure error and energy over many RK4 steps with Baumgarte")
    lr.add_argument("--robots", default="five_bar,hexa", help="comma-separated robot names")
    lr.add_argument("--steps", type=_pos_int, default=10_000_000, help="RK4 steps per robot")
    lr.add_argument("--out", help="JSON file")
    lr.set_defaults(fn=_longrun)
    fl = sub.add_parser("float", help="the float build against double: stabilization candidates, long runs, "
                        "every entry point (writes docs/float.md)")
    fl.add_argument("--out", default="docs/float.md", help="markdown file")
    fl.add_argument("--json", help="also write the figures as JSON to this file")
    fl.set_defaults(fn=_float)
    c = sub.add_parser("check", help="validate a robot description")
    c.add_argument("robot", help="a name in robots/ or a path to a .toml description")
    c.set_defaults(fn=_check)
    v = sub.add_parser("validate", help="the numerical battery on a description: method agreement, inverse round "
                       "trip, Jacobian, energy, closure drift, peers; exit 1 when a check fails")
    v.add_argument("robot", help="a name in robots/ or a path to a .toml description")
    v.add_argument("--states", type=_pos_int, default=None,
                   help="random states per check (default 60, 15 above 30 velocity coordinates)")
    v.add_argument("--n-ek", type=_pos_int, default=1, help="elastic coordinates per chain (descriptions with "
                   "bending tables)")
    v.add_argument("--seed", type=_nonneg_int, default=0, help="offset of the checks' seeds (0: the tests')")
    v.add_argument("--steps", type=_pos_int, default=2000, help="RK4 steps of the energy runs (twice as many at "
                   "half the step)")
    v.add_argument("--drift-steps", type=_pos_int, default=20_000, help="RK4 steps of the closure drift run")
    v.add_argument("--no-peers", action="store_true", help="leave out Pinocchio and MuJoCo")
    v.add_argument("--json", help="also write the checks as JSON to this file")
    v.set_defaults(fn=_validate)


def build_parser():
    """The command line: (parser, subparsers)."""
    from . import __version__

    ap = argparse.ArgumentParser(prog="scdd", description="real-time dynamics of elastic parallel robots")
    ap.add_argument("--version", action="version", version=f"scdd {__version__}")
    ap.add_argument("--debug", action="store_true", help="on an error show the Python traceback instead of the "
                    "one-line message (for a bug report)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    _add_gen(sub)
    _add_runs(sub)
    _add_loop(sub)
    _add_model_files(sub)
    _add_bench_and_data(sub)
    _add_checks(sub)
    return ap, sub


# every output path of each subcommand, checked before any work (scdd.outputs.check_output): the
# option's attribute and its kind: "folder"; "file" (its folder made if missing); "file_in" (its
# folder must exist, as the command writes it); beside: the files written next to it (suffixes)
_OUTPUTS = {
    "gen": [("out", "folder")], "hilgen": [("out", "folder")], "reproduce": [("out", "folder")],
    "diagnose": [("out", "folder")], "embedded": [("json", "file")], "complexity": [("out", "file", ".json")],
    "bench": [("out", "file", ".json"), ("json", "file")], "float": [("out", "file"), ("json", "file")],
    "validate": [("json", "file")], "longrun": [("out", "file")], "fuzz": [("out", "file_in")],
    "export": [("mjcf", "file_in")], "import": [("out", "file_in")], "log2csv": [("out", "file_in")],
    "synth": [("out", "file_in", ".truth.json")],
}


def check_outputs(a):
    """Every output path of the command can be written (folder exists or can be made, not a folder
    where a file goes, not a link), before the work: an OSError naming the path otherwise."""
    for attr, kind, *beside in _OUTPUTS.get(a.cmd, ()):
        path = getattr(a, attr, None)
        if path is None:
            continue
        outputs.check_output(path, make_parents=kind != "file_in", folder=kind == "folder")
        for suffix in beside:
            if suffix == ".truth.json":
                outputs.check_output(Path(path).with_suffix(suffix), make_parents=False)
            else:
                outputs.check_output(Path(path).with_suffix(suffix), make_parents=True)


# the optional dependencies by the extra of tools/pyproject.toml that installs them
_EXTRAS = {"matplotlib": "plots", "lcm": "loop", "pinocchio": "peers", "mujoco": "peers"}


def main(argv=None):
    ap, sub = build_parser()
    a, extra = ap.parse_known_args(argv)
    if extra:  # the subcommand's own usage, not the top-level one
        sub.choices[a.cmd].error(f"unrecognized arguments: {' '.join(extra)}")
    from .runtime.robot import StatusError

    if a.debug:  # no translation of errors into messages: the traceback shows where
        check_outputs(a)
        return a.fn(a) or 0
    try:
        check_outputs(a)
        rc = a.fn(a)
    except _description.DescriptionError as e:
        print(f"scdd: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # an output or input path of the wrong kind, missing, not permitted, too long
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"scdd {a.cmd}: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except StatusError as e:  # the dynamics refused a state the inputs led to
        print(f"scdd {a.cmd}: {e}", file=sys.stderr)
        return 1
    except ModuleNotFoundError as e:  # an optional dependency (pyproject extras) not installed
        extra = _EXTRAS.get((e.name or "").split(".")[0])
        if extra is None:
            raise
        print(f"scdd {a.cmd}: needs the Python package {e.name}: pip install 'scdd[{extra}]'", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: every output is written whole or not at all (scdd.outputs)
        print(f"scdd {a.cmd}: interrupted", file=sys.stderr)
        return 130
    except ValueError as e:  # malformed measured data, unknown effect or parameter
        from .analysis.measured import MeasuredDataError
        from .analysis.diagnose import DiagnoseError

        if not isinstance(e, (MeasuredDataError, DiagnoseError)) and a.cmd not in ("synth",):
            raise
        print(f"scdd {a.cmd}: {e}", file=sys.stderr)
        return 2
    return rc or 0


if __name__ == "__main__":
    sys.exit(main())
