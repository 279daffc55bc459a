"""Where scdd finds its C sources and data, and where it writes its build cache.

Every module takes these paths from here. The C lives at the repository's top level, beside the
generator package (``tools/scdd``):

    include/scdd/        the public C API (scdd.h)       lib/              the C core (*.c)
    firmware_sim/        the simulated real-time loop     firmware_sim/target/  the emulated Cortex-M4F
    pytests/c/           the core's C test

An installed package (``pip install``, or CMake's install into share/scdd/tools) carries the same
folders in ``scdd/_csrc/`` (the wheel maps them there; see pyproject.toml). An editable install
reads the checkout's own files. Inside the package: model/robots/ (the reference robots),
generator/templates/ (the generator's templates), bench/harness/ (benchmark harnesses),
verify/fuzz/ (fuzz drivers).

Builds are cached outside the package and the current folder (see ``cache_root``).
"""
from __future__ import annotations

import os
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def _c_root() -> Path:
    """The folder that holds lib/, include/, firmware_sim/ and pytests/c/: the checkout's top level
    when the package runs from it, else the copy inside the installed package."""
    checkout = PACKAGE.parent.parent
    if (checkout / "lib" / "scdd_core.c").is_file() and (checkout / "include" / "scdd" / "scdd.h").is_file():
        return checkout
    return PACKAGE / "_csrc"


C_ROOT = _c_root()
INCLUDE = C_ROOT / "include"
LIB = C_ROOT / "lib"
LIB_SOURCES = sorted(LIB.glob("*.c"))
FIRMWARE_SIM = C_ROOT / "firmware_sim"
TARGET = FIRMWARE_SIM / "target"
C_TESTS = C_ROOT / "pytests" / "c"
ROBOTS = PACKAGE / "model" / "robots"
TEMPLATES = PACKAGE / "generator" / "templates"
BENCH = PACKAGE / "bench" / "harness"
FUZZ = PACKAGE / "verify" / "fuzz"
# the folder that holds the package (for PYTHONPATH of child processes)
PYTHONPATH_ROOT = PACKAGE.parent


def cache_root() -> Path:
    """The build cache: ``$SCDD_CACHE`` if set, else ``$XDG_CACHE_HOME/scdd``, else
    ``~/.cache/scdd``. Safe to delete at any time (rebuilt on demand)."""
    env = os.environ.get("SCDD_CACHE")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg and Path(xdg).is_absolute():  # the XDG spec: a relative value is ignored
        return Path(xdg) / "scdd"
    return Path.home() / ".cache" / "scdd"


def cache_dir(kind: str) -> Path:
    """A sub-folder of the cache: "py" (the shared libraries of ``scdd.load``), "hil" (the
    real-time loop's programs), "bench" (benchmark harnesses). ``$SCDD_BUILD_DIR`` overrides
    the "py" folder alone."""
    if kind == "py" and os.environ.get("SCDD_BUILD_DIR"):
        return Path(os.environ["SCDD_BUILD_DIR"]).expanduser()
    return cache_root() / kind
