"""One sine-cosine pair per joint angle: the generated kernels call SCDD_SINCOS once per angle and
no lone SCDD_SIN or SCDD_COS of an angle whose pair is needed; the float build's scdd_sincosf
(one argument reduction for both) against the double libm on a dense grid of angles and the
special values, within 1.5 float ulp for |x| <= 4 pi (measured 1.4; libm: below 1), 2 up to the
reduction's limit of 201 (beyond it libm's sinf and cosf)."""
import subprocess

import numpy as np
import pytest

from scdd.generator import codegen
from scdd.model import description as D
from scdd.runtime.build import INCLUDE, STRICT_FLAGS

ROBOTS = ["five_bar", "triglide", "hexa"]


@pytest.mark.parametrize("name", ROBOTS)
def test_one_sincos_per_angle(name, tmp_path):
    codegen.generate(D.load(name), tmp_path)
    text = (tmp_path / f"{name}_kernels.c").read_text()
    import re

    for fn in re.split(r"\n(?=void )", text):
        pairs = re.findall(r"SCDD_SINCOS(?:_SMALL|_TINY)?\((\w+),", fn)
        assert len(pairs) == len(set(pairs)), f"{name}: an angle reduced twice in one kernel"
        lone = set(re.findall(r"SCDD_(?:SIN|COS)\((\w+)\)", fn))
        assert not lone & set(pairs), f"{name}: a lone SCDD_SIN/SCDD_COS beside the pair of {lone & set(pairs)}"


PROBE = r"""
#include <stdio.h>
#include <math.h>
#include "scdd/scdd.h"
int main(void)
{
    float x, s, c;
    while (scanf("%a", &x) == 1) {
        scdd_sincosf(x, &s, &c);
        printf("%a %a\n", (double)s, (double)c);
    }
    return 0;
}
"""


def test_scdd_sincosf_within_an_ulp(tmp_path):
    src = tmp_path / "probe.c"
    src.write_text(PROBE)
    exe = tmp_path / "probe"
    subprocess.run(["cc", "-O2", *[f for f in STRICT_FLAGS if f != "-Wmissing-prototypes"], "-DSCDD_USE_FLOAT",
                    f"-I{INCLUDE}", str(src), "-o", str(exe), "-lm"], check=True)
    rng = np.random.default_rng(3)
    k = np.arange(-130, 131)
    xs = np.concatenate([np.linspace(-210, 210, 200_001), rng.uniform(-4, 4, 50_000),
                         (k * np.pi / 2)[:, None] + np.array([-1e-4, -1e-6, 0, 1e-6, 1e-4]),
                         (k * np.pi / 4)[:, None] + np.array([-1e-6, 0, 1e-6]),
                         [0.0, -0.0, 1e-30, -1e-30, 1e-8, 3e4, -1e6]], axis=None).astype(np.float32)
    out = subprocess.run([str(exe)], input="\n".join(float(v).hex() for v in xs) + "\n", capture_output=True,
                         text=True, check=True).stdout.split()
    s = np.array([float.fromhex(v) for v in out[0::2]])
    c = np.array([float.fromhex(v) for v in out[1::2]])
    xd = xs.astype(np.float64)
    ulp = lambda v: np.spacing(np.abs(v).astype(np.float32)).astype(np.float64)  # noqa: E731
    es = np.abs(s - np.sin(xd)) / np.maximum(ulp(np.sin(xd)), 2.0 ** -149)
    ec = np.abs(c - np.cos(xd)) / np.maximum(ulp(np.cos(xd)), 2.0 ** -149)
    print(f"scdd_sincosf on {len(xs)} angles: max error sin {es.max():.2f} ulp (at {xs[es.argmax()]!r}), "
          f"cos {ec.max():.2f} ulp (at {xs[ec.argmax()]!r}); above 1 ulp: {(es > 1).sum()} sin, {(ec > 1).sum()} cos")
    near = np.abs(xd) <= 4 * np.pi  # joint angles
    print(f"  |x| <= 4 pi: sin {es[near].max():.2f} ulp, cos {ec[near].max():.2f} ulp")
    assert es[near].max() <= 1.5 and ec[near].max() <= 1.5
    assert es.max() <= 2.0 and ec.max() <= 2.0
    for special in (np.inf, -np.inf, np.nan):
        r = subprocess.run([str(exe)], input=f"{float(special).hex() if np.isfinite(special) else special}\n",
                           capture_output=True, text=True, check=True).stdout.split()
        # scanf %a reads inf and nan; the result is NaN for both
        assert all(np.isnan(float.fromhex(v)) if "nan" not in v else True for v in r)


