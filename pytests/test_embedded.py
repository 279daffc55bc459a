"""The embedded rules hold for the C library and the generated code, checked on the objects:
no heap or stdio symbol, no VLA (-Wvla -Werror), no recursion (call graph), bounded static stack
frames, and a Cortex-M4F cross build in double and in float from include/, lib/*.c and the
generated folder alone."""
from pathlib import Path

import pytest

from scdd.generator import codegen

from scdd.verify import embedded
from scdd.model import description as D

REPO = Path(__file__).resolve().parents[1]  # the checkout (its root CMakeLists.txt)


# five_bar:6: chains of 8 joints, in SCDD's articulated-body form (codegen.chain_forms)
@pytest.fixture(scope="module", params=["five_bar", "triglide", "hexa", "five_bar:6"])
def gen_dir(tmp_path_factory, request):
    name, _, n_ek = request.param.partition(":")
    desc = D.load(name).with_elastic_dof(int(n_ek)) if n_ek else D.load(name)
    d = tmp_path_factory.mktemp("gen") / desc.name
    manifest = codegen.generate(desc, d)
    assert ("articulated" in manifest["chain_forms"]) == bool(n_ek)
    return d


def _entries(gen_dir):
    return [f"{gen_dir.name}_{e}" for e in ("forward", "step", "simulate", "inverse", "jacobian")]


def _check(out, objs, nm, entries):
    bad = embedded.forbidden_symbols(objs, nm)
    assert not bad, f"heap/stdio symbols referenced: {bad}"
    su = embedded.stack_usage(out)
    assert su, "no stack usage reported"
    unbounded = {f: q for f, (_, q) in su.items() if "bounded" not in q and q != "static"}
    assert not unbounded, unbounded
    g = embedded.call_graph(out)
    assert g, "no call graph"
    cyc = embedded.find_cycle(g)
    assert cyc is None, f"recursion: {' -> '.join(cyc)}"
    worst = {e: embedded.worst_stack(g, su, e) for e in entries}
    return su, worst


# what generated code may call: libm's functions of the scalar type and the mem* functions that a
# compiler emits for block copies and zeroing (freestanding C requires them)
LIBM_DOUBLE = {"sin", "cos", "sincos", "sqrt"}
LIBM_FLOAT = {"sinf", "cosf", "sincosf", "sqrtf"}
MEM = {"memset", "memmove", "memcpy"}


def test_host_objects_follow_the_rules(gen_dir, tmp_path):
    objs = embedded.compile_objects(gen_dir, tmp_path)
    su, worst = _check(tmp_path, objs, "nm", _entries(gen_dir))
    print(f"host {gen_dir.name}: worst stack per entry point (bytes):", worst)
    # what the objects may reference beyond themselves: libm only
    und = set().union(*embedded.undefined_symbols(objs).values())
    own = {s for s in und if s.startswith(("scdd_", gen_dir.name + "_"))}
    assert und - own <= LIBM_DOUBLE | MEM | {"__stack_chk_fail"}, und - own


@pytest.mark.skipif(not embedded.have_cross(), reason="arm-none-eabi-gcc missing (scripts/setup.sh installs it)")
@pytest.mark.parametrize("precision", ["double", "float"])
def test_cortex_m4f_cross_build(gen_dir, tmp_path, precision):
    objs = embedded.compile_objects(gen_dir, tmp_path, cc="arm-none-eabi-gcc", target=embedded.CORTEX_M4F,
                                    use_float=precision == "float")
    su, worst = _check(tmp_path, objs, "arm-none-eabi-nm", _entries(gen_dir))
    assert all(q == "static" for _, q in su.values()), "every Cortex-M4F frame has a static size"
    size = embedded.code_size(objs, "arm-none-eabi-size")
    print(f"Cortex-M4F {gen_dir.name} {precision}: code {size['text']} B, data {size['data']} B, bss {size['bss']} B; "
          f"worst stack {worst}")
    assert size["data"] == 0 and size["bss"] == 0, "no mutable global state"
    und = set().union(*embedded.undefined_symbols(objs, "arm-none-eabi-nm").values())
    ext = {s for s in und if not s.startswith(("scdd_", gen_dir.name + "_"))}
    if precision == "float":
        # float code calls only the float functions: no hidden double arithmetic (soft-float
        # __aeabi_d* helpers) on the single-precision FPU
        assert ext <= LIBM_FLOAT | MEM, ext
    else:
        aeabi = {s for s in ext if s.startswith("__aeabi_")}
        assert ext - aeabi <= LIBM_DOUBLE | MEM, ext


def test_heap_check_can_fail(tmp_path):
    """The symbol check is not vacuous: an object that calls malloc and printf is caught."""
    src = tmp_path / "bad.c"
    src.write_text("#include <stdlib.h>\n#include <stdio.h>\nvoid *f(void){printf(\"%d\", 4);return malloc(4);}\n")
    import subprocess

    subprocess.run(["cc", "-c", str(src), "-o", str(tmp_path / "bad.o")], check=True)
    bad = embedded.forbidden_symbols([tmp_path / "bad.o"])
    assert set(bad["bad.o"]) >= {"malloc", "printf"}


def test_recursion_check_can_fail():
    assert embedded.find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert embedded.find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_cmake_build_and_c_tests(tmp_path):
    """The one CMake build: core, generated reference robots in the build tree, and the C tests."""
    import subprocess
    import sys

    from scdd.loop.hil import lcm_root

    b = tmp_path / "cmake"
    subprocess.run(["cmake", "-S", str(REPO), "-B", str(b), f"-DPython3_EXECUTABLE={sys.executable}",
                    "-DSCDD_WITH_LCM=ON", f"-DCMAKE_PREFIX_PATH={lcm_root()}"], check=True, capture_output=True)
    r = subprocess.run(["cmake", "--build", str(b), "-j2"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    for robot in ("five_bar", "triglide", "hexa"):
        assert (b / "gen" / robot / f"{robot}.h").is_file()
        # find_package(lcm): the loop's plant and controller build too
        assert (b / f"plant_{robot}").is_file() and (b / f"controller_{robot}").is_file()
    assert not list(D.ROBOTS_DIR.glob("*.c")), "nothing generated in the source tree"
    r = subprocess.run(["ctest", "--test-dir", str(b), "--output-on-failure"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:]


def test_cmake_float_build_runs_the_c_tests(tmp_path):
    """The CMake build with SCDD_USE_FLOAT=ON (what a Cortex-M4F firmware compiles) is run, not
    only compiled: the C consistency test of every reference robot passes in float, with its
    tolerance of 1e4 eps (1.2e-3 relative in float)."""
    import subprocess
    import sys


    b = tmp_path / "cmake-float"
    subprocess.run(["cmake", "-S", str(REPO), "-B", str(b), f"-DPython3_EXECUTABLE={sys.executable}",
                    "-DSCDD_USE_FLOAT=ON"], check=True, capture_output=True)
    r = subprocess.run(["cmake", "--build", str(b), "-j2"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    r = subprocess.run(["ctest", "--test-dir", str(b), "--output-on-failure"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:]
    for robot in ("five_bar", "triglide", "hexa"):
        assert f"consistency_{robot} " in r.stdout and "100% tests passed" in r.stdout
