"""`scdd bench`: ns per direct-dynamics call of the generated code against MuJoCo's mj_forward,
all in one run, on one core. (The Pinocchio C++ harness, heap counts and instruction counts are
not here yet.)"""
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
        for name, n_ek in cases:
            desc = _description.load(name).with_elastic_dof(n_ek)
            robot = Robot(desc)
            ours = timing.run(desc=desc, calls=calls, quiet=True)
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
            r = dict(robot=name, n_ek=n_ek, **{m: ours[m]["ns_median"] for m in ours}, mujoco_forward=med,
                     mujoco_min=lo, mujoco_max=hi)
            rows.append(r)
            if not quiet:
                print(f"{name} n_ek={n_ek}: scdd {r['scdd']:.0f} ns, lda {r['lda']:.0f}, kkt {r['kkt']:.0f}, "
                      f"mj_forward {med:.0f} (x{med / r['scdd']:.1f})")
    md = ["# Benchmark: generated SCDD against MuJoCo", "",
          f"`scdd bench` on {machine()}; ns per call, median of 15 repeats of {calls} calls, pinned to one core. "
          "MuJoCo: `mj_forward` on the model of `scdd export` (its soft constraints, the same states' region "
          "near home). Pinocchio's C++ harness, heap counts and instruction counts are still to come.", "",
          "| robot | n_ek | SCDD | chapter loop (k=0) | L-D'A | KKT | MuJoCo mj_forward | MuJoCo / SCDD |",
          "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['robot']} | {r['n_ek']} | {r['scdd']:.0f} | {r['scdd_paper']:.0f} | {r['lda']:.0f} | "
                  f"{r['kkt']:.0f} | {r['mujoco_forward']:.0f} | {r['mujoco_forward'] / r['scdd']:.1f} |")
    if out:
        Path(out).write_text("\n".join(md) + "\n")
        Path(out).with_suffix(".json").write_text(json.dumps(dict(machine=machine(), cases=rows), indent=1))
    return rows
