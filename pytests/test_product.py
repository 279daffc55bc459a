"""The generated folder as a firmware product: it builds on its own with its CMakeLists.txt and its
Makefile, in double and float, its example and its consistency test run; two robots link into one
binary with the core once and no internal symbol exported; the installed package
(cmake --install, find_package(scdd), scdd_add_robot) works from a separate project; the API is
typed and names its input slots."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scdd.generator import codegen
from scdd.model import description as D
from scdd.runtime.build import STRICT_FLAGS
from scdd.runtime.states import random_state

REPO = Path(__file__).resolve().parents[1]  # the checkout (its root CMakeLists.txt)

# the generated files, the core, the example and the consistency test pass the strict warnings
CFLAGS = " ".join(["-O2", *STRICT_FLAGS])

MAIN = r'''#include <stdio.h>
#include "five_bar.h"
#include "triglide.h"
static five_bar_params pf; static five_bar_options of; static five_bar_data df;
static triglide_params pt; static triglide_options ot; static triglide_data dt;
int main(void)
{
    static const scdd_real hf[FIVE_BAR_NQ] = FIVE_BAR_HOME_Q, ht[TRIGLIDE_NQ] = TRIGLIDE_HOME_Q;
    static const int af[FIVE_BAR_NAE] = FIVE_BAR_IDX_AE_INIT, at[TRIGLIDE_NAE] = TRIGLIDE_IDX_AE_INIT;
    scdd_real q[TRIGLIDE_NQ], qd[TRIGLIDE_NT], y[TRIGLIDE_NAE], v[TRIGLIDE_NAE] = {0}, tau[TRIGLIDE_NAE] = {0};
    scdd_real qdd[TRIGLIDE_NT], ref[TRIGLIDE_NT];
    int k, bad = 0;
    five_bar_default_params(&pf); five_bar_default_options(&of, 0);
    triglide_default_params(&pt); triglide_default_options(&ot, 0);
    for (k = 0; k < FIVE_BAR_NQ; ++k) q[k] = hf[k];
    for (k = 0; k < FIVE_BAR_NAE; ++k) y[k] = hf[af[k]];
    tau[FIVE_BAR_IN_TH_A1] = 0.2;
    bad |= five_bar_assemble(&pf, &of, y, v, q, qd, &df) != SCDD_OK;
    bad |= five_bar_forward(&pf, &of, SCDD_METHOD_SCDD, q, qd, tau, qdd, &df) != SCDD_OK;
    bad |= five_bar_forward(&pf, &of, SCDD_METHOD_KKT, q, qd, tau, ref, &df) != SCDD_OK;
    for (k = 0; k < FIVE_BAR_NT; ++k) bad |= qdd[k] - ref[k] > 1e-9 || ref[k] - qdd[k] > 1e-9;
    for (k = 0; k < TRIGLIDE_NQ; ++k) q[k] = ht[k];
    for (k = 0; k < TRIGLIDE_NAE; ++k) { y[k] = ht[at[k]]; tau[k] = 0; }
    bad |= triglide_assemble(&pt, &ot, y, v, q, qd, &dt) != SCDD_OK;
    bad |= triglide_forward(&pt, &ot, SCDD_METHOD_SCDD, q, qd, tau, qdd, &dt) != SCDD_OK;
    bad |= triglide_forward(&pt, &ot, SCDD_METHOD_LDA, q, qd, tau, ref, &dt) != SCDD_OK;
    for (k = 0; k < TRIGLIDE_NT; ++k) bad |= qdd[k] - ref[k] > 1e-9 || ref[k] - qdd[k] > 1e-9;
    printf("two robots: %s\n", bad ? "FAIL" : "ok");
    return bad;
}
'''


def _run(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    assert r.returncode == 0, f"{' '.join(map(str, cmd))}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r.stdout


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("product")
    for name in ("five_bar", "triglide"):
        codegen.generate(D.load(name), root / name, standalone=True)
    return root


def _mul_instructions(obj):
    """Counts of the x86 scalar multiplies in an object: mulss (float), mulsd (double), with or
    without the AVX v prefix."""
    text = _run(["objdump", "-d", str(obj)])
    return {m: len(re.findall(rf"\bv?{m}\b", text)) for m in ("mulss", "mulsd")}


def test_folder_builds_with_its_makefile(folders, tmp_path):
    """make check, then make FLOAT=1 check in the same folder: each precision builds its own
    objects (the float build reused the double objects: 304 mulsd, 0 mulss in five_bar.o, and
    said nothing about the precision), and both programs say which precision they ran."""
    d = tmp_path / "five_bar"
    shutil.copytree(folders / "five_bar", d)
    for flt, prec in ((False, "double"), (True, "float")):
        out = _run(["make", "-C", str(d), "check", *(["FLOAT=1"] if flt else []), f"CFLAGS={CFLAGS}"])
        # the example ends with the NaN input refused, the consistency test with its own count
        assert "NaN input -> status -2" in out
        assert f"20 passed, 0 failed ({prec} precision)" in out
        assert f"make check: {prec} precision" in out
        # the robot's own object, compiled in this precision: the x86 multiply of that width only
        n = _mul_instructions(d / f"build-{prec}" / "five_bar.o")
        wide, narrow = ("mulsd", "mulss") if prec == "double" else ("mulss", "mulsd")
        assert n[wide] > 0 and n[narrow] == 0, (prec, n)
    assert (d / "build-double" / "libfive_bar.a").is_file() and (d / "build-float" / "libfive_bar.a").is_file()


def test_makefile_without_the_core_says_how_to_get_it(tmp_path):
    """A folder generated without --standalone has no scdd/: its Makefile said "No rule to make
    target 'build-double/five_bar.o'"; it now names the missing core and the two ways to get it,
    and `make clean` still works."""
    codegen.generate(D.load("five_bar"), tmp_path / "g")
    r = subprocess.run(["make", "-C", str(tmp_path / "g"), "check"], capture_output=True, text=True)
    assert r.returncode != 0 and "is not in this folder" in r.stderr and "--standalone" in r.stderr, r.stderr
    assert subprocess.run(["make", "-C", str(tmp_path / "g"), "clean"], capture_output=True).returncode == 0


@pytest.mark.parametrize("flt", [False, True], ids=["double", "float"])
def test_folder_builds_with_its_cmakelists(folders, tmp_path, flt):
    b = tmp_path / "b"
    _run(["cmake", "-S", str(folders / "five_bar"), "-B", str(b), f"-DSCDD_USE_FLOAT={'ON' if flt else 'OFF'}",
          f"-DCMAKE_C_FLAGS={CFLAGS}"])
    _run(["cmake", "--build", str(b), "-j2"])
    out = _run(["ctest", "--test-dir", str(b), "--output-on-failure"])
    assert "100% tests passed" in out and "five_bar_example" in out and "five_bar_consistency" in out


def test_two_robots_in_one_binary(folders, tmp_path):
    """Both folders added to one project: the core is built once (by the first), the program
    links and runs both robots, and only the API of each robot is exported."""
    proj = tmp_path / "fw"
    proj.mkdir()
    (proj / "main.c").write_text(MAIN)
    (proj / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.16)\nproject(fw C)\n"
        f"add_subdirectory({folders / 'five_bar'} five_bar)\nadd_subdirectory({folders / 'triglide'} triglide)\n"
        "add_executable(fw main.c)\ntarget_link_libraries(fw PRIVATE five_bar triglide)\n")
    _run(["cmake", "-S", str(proj), "-B", str(proj / "b")])
    _run(["cmake", "--build", str(proj / "b"), "-j2"])
    assert "two robots: ok" in _run([str(proj / "b" / "fw")])
    for name in ("five_bar", "triglide"):
        lib = next((proj / "b" / name).glob(f"lib{name}.a"))
        exported = {ln.split()[-1] for ln in _run(["nm", "-g", "--defined-only", str(lib)]).splitlines()
                    if re.match(r"^[0-9a-f]+ [TDRB] ", ln)}
        api = {f"{name}_{e}" for e in ("default_params", "default_options", "check_params", "forward", "forward_batch",
                                       "inverse", "inverse_batch", "assemble", "jacobian", "closure", "energy", "step", "advance", "simulate",
                                       "joints_from_encoders", "encoders_from_joints", "check_params_at", "param_name",
                                       "tip", "defaults")}
        kernels = {s for s in exported if re.fullmatch(rf"{name}_(chain\d+|platform)_[a-z]+", s)}
        assert exported == api | kernels, exported - api - kernels
        # a firmware's folder carries no analysis-only kernel (the Coriolis matrices: nothing calls them)
        assert not [s for s in kernels if s.endswith("_coriolis")], kernels
        # the defaults are a constant object in flash (read-only data), not code
        assert re.search(rf"^[0-9a-f]+ R {name}_defaults$", _run(["nm", "-g", "--defined-only", str(lib)]), re.M)


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """cmake --install of this repository (the core in both precisions, the generator, the CMake
    package) into a prefix."""
    tmp = tmp_path_factory.mktemp("install")
    b, prefix = tmp / "b", tmp / "prefix"
    _run(["cmake", "-S", str(REPO), "-B", str(b), f"-DPython3_EXECUTABLE={sys.executable}", "-DSCDD_BUILD_TESTS=OFF",
          "-DSCDD_ROBOTS="])
    _run(["cmake", "--build", str(b), "-j2"])
    _run(["cmake", "--install", str(b), "--prefix", str(prefix)])
    return prefix


def _project(proj, prefix, body, files=(), python=sys.executable):
    proj.mkdir()
    for name, text in files:
        (proj / name).write_text(text)
    (proj / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.16)\nproject(user C)\nfind_package(scdd REQUIRED)\n" + body)
    return subprocess.run(["cmake", "-S", str(proj), "-B", str(proj / "b"), f"-DCMAKE_PREFIX_PATH={prefix}",
                           f"-DSCDD_PYTHON_EXECUTABLE={python}"], capture_output=True, text=True)


def test_installed_package_from_another_project(installed, tmp_path):
    """find_package(scdd) and scdd_add_robot in a separate project generate, build and run a robot."""
    proj = tmp_path / "proj"
    r = _project(proj, installed,
                 f"scdd_add_robot(five_bar {D.ROBOTS_DIR / 'five_bar.toml'} METHODS scdd kkt N_EK 2)\n"
                 f"scdd_add_robot(triglide {D.ROBOTS_DIR / 'triglide.toml'} METHODS scdd lda)\n"
                 "add_executable(user main.c)\ntarget_link_libraries(user PRIVATE five_bar triglide)\n",
                 [("main.c", MAIN)])
    assert r.returncode == 0, r.stderr
    _run(["cmake", "--build", str(proj / "b"), "-j2"])
    assert "two robots: ok" in _run([str(proj / "b" / "user")])
    # METHODS reached the generator: the five_bar carries no L-D'A
    h = (proj / "b" / "scdd_gen" / "five_bar" / "five_bar.h").read_text()
    assert "#define FIVE_BAR_HAS_LDA 0" in h and "#define FIVE_BAR_HAS_KKT 1" in h
    # N_EK reached it: two elastic coordinates per chain (SCDD and KKT agreed on them in main.c)
    n_v = D.load("five_bar").with_elastic_dof(2).n_v
    assert f"#define FIVE_BAR_NT {n_v} " in h and n_v > D.load("five_bar").n_v
    # a count that is not one: refused at configure time, naming the argument
    r = _project(tmp_path / "bad", installed, f"scdd_add_robot(fb {D.ROBOTS_DIR / 'five_bar.toml'} N_EK 0)\n")
    assert r.returncode != 0 and "N_EK '0'" in r.stderr and "1 to 64" in r.stderr, r.stderr


# one robot's part of a firmware, in its own translation unit (a robot's header gives scdd_real the
# precision of the core it links): assemble at home, forward with a torque, the results in hex
PART = r'''#include <stdio.h>
#include ROBOT_HEADER
#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define F(name) CAT(ROBOT_PREFIX, CAT(_, name))
#define U(name) CAT(ROBOT_UPPER, CAT(_, name))
static F(params) p; static F(options) o; static F(data) d;
int RUN(void);
int RUN(void)
{
    static const scdd_real home[U(NQ)] = U(HOME_Q);
    static const int ae[U(NAE)] = U(IDX_AE_INIT);
    scdd_real q[U(NQ)], qd[U(NT)], y[U(NAE)], v[U(NAE)], tau[U(NAE)], qdd[U(NT)];
    int k, rc, rc2;
    F(default_params)(&p); F(default_options)(&o, 0);
    for (k = 0; k < U(NQ); ++k) q[k] = home[k];
    for (k = 0; k < U(NAE); ++k) { y[k] = home[ae[k]]; v[k] = SCDD_C(0.01) * k; tau[k] = SCDD_C(0.1) * (k + 1); }
    rc = F(assemble)(&p, &o, y, v, q, qd, &d);
    rc2 = F(forward)(&p, &o, SCDD_METHOD_SCDD, q, qd, tau, qdd, &d);
    printf("%s %s %d %d", NAME, sizeof(scdd_real) == 4 ? "float" : "double", rc, rc2);
    for (k = 0; k < U(NT); ++k) printf(" %a", (double)qdd[k]);
    printf("\n");
    return rc != 0 || rc2 != 0;
}
'''


def _part(target, upper):
    """CMake lines of one robot's part: a library of its own, linked PRIVATE to the robot (the
    precision's SCDD_USE_FLOAT stays with that robot's code)."""
    return (f"add_library(part_{target} STATIC part.c)\n"
            f"target_link_libraries(part_{target} PRIVATE {target})\n"
            f"target_compile_definitions(part_{target} PRIVATE ROBOT_HEADER=\"{target}.h\" ROBOT_PREFIX={target} "
            f"ROBOT_UPPER={upper} RUN=run_{target} NAME=\"{target}\")\n")


def test_float_and_double_robots_in_one_firmware(installed, tmp_path):
    """A float robot and a double robot in one binary (the core in both precisions linked): each
    calls its own core and gives, bit for bit, what it gives in a firmware of its precision alone;
    both assemble from their home pose. The core's symbols carry the precision (scdd_lu_f32,
    scdd_lu_f64): with one set of names the linker took one core for both robots."""
    fbf = f"scdd_add_robot(fbf {D.ROBOTS_DIR / 'five_bar.toml'} FLOAT METHODS scdd)\n" + _part("fbf", "FBF")
    tri = f"scdd_add_robot(tri {D.ROBOTS_DIR / 'triglide.toml'} METHODS scdd)\n" + _part("tri", "TRI")
    out = {}
    for name, body, runs in (("mixed", fbf + tri, ["fbf", "tri"]), ("float", fbf, ["fbf"]), ("double", tri, ["tri"])):
        decl = "".join(f"int run_{r}(void);\n" for r in runs)
        main = f"{decl}int main(void)\n{{\n    int bad = 0;\n" + "".join(f"    bad |= run_{r}();\n" for r in runs) \
            + "    return bad;\n}\n"
        proj = tmp_path / name
        r = _project(proj, installed, body + "add_executable(fw main.c)\n"
                     f"target_link_libraries(fw PRIVATE {' '.join('part_' + r for r in runs)})\n",
                     [("main.c", main), ("part.c", PART)])
        assert r.returncode == 0, r.stderr
        _run(["cmake", "--build", str(proj / "b"), "-j2"])
        out[name] = _run([str(proj / "b" / "fw")]).splitlines()
    assert out["float"][0].startswith("fbf float 0 0 ") and out["double"][0].startswith("tri double 0 0 ")
    assert out["mixed"] == out["float"] + out["double"]
    # the robot of one precision alone does not link against the other's core: an undefined
    # symbol names the precision, instead of a program on the wrong scalar type
    lib = next((tmp_path / "mixed" / "b").glob("libfbf.a"))
    undefined = _run(["nm", "-u", str(lib)])
    assert "scdd_lu_f32" in undefined or "scdd_all_finite_f32" in undefined, undefined
    assert "_f64" not in undefined


def test_configure_names_a_python_that_cannot_run_the_generator(installed, tmp_path):
    """scdd_add_robot with an interpreter that lacks the generator's dependencies (a bare venv: no
    numpy) stops at configure time with a message that names the interpreter and the
    variable to set, instead of a traceback in the build."""
    venv = tmp_path / "bare"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)])  # no site-packages: no numpy
    fake = venv / "bin" / "python"
    r = _project(tmp_path / "proj", installed, f"scdd_add_robot(fb {D.ROBOTS_DIR / 'five_bar.toml'})\n",
                 python=fake)
    assert r.returncode != 0
    assert str(fake) in r.stderr and "SCDD_PYTHON_EXECUTABLE" in r.stderr and "numpy" in r.stderr, r.stderr


def test_api_is_typed_and_names_the_slots(folders):
    h = (folders / "five_bar" / "five_bar.h").read_text()
    assert re.search(r"scdd_status five_bar_forward\(const five_bar_params \*p, const five_bar_options \*o, "
                     r"scdd_method method,", h)
    assert "scdd_status five_bar_inverse(" in h and "scdd_inverse_form form" in h
    assert "scdd_integrator integrator" in h
    # the input slots follow the independent coordinates in tree order: th_a1, e1, th_a2, e2
    slots = dict(re.findall(r"FIVE_BAR_IN_([A-Z0-9_]+) = (\d+)", h))
    assert slots == {"TH_A1": "0", "E1": "1", "TH_A2": "2", "E2": "3"}
    # every parameter of every entry point is documented with its direction
    assert h.count("@param[in]") > 30 and "@param[out] qdd" in h and "@param[in,out] q " in h
    # a robot without a platform carries no platform code and no #if of the structure
    for f in (folders / "five_bar").glob("*.c"):
        text = f.read_text()
        assert "#if" not in text and "platform_" not in text.replace("platform_kinematics", ""), f.name
    assert "five_bar_chain0_dynamics" not in h  # the kernels have their own header
    assert "five_bar_chain0_dynamics" in (folders / "five_bar" / "five_bar_kernels.h").read_text()


def _m4f_float(desc, tmp, methods):
    from scdd.verify import embedded

    g = tmp / "gen"
    codegen.generate(desc, g, methods=methods)
    objs = embedded.compile_objects(g, tmp / "obj", cc="arm-none-eabi-gcc", target=embedded.CORTEX_M4F, use_float=True)
    return embedded.code_size(objs, "arm-none-eabi-size")["text"]


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc missing")
def test_scdd_only_configuration_is_small(tmp_path):
    """`--methods scdd` carries only SCDD's code and scratch: the HEXA on a Cortex-M4F in float in at
    most a third of the all-methods build before this configuration existed (159 kB: <= 53 kB),
    its data struct at most 12 kB; the dense scratch (KKT matrix, M_c) is gone."""
    import scdd

    code = _m4f_float(D.load("hexa"), tmp_path, ["scdd"])
    r = scdd.load("hexa", real="float", methods=["scdd"])
    data = r.ffi.sizeof("hexa_data")
    print(f"hexa --methods scdd, Cortex-M4F float: code {code} B, hexa_data {data} B")
    assert code <= 53_000 and data <= 12_000
    assert not hasattr(r.data, "kkt") and not hasattr(r.data, "Mc") and not hasattr(r.data, "qdd_guess")
    with pytest.raises(ValueError, match="not generated into this build"):
        r.forward(*r.assemble(r.home[r.idx_ae]), np.zeros(r.n_ae), method="lda")
    # the C entry point itself refuses a method it does not carry
    q, qd = r.assemble(r.home[r.idx_ae])
    out = np.zeros(r.n_v, dtype=np.float32)
    fb = lambda a: r.ffi.from_buffer("float[]", a)  # noqa: E731
    tau = np.zeros(r.n_ae, dtype=np.float32)
    rc = r.lib.hexa_forward(r.params, r.options, 2, fb(q), fb(qd), fb(tau), fb(out), r.data)
    assert rc == scdd.runtime.robot.ERR_BAD_ARGUMENT and (out == 0).all()


def test_shared_kernels_equal_the_per_chain_ones():
    """The HEXA's six chains (one structure) share one kernel with their base placement applied
    after it; it must give what six per-chain kernels give, to round-off, for every kernel."""
    import scdd
    from scdd.runtime.robot import Robot

    desc = D.load("hexa")
    shared, own = Robot(desc), Robot(desc, share_min=99)
    assert "hexa_class0_dynamics" in (shared.gen_dir / "hexa_kernels.c").read_text()
    assert "class0" not in (own.gen_dir / "hexa_kernels.c").read_text()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, qd = random_state(shared, rng)
        qdd = rng.uniform(-5, 5, shared.n_v)
        for i, sl in enumerate(shared.slices):
            for kernel in ("dynamics", "kinematics", "rnea", "coriolis", "energy"):
                a = shared.chain(i, kernel, q[sl], qd[sl], qdd[sl])
                b = own.chain(i, kernel, q[sl], qd[sl], qdd[sl])
                for k in (a if isinstance(a, dict) else {"out": a}):
                    x = a[k] if isinstance(a, dict) else a
                    y = b[k] if isinstance(b, dict) else b
                    assert np.allclose(x, y, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(y).max())), (i, kernel, k)
        assert np.allclose(shared.forward(q, qd, np.zeros(shared.n_ae)), own.forward(q, qd, np.zeros(own.n_ae)),
                           rtol=1e-11, atol=1e-11)


def _macro(header: str, name: str) -> str:
    m = re.search(rf'^#define {name} "([^"]*)"$', header, re.M)
    assert m, name
    return m.group(1)


@pytest.mark.parametrize("methods", [("scdd",), ("scdd", "lda"), ("lda", "kkt"), None])
def test_header_documents_exactly_the_methods_compiled_in(tmp_path, methods):
    """The forward's doc names the methods the build carries (HAS_* 1) and no other as callable: a
    `--methods scdd` HEXA header documented _SCDD_PAPER, _LDA and _KKT beside HEXA_HAS_LDA 0. The
    ones left out are named only as returning SCDD_ERR_BAD_ARGUMENT."""
    from scdd import vocabulary

    codegen.generate(D.load("hexa"), tmp_path, methods=methods)
    header = (tmp_path / "hexa.h").read_text()
    doc = re.search(r"@param\[in\] method (.*?)\n \* @param", header, re.S).group(1)
    doc = " ".join(ln.strip(" *") for ln in doc.splitlines())
    callable_part, _, refused = doc.partition("this build carries no other:")
    carried = set(methods or vocabulary.METHOD_NAMES)
    for m in vocabulary.METHODS:
        has = int(re.search(rf"^#define HEXA_HAS_{m.name.upper()} ([01])$", header, re.M).group(1))
        assert has == (m.name in carried)
        assert (re.search(rf"\b{m.c_name}\b", callable_part) is not None) == bool(has), (m.name, doc)
        assert (re.search(rf"\b{m.c_name}\b", refused) is not None) == (not has), (m.name, doc)


def test_header_and_manifest_name_what_made_them(tmp_path):
    """FIVE_BAR_GENERATOR_VERSION (scdd.__version__, what scdd --version prints), _GENERATOR_HASH (the
    generator's fingerprint) and _DESCRIPTION_HASH are in the header and, the same, in manifest.json;
    the description's hash is that of its content: the same file copied elsewhere keeps it, one
    stiffness changed changes it, and so does n_ek."""
    import scdd

    src = D.load("five_bar").source
    text = Path(src).read_text()
    (tmp_path / "copy").mkdir()
    (tmp_path / "copy" / "five_bar.toml").write_text(text)
    changed = re.sub(r"stiffness = ([0-9.eE+-]+)", lambda m: f"stiffness = {float(m.group(1)) * 1.5!r}", text, count=1)
    assert changed != text
    (tmp_path / "changed").mkdir()
    (tmp_path / "changed" / "five_bar.toml").write_text(changed)
    made = {}
    for what, desc in (("ref", D.load("five_bar")), ("copy", D.load(str(tmp_path / "copy" / "five_bar.toml"))),
                       ("changed", D.load(str(tmp_path / "changed" / "five_bar.toml"))),
                       ("n_ek", D.load("five_bar").with_elastic_dof(2))):
        manifest = codegen.generate(desc, tmp_path / what / "gen", prefix="five_bar")
        header = (tmp_path / what / "gen" / "five_bar.h").read_text()
        got = {k: _macro(header, f"FIVE_BAR_{k.upper()}") for k in ("generator_version", "generator_hash",
                                                                    "description_hash")}
        assert got == {k: manifest[k] for k in got}, what  # the header and the manifest agree
        assert got["generator_version"] == scdd.__version__
        assert got["generator_hash"] == codegen.generator_fingerprint()
        assert re.fullmatch(r"[0-9a-f]{16}", got["description_hash"])
        made[what] = got["description_hash"]
    assert made["copy"] == made["ref"] and made["changed"] != made["ref"] and made["n_ek"] != made["ref"]
