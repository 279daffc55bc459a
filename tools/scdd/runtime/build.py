"""Generate a robot's C and compile it into a shared library for the Python side (cached)."""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
from pathlib import Path

from ..errors import BuildError  # noqa: F401 (raised here)
from ..generator import codegen
from ..model.description import Description

from ..resources import INCLUDE, LIB_SOURCES, cache_dir

# the flags of the embedded rules (C99, warnings as errors, no VLAs); -O2 for the host library
WARN_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wvla", "-Wshadow"]
# what the core and every generated file must also pass, in both precisions (harnesses and tests
# need only WARN_FLAGS)
STRICT_FLAGS = [*WARN_FLAGS, "-Wconversion", "-Wdouble-promotion", "-Wundef", "-Wmissing-prototypes"]
# the host release build of the generated product (its Makefile and CMakeLists use the same):
# -O3, and libm's functions not setting errno (the library never reads it; sqrt then is one
# instruction instead of a test and a call on a negative argument). Results are unchanged: no
# fast-math, and ISO C mode keeps products and sums apart (no contraction into FMA).
HOST_OPT = ["-O3", "-fno-math-errno"]


def build_root() -> Path:
    """The cache of built libraries (resources.cache_dir: $SCDD_BUILD_DIR, else $SCDD_CACHE/py,
    else $XDG_CACHE_HOME/scdd/py, else ~/.cache/scdd/py)."""
    return cache_dir("py")


REALS = ("double", "float")


def _hash_core(h) -> None:
    """The core's sources and public headers into the hash ``h`` (every build links them)."""
    for f in LIB_SOURCES + sorted(INCLUDE.rglob("*.h")):
        h.update(f.read_bytes())


def _key(desc: Description, real: str = "double", defines=(), methods=None,
         share_min: int = codegen.SHARE_MIN_CHAINS, articulated_min: int | None = None) -> str:
    h = hashlib.sha256()
    h.update(repr(desc).encode())
    h.update(real.encode())
    h.update(repr(sorted(defines)).encode())
    h.update(repr(codegen.check_methods(methods)).encode())
    h.update(str(share_min).encode())
    if articulated_min is not None:
        h.update(f"articulated_min={int(articulated_min)}".encode())
    h.update(codegen.generator_fingerprint().encode())
    _hash_core(h)
    return h.hexdigest()[:16]


def build(desc: Description, root: Path | None = None, real: str = "double",
          defines=(), methods=None, share_min: int = codegen.SHARE_MIN_CHAINS,
          articulated_min: int | None = None) -> tuple[Path, Path]:
    """Return (shared library, generated folder) for this description, building if needed.
    ``real``: "double", or "float" (the single-precision build a Cortex-M4F runs, -DSCDD_USE_FLOAT);
    ``defines``: extra preprocessor macros (measurements only, e.g. SCDD_NO_COMPENSATED_SUM);
    ``methods``: the direct-dynamics methods to generate (default all); ``share_min``,
    ``articulated_min``: see codegen.generate."""
    if real not in REALS:
        raise ValueError(f"real must be one of {', '.join(REALS)}, got {real!r}")
    root = Path(root) if root else build_root()
    out = root / f"{desc.name}-{_key(desc, real, defines, methods, share_min, articulated_min)}"
    so = out / f"libscdd_{desc.name}.so"
    gen = out / "gen"
    if so.is_file():
        return so, gen
    tmp = out.with_name(out.name + f".tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    # the Python library runs forward over many states: the block form of SCDD (scdd.generator.soa)
    codegen.generate(desc, tmp / "gen", methods=methods, share_min=share_min, batch_blocks=True,
                     articulated_min=articulated_min, coriolis=True)
    cc = os.environ.get("CC", "cc")
    srcs = [str(p) for p in sorted((tmp / "gen").glob("*.c"))] + [str(p) for p in LIB_SOURCES]
    cmd = [cc, *STRICT_FLAGS, "-O2", "-fPIC", "-shared",
           *(["-DSCDD_USE_FLOAT", "-Wdouble-promotion"] if real == "float" else []),
           *(f"-D{m}" for m in defines), f"-I{INCLUDE}", f"-I{tmp / 'gen'}", *srcs,
           "-o", str(tmp / so.name), "-lm"]
    shared = root / "by-code" / f"{desc.name}-{_code_key(desc.name, tmp / 'gen', cmd)}.so" if real == "double" else None
    if not (shared and _link(shared, tmp / so.name)):
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise BuildError(f"compiling the generated code of {desc.source} failed:\n{r.stderr[-4000:]}")
        if shared:
            shared.parent.mkdir(parents=True, exist_ok=True)
            _link(tmp / so.name, shared)
    try:
        tmp.rename(out)
    except OSError:  # built concurrently by another process: use theirs
        shutil.rmtree(tmp, ignore_errors=True)
    return so, gen


# Descriptions that differ only in parameter values (a fitted payload, a drawn friction, a stiffness
# factor) generate the same C but for the initializer of <robot>_defaults: the parameters are read
# from the params struct at run time (schema.PARAMS), only their structural zeros fold into the
# code. Such builds share one compiled library, keyed by the generated files with that initializer
# left out and the compile command; the Python side sets every parameter from its own description
# (Robot.reset). Double builds only: a float build's defaults are float literals, which a double
# value rounded to float may not equal in the last bit.
def _code_key(name: str, gen: Path, cmd) -> str:
    h = hashlib.sha256()
    for f in sorted(p for p in gen.rglob("*") if p.is_file()):
        text = f.read_bytes()
        if f.parent == gen and f.name == f"{name}.c":
            text = _DEFAULTS_INIT(name).sub(b"\\1\\2", text, count=1)
        if f.parent == gen and f.name in (f"{name}.h", "manifest.json"):
            # the description's hash (a macro nothing compiles, and the manifest's copy) differs too
            text = re.sub(rb'(_DESCRIPTION_HASH "|"description_hash": ")[0-9a-f]+"', rb'\1"', text)
        h.update(f.relative_to(gen).as_posix().encode() + b"\0" + text + b"\0")
    for a in cmd:
        # the temporary folder's name is no part of what is compiled
        h.update(a.replace(str(gen.parent), "@").encode() + b"\0")
    _hash_core(h)
    return h.hexdigest()[:24]


def _DEFAULTS_INIT(name: str):
    import re

    n = re.escape(name.encode())
    return re.compile(rb"(\nconst " + n + rb"_params " + n + rb"_defaults = \{\n).*?(\n\};\n)", re.S)


def _link(src: Path, dst: Path) -> bool:
    """dst as a hard link of src (a copy where links are refused); False when src is missing or
    dst exists (built concurrently: theirs is the same)."""
    if not src.is_file():
        return False
    try:
        os.link(src, dst)
    except FileExistsError:
        return False
    except OSError:
        tmp = dst.with_name(dst.name + f".tmp{os.getpid()}")
        shutil.copy2(src, tmp)
        os.replace(tmp, dst)
    return True
