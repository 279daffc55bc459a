"""The generator writes C one way: Jinja2 templates in generator/templates/ (scdd.generator.templating).

- a name missing from a template's context fails the generation, naming the template and the name
  (StrictUndefined), instead of leaving a hole in the C;
- no module of the package holds C in a string beyond one line (the rule below);
- every template file is used, and every template the package names exists;
- the batch blocks are built from the generator's data: chains that share one kernel get the stub
  (the blocks read the tape of a kernel of its own), and the file compiles.
"""
from __future__ import annotations

import ast
import re
import subprocess

import pytest

from scdd.generator import codegen, templating
from scdd.model import description as D
from scdd.resources import INCLUDE, PACKAGE, TEMPLATES


def test_a_name_missing_from_the_context_fails_the_generation(monkeypatch, tmp_path):
    real = codegen.context

    def without_first_input(*a, **k):
        ctx = real(*a, **k)
        del ctx["FIRST_IN"]  # the first input slot: the header's doc and the example read it
        return ctx

    monkeypatch.setattr(codegen, "context", without_first_input)
    with pytest.raises(templating.TemplateContextError, match=r"template header\.h\.j2: 'FIRST_IN' is undefined"):
        codegen.generate(D.load("five_bar"), tmp_path / "gen")
    assert not (tmp_path / "gen").exists()  # every file is rendered before any is written


def test_render_names_a_missing_template():
    with pytest.raises(templating.TemplateContextError, match=r"no_such\.c\.j2"):
        templating.render("no_such.c.j2", {})


# ---- no C in Python strings ---------------------------------------------------------------
# The rule: a string literal (an f-string's literal parts joined; docstrings excepted) whose text
# has two or more lines and holds a statement and a block (";" and "{"), or two statements (two
# ";"), or a preprocessor line, is C written in Python. One statement (wrapped over lines or not),
# one expression, and statement lists built line by line (the tape's bodies, one item a line) pass.
# loop/hil.py is excepted: its literal is the LCM message definition (lcm-gen's input language, not C)
# of the simulated loop, another module's business.
EXCEPT = {"loop/hil.py"}


def _c_literals(source: str):
    tree = ast.parse(source)
    docs = {id(n.body[0].value) for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and n.body
            and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    parts = {id(v) for n in ast.walk(tree) if isinstance(n, ast.JoinedStr) for v in n.values}
    for n in ast.walk(tree):
        if isinstance(n, ast.JoinedStr):
            text = "".join(v.value for v in n.values if isinstance(v, ast.Constant))
        elif isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs | parts:
            text = n.value
        else:
            continue
        lines = text.strip("\n").split("\n")
        if len(lines) >= 2 and (";" in text and "{" in text or text.count(";") >= 2
                                or any(ln.lstrip().startswith(("#include", "#define", "#if")) for ln in lines)):
            yield n.lineno, text.strip()[:60]


def test_the_rule_finds_c_in_a_string():
    sample = ('X = 1\nBODY = f"""static int f(void)\n{{\n    return {X};\n}}\n"""\nONE = "x[0] = 1; {"\n'
              'TWO = "a = 1;\\n    b = 2;"\nINC = "#include \\"x.h\\"\\nint y"\nCALL = "f(a,\\n  b);"\n')
    assert [ln for ln, _ in _c_literals(sample)] == [2, 8, 9]  # BODY, TWO, INC; not ONE, CALL


def test_no_module_writes_c_in_a_string():
    modules = {f.relative_to(PACKAGE).as_posix(): f for f in sorted(PACKAGE.rglob("*.py"))}
    assert "generator/codegen.py" in modules and EXCEPT <= set(modules)  # the scan sees the subpackages
    found = [f"{name}:{ln}: {text!r}" for name, f in modules.items() if name not in EXCEPT
             for ln, text in _c_literals(f.read_text())]
    assert not found, "C in Python strings (write it in a template under generator/templates/):\n" + "\n".join(found)


# ---- every template used --------------------------------------------------------------------
REF = re.compile(r"""\{%-?\s*(?:include|import|from)\s+["']([^"']+)["']""")


def test_every_template_is_used_and_every_named_one_exists():
    files = {f.name for f in TEMPLATES.iterdir() if f.is_file()}
    named = set()
    for f in PACKAGE.rglob("*.py"):
        named |= set(re.findall(r"""["']([\w.]+\.j2)["']""", f.read_text()))
    assert named, "no module renders a template"
    assert named <= files, f"named but missing: {sorted(named - files)}"
    seen, todo = set(), list(named)
    while todo:  # what the rendered templates include or import
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        todo += REF.findall((TEMPLATES / name).read_text())
    assert seen <= files, f"included but missing: {sorted(seen - files)}"
    assert files == seen, f"template files nothing renders or includes: {sorted(files - seen)}"


def test_batch_blocks_of_chains_sharing_a_kernel_are_the_stub_and_compile(tmp_path):
    """share_min=1: both FIVE-BAR chains are thin wrappers around one class kernel. The blocks take
    the tape of a chain's own kernel; for a shared one they are the stub (the earlier regex over the
    emitted C copied the wrapper's body, a call of the class kernel, into code that did not
    compile)."""
    gen = tmp_path / "gen"
    codegen.generate(D.load("five_bar"), gen, share_min=1, batch_blocks=True)
    text = (gen / "five_bar.c").read_text()
    assert "five_bar_class0_dynamics(" in (gen / "five_bar_kernels.c").read_text()
    assert "_x4(" not in text and "not for this robot" in text
    r = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-fsyntax-only", f"-I{INCLUDE}", f"-I{gen}",
                        str(gen / "five_bar.c")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
