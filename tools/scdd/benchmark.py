"""`scdd bench`: ns per direct-dynamics call of the generated code against Pinocchio's
constraintDynamics and MuJoCo's mj_forward, C/C++ harnesses on the same robots, all in one run,
pinned to one core, with heap calls and instruction counts per call."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from . import description as _description
from . import peers, timing
from .complexity import machine
from .robot import Robot

CASES = [("five_bar", 1), ("five_bar", 2), ("five_bar", 4), ("five_bar", 8), ("five_bar", 16),
         ("triglide", 1), ("hexa", 1)]


def _mujoco_harness(tmp: Path):
    import mujoco

    root = Path(mujoco.__file__).parent
    exe = tmp / "mujoco_harness"
    lib = sorted(root.glob("libmujoco.so*"))[0]
    subprocess.run(["cc", "-O2", "-std=c99", f"-I{root / 'include'}", str(Path(__file__).parent / "bench" / "mujoco_harness.c"),
                    str(lib), f"-Wl,-rpath,{root}", "-o", str(exe), "-lm"], check=True)
    return exe


def _pinocchio_harness(tmp: Path):
    """Compiled once into build/bench (38 s): Pinocchio's headers from the wheel, Eigen from Debian."""
    from .build import REPO

    sp = Path(np.__file__).resolve().parents[1]
    prefix = sp / "cmeel.prefix"
    src = Path(__file__).parent / "bench" / "pinocchio_harness.cpp"
    out = REPO / "build" / "bench"
    out.mkdir(parents=True, exist_ok=True)
    exe = out / "pinocchio_harness"
    if exe.is_file() and exe.stat().st_mtime > src.stat().st_mtime:
        return exe
    if not Path("/usr/include/eigen3").is_dir():
        raise RuntimeError("the Pinocchio harness needs Eigen headers: apt-get install libeigen3-dev (scripts/setup.sh)")
    subprocess.run(["g++", "-O2", "-std=c++17", "-DNDEBUG", "-DBOOST_MPL_LIMIT_LIST_SIZE=30",
                    "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30", "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
                    "-DBOOST_FUSION_INVOKE_MAX_ARITY=12", "-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION",
                    "-I/usr/include/eigen3", f"-I{prefix / 'include'}", str(src), f"-L{prefix / 'lib'}",
                    "-lpinocchio_default", f"-Wl,-rpath,{prefix / 'lib'}", "-o", str(exe)], check=True)
    return exe


def _pin(exe, robot, tmp, st, calls):
    pm = peers.pinocchio_model(robot.desc)
    (tmp / "spec.txt").write_text(peers.pinocchio_spec(pm))
    rows = [np.concatenate(peers.pinocchio_state(robot, pm[0], q, qd, tau)[:3]) for q, qd, tau in st]
    np.array(rows).astype("<f8").tofile(tmp / "pin_states.bin")
    base = [str(exe), str(tmp / "spec.txt"), str(tmp / "pin_states.bin"), str(len(rows))]
    # the harness's model is the tests' one: its accelerations of the first state must agree
    a = np.array(subprocess.run(base + ["0"], check=True, capture_output=True, text=True).stdout.split(), float)
    ref = peers.pinocchio_forward(robot, pm, *st[0])
    nj = robot.n_j
    if np.linalg.norm(a[:nj] - ref[:nj]) > 1e-8 * np.linalg.norm(ref[:nj]):
        raise RuntimeError(f"the Pinocchio harness disagrees with the Python model of {robot.desc.name}")
    cmd = base + [str(calls)]
    if shutil.which("taskset"):
        cmd = ["taskset", "-c", "1", *cmd]
    return [float(v) for v in subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.split()]


def _malloc_counter(tmp: Path) -> Path:
    so = tmp / "malloc_count.so"
    subprocess.run(["cc", "-O2", "-shared", "-fPIC", str(Path(__file__).parent / "bench" / "malloc_count.c"),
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
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "pytests"))
    from conftest import random_inputs, random_state  # the tests' own generator

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q, qd = random_state(robot, rng)
        out.append((q, qd, random_inputs(robot, rng)))
    return out


