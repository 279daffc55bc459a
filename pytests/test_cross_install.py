"""Cross-compiling through the install, as an embedded user does it (issue 25, item 3): one
`cmake --install` of this repository (configured with no build type: Release), and the consumer
project of docs/embedding.md ("Cross-compiling through the install": its toolchain file,
CMakeLists.txt and main.c, its commands as written but for the install prefix) built on the host and
with the ARM toolchain for the Cortex-M4F, run on QEMU's mps2-an386; both programs agree with each
other and with the host's Python. The consumer's default python is one without numpy: the package
takes the interpreter that built the install and says so. The generated robot is regenerated when
an installed generator file changes."""
import os
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import scdd
from scdd.verify import target_run

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "embedding.md"
SECTION = "Cross-compiling through the install"
DOC_PREFIX = "/opt/scdd"  # the page's install prefix, replaced by the test's
# the float build's acceptance figure against double (pytests/test_target.py FLOAT_BOUND): the
# largest error relative to the largest magnitude of the array
FLOAT_BOUND = 1e-3

try:
    target_run.check_tools()
    MISSING = None
except target_run.TargetError as e:
    MISSING = str(e)
needs_target = pytest.mark.skipif(MISSING is not None, reason=f"no ARM toolchain or emulated board: {MISSING}")