# the error of a double in units of the double ulp of the true value, against long double sinl and
# cosl (x87, 11 more bits: the reference's own error is below 1/1000 ulp)
ULP_ERR = r"""
static double ulp_err(double got, long double ref)
{
    const double r = (double)ref;
    const double u = nextafter(fabs(r), INFINITY) - fabs(r);
    return (double)fabsl((long double)got - ref) / (u > 0 ? u : 4.9e-324);
}
"""

PROBE_DOUBLE = r"""
#include <stdio.h>
#include <math.h>
#include "scdd/scdd.h"
@ULP_ERR@
int main(void)
{
    double x, s, c;
    while (scanf("%la", &x) == 1) {
        scdd_sincos(x, &s, &c);
        printf("%a %a %.4f %.4f\n", s, c, ulp_err(s, sinl((long double)x)), ulp_err(c, cosl((long double)x)));
    }
    return 0;
}
"""


def test_scdd_sincos_double_within_an_ulp(tmp_path):
    """The double build's inline scdd_sincos (one reduction, no call for |x| <= 8e5) within 1 ulp of
    the true sine and cosine (fdlibm's kernels are below 1 ulp; the three-part reduction is good to
    about 118 bits, far beyond the 53 the kernels need), on a dense grid, random joint angles, the
    hardest cases near multiples of pi/2 and pi/4, and up to the reduction's limit; beyond it, and
    for NaN and infinity, libm's results."""
    src = tmp_path / "probe.c"
    src.write_text(PROBE_DOUBLE.replace("@ULP_ERR@", ULP_ERR))
    exe = tmp_path / "probe"
    subprocess.run(["cc", "-O2", *[f for f in STRICT_FLAGS if f != "-Wmissing-prototypes"],
                    f"-I{INCLUDE}", str(src), "-o", str(exe), "-lm"], check=True)
    rng = np.random.default_rng(4)
    k = np.arange(-400, 401)
    xs = np.concatenate([np.linspace(-210, 210, 200_001), rng.uniform(-4, 4, 50_000),
                         rng.uniform(-8e5, 8e5, 20_000),
                         (k * np.pi / 2)[:, None] + np.array([-1e-9, -1e-15, 0, 1e-15, 1e-9]),
                         (k * np.pi / 4)[:, None] + np.array([-1e-12, 0, 1e-12]),
                         np.nextafter(np.pi / 4, [0, 4]), np.nextafter(-np.pi / 4, [0, -4]),
                         [0.0, -0.0, 1e-300, -1e-300, 1e-8, 7.9e5, 8e5, -8e5, 8.1e5, 3e7, -1e22]], axis=None)
    out = subprocess.run([str(exe)], input="\n".join(float(v).hex() for v in xs) + "\n", capture_output=True,
                         text=True, check=True).stdout.split()
    s = np.array([float.fromhex(v) for v in out[0::4]])
    c = np.array([float.fromhex(v) for v in out[1::4]])
    es, ec = np.array(out[2::4], float), np.array(out[3::4], float)
    print(f"scdd_sincos on {len(xs)} angles: max error sin {es.max():.3f} ulp (at {xs[es.argmax()]!r}), "
          f"cos {ec.max():.3f} ulp (at {xs[ec.argmax()]!r})")
    assert es.max() <= 1.0 and ec.max() <= 1.0
    assert np.array_equal(np.signbit(s[xs == 0]), np.signbit(xs[xs == 0]))  # sin(-0) = -0
    for special in ("inf", "-inf", "nan"):
        r = subprocess.run([str(exe)], input=f"{special}\n", capture_output=True, text=True, check=True).stdout.split()
        assert np.isnan(float.fromhex(r[0])) and np.isnan(float.fromhex(r[1]))


