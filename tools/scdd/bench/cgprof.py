"""Where the instructions of one `<robot>_forward` call go: a callgrind profile by source line,
mapped to the C function that the line belongs to (also when the compiler inlined it, which at
-O3 it does for nearly everything), and those functions grouped by what they do.

The harness is built with -g (which does not change the generated code); callgrind writes the
instructions of every source line (`--compress-strings=no --compress-pos=no`: plain file names
and line numbers). Two runs with different call counts give the per-call figure by difference,
so that setup and the harness's start cancel.
"""
from __future__ import annotations

import re
import subprocess
from collections import defaultdict
from pathlib import Path

# what a function does, by its name (the first pattern that matches; names without the robot prefix)
GROUPS = [
    ("sin/cos", r"^scdd_+sincos"),
    ("kernels", r"^chain\d+_|^class\d+_|^platform_"),
    ("factorizations", r"^scdd_fx_chol\d*$|^scdd_chol$|^scdd_ldlt|^scdd_lu$|^_passive_lu$"),
    ("reduction and back-substitution", r"^scdd_fx_(reduce|back|fwd|bwd)|^scdd_gen_|^scdd_chol_solve$|"
                                        r"^scdd_back_substitute$|^_tip_forces$"),
    ("coupling and closure", r"^scdd_coupling_solve$|^scdd_fx_block_|^_gamma$|^_closure_from_tips$|^_tau_tree$|^_platform_|"
                             r"^_adot_qd$|^_coupling|^scdd_baumgarte"),
    ("checks", r"^_check$|^_check_state$|^scdd_fx_finite|^scdd_all_finite$|^scdd_finite_n$"),
    ("harness", r"^main$|^now_ns$"),
]
GROUP_ORDER = [g for g, _ in GROUPS] + ["dispatch and glue", "libm", "other"]

_DEF = re.compile(r"^(?!\s)(?:static\s+)?(?:inline\s+)?[A-Za-z_][\w\s\*]*?\b([A-Za-z_]\w*)\s*\(")


def functions_of(path: Path):
    """[(first line, last line, name)] of the function definitions of a C file in this project's
    style (the head at column 0, the opening and the closing brace alone at column 0; a
    prototype, which ends in ';' before any brace, is not a definition)."""
    out, name, start, body = [], None, 0, False
    for k, line in enumerate(Path(path).read_text().splitlines(), 1):
        if name is None:
            m = _DEF.match(line)
            if m and not line.startswith(("typedef", "#")):
                name, start, body = m.group(1), k, False
                if line.rstrip().endswith(";"):
                    name = None
        elif not body:
            if line.startswith("{"):
                body = True
            elif line.rstrip().endswith(";"):
                name = None
        elif line.startswith("}"):
            out.append((start, k, name))
            name = None
    return out


def line_costs(callgrind_out: Path):
    """{(object, file, line): instructions} of self cost (the inclusive cost lines after a call
    are left out)."""
    costs = defaultdict(int)
    ob = fl = fi = None
    skip = False
    for raw in Path(callgrind_out).read_text().splitlines():
        if not raw or raw[0] in "#":
            continue
        if raw[0].isdigit():
            if skip:
                skip = False
                continue
            ln, c = raw.split()[:2]
            costs[(ob, fi or fl, int(ln))] += int(c)
            continue
        key, _, val = raw.partition("=")
        if key == "ob":
            ob = val
        elif key == "fl":
            fl, fi = val, None
        elif key in ("fi", "fe"):
            fi = val if val != fl else None
        elif key == "fn":
            fi = None
        elif key == "calls":
            skip = True
    return costs


def breakdown(out_small: Path, out_large: Path, calls: int, sources, prefix: str):
    """Instructions per call by group and by function: the difference of two callgrind runs whose
    call counts differ by ``calls``. ``sources``: the C files whose lines map to functions (the
    generated ones and the core); instructions in libm go to "libm", those of files outside
    ``sources`` to "other"."""
    a, b = line_costs(out_small), line_costs(out_large)
    tables = {str(Path(s).resolve()): functions_of(s) for s in sources}
    by_fn = defaultdict(float)
    for key in set(a) | set(b):
        d = (b.get(key, 0) - a.get(key, 0)) / calls
        if d == 0:
            continue
        ob, f, ln = key
        name = None
        if f is not None:
            for lo, hi, fn in tables.get(str(Path(f).resolve()), ()):
                if lo <= ln <= hi:
                    name = fn
                    break
        if name is None:
            name = "libm" if ob and "libm" in ob else ("harness" if f and f.endswith("harness.c") else "other")
        by_fn[name] += d
    groups = defaultdict(float)
    for fn, v in by_fn.items():
        short = fn[len(prefix) + 1:] if fn.startswith(prefix + "_") else fn
        g = fn if fn in ("libm", "other") else "dispatch and glue"
        for name, pat in GROUPS:
            if re.search(pat, short):
                g = name
                break
        groups[g] += v
    return ({g: round(groups[g], 1) for g in GROUP_ORDER if abs(groups.get(g, 0)) >= 0.05},
            {k: round(v, 1) for k, v in sorted(by_fn.items(), key=lambda kv: -kv[1]) if abs(v) >= 0.05})


def harness_sources(folder: Path):
    """The C files whose lines a timing harness built in ``folder`` (timing.build_harness) executes:
    the generated ones, the core, the inline functions of scdd.h and the harness itself."""
    from ..runtime.build import LIB_SOURCES
    from ..resources import INCLUDE

    folder = Path(folder)
    return [*sorted((folder / "gen").glob("*.c")), *LIB_SOURCES, Path(INCLUDE) / "scdd" / "scdd.h",
            folder / "harness.c"]


def profile(exe: Path, args_of, small: int, large: int, tmp: Path, sources, prefix: str, repeats: int = 15):
    """Run the harness ``exe`` under callgrind with ``args_of(n)`` for n = small and large calls (each
    repeated ``repeats`` times by the harness) and return breakdown(...) per call."""
    outs = []
    for n in (small, large):
        out = Path(tmp) / f"cgprof_{n}.out"
        subprocess.run(["valgrind", "--tool=callgrind", "--compress-strings=no", "--compress-pos=no",
                        f"--callgrind-out-file={out}", str(exe), *args_of(n)], check=True, capture_output=True)
        outs.append(out)
    return breakdown(outs[0], outs[1], repeats * (large - small), sources, prefix)
