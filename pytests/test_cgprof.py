"""The bench's breakdown of a forward call by function (scdd.bench.cgprof): self costs only (a call's
inclusive cost is not counted twice), inlined lines given to the function they were written in,
and the groups adding up to the whole per-call count that callgrind's summary gives."""
import re
import shutil
import subprocess

import pytest

from scdd.bench import cgprof, timing
from scdd.model import description as D

SRC = """static int helper(int x);
static inline int small(int x)
{
    return x + 1;
}

int outer(int a,
          int b)
{
    return small(a) * b;
}
"""

OUT = """# callgrind format
events: Ir
summary: 999
ob=/x/prog
fl=/src/a.c
fn=outer
9 10
fi=/src/a.c
4 7
fe=/src/a.c
10 3
cfi=/src/a.c
cfn=small
calls=2 4
10 500
fn=main
fl=/src/main.c
1 5
ob=/lib/libm.so.6
fl=./s_sin.c
fn=sin
12 40
"""


def test_line_costs_and_mapping(tmp_path):
    (tmp_path / "a.c").write_text(SRC)
    assert [(lo, hi, n) for lo, hi, n in cgprof.functions_of(tmp_path / "a.c")] == [(2, 5, "small"), (7, 11, "outer")]
    small = tmp_path / "small.out"
    small.write_text(OUT.replace("/src/a.c", str(tmp_path / "a.c")))
    costs = cgprof.line_costs(small)
    # the inclusive 500 after calls= is not a self cost; the inlined line 4 counts in a.c
    assert sum(costs.values()) == 10 + 7 + 3 + 5 + 40
    large = tmp_path / "large.out"
    large.write_text(small.read_text().replace("\n9 10\n", "\n9 30\n").replace("\n4 7\n", "\n4 27\n")
                     .replace("\n12 40\n", "\n12 80\n"))
    groups, fns = cgprof.breakdown(small, large, 10, [tmp_path / "a.c"], "robot")
    assert fns == {"outer": 2.0, "small": 2.0, "libm": 4.0}
    assert groups == {"dispatch and glue": 4.0, "libm": 4.0}


@pytest.mark.skipif(not shutil.which("valgrind"), reason="valgrind not installed")
def test_breakdown_adds_up_to_the_call(tmp_path):
    desc = D.load("five_bar")
    exe = timing.build_harness(desc, tmp_path / "h")
    groups, fns = cgprof.profile(exe, lambda n: [str(n), "0", "0"], 5, 15, tmp_path,
                                 cgprof.harness_sources(tmp_path / "h"), desc.name)
    total = []
    for n in (5, 15):
        out = tmp_path / f"cgprof_{n}.out"
        total.append(int(re.search(r"summary: (\d+)", out.read_text()).group(1)))
    per_call = (total[1] - total[0]) / (15 * 10)
    assert abs(sum(groups.values()) - per_call) < 0.5, (groups, per_call)
    # every instruction of the call is in a function of the sources (the double build's sine and
    # cosine are inline: nothing in libm), and the chains' kernels are found as such. "other" may
    # hold a few instructions of the harness's clock (the vDSO's clock_gettime retries its read when
    # the kernel updates the time, a varying count around each of the 15 timed repeats)
    assert groups.get("other", 0) < 0.002 * per_call and groups.get("libm", 0) < 0.5, groups
    assert fns[f"{desc.name}_chain0_dynamics"] > 100 and groups["kernels"] >= fns[f"{desc.name}_chain0_dynamics"]
    assert groups["sin/cos"] > 0 and groups["factorizations"] > 0 and groups["checks"] > 0
