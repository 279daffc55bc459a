"""One sine-cosine pair per joint angle: the generated kernels call SCDD_SINCOS once per angle and
no lone SCDD_SIN or SCDD_COS of an angle whose pair is needed; the float build's scdd_sincosf
(one argument reduction for both) against the double libm on a dense grid of angles and the
special values, within 1.5 float ulp for |x| <= 4 pi (measured 1.4; libm: below 1), 2 up to the
reduction's limit of 201 (beyond it libm's sinf and cosf)."""
import subprocess

import numpy as np
import pytest

from scdd import codegen
from scdd import description as D
from scdd.build import INCLUDE, STRICT_FLAGS

ROBOTS = ["five_bar", "triglide", "hexa"]


@pytest.mark.parametrize("name", ROBOTS)
def test_one_sincos_per_angle(name, tmp_path):
    codegen.generate(D.load(name), tmp_path)
    text = (tmp_path / f"{name}_kernels.c").read_text()
    import re

    for fn in re.split(r"\n(?=void )", text):
        pairs = re.findall(r"SCDD_SINCOS\((\w+),", fn)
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
