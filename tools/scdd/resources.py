"""Where scdd finds what ships inside the package, and where it writes its build cache.

Every module takes these paths from here. The package carries its own data (the same in a
checkout, with ``pip install``, or installed by CMake into share/scdd/tools):

    include/scdd/   the public C API (scdd.h)        lib/          the C core (*.c)
    robots/         the reference robot files         c_templates/  the generator's templates
    firmware_sim/   the simulated real-time loop      target/       the emulated Cortex-M4F's files
    bench/          benchmark harnesses               fuzz/         fuzz drivers and the core's C test

Builds are cached outside the package and the current folder (see ``cache_root``).
"""
from __future__ import annotations

import os
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
INCLUDE = PACKAGE / "include"
LIB = PACKAGE / "lib"
LIB_SOURCES = sorted(LIB.glob("*.c"))
ROBOTS = PACKAGE / "robots"
TEMPLATES = PACKAGE / "c_templates"
FIRMWARE_SIM = PACKAGE / "firmware_sim"
TARGET = PACKAGE / "target"
BENCH = PACKAGE / "bench"
FUZZ = PACKAGE / "fuzz"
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