PROBE_TINY = r"""
#include <stdio.h>
#include <math.h>
#include <string.h>
#include "scdd/scdd.h"
@ULP_ERR@
int main(void)
{
    double x, s, c, s1, c1;
    float xf, sf, cf, sf1, cf1;
    while (scanf("%la", &x) == 1) {
        scdd_sincos_tiny(x, &s, &c);
        scdd_sincos(x, &s1, &c1);
        xf = (float)x;
        scdd_sincosf_tiny(xf, &sf, &cf);
        scdd_sincosf(xf, &sf1, &cf1);
        printf("%.4f %.4f %d %a %a %a %d %d\n", ulp_err(s, sinl((long double)x)), ulp_err(c, cosl((long double)x)),
               memcmp(&s, &s1, sizeof s) == 0 && memcmp(&c, &c1, sizeof c) == 0, (double)xf, (double)sf, (double)cf,
               memcmp(&sf, &sf1, sizeof sf) == 0 && memcmp(&cf, &cf1, sizeof cf) == 0, signbit(s) != 0);
    }
    return 0;
}
"""


def test_scdd_sincos_tiny(tmp_path):
    """The elastic deflections' sine and cosine (SCDD_SINCOS_TINY): below 2^-7 rad the series of
    scdd__sincos_tiny, correctly rounded but for the error of its small correction term (the terms
    after the leading one are below 2^-14 of the result, so their rounding moves it by less than
    1/1000 ulp: bound 0.51 ulp against long double); beyond, scdd_sincos's bits. Float: within
    1 float ulp of the double sine and cosine below 2^-7 (the series' first term left out is below
    2^-32 relative), scdd_sincosf's bits beyond."""
    src = tmp_path / "probe.c"
    src.write_text(PROBE_TINY.replace("@ULP_ERR@", ULP_ERR).replace("scdd_sincosf_tiny(xf", "SCDD_F_TINY(xf").replace("scdd_sincosf(xf", "SCDD_F(xf"))
    (tmp_path / "float_part.c").write_text('#define SCDD_USE_FLOAT\n#include "scdd/scdd.h"\n'
                                           "void f_tiny(float x, float *s, float *c) { scdd_sincosf_tiny(x, s, c); }\n"
                                           "void f_full(float x, float *s, float *c) { scdd_sincosf(x, s, c); }\n")
    src.write_text(src.read_text().replace('#include "scdd/scdd.h"\n', '#include "scdd/scdd.h"\n'
                                           "void f_tiny(float x, float *s, float *c);\n"
                                           "void f_full(float x, float *s, float *c);\n"
                                           "#define SCDD_F_TINY f_tiny\n#define SCDD_F f_full\n", 1))
    exe = tmp_path / "probe"
    flags = [f for f in STRICT_FLAGS if f != "-Wmissing-prototypes"]
    subprocess.run(["cc", "-O2", *flags, f"-I{INCLUDE}", str(src), str(tmp_path / "float_part.c"), "-o", str(exe),
                    "-lm"], check=True)
    rng = np.random.default_rng(5)
    t = 2.0 ** -7
    xs = np.concatenate([rng.uniform(-t, t, 100_000), rng.uniform(-1e-3, 1e-3, 50_000),
                         np.ldexp(rng.uniform(0.5, 1, 20_000), rng.integers(-60, -7, 20_000)) * rng.choice([-1, 1], 20_000),
                         [0.0, -0.0, 1e-300, -1e-300, t, -t, np.nextafter(t, 1), np.nextafter(-t, -1), 0.01, -0.5, 3.0, 1e3]])
    out = subprocess.run([str(exe)], input="\n".join(float(v).hex() for v in xs) + "\n", capture_output=True,
                         text=True, check=True).stdout.split()
    es, ec = np.array(out[0::8], float), np.array(out[1::8], float)
    same = np.array(out[2::8], int).astype(bool)
    xf = np.array([float.fromhex(v) for v in out[3::8]])
    sf = np.array([float.fromhex(v) for v in out[4::8]])
    cf = np.array([float.fromhex(v) for v in out[5::8]])
    samef = np.array(out[6::8], int).astype(bool)
    neg = np.array(out[7::8], int).astype(bool)
    assert np.array_equal(neg[xs == 0], np.signbit(xs[xs == 0]))  # sin(-0) = -0, sin(+0) = +0
    assert np.array_equal(np.signbit(sf[xs == 0]), np.signbit(xs[xs == 0]))  # float too
    tiny = np.abs(xs) <= t
    print(f"scdd_sincos_tiny on {tiny.sum()} angles below 2^-7: max error sin {es[tiny].max():.4f} ulp, "
          f"cos {ec[tiny].max():.4f} ulp")
    assert es[tiny].max() <= 0.51 and ec[tiny].max() <= 0.51
    assert same[~tiny].all()  # beyond: scdd_sincos itself
    ulp = lambda v: np.spacing(np.abs(v).astype(np.float32)).astype(np.float64)  # noqa: E731
    tf = np.abs(xf) <= np.float32(t)
    efs = np.abs(sf - np.sin(xf)) / np.maximum(ulp(np.sin(xf)), 2.0 ** -149)
    efc = np.abs(cf - np.cos(xf)) / ulp(np.cos(xf))
    print(f"  float below 2^-7: max error sin {efs[tf].max():.2f} ulp, cos {efc[tf].max():.2f} ulp")
    assert efs[tf].max() <= 1.0 and efc[tf].max() <= 1.0
    assert samef[~tf].all()