def _run(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    assert r.returncode == 0, f"{' '.join(map(str, cmd))}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r.stdout


def page_section():
    """The files (named by their first line: `# fw/NAME` or `/* fw/NAME`) and the shell block of
    the page's section."""
    text = PAGE.read_text()
    m = re.search(rf"^## {re.escape(SECTION)}\n(.*?)(?=^## |\Z)", text, flags=re.S | re.M)
    assert m, f"{PAGE.name} has no section '## {SECTION}'"
    files, shell = {}, []
    for lang, body in re.findall(r"^```(\w*)\n(.*?)^```", m.group(1), flags=re.S | re.M):
        if lang == "sh":
            shell.append(body)
            continue
        name = re.match(r"^(?:#|/\*)\s*(fw/[\w.-]+)", body)
        assert name, f"a {lang} block of '{SECTION}' does not name its file on its first line"
        files[name.group(1).rstrip(":")] = body
    assert len(shell) == 1 and set(files) == {"fw/arm-none-eabi.cmake", "fw/CMakeLists.txt", "fw/main.c"}, files
    return files, shell[0]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """cmake --install of this repository, configured without a build type, into a prefix."""
    tmp = tmp_path_factory.mktemp("install")
    b, prefix = tmp / "b", tmp / "prefix"
    _run(["cmake", "-S", str(REPO), "-B", str(b), f"-DPython3_EXECUTABLE={sys.executable}",
          "-DSCDD_BUILD_TESTS=OFF", "-DSCDD_ROBOTS="])
    _run(["cmake", "--build", str(b), "-j2"])
    _run(["cmake", "--install", str(b), "--prefix", str(prefix)])
    return b, prefix


@pytest.fixture(scope="module")
def consumer(installed, tmp_path_factory):
    """The page's consumer project written and its commands run, with the consumer's default
    Python a bare venv (no numpy) and no SCDD_PYTHON_EXECUTABLE. Returns (folder, output)."""
    _, prefix = installed
    cwd = tmp_path_factory.mktemp("consumer")
    files, shell = page_section()
    for name, body in files.items():
        (cwd / name).parent.mkdir(parents=True, exist_ok=True)
        (cwd / name).write_text(body)
    bare = cwd / "bare"
    _run([sys.executable, "-m", "venv", "--without-pip", str(bare)])
    env = {k: v for k, v in os.environ.items() if k not in ("SCDD_PYTHON_EXECUTABLE", "PYTHONPATH")}
    env.update(VIRTUAL_ENV=str(bare), PATH=f"{bare / 'bin'}{os.pathsep}{env.get('PATH', '')}")
    assert DOC_PREFIX in shell
    r = subprocess.run(["bash", "-e", "-c", shell.replace(DOC_PREFIX, str(prefix))], cwd=cwd, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"the page's commands failed (exit {r.returncode}):\n{r.stdout[-4000:]}\n{r.stderr[-3000:]}"
    return cwd, r.stdout


def test_repository_builds_release_without_a_build_type(installed):
    b, _ = installed
    assert re.search(r"^CMAKE_BUILD_TYPE:STRING=Release$", (b / "CMakeCache.txt").read_text(), flags=re.M)


def test_the_package_holds_no_binaries(installed, tmp_path):
    """The core is installed as sources (built by the consumer's compiler), nothing compiled, and
    the version file accepts a consumer of 32-bit pointers (an ARM toolchain) as one of 64."""
    _, prefix = installed
    assert sorted(p.name for p in (prefix / "share" / "scdd" / "src").iterdir()) == ["scdd_core.c", "scdd_linalg.c"]
    assert not [p for p in prefix.rglob("*") if p.suffix in (".a", ".o", ".so", ".lib")]
    script = tmp_path / "v.cmake"
    script.write_text(f'cmake_minimum_required(VERSION 3.16)\ninclude("{prefix}/share/cmake/scdd/scddConfigVersion.cmake")\n'
                      'message("compatible=${PACKAGE_VERSION_COMPATIBLE} unsuitable=${PACKAGE_VERSION_UNSUITABLE}")\n')
    for bits in (4, 8):
        r = subprocess.run(["cmake", f"-DCMAKE_SIZEOF_VOID_P={bits}", "-DPACKAGE_FIND_VERSION=0.1",
                            "-DPACKAGE_FIND_VERSION_MAJOR=0", "-P", str(script)], capture_output=True, text=True)
        assert "compatible=TRUE unsuitable=\n" in r.stderr, (bits, r.stderr)


def _results(out):
    lines = [ln.split() for ln in out.splitlines() if ln.startswith(("ok ", "FAIL"))]
    assert len(lines) == 2, f"expected the host's and the board's result lines:\n{out[-3000:]}"
    return lines


@needs_target
def test_host_and_board_agree_with_python(consumer):
    """The host program and the Cortex-M4F firmware print `ok` and the same bits (IEEE single on
    both, ISO C: no contraction), and q and qdd agree with the host's double Python within the
    float bound."""
    cwd, out = consumer
    host, board = _results(out)
    assert host[0] == "ok" and host == board
    r = scdd.load("five_bar")
    vals = np.array([struct.unpack("<d", bytes.fromhex(h)[::-1])[0] for h in host[1:]])
    assert len(vals) == r.n_q + r.n_v
    q_ref, qd_ref = r.assemble(r.home[r.idx_ae])
    tau = np.zeros(r.n_ae)
    tau[r.input_names.index("th_a1")], tau[r.input_names.index("th_a2")] = 0.2, -0.1
    qdd_ref = r.forward(q_ref, qd_ref, tau)
    for got, ref in ((vals[:r.n_q], q_ref), (vals[r.n_q:], qdd_ref)):
        assert np.max(np.abs(got - ref)) <= FLOAT_BOUND * np.max(np.abs(ref)), (got, ref)
    # the firmware is the Cortex-M4F's, hard float, with libm linked by name (newlib's)
    elf = cwd / "build" / "fw-m4" / "fw"
    head = elf.read_bytes()[:20]
    assert head[:4] == b"\x7fELF" and head[4] == 1 and struct.unpack("<H", head[18:20])[0] == 40  # 32-bit ARM
    link = next((cwd / "build" / "fw-m4").rglob("fw.dir/link.txt")).read_text()
    assert "-mfloat-abi=hard" in link and re.search(r"(^|\s)-lm(\s|$)", link), link
    # the robot needs libm (sinf, cosf: undefined in its library) and the link resolved them from
    # newlib's; no heap or stdio reached the firmware
    libm_used = {"sinf", "cosf", "sqrtf", "atan2f"} & set(_run(["arm-none-eabi-nm", "-u", str(elf.parent / "libfb.a")]).split())
    defined = {ln.split()[-1] for ln in _run(["arm-none-eabi-nm", "--defined-only", str(elf)]).splitlines()}
    assert libm_used and libm_used <= defined, libm_used
    assert not {s for s in defined if target_run.HEAP.match(s)}, sorted(s for s in defined if target_run.HEAP.match(s))


@needs_target
def test_default_python_is_the_installs_and_said(consumer, installed):
    """The consumer's python3 lacks numpy; the package took the interpreter that built the install,
    and configure says so."""
    cwd, out = consumer
    assert f"the generator runs with {sys.executable}, the interpreter that built the install" in out
    cache = (cwd / "build" / "fw-m4" / "CMakeCache.txt").read_text()
    assert re.search(r"^SCDD_PYTHON_EXECUTABLE:FILEPATH=$", cache, flags=re.M)


@needs_target
def test_robot_regenerated_when_the_generator_changes(consumer, installed):
    """A rebuild with nothing changed generates nothing; after an installed template or module
    changes, or a module is added, the rebuild runs the generator again; a module removed breaks
    no rule."""
    cwd, _ = consumer
    _, prefix = installed
    build = cwd / "build" / "fw-host"
    assert "scdd gen" not in _run(["cmake", "--build", str(build)])
    tools = prefix / "share" / "scdd" / "tools"
    for f in (next(tools.rglob("*.j2")), next(tools.rglob("codegen.py"))):
        os.utime(f)
        assert "scdd gen" in _run(["cmake", "--build", str(build)]), f
        assert "scdd gen" not in _run(["cmake", "--build", str(build)])
    # a newer install with a module more, then without it: the build notices both (no rule names
    # the removed file: "No rule to make target")
    probe = next(tools.rglob("codegen.py")).parent / "_test_probe.py"
    probe.write_text("")
    try:
        assert "scdd gen" in _run(["cmake", "--build", str(build)])
    finally:
        probe.unlink()
    _run(["cmake", "--build", str(build)])
    assert "scdd gen" not in _run(["cmake", "--build", str(build)])


def test_generated_folder_with_the_installed_core_takes_float(installed, tmp_path):
    """A generated folder without its own core (scdd gen without --standalone) configured with
    -DSCDD_USE_FLOAT=ON against the install: the robot is float and links the float core (it was
    double, the option silently ignored: scdd::scdd was always the double core)."""
    _, prefix = installed
    _run([sys.executable, "-m", "scdd", "gen", "five_bar", "-o", str(tmp_path / "fb"), "--methods", "scdd"])
    assert not (tmp_path / "fb" / "scdd").exists()
    b = tmp_path / "b"
    _run(["cmake", "-S", str(tmp_path / "fb"), "-B", str(b), "-DSCDD_USE_FLOAT=ON", f"-DCMAKE_PREFIX_PATH={prefix}"])
    _run(["cmake", "--build", str(b), "--target", "five_bar"])
    undefined = set(_run(["nm", "-u", str(b / "libfive_bar.a")]).split())
    core = {s for s in undefined if s.startswith("scdd_")}
    assert core and all(s.endswith("_f32") for s in core), sorted(core)


def test_neither_interpreter_runs_the_generator(installed, tmp_path):
    """The install's interpreter gone (here: replaced by one without numpy) and the consumer's
    python3 without numpy: configure stops naming both and the variable to set."""
    _, prefix = installed
    bare = tmp_path / "bare"
    _run([sys.executable, "-m", "venv", "--without-pip", str(bare)])
    copy = tmp_path / "prefix"
    shutil.copytree(prefix, copy)
    (copy / "share" / "cmake" / "scdd" / "scddPython.cmake").write_text(f'set(SCDD_INSTALL_PYTHON "{bare}/bin/python")\n')
    proj = tmp_path / "proj"
    proj.mkdir()
    (proj / "CMakeLists.txt").write_text("cmake_minimum_required(VERSION 3.16)\nproject(x C)\nfind_package(scdd REQUIRED)\n"
                                         "scdd_add_robot(fb ${SCDD_ROBOTS_DIR}/five_bar.toml)\n")
    env = {k: v for k, v in os.environ.items() if k not in ("SCDD_PYTHON_EXECUTABLE", "PYTHONPATH")}
    env.update(VIRTUAL_ENV=str(bare), PATH=f"{bare / 'bin'}{os.pathsep}{env.get('PATH', '')}")
    r = subprocess.run(["cmake", "-S", str(proj), "-B", str(proj / "b"), f"-DCMAKE_PREFIX_PATH={copy}"],
                       capture_output=True, text=True, env=env)
    err = " ".join(r.stderr.split())  # CMake wraps the message's lines
    assert r.returncode != 0, r.stdout
    assert "the interpreter that built the install" in err and f"{bare}/bin/python" in err, err
    assert "SCDD_PYTHON_EXECUTABLE" in err and "numpy" in err, err


def test_find_package_names_the_missing_language(installed, tmp_path):
    """A consumer without C enabled: configure stops with a message naming the language, instead of
    CMake's error about a source file of an unknown language."""
    _, prefix = installed
    (tmp_path / "CMakeLists.txt").write_text("cmake_minimum_required(VERSION 3.16)\nproject(x NONE)\n"
                                             "find_package(scdd REQUIRED)\n")
    r = subprocess.run(["cmake", "-S", str(tmp_path), "-B", str(tmp_path / "b"), f"-DCMAKE_PREFIX_PATH={prefix}"],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "the scdd core is C: enable the language C" in r.stderr, r.stderr