def run(out="docs/benchmarks.md", calls=20000, cases=CASES, quiet=False):
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        mj = _mujoco_harness(tmp)
        ph = _pinocchio_harness(tmp)
        counter = _malloc_counter(tmp)
        for name, n_ek in cases:
            desc = _description.load(name).with_elastic_dof(n_ek)
            robot = Robot(desc)
            ours_exe = timing.build_harness(desc, tmp / f"h_{desc.name}")
            ours = timing.run(desc=desc, calls=calls, quiet=True, exe=ours_exe)
            st = _states(robot)
            xml = tmp / f"{desc.name}.xml"
            xml.write_text(peers.mjcf(desc))
            buf = []
            for q, qd, tau in st:
                x = np.array(q[robot.n_j:], float)
                v = np.array(qd[robot.n_j:], float)
                qv = np.array(qd[:robot.n_j], float)
                if desc.platform is not None and desc.platform.type == "free":
                    R = peers._quat_R(*x[3:7])
                    v = np.concatenate([v[:3], R.T @ v[3:]])
                buf.append(np.concatenate([q, qv, v, [tau[list(robot.idx_ae).index(g)] for g in robot.idx_a]]))
            np.array(buf).astype("<f8").tofile(tmp / "states.bin")
            cmd = [str(mj), str(xml), str(tmp / "states.bin"), str(len(buf)), str(calls)]
            if shutil.which("taskset"):
                cmd = ["taskset", "-c", "1", *cmd]
            med, lo, hi = (float(v) for v in subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.split())
            pmed, plo, phi = _pin(ph, robot, tmp, st, max(200, calls // 10))
            # heap calls and instructions per call (valgrind callgrind: repeatable)
            counts = {}
            for m, idx in (("scdd", 0), ("lda", 2), ("kkt", 3)):
                counts[m] = _per_call(lambda n, i=idx: [str(ours_exe), str(n), "0", str(i)], 20, 60, tmp, counter)
            counts["mujoco_forward"] = _per_call(lambda n: [str(mj), str(xml), str(tmp / "states.bin"), str(len(buf)), str(n)],
                                                 20, 60, tmp, counter)
            counts["pinocchio_constraint_dynamics"] = _per_call(
                lambda n: [str(ph), str(tmp / "spec.txt"), str(tmp / "pin_states.bin"), str(len(st)), str(n)], 20, 60, tmp, counter)
            r = dict(robot=name, n_ek=n_ek, **{m: ours[m]["ns_median"] for m in ours}, mujoco_forward=med,
                     mujoco_min=lo, mujoco_max=hi, pinocchio_constraint_dynamics=pmed, pinocchio_min=plo,
                     pinocchio_max=phi, heap_per_call={k: v[0] for k, v in counts.items()},
                     instructions={k: v[1] for k, v in counts.items()})
            rows.append(r)
            if not quiet:
                print(f"{name} n_ek={n_ek}: scdd {r['scdd']:.0f} ns, lda {r['lda']:.0f}, kkt {r['kkt']:.0f}, "
                      f"mj_forward {med:.0f} (x{med / r['scdd']:.1f}), constraintDynamics {pmed:.0f} "
                      f"(x{pmed / r['scdd']:.1f})")
    md = ["# Benchmark: generated SCDD against Pinocchio and MuJoCo", "",
          f"`scdd bench` on {machine()}; ns per call, median of 15 repeats, pinned to one core (taskset). "
          f"scdd: the generated `forward` ({calls} calls of a state near home); MuJoCo: `mj_forward` on the "
          f"model of `scdd export` ({calls} calls over 32 random states near home; soft constraints); "
          f"Pinocchio: `constraintDynamics` (C++ harness on the model of `scdd.peers.pinocchio_model`, "
          f"{max(200, calls // 10)} calls over the same states, proximal settings mu 1e-14, its accelerations "
          "checked against the Python model first).", "",
          "| robot | n_ek | SCDD | chapter loop (k=0) | L-D'A | KKT | Pinocchio constraintDynamics | MuJoCo mj_forward | Pinocchio / SCDD | MuJoCo / SCDD |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['robot']} | {r['n_ek']} | {r['scdd']:.0f} | {r['scdd_paper']:.0f} | {r['lda']:.0f} | "
                  f"{r['kkt']:.0f} | {r['pinocchio_constraint_dynamics']:.0f} | {r['mujoco_forward']:.0f} | "
                  f"{r['pinocchio_constraint_dynamics'] / r['scdd']:.1f} | {r['mujoco_forward'] / r['scdd']:.1f} |")
    md += ["", "Heap calls (malloc, calloc, realloc) and instructions (valgrind callgrind) per call, from two "
           "runs of each harness with different call counts (setup cancels):", "",
           "| robot | n_ek | heap SCDD / L-D'A / KKT | heap Pinocchio | heap MuJoCo | instructions SCDD | L-D'A | KKT | Pinocchio | MuJoCo |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        h, i = r["heap_per_call"], r["instructions"]
        fi = lambda v: f"{v:.0f}" if v is not None else "-"  # noqa: E731
        md.append(f"| {r['robot']} | {r['n_ek']} | {h['scdd']:.1f} / {h['lda']:.1f} / {h['kkt']:.1f} | "
                  f"{h['pinocchio_constraint_dynamics']:.1f} | {h['mujoco_forward']:.1f} | {fi(i['scdd'])} | {fi(i['lda'])} | "
                  f"{fi(i['kkt'])} | {fi(i['pinocchio_constraint_dynamics'])} | {fi(i['mujoco_forward'])} |")
    if out:
        Path(out).write_text("\n".join(md) + "\n")
        Path(out).with_suffix(".json").write_text(json.dumps(dict(machine=machine(), cases=rows), indent=1))
    return rows