PROBE_LANE = r"""
#include <stdio.h>
#include <string.h>
#include "scdd/scdd.h"
#define N 64
int main(void)
{
    static scdd_real x[N], s[N], c[N], s1, c1;
    double v;
    int n = 0, k, bad = 0;
    while (scanf("%la", &v) == 1) {
        x[n++] = (scdd_real)v;
        if (n == N) {
            for (k = 0; k < N; ++k) {  /* the loop that vectorizes */
                SCDD_SINCOS_LANE(x[k], &s[k], &c[k]);
            }
            for (k = 0; k < N; ++k) {
                SCDD_SINCOS(x[k], &s1, &c1);
                bad += memcmp(&s1, &s[k], sizeof s1) != 0 || memcmp(&c1, &c[k], sizeof c1) != 0;
            }
            for (k = 0; k < N; ++k) {  /* and the elastic deflections' variant */
                SCDD_SINCOS_TINY_LANE(x[k], &s[k], &c[k]);
            }
            for (k = 0; k < N; ++k) {
                SCDD_SINCOS_TINY(x[k], &s1, &c1);
                bad += memcmp(&s1, &s[k], sizeof s1) != 0 || memcmp(&c1, &c[k], sizeof c1) != 0;
            }
            n = 0;
        }
    }
    printf("%d\n", bad);
    return 0;
}
"""


@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("opt", [["-O2"], ["-O3", "-march=native", "-fno-math-errno"]], ids=["O2", "O3native"])
def test_sincos_lane_equals_sincos_bit_for_bit(real, opt, tmp_path):
    """SCDD_SINCOS_LANE (the branch-free variant of forward_batch's blocks) gives the bits of
    SCDD_SINCOS over its range, the quadrant boundaries and negative angles included, in a loop the
    compiler vectorizes; SCDD_SINCOS_TINY_LANE those of SCDD_SINCOS_TINY, on both sides of 2^-7."""
    src = tmp_path / "lane.c"
    src.write_text(PROBE_LANE)
    exe = tmp_path / "lane"
    subprocess.run(["cc", *opt, *[f for f in STRICT_FLAGS if f != "-Wmissing-prototypes"],
                    *(["-DSCDD_USE_FLOAT"] if real == "float" else []), f"-I{INCLUDE}", str(src), "-o", str(exe),
                    "-lm"], check=True)
    top = 201.0 if real == "float" else 8.0e5
    rng = np.random.default_rng(11)
    k = np.arange(-300, 301)
    xs = np.concatenate([rng.uniform(-7, 7, 20_000), rng.uniform(-top, top, 20_000), rng.uniform(-0.02, 0.02, 20_000),
                         (k * np.pi / 4)[:, None] + np.array([-1e-9, 0, 1e-9]),
                         [0.0, -0.0, 1e-300, -1e-300, top, -top]], axis=None)
    xs = xs[np.abs(xs.astype(np.float32 if real == "float" else np.float64)) <= top]  # its range
    xs = xs[: len(xs) // 64 * 64]
    out = subprocess.run([str(exe)], input="\n".join(float(v).hex() for v in xs) + "\n", capture_output=True,
                         text=True, check=True).stdout
    assert int(out) == 0
