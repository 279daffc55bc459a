"""The package's architecture, read from its source: parts that a reader sees as folders, each
importing only the parts below it, no import cycle, one error base class, a pinned public API.

The imports are parsed (ast), not executed: every ``from . import``/``from ..x import`` at any
depth of a module (inside functions too), except under ``if TYPE_CHECKING:``."""
import ast
import inspect
from pathlib import Path

import scdd
from scdd import errors

PACKAGE = Path(scdd.__file__).resolve().parent

# the parts, lowest first: a part may import the top-level modules and the parts before it
LAYERS = ["model", "generator", "runtime", "logs", "analysis", "loop", "verify", "bench"]
TOP_MODULES = {"__init__", "__main__", "cli", "errors", "outputs", "resources", "vocabulary"}
# the top-level modules below every part (cli is above them all)
FOUNDATION = {"errors", "outputs", "resources", "vocabulary"}

PUBLIC = ["ClosureWarning", "DescriptionError", "INTEGRATORS", "METHODS", "ParameterError", "Robot", "ScddError",
          "StatusError", "load", "load_description"]


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(["scdd", *parts])


def imports(root: Path = PACKAGE) -> dict:
    """{module: set of the package's modules (or packages) it imports}."""
    paths = {module_name(p, root): p for p in sorted(root.rglob("*.py"))}
    graph = {}
    for name, path in paths.items():
        tree = ast.parse(path.read_text(), str(path))
        skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                and "TYPE_CHECKING" in ast.unparse(node.test) for n in ast.walk(node)}
        here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        out = set()
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.ImportFrom) and node.level:
                base = ".".join(here[:len(here) - node.level + 1] + ([node.module] if node.module else []))
                for alias in node.names:
                    out.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in paths else base)
            elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "scdd":
                out.add(node.module)
            elif isinstance(node, ast.Import):
                out |= {a.name for a in node.names if a.name.split(".")[0] == "scdd"}
        graph[name] = {m for m in out if m in paths and m != name}
    return graph


def cycles(graph: dict) -> list:
    """The strongly connected components of more than one node (Tarjan, iterative)."""
    index, low, on, stack, found, counter = {}, {}, set(), [], [], [0]
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph.get(start, ()))))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_parser_sees_function_level_imports(tmp_path):
    pkg = tmp_path / "scdd"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "low.py").write_text("def f():\n    from .sub import high\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "high.py").write_text("from .. import low\nfrom typing import TYPE_CHECKING\n"
                                         "if TYPE_CHECKING:\n    from ..other import x\n")
    g = imports(pkg)
    assert g["scdd.low"] == {"scdd.sub.high"} and g["scdd.sub.high"] == {"scdd.low"}
    assert cycles(g) == [["scdd.low", "scdd.sub.high"]]


def test_no_import_cycle():
    assert cycles(imports()) == []


def test_parts_import_only_the_parts_below_them():
    rank = {p: k for k, p in enumerate(LAYERS)}
    upward = []
    for a, targets in imports().items():
        pa = part(a)
        for b in targets:
            pb = part(b)
            if pa == pb or pb in FOUNDATION or b == "scdd":  # the root: __version__ (initialized first anyway)
                continue
            if pa == "cli" or pa == "__main__" and pb == "cli":
                continue
            if pa == "__init__" and pb in ("model", "runtime", "errors"):
                continue  # the public API re-exported
            if pa in FOUNDATION or pa not in rank or pb not in rank or rank[pb] > rank[pa]:
                upward.append(f"{a} -> {b}")
    assert not upward, "imports against the layering " + " < ".join(LAYERS) + ":\n" + "\n".join(sorted(upward))


def test_the_package_is_in_parts():
    subpackages = sorted(p.parent.name for p in PACKAGE.glob("*/__init__.py"))
    assert subpackages == sorted(LAYERS)
    top = {p.stem for p in PACKAGE.glob("*.py")}
    assert top == TOP_MODULES and len(top) <= 8


def test_every_error_derives_from_the_base():
    """Every exception class defined in the package's modules derives from scdd.ScddError, except
    the private control-flow signals named here (never seen by a caller); warnings (ClosureWarning)
    are not errors."""
    import importlib

    signals = {"scdd.analysis.diagnose._Verdict", "scdd.loop.hil._Stop"}
    found, stray = set(), []
    for name in sorted(imports()):
        if name.endswith("__main__"):
            continue
        mod = importlib.import_module(name)
        for cname, cls in inspect.getmembers(mod, inspect.isclass):
            if issubclass(cls, BaseException) and not issubclass(cls, Warning) and cls.__module__ == name:
                found.add(f"{name}.{cname}")
                if not issubclass(cls, errors.ScddError) and f"{name}.{cname}" not in signals:
                    stray.append(f"{name}.{cname}")
    assert not stray, f"errors that do not derive from scdd.ScddError: {stray}"
    assert signals <= found  # the exemptions exist (a renamed one must leave this list)
    assert len([c for c in vars(errors).values() if isinstance(c, type) and issubclass(c, errors.ScddError)]) >= 15


def test_the_public_names():
    """What the README and docs show at the top of the package; a change here is a change of the API."""
    assert sorted(scdd.__all__) == PUBLIC
    assert all(hasattr(scdd, n) for n in PUBLIC)
    assert issubclass(scdd.StatusError, scdd.ScddError) and issubclass(scdd.DescriptionError, scdd.ScddError)
    assert issubclass(scdd.DescriptionError, ValueError) and issubclass(scdd.StatusError, RuntimeError)
    assert inspect.signature(scdd.load).parameters.keys() >= {"robot", "methods"}
