"""scdd as an installed package, outside its checkout: a fresh venv (no system site-packages) with
the pinned core dependencies, `pip install` of the package (not editable), then from a folder
outside the checkout the command line, the standalone generated folder (built with its own
Makefile) and the Python binding on a reference robot and on a robot file of the user's. Every
build lands in the cache folder ($SCDD_CACHE); nothing appears in the checkout (not even files git
ignores) or in the installed package."""
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# the core dependencies of pyproject.toml, at the exact pins of requirements.txt
CORE = ("numpy", "cffi", "pycparser", "tomli_w", "tomlkit", "jinja2", "markupsafe")
# the build backend of pyproject.toml and its dependencies
BACKEND = ("hatchling", "packaging", "pathspec", "pluggy", "trove-classifiers")


def _pins(names=CORE):
    pins = {}
    for ln in (REPO / "requirements.txt").read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9_.-]+)==(\S+)", ln.strip())
        if m:
            pins[m.group(1).lower()] = f"{m.group(1)}=={m.group(2)}"
    return [pins[n] for n in names]


def _run(cmd, **kw):
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert r.returncode == 0, f"{cmd}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r.stdout


def _status(*extra):
    return _run(["git", "-C", REPO, "status", "--porcelain", "--untracked-files=all", *extra])


def _tree(folder: Path):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.skipif(shutil.which("git") is None or not (REPO / ".git").exists(), reason="needs the git checkout")
def test_installed_package_outside_the_checkout(tmp_path):
    before = _status("--ignored")
    venv, work, cache = tmp_path / "venv", tmp_path / "work", tmp_path / "cache"
    _run([sys.executable, "-m", "venv", venv])  # no --system-site-packages
    py = venv / "bin" / "python"
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "SCDD_BUILD_DIR", "SCDD_CACHE", "XDG_CACHE_HOME", "VIRTUAL_ENV", "PYTHONHOME")}
    env.update(PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}", SCDD_CACHE=str(cache),
               PIP_DISABLE_PIP_VERSION_CHECK="1")
    _run([py, "-m", "pip", "install", "-q", *_pins()], env=env)
    # the package itself, from the checkout's root (pyproject.toml, hatchling: the C of the top
    # level goes into the wheel), built without isolation by the pinned backend; the wheel is
    # built in a temporary folder, so the checkout stays as it was (checked below)
    _run([py, "-m", "pip", "install", "-q", *_pins(BACKEND)], env=env)
    _run([py, "-m", "pip", "install", "-q", "--no-build-isolation", "--no-deps", REPO], env=env)
    installed = Path(_run([py, "-c", "import scdd, pathlib; print(pathlib.Path(scdd.__file__).parent)"],
                          env=env, cwd=tmp_path).strip())
    assert installed.is_relative_to(venv), installed
    # the C came along (scdd/_csrc/) and the installed package reads it, not the checkout's
    c_root = _run([py, "-c", "from scdd import resources as r; print(r.C_ROOT)"], env=env, cwd=tmp_path).strip()
    assert Path(c_root) == installed / "_csrc", c_root
    assert (installed / "_csrc" / "lib" / "scdd_core.c").read_bytes() == (REPO / "lib" / "scdd_core.c").read_bytes()
    package_before = _tree(installed)

    work.mkdir()
    from scdd import __version__

    assert _run(["scdd", "--version"], env=env, cwd=work).strip() == f"scdd {__version__}"
    assert _run([py, "-c", "import importlib.metadata as m; print(m.version('scdd'))"], env=env).strip() == __version__

    # the standalone generated folder carries the core and builds with its own Makefile
    _run(["scdd", "gen", "five_bar", "-o", "fw", "--standalone"], env=env, cwd=work)
    assert (work / "fw" / "scdd" / "scdd.h").is_file()
    _run(["make", "-C", "fw", "-j2", "check"], env=env, cwd=work)

    # every module imports in the core install (matplotlib, lcm, Pinocchio, MuJoCo only where used)
    out = _run([py, "-c", textwrap.dedent("""
        import importlib, importlib.util as u, pkgutil, scdd
        for m in pkgutil.walk_packages(scdd.__path__, "scdd."):
            if m.name != "scdd.__main__":  # (runs the command line)
                importlib.import_module(m.name)
        print([n for n in ("matplotlib", "lcm", "pinocchio", "mujoco") if u.find_spec(n)])
        """)], env=env, cwd=work)
    assert out.strip() == "[]", out

    # the binding: a reference robot by name, and a user's robot file
    shutil.copy(installed / "model" / "robots" / "five_bar.toml", work / "my_robot.toml")
    text = (work / "my_robot.toml").read_text()
    (work / "my_robot.toml").write_text(text.replace('name = "five_bar"', 'name = "my_robot"', 1))
    out = _run([py, "-c", textwrap.dedent("""
        import numpy as np, scdd
        for name in ("five_bar", "my_robot.toml"):
            r = scdd.load(name)
            q, qd = r.assemble([2.1, 0.0, 0.98, 0.0], [0.3, 0.0, -0.2, 0.0])
            qdd = r.forward(q, qd, [0.5, -0.3], method="scdd")
            assert np.all(np.isfinite(qdd)) and np.allclose(qdd, r.forward(q, qd, [0.5, -0.3], method="lda"))
            print(r.desc.name, "ok")
        """)], env=env, cwd=work)
    assert out.count("ok") == 2, out

    # the builds went to the cache folder, nothing into the checkout or the installed package
    built = sorted(p.parent.name.split("-")[0] for p in (cache / "py").glob("*/libscdd_*.so"))
    assert built == ["five_bar", "my_robot"], built
    assert _status("--ignored") == before
    assert _tree(installed) == package_before
    assert sorted(p.name for p in work.iterdir()) == ["fw", "my_robot.toml"]
