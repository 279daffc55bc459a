"""The repository's top level is the one the project was specified with (a plain-C library with a
Python test harness): CMakeLists.txt, lib/, include/, firmware_sim/, pytests/, tools/, README.md.
The C lives there and only there (the package finds it; the wheel maps it into scdd/_csrc/)."""
from pathlib import Path

from scdd import resources

REPO = Path(__file__).resolve().parents[1]
SPECIFIED = ["CMakeLists.txt", "lib", "include", "firmware_sim", "pytests", "tools", "README.md"]


def test_top_level_is_as_specified():
    missing = [n for n in SPECIFIED if not (REPO / n).exists()]
    assert not missing, missing
    assert sorted(p.name for p in (REPO / "lib").glob("*.c")) == ["scdd_core.c", "scdd_linalg.c"]
    assert (REPO / "include" / "scdd" / "scdd.h").is_file()
    assert {"plant.c", "controller.c"} <= {p.name for p in (REPO / "firmware_sim").iterdir()}
    assert (REPO / "pytests" / "c" / "test_linalg.c").is_file()
    # no second copy of the C inside the package
    pkg = REPO / "tools" / "scdd"
    assert not [n for n in ("lib", "include", "firmware_sim", "target", "_csrc") if (pkg / n).exists()]


def test_the_checkout_reads_its_own_c():
    """Run from the checkout (an editable install), the package reads the top-level C, not a copy."""
    assert resources.C_ROOT == REPO
    assert resources.LIB_SOURCES == sorted((REPO / "lib").glob("*.c"))
    assert resources.TARGET == REPO / "firmware_sim" / "target"
