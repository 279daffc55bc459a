"""The generated code runs on an emulated Cortex-M4F (QEMU mps2-an386, hard float): FIVE-BAR forward
(SCDD, L-D'A, KKT), inverse (17) and RK4 steps in double and float agree with the host's double
run; the instruction counts are calibrated against a loop of known length and an instruction
trace; a bad address, a stack overflow and a hang are reported as such, within seconds."""
import time

import pytest

from scdd import cli

from scdd.verify import target_run
from scdd.model import description as D

try:
    target_run.check_tools()
    MISSING = None
except target_run.TargetError as e:
    MISSING = str(e)

needs_target = pytest.mark.skipif(MISSING is not None, reason=f"no emulated target: {MISSING}")

# double: the same IEEE-754 arithmetic as the host (ISO C mode: no contraction into fused
# multiply-adds), only libm's sin/cos may differ by an ulp, amplified by the problem's conditioning
# (below 1e3, pytests/test_float.py): round-off level. float: the acceptance figure of the float
# build; the host float build's errors are bounded function by function in pytests/test_float.py,
# and the target's float arithmetic is the same
DOUBLE_BOUND = 1e-12
FLOAT_BOUND = 1e-3


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One build and run per precision for the whole module."""
    return target_run.run_robot(D.load("five_bar"), n_steps=10, work_dir=tmp_path_factory.mktemp("target"),
                                timeout_s=60)


@needs_target
@pytest.mark.parametrize("real", ["double", "float"])
def test_five_bar_agrees_with_the_host(run, real):
    bound = DOUBLE_BOUND if real == "double" else FLOAT_BOUND
    cases = {(c["function"], c["method"]): c for c in run[real]["cases"]}
    assert set(cases) == {("forward", "scdd"), ("forward", "lda"), ("forward", "kkt"), ("inverse", "form 17"),
                          ("step", "rk4 scdd")}
    for key, c in cases.items():
        print(f"{real} {key}: rel. error {c['max_rel_error_vs_host_double']:.2e}, "
              f"{c['instructions_per_call']} instructions, stack {c['stack_bytes']} B")
        assert c["max_rel_error_vs_host_double"] <= bound, (real, key, c)
        assert c["instructions_per_call"] > 0
        assert 0 < c["stack_bytes"] < run[real]["stack_size"]
        assert c["code_bytes"] == run[real]["code"]["text"] > 0
    assert 0 < run[real]["stack_high_water"] < run[real]["stack_size"]


@needs_target
@pytest.mark.parametrize("real", ["double", "float"])
def test_calibration(run, real):
    cal = run[real]["calibration"]
    print(real, cal)
    assert abs(cal["relative_error"]) <= 0.02
    assert abs(cal["slope_relative_error"]) <= 0.02


@needs_target
def test_count_matches_an_instruction_trace(tmp_path):
    tr = target_run.trace_check(tmp_path)
    print(tr)
    assert tr["traced_instructions"] > 10000
    assert abs(tr["difference"]) <= 2 * tr["resolution"]


def _elf(tmp_path, body):
    src = tmp_path / "bad.c"
    src.write_text('#include <stdint.h>\n#include "scdd_target.h"\nvolatile uint32_t sink;\n' + body)
    return target_run.build_elf(None, src, tmp_path / "build")


@needs_target
def test_bad_address_is_a_fault(tmp_path):
    elf = _elf(tmp_path, "int main(void)\n{\n    sink = *(volatile uint32_t *)0x90000000u;\n    return 0;\n}\n")
    t = time.monotonic()
    with pytest.raises(target_run.TargetError, match=r"FAULT BusFault .*bfar=0x90000000"):
        target_run.run_elf(elf, timeout_s=10)
    assert time.monotonic() - t < 5


@needs_target
def test_stack_overflow_is_caught_by_the_guard(tmp_path):
    elf = _elf(tmp_path, """static uint32_t deep(uint32_t n)
{
    volatile uint32_t buf[128];
    buf[0] = n;
    buf[127] = n;
    return n ? deep(n - 1) + buf[0] + buf[127] : 0;
}
int main(void)
{
    sink = deep(1000000u);
    return 0;
}
""")
    with pytest.raises(target_run.TargetError, match="FAULT stack overflow"):
        target_run.run_elf(elf, timeout_s=10)


@needs_target
def test_hang_is_a_timeout(tmp_path):
    elf = _elf(tmp_path, "int main(void)\n{\n    for (;;)\n        sink++;\n}\n")
    t = time.monotonic()
    with pytest.raises(target_run.TargetError, match=r"did not finish within 2 s .*hang or fault loop"):
        target_run.run_elf(elf, timeout_s=2)
    assert time.monotonic() - t < 5


def test_missing_tools_are_named(monkeypatch, capsys):
    monkeypatch.setenv("PATH", "")
    with pytest.raises(target_run.TargetError, match="qemu-system-arm"):
        target_run.check_tools()
    assert cli.main(["embedded", "five_bar", "--run"]) == 1
    err = capsys.readouterr().err
    assert "install" in err and "qemu-system-arm" in err and "Traceback" not in err


@needs_target
def test_cli_writes_the_json_into_a_new_folder(tmp_path, capsys):
    out = tmp_path / "new" / "folder" / "five_bar.json"
    assert cli.main(["embedded", "five_bar", "--run", "--json", str(out)]) == 0
    import json

    rep = json.loads(out.read_text())
    assert {c["real"] for c in rep["cases"]} == {"float", "double"} and rep["static"]["float"]["text"] > 0


def test_cli_refuses_a_bad_timeout(capsys):
    for bad in ("nan", "-1", "0"):
        assert cli.main(["embedded", "five_bar", "--run", "--timeout", bad]) == 2
        assert "--timeout must be a positive number" in capsys.readouterr().err


def _alive(pid):
    """The process exists and is not a zombie (an orphan's zombie waits for its new parent)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_timeout_kills_the_emulator_a_wrapper_started(tmp_path, monkeypatch):
    """A qemu-system-arm that is a wrapper script: the timeout must end the emulator it started
    (here a long sleep), not just the wrapper; no tools needed."""
    pidfile = tmp_path / "child.pid"
    wrapper = tmp_path / "bin" / "qemu-system-arm"
    wrapper.parent.mkdir()
    wrapper.write_text(f"#!/bin/sh\nsleep 300 &\necho $! > {pidfile}\nwait\n")
    wrapper.chmod(0o755)
    monkeypatch.setenv("PATH", f"{wrapper.parent}:/usr/bin:/bin")
    t = time.monotonic()
    with pytest.raises(target_run.TargetError, match="did not finish within 1 s"):
        target_run.run_elf(tmp_path / "x.elf", timeout_s=1)
    assert time.monotonic() - t < 5
    pid = int(pidfile.read_text())
    deadline = time.monotonic() + 2
    while _alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(pid), f"the wrapper's child {pid} survived the timeout"
