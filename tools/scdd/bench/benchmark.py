"""`scdd bench`: ns per direct-dynamics call of the generated code against Pinocchio's
constraintDynamics and MuJoCo's mj_forward, C/C++ harnesses on the same robots, all in one run,
pinned to one core, with heap calls and instruction counts per call."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..model import description as _description
from ..verify import peers
from . import timing
from .. import vocabulary
from ..runtime.build import HOST_OPT
from .complexity import machine
from ..runtime.robot import Robot
from ..resources import BENCH, cache_dir

CASES = [("five_bar", 1), ("five_bar", 2), ("five_bar", 4), ("five_bar", 8), ("five_bar", 16),
         ("triglide", 1), ("hexa", 1)]


def _mujoco_harness(tmp: Path):
    import mujoco

    root = Path(mujoco.__file__).parent
    exe = tmp / "mujoco_harness"
    lib = sorted(root.glob("libmujoco.so*"))[0]
    subprocess.run(["cc", *HOST_OPT, "-std=c99", f"-I{root / 'include'}", str(BENCH / "mujoco_harness.c"),
                    str(lib), f"-Wl,-rpath,{root}", "-o", str(exe), "-lm"], check=True)
    return exe


def _pinocchio_harness(tmp: Path):
    """Compiled once into the cache's bench/ folder (38 s): Pinocchio's headers from the wheel,
    Eigen from Debian."""

    sp = Path(np.__file__).resolve().parents[1]
    prefix = sp / "cmeel.prefix"
    src = BENCH / "pinocchio_harness.cpp"
    out = cache_dir("bench")
    out.mkdir(parents=True, exist_ok=True)
    exe = out / "pinocchio_harness_O3"
    if exe.is_file() and exe.stat().st_mtime > src.stat().st_mtime:
        return exe
    if not Path("/usr/include/eigen3").is_dir():
        raise RuntimeError("the Pinocchio harness needs Eigen headers: apt-get install libeigen3-dev (scripts/setup.sh)")
    # the same optimization as the generated code's host build (build.HOST_OPT)
    subprocess.run(["g++", *HOST_OPT, "-std=c++17", "-Wno-deprecated-declarations", "-DNDEBUG", "-DBOOST_MPL_LIMIT_LIST_SIZE=30",
                    "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30", "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
                    "-DBOOST_FUSION_INVOKE_MAX_ARITY=12", "-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION",
                    "-I/usr/include/eigen3", f"-I{prefix / 'include'}", str(src), f"-L{prefix / 'lib'}",
                    "-lpinocchio_default", f"-Wl,-rpath,{prefix / 'lib'}", "-o", str(exe)], check=True)
    return exe


PIN_METHODS = {"pinocchio_constraint_dynamics": 0, "pinocchio_kkt": 1}


def _pin(exe, robot, tmp, st, calls, method):
    """Times one Pinocchio method (harness METHOD 0: constraintDynamics, 1: the KKT
    forwardDynamics path) after checking its accelerations of the first state against the
    Python model of the tests."""
    pm = peers.pinocchio_model(robot.desc)
    (tmp / "spec.txt").write_text(peers.pinocchio_spec(pm))
    rows = [np.concatenate(peers.pinocchio_state(robot, pm[0], q, qd, tau)[:3]) for q, qd, tau in st]
    np.array(rows).astype("<f8").tofile(tmp / "pin_states.bin")
    base = [str(exe), str(tmp / "spec.txt"), str(tmp / "pin_states.bin"), str(len(rows))]
    a = np.array(subprocess.run(base + ["0", str(method)], check=True, capture_output=True, text=True).stdout.split(),
                 float)
    ref = peers.pinocchio_forward(robot, pm, *st[0])
    nj = robot.n_j
    if np.linalg.norm(a[:nj] - ref[:nj]) > 1e-8 * np.linalg.norm(ref[:nj]):
        raise RuntimeError(f"the Pinocchio harness (method {method}) disagrees with the Python model of "
                           f"{robot.desc.name}")
    cmd = base + [str(calls), str(method)]
    if shutil.which("taskset"):
        cmd = ["taskset", "-c", "1", *cmd]
    return [float(v) for v in subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.split()]


def _malloc_counter(tmp: Path) -> Path:
    so = tmp / "malloc_count.so"
    subprocess.run(["cc", "-O2", "-shared", "-fPIC", str(BENCH / "malloc_count.c"),
                    "-o", str(so), "-ldl"], check=True)
    return so


def _per_call(cmd_of, n1, n2, tmp: Path, counter: Path):
    """(heap calls per call, instructions per call) of a harness command cmd_of(calls): runs with
    two call counts (each timed 15 times by the harness) and takes the differences."""
    import os

    heap, ir = [], []
    for n in (n1, n2):
        env = dict(os.environ, LD_PRELOAD=str(counter), SCDD_MALLOC_COUNT_FILE=str(tmp / "mcount"))
        subprocess.run(cmd_of(n), check=True, capture_output=True, env=env)
        heap.append(int((tmp / "mcount").read_text()))
        if shutil.which("valgrind"):
            out = tmp / "callgrind.out"
            subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", *cmd_of(n)],
                           check=True, capture_output=True)
            ir.append(next(int(ln.split()[1]) for ln in out.read_text().splitlines() if ln.startswith("summary:")))
    calls = 15 * (n2 - n1)
    return (heap[1] - heap[0]) / calls, ((ir[1] - ir[0]) / calls if ir else None)


def _states(robot: Robot, n=32, seed=0):
    """Consistent random states near home (the tests' generator), as (q, qd, tau) rows."""
    from ..runtime.states import random_inputs, random_state  # the tests' own generator

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q, qd = random_state(robot, rng)
        out.append((q, qd, random_inputs(robot, rng)))
    return out


OURS = vocabulary.values(vocabulary.METHODS)  # the timing harness's method index (scdd_method)
IMPLS = [*OURS, "pinocchio_constraint_dynamics", "pinocchio_kkt", "mujoco_forward"]
LABEL = {**vocabulary.LABELS, "scdd_paper": "chapter loop (k=0)",
         "pinocchio_constraint_dynamics": "Pinocchio constraintDynamics", "pinocchio_kkt": "Pinocchio KKT forwardDynamics",
         "mujoco_forward": "MuJoCo mj_forward"}


def _mujoco_states(robot, desc, st):
    """(qpos, qvel, ctrl) rows of the same states for the exported MuJoCo model."""
    buf = []
    for q, qd, tau in st:
        x = np.array(q[robot.n_j:], float)
        v = np.array(qd[robot.n_j:], float)
        qv = np.array(qd[:robot.n_j], float)
        if desc.platform is not None and desc.platform.type == "free":
            R = peers._quat_R(*x[3:7])
            v = np.concatenate([v[:3], R.T @ v[3:]])
        buf.append(np.concatenate([q, qv, v, [tau[list(robot.idx_ae).index(g)] for g in robot.idx_a]]))
    return buf


def _case(name, n_ek, calls, tmp, mj, ph, counter, quiet):
    desc = _description.load(name).with_elastic_dof(n_ek)
    robot = Robot(desc)
    ours_exe = timing.build_harness(desc, tmp / f"h_{desc.name}")
    t = timing.run(desc=desc, calls=calls, quiet=True, exe=ours_exe)
    st = _states(robot)
    xml = tmp / f"{desc.name}.xml"
    xml.write_text(peers.mjcf(desc))
    buf = _mujoco_states(robot, desc, st)
    np.array(buf).astype("<f8").tofile(tmp / "states.bin")
    mj_cmd = lambda n: [str(mj), str(xml), str(tmp / "states.bin"), str(len(buf)), str(n)]  # noqa: E731
    cmd = mj_cmd(calls)
    if shutil.which("taskset"):
        cmd = ["taskset", "-c", "1", *cmd]
    t["mujoco_forward"] = dict(zip(("ns_median", "ns_min", "ns_max"),
                                   (float(v) for v in subprocess.run(cmd, check=True, capture_output=True,
                                                                     text=True).stdout.split())))
    pin_calls = max(200, calls // 10)
    for impl, m in PIN_METHODS.items():
        t[impl] = dict(zip(("ns_median", "ns_min", "ns_max"), _pin(ph, robot, tmp, st, pin_calls, m)))
    # heap calls and instructions per call (valgrind callgrind: repeatable)
    run_of = {impl: (lambda n, i=i: [str(ours_exe), str(n), "0", str(i)]) for impl, i in OURS.items()}
    run_of["mujoco_forward"] = mj_cmd
    for impl, m in PIN_METHODS.items():
        run_of[impl] = lambda n, m=m: [str(ph), str(tmp / "spec.txt"), str(tmp / "pin_states.bin"), str(len(st)),
                                       str(n), str(m)]
    rows = []
    for impl in IMPLS:
        heap, ins = _per_call(run_of[impl], 20, 60, tmp, counter)
        rows.append(dict(robot=name, n_ek=n_ek, impl=impl, **t[impl], heap_per_call=heap, instructions=ins))
    rows[0].update(_limit(desc, ours_exe, tmp))
    if not quiet:
        ns = {r["impl"]: r["ns_median"] for r in rows}
        print(f"{name} n_ek={n_ek}: " + ", ".join(f"{k} {v:.0f}" for k, v in ns.items()) +
              f"  (constraintDynamics / scdd x{ns['pinocchio_constraint_dynamics'] / ns['scdd']:.1f}, "
              f"mj_forward / scdd x{ns['mujoco_forward'] / ns['scdd']:.1f})")
        r = rows[0]
        if r["instructions"]:
            ins = {x["impl"]: x["instructions"] for x in rows}
            f = r["floor"]
            print(f"  instructions: scdd {r['instructions']:.0f} (floor {f['instructions']}: {f['flops']} flops, "
                  f"{f['sqrt']} sqrt, {f['sincos']} sin/cos pairs; x{r['instructions'] / f['instructions']:.2f}); "
                  "peers / scdd: " + ", ".join(f"{k} {ins[k] / r['instructions']:.1f}" for k in
                                              ("pinocchio_constraint_dynamics", "pinocchio_kkt", "mujoco_forward")))
            print("  where they go: " + ", ".join(f"{k} {v:.0f}" for k, v in r.get("breakdown", {}).items()))
    return rows


def _limit(desc, exe, tmp):
    """SCDD's floor (opcount.floor of the generated code's operation counts) and where the
    instructions of one forward call go (cgprof: callgrind by source line, grouped)."""
    from . import cgprof
    from ..generator import opcount

    gen = Path(exe).parent / "gen"
    manifest = json.loads((gen / "manifest.json").read_text())
    fl = opcount.floor(opcount.method_counts(desc, manifest)["scdd"])
    if not shutil.which("valgrind"):
        return dict(floor=fl)
    groups, fns = cgprof.profile(exe, lambda n: [str(n), "0", "0"], 20, 60, tmp,
                                 cgprof.harness_sources(Path(exe).parent), desc.name)
    return dict(floor=fl, breakdown=groups, functions=fns)


def _markdown(rows, emb, calls):
    from . import cgprof
    from ..generator import opcount

    by = {}
    for r in rows:
        by.setdefault((r["robot"], r["n_ek"]), {})[r["impl"]] = r
    md = ["# Benchmark: generated SCDD against Pinocchio and MuJoCo", "",
          f"`scdd bench` on {machine(' '.join(HOST_OPT))}. ns per direct-dynamics call, median of 15 repeats (min and max "
          "in docs/benchmarks.json), pinned to one core (taskset). All implementations get the same 32 random "
          "consistent states near home (the tests' generator).", "",
          f"- scdd (SCDD exact), chapter loop (k = 0, one pass), L-D'A, KKT: the generated `forward`, {calls} calls;",
          "- Pinocchio constraintDynamics: C++ harness on the model of `scdd.verify.peers.pinocchio_model` "
          f"({max(200, calls // 10)} calls), proximal settings mu 1e-14, accelerations checked against the "
          "Python model first;",
          "- Pinocchio KKT forwardDynamics: the same model, per call forwardKinematics, computeJointJacobians, "
          "the closure Jacobian and drift from frame Jacobians and classical accelerations, then "
          "forwardDynamics (CRBA, dense J M^-1 J^T Cholesky); also checked first;",
          f"- MuJoCo mj_forward on the model of `scdd export --mjcf` ({calls} calls; soft equality constraints).", "",
          "| robot | n_ek | " + " | ".join(LABEL[i] for i in IMPLS) +
          " | Pinocchio CD / SCDD | Pinocchio KKT / SCDD | MuJoCo / SCDD |",
          "|---|---|" + "---|" * (len(IMPLS) + 3)]
    for (robot, n_ek), c in by.items():
        s = c["scdd"]["ns_median"]
        md.append(f"| {robot} | {n_ek} | " + " | ".join(f"{c[i]['ns_median']:.0f}" for i in IMPLS) + " | " +
                  " | ".join(f"{c[i]['ns_median'] / s:.1f}" for i in
                             ("pinocchio_constraint_dynamics", "pinocchio_kkt", "mujoco_forward")) + " |")
    md += ["", "Heap calls (malloc, calloc, realloc through an LD_PRELOAD counter) and instructions (valgrind "
           "callgrind) per call, from two runs of each harness with 20 and 60 calls (setup cancels); the "
           "instruction count is the repeatable figure:", "",
           "| robot | n_ek | " + " | ".join(LABEL[i] for i in IMPLS) + " |", "|---|---|" + "---|" * len(IMPLS)]
    fi = lambda v: f"{v:.0f}" if v is not None else "-"  # noqa: E731
    for (robot, n_ek), c in by.items():
        md.append(f"| {robot} | {n_ek} | " + " | ".join(f"{c[i]['heap_per_call']:.0f} heap, {fi(c[i]['instructions'])} instr."
                                                      for i in IMPLS) + " |")
    peers3 = ("pinocchio_constraint_dynamics", "pinocchio_kkt", "mujoco_forward")
    if all(c["scdd"]["instructions"] for c in by.values()):
        md += ["", "Instructions per call, SCDD against each peer (the issue's measure: peer / SCDD), and SCDD's "
               "floor: its floating-point operations (+ - * / from the generator's operation counts, "
               "`scdd.generator.opcount`), square roots and sin/cos pairs, each operation one scalar instruction and a pair "
               f"the {opcount.SINCOS_FLOPS} operations of the inline `scdd_sincos`; loads, stores, register moves "
               "and branches come on top of the floor:", "",
               "| robot | n_ek | SCDD | Pinocchio CD / SCDD | Pinocchio KKT / SCDD | MuJoCo / SCDD | flops | sqrt | "
               "sin/cos pairs | floor | SCDD / floor | instr. per flop |", "|---|---|" + "---|" * 10]
        for (robot, n_ek), c in by.items():
            r = c["scdd"]
            f = r.get("floor", {})
            md.append(f"| {robot} | {n_ek} | {r['instructions']:.0f} | " +
                      " | ".join(f"{c[i]['instructions'] / r['instructions']:.1f}" for i in peers3) +
                      (f" | {f['flops']} | {f['sqrt']} | {f['sincos']} | {f['instructions']} | "
                       f"{r['instructions'] / f['instructions']:.2f} | {r['instructions'] / f['flops']:.2f} |"
                       if f else " | - | - | - | - | - | - |"))
        groups = [g for g in cgprof.GROUP_ORDER if any(g in c["scdd"].get("breakdown", {}) for c in by.values())]
        if groups:
            md += ["", "Where SCDD's instructions go, per forward call (callgrind by source line, each line given to "
                   "the C function it belongs to also where the compiler inlined it, `scdd.bench.cgprof`; "
                   "\"harness\" is the timing loop around the call):", "",
                   "| robot | n_ek | " + " | ".join(groups) + " |", "|---|---|" + "---|" * len(groups)]
            for (robot, n_ek), c in by.items():
                b = c["scdd"].get("breakdown", {})
                md.append(f"| {robot} | {n_ek} | " + " | ".join(f"{b.get(g, 0):.0f}" for g in groups) + " |")
    if emb:
        md += ["", "Cortex-M4F (arm-none-eabi-gcc -O2 -mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard): code "
               "size of lib/ plus the generated folder (arm-none-eabi-size, text; data and bss are 0) and the "
               "worst stack use of `forward` and `step` (static frames summed along the call graph):", "",
               "| robot | code double, B | code float, B | stack forward double / float, B | stack step double / float, B |",
               "|---|---|---|---|---|"]
        for robot, e in emb.items():
            d, f = e["double"], e["float"]
            md.append(f"| {robot} | {d['text']} | {f['text']} | {d['stack']['forward']} / {f['stack']['forward']} | "
                      f"{d['stack']['step']} / {f['stack']['step']} |")
    return md


BATCH_FLAGS = {"O2": ["-O2"], "O3 native": ["-O3", "-march=native", "-fno-math-errno"]}


def batch(n=10_000, seed=0, quiet=False, progress=None):
    """ns per state of the FIVE-BAR's SCDD forward over ``n`` random consistent states: from Python
    a loop of single ``Robot.forward`` calls against one batched call; in C (harness
    bench/batch_harness.c, one core) a loop of ``five_bar_forward`` against one
    ``five_bar_forward_batch`` (SCDD: the structure-of-arrays blocks of scdd.generator.soa; L-D'A, without
    blocks, the control), each under BATCH_FLAGS (-fno-math-errno lets the square roots
    vectorize; the results stay exact). Ratios are against the loops of the same run. The blocks
    vectorize under "O3 native" (4 doubles with AVX2); the max diff there, about 4e-12, is the
    single calls' (GCC 12 fuses a rotation's products and sums in the chain kernels into
    vfmaddsub, even with -ffp-contract=off): the batch equals the uncontracted single calls of the O2
    build bit for bit."""
    import time

    from ..generator import codegen
    from ..runtime.build import INCLUDE, LIB_SOURCES

    say = progress or (lambda msg: None)
    desc = _description.load("five_bar")
    robot = Robot(desc)
    say(f"batch: {n} random FIVE-BAR states")
    rng = np.random.default_rng(seed)
    from ..runtime.states import random_inputs, random_state

    rows = [random_state(robot, rng) for _ in range(n)]
    q = np.array([a for a, _ in rows])
    qd = np.array([b for _, b in rows])
    tau = np.array([random_inputs(robot, rng) for _ in range(n)])
    say("batch: Python, a loop of single calls and one batched call")
    py = {}
    for name, fn in (("python_loop", lambda: [robot.forward(q[k], qd[k], tau[k]) for k in range(n)]),
                     ("python_batch", lambda: robot.forward(q, qd, tau))):
        ts = []
        for _ in range(5 if name == "python_loop" else 15):
            t0 = time.perf_counter()
            res = fn()
            ts.append((time.perf_counter() - t0) / n * 1e9)
        py[name] = dict(ns_median=float(np.median(ts)), ns_min=float(min(ts)), ns_max=float(max(ts)))
        py[name]["result"] = np.asarray(res)
    exact = bool(np.array_equal(py["python_loop"].pop("result"), py["python_batch"].pop("result")))
    out = dict(states=n, python=py, python_batch_equals_loop=exact, c={})
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        gen = tmp / "gen"
        codegen.generate(desc, gen, batch_blocks=True)
        np.concatenate([q.ravel(), qd.ravel(), tau.ravel()]).astype("<f8").tofile(tmp / "states.bin")
        for label, flags in BATCH_FLAGS.items():
            say(f"batch: C harness, {' '.join(flags)}")
            exe = tmp / f"batch_{label.replace(' ', '_')}"
            subprocess.run([os.environ.get("CC", "cc"), *flags, "-std=c99", f"-I{INCLUDE}", f"-I{gen}", f"-I{BENCH}",
                            str(BENCH / "batch_harness.c"), *map(str, sorted(gen.glob("*.c"))), *map(str, LIB_SOURCES), "-o", str(exe), "-lm"],
                           check=True)
            cmd = [str(exe), str(tmp / "states.bin"), str(n)]
            if shutil.which("taskset"):
                cmd = ["taskset", "-c", "1", *cmd]
            res = {}
            for ln in subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.splitlines():
                name, med, lo, hi, diff = ln.split()
                res[name] = dict(ns_median=float(med), ns_min=float(lo), ns_max=float(hi), max_abs_diff=float(diff))
            out["c"][label] = res
    if not quiet:
        for line in batch_lines(out):
            print(line)
    return out


def batch_lines(b):
    """The batch figures as text lines (ns per state, median of the repeats, and ratios)."""
    py = b["python"]
    pl, pb = py["python_loop"]["ns_median"], py["python_batch"]["ns_median"]
    lines = [f"forward over {b['states']} FIVE-BAR states (SCDD), ns per state, median:",
             f"  Python loop of single calls {pl:.0f}, one batched call {pb:.0f}: x{pl / pb:.1f} "
             f"(equal bit for bit: {b['python_batch_equals_loop']})"]
    for label, res in b["c"].items():
        lines.append(f"  C, {label}: " + ", ".join(
            f"{m} loop {res[m + '_loop']['ns_median']:.0f}, batch {res[m + '_batch']['ns_median']:.0f} "
            f"(x{res[m + '_loop']['ns_median'] / res[m + '_batch']['ns_median']:.2f}, max diff "
            f"{res[m + '_batch']['max_abs_diff']:.2g})" for m in ("scdd", "lda")))
    return lines


def diagnose_time(repeats=3, seed=11):
    """Seconds per `scdd diagnose` of an 8 s, 1 kHz FIVE-BAR dataset (payload hidden), median of
    ``repeats`` runs in this process after one warm-up (the generated library is built once)."""
    import time

    from ..analysis import diagnose, synth

    m, _ = synth.synth("five_bar", "payload", seed=seed)
    diagnose.diagnose("five_bar", m, quiet=True, plots=False)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        diagnose.diagnose("five_bar", m, quiet=True, plots=False)
        ts.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        diagnose.diagnose("five_bar", m, out=tmp, quiet=True, plots=True)
    return dict(samples=len(m), seconds_median=float(np.median(ts)), seconds_min=float(min(ts)),
                seconds_with_plots=time.perf_counter() - t0)


def run(out="docs/benchmarks.md", calls=20000, cases=CASES, quiet=False, json_out=None, with_embedded=True,
        progress=None):
    """``progress``: called with a line of text before each long stage (the CLI prints it to stderr)."""
    from ..verify import embedded

    say = progress or (lambda msg: None)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        say("bench: building the MuJoCo and Pinocchio harnesses")
        mj = _mujoco_harness(tmp)
        ph = _pinocchio_harness(tmp)
        counter = _malloc_counter(tmp)
        for k, (name, n_ek) in enumerate(cases):
            say(f"bench: {name} n_ek={n_ek} ({k + 1} of {len(cases)})")
            rows += _case(name, n_ek, calls, tmp, mj, ph, counter, quiet)
    emb = {}
    if with_embedded and embedded.have_cross():
        for name in dict.fromkeys(n for n, _ in cases):
            say(f"bench: Cortex-M4F figures of {name}")
            emb[name] = embedded.report(_description.load(name))
    bat = batch(quiet=quiet, progress=progress)
    say("bench: diagnose time")
    diag = diagnose_time()
    if not quiet:
        print(f"diagnose: {diag['seconds_median']:.2f} s per 8 s, 1 kHz FIVE-BAR dataset "
              f"({diag['seconds_with_plots']:.2f} s with the plots)")
    doc = dict(machine=machine(' '.join(HOST_OPT)), command="scdd bench", cases=rows, embedded=emb, diagnose=diag, batch=bat)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        md = _markdown(rows, emb, calls)
        md += ["", "Batched forward (`Robot.forward` with (N, n_q) arrays, one call of `five_bar_forward_batch`; "
               "SCDD in structure-of-arrays blocks of 4 states), `scdd bench --batch`:", "", "```",
               *batch_lines(bat), "```"]
        md += ["", f"`scdd diagnose` on an 8 s, 1 kHz FIVE-BAR dataset ({diag['samples']} samples of `scdd synth "
               f"five_bar --effect payload --seed 11`), one core: {diag['seconds_median']:.2f} s median of 3 "
               f"(min {diag['seconds_min']:.2f} s) without the plots, {diag['seconds_with_plots']:.2f} s writing "
               "the three PNG plots."]
        Path(out).write_text("\n".join(md) + "\n")
        Path(out).with_suffix(".json").write_text(json.dumps(doc, indent=1))
    if json_out:
        Path(json_out).parent.mkdir(parents=True, exist_ok=True)
        Path(json_out).write_text(json.dumps(doc, indent=1))
    return doc
