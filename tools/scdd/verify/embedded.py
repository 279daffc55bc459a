"""Embedded-rule checks of the C library and a robot's generated code (no heap, no stdio, no
VLAs, no recursion, warnings as errors): compile every file alone, with the project's warnings as
errors, for the host and for a Cortex-M4F in double and float; then read the objects (nm), the
stack-usage files and the call graph. Used by the tests and by `scdd embedded`."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

from ..generator import templating
from ..runtime.build import INCLUDE, LIB_SOURCES, STRICT_FLAGS

CORTEX_M4F = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
# undefined symbols that break the rules: the heap, stdio, process exit
FORBIDDEN = re.compile(r"^(malloc|calloc|realloc|free|aligned_alloc|posix_memalign|alloca|"
                       r"printf|fprintf|sprintf|snprintf|vprintf|vfprintf|puts|fputs|putchar|fputc|"
                       r"fopen|fclose|fwrite|fread|fflush|perror|exit|abort|_exit|stdout|stderr|stdin|"
                       r"__.*printf.*|_impure_ptr)$")


def compile_objects(gen_dir: Path, out: Path, cc="cc", target=(), use_float=False, extra=()):
    """Compile lib/*.c and the generated folder, one object per file, into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    flags = [*STRICT_FLAGS, "-O2", *target, f"-I{INCLUDE}", f"-I{gen_dir}", "-fstack-usage",
             "-fcallgraph-info=su", *extra]
    if use_float:
        flags += ["-DSCDD_USE_FLOAT", "-Wdouble-promotion"]
    objs = []
    for src in LIB_SOURCES + sorted(Path(gen_dir).glob("*.c")):
        obj = out / (src.stem + ".o")
        r = subprocess.run([cc, *flags, "-c", str(src), "-o", str(obj)], capture_output=True, text=True,
                           cwd=out)
        if r.returncode != 0:
            raise RuntimeError(f"{cc} failed on {src.name}:\n{r.stderr[-3000:]}")
        objs.append(obj)
    return objs


def undefined_symbols(objs, nm="nm"):
    out = {}
    for o in objs:
        r = subprocess.run([nm, "-u", str(o)], capture_output=True, text=True, check=True)
        out[o.name] = [ln.split()[-1] for ln in r.stdout.splitlines() if ln.strip()]
    return out


def forbidden_symbols(objs, nm="nm"):
    return {o: [s for s in syms if FORBIDDEN.match(s)] for o, syms in undefined_symbols(objs, nm).items()
            if any(FORBIDDEN.match(s) for s in syms)}


def stack_usage(out: Path):
    """{function: (bytes, qualifier)} from the .su files."""
    res = {}
    for su in out.glob("*.su"):
        for ln in su.read_text().splitlines():
            loc, size, qual = ln.rsplit("\t", 2)
            res[loc.rsplit(":", 1)[-1]] = (int(size), qual)
    return res


def call_graph(out: Path):
    """{caller: {callees}} from the .ci files (function names without file prefixes)."""
    g = {}
    pat = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
    for ci in out.glob("*.ci"):
        for a, b in pat.findall(ci.read_text()):
            g.setdefault(a.rsplit(":", 1)[-1], set()).add(b.rsplit(":", 1)[-1])
    return g


def find_cycle(g):
    """A call cycle (recursion) as a list of names, or None. Iterative DFS."""
    color = {}
    for root in g:
        if color.get(root):
            continue
        stack = [(root, iter(g.get(root, ())))]
        path = [root]
        color[root] = 1
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                stack.pop()
                path.pop()
                color[node] = 2
                continue
            if color.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if not color.get(nxt):
                color[nxt] = 1
                path.append(nxt)
                stack.append((nxt, iter(g.get(nxt, ()))))
    return None


def worst_stack(g, su, entry):
    """Deepest stack from ``entry`` through the (acyclic) call graph: own frames summed along the
    worst path; library functions outside the project (libm) count 0."""
    memo = {}
    order = [(entry, False)]
    while order:
        f, done = order.pop()
        if f in memo:
            continue
        kids = [k for k in g.get(f, ()) if k not in memo]
        if not done and kids:
            order.append((f, True))
            order.extend((k, False) for k in kids)
            continue
        memo[f] = su.get(f, (0, ""))[0] + max((memo.get(k, 0) for k in g.get(f, ())), default=0)
    return memo[entry]


def code_size(objs, size="size"):
    r = subprocess.run([size, "-t", *map(str, objs)], capture_output=True, text=True, check=True)
    text, data, bss = (int(x) for x in r.stdout.strip().splitlines()[-1].split()[:3])
    return dict(text=text, data=data, bss=bss)


def have_cross():
    return shutil.which("arm-none-eabi-gcc") is not None


ENTRIES = ("forward", "step", "simulate", "inverse", "jacobian", "assemble")


def data_size(gen_dir: Path, prefix: str, out: Path, use_float=False) -> int:
    """sizeof(<prefix>_data) on the Cortex-M4F: a probe object whose bss is one such struct."""
    out.mkdir(parents=True, exist_ok=True)
    probe = out / "data_probe.c"
    probe.write_text(templating.render("data_probe.c.j2", dict(P=prefix)))
    obj = out / "data_probe.o"
    flags = [*CORTEX_M4F, "-O2", f"-I{INCLUDE}", f"-I{gen_dir}", *(["-DSCDD_USE_FLOAT"] if use_float else [])]
    subprocess.run(["arm-none-eabi-gcc", *flags, "-fno-common", "-c", str(probe), "-o", str(obj)], check=True,
                   capture_output=True)
    return code_size([obj], "arm-none-eabi-size")["bss"]


CONFIGURATIONS = {"all": None, "scdd": ("scdd",)}  # "all" first: report()'s rule checks use it


def report(desc) -> dict:
    """Cortex-M4F figures of one robot in double and float: code/data/bss bytes of lib/ plus the
    generated folder (arm-none-eabi-size), rule violations, and the worst stack use of each entry
    point (static frames from -fstack-usage summed along the call graph); under "configurations"
    the code and sizeof(<robot>_data) of each configuration (all methods, `--methods scdd`)."""
    import tempfile

    from ..generator import codegen

    res = {"configurations": {}}
    with tempfile.TemporaryDirectory() as tmp:
        # the first configuration (all methods) is also the one the rule checks and stacks are of
        for label, methods in CONFIGURATIONS.items():
            gen = Path(tmp) / f"gen_{label}"
            codegen.generate(desc, gen, methods=methods)
            cfg = {}
            for prec in ("double", "float"):
                out = Path(tmp) / f"{label}_{prec}"
                objs = compile_objects(gen, out, cc="arm-none-eabi-gcc", target=CORTEX_M4F, use_float=prec == "float")
                size = code_size(objs, "arm-none-eabi-size")
                cfg[prec] = dict(code=size["text"], data_struct=data_size(gen, desc.name, out, prec == "float"))
                if methods is None:
                    su = stack_usage(out)
                    g = call_graph(out)
                    res[prec] = dict(**size,
                                     forbidden={o.name: v for o, v in forbidden_symbols(objs, "arm-none-eabi-nm").items()},
                                     recursion=find_cycle(g),
                                     stack={e: worst_stack(g, su, f"{desc.name}_{e}") for e in ENTRIES})
            res["configurations"][label] = dict(methods=list(codegen.check_methods(methods)), **cfg)
    return res
