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


# Functions over 80 lines that are still to be split (their modules were being changed by other
# work when the rest were split). This list must only shrink: a function leaves it when it is
# split, and none joins it (split the new one along the steps it narrates instead).
LONG_FUNCTIONS_ALLOWED = set()
MAX_FUNCTION_LINES = 80  # def line to last line, docstring included


def long_functions(package=REPO / "tools" / "scdd", limit=MAX_FUNCTION_LINES):
    """{"module.function" (nested names dotted, e.g. "importer._MjState.chain"): its lines} of every
    function of the package's modules longer than ``limit`` lines."""
    import ast

    found = {}

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}.{child.name}"
                if not isinstance(child, ast.ClassDef):
                    n = child.end_lineno - child.lineno + 1
                    if n > limit:
                        found[name] = n
                visit(child, name)

    for path in sorted(package.rglob("*.py")):
        module = ".".join(path.relative_to(package).with_suffix("").parts)
        visit(ast.parse(path.read_text(), str(path)), module)
    return found


def test_long_functions_finds_what_is_long(tmp_path):
    """The counter itself: a function of 81 lines (a nested one too) is found, one of 80 is not."""
    body = "".join(f"    x{k} = {k}\n" for k in range(79))
    (tmp_path / "m.py").write_text(f"def short():\n{body}\n\nclass C:\n    def long(self):\n"
                                   + "".join(f"        x{k} = {k}\n" for k in range(80))
                                   + f"\n\ndef outer():\n    def inner():\n{body.replace('    ', '        ')}"
                                   "        return 0\n    return inner\n")
    assert long_functions(tmp_path) == {"m.C.long": 81, "m.outer": 83, "m.outer.inner": 81}


def test_no_function_over_80_lines():
    found = long_functions()
    new = {k: v for k, v in found.items() if k not in LONG_FUNCTIONS_ALLOWED}
    assert not new, f"functions over {MAX_FUNCTION_LINES} lines (split them along their steps): {new}"
    stale = sorted(LONG_FUNCTIONS_ALLOWED - set(found))
    assert not stale, f"no longer over {MAX_FUNCTION_LINES} lines: remove {stale} from LONG_FUNCTIONS_ALLOWED"
