"""`scdd timing ROBOT`: a quick ns-per-call figure of each direct-dynamics method, from a small C
harness compiled against the generated code (the product's host flags, build.HOST_OPT; one core). The full benchmark against peers
is a separate command."""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from ..generator import codegen, templating
from .. import vocabulary
from ..model import description as _description
from ..runtime.build import HOST_OPT, INCLUDE, LIB_SOURCES
from ..resources import BENCH



def harness_source(desc) -> str:
    """C of the timing harness of a robot (timing_harness.c.j2): ns per forward call of each method."""
    names = "{" + ", ".join(f'"{m}"' for m in vocabulary.METHOD_NAMES) + "}"  # scdd_method order
    return templating.render("timing_harness.c.j2", dict(P=desc.name, U=desc.name.upper(), names=names))


def build_harness(desc, folder: Path, articulated_min=None) -> Path:
    """The timing harness of a robot, compiled into folder (kept for the benchmark's counts);
    ``articulated_min``: as for codegen.generate (None: the generator's choice of chain forms)."""
    folder = Path(folder)
    codegen.generate(desc, folder / "gen", articulated_min=articulated_min)
    (folder / "harness.c").write_text(harness_source(desc))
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
