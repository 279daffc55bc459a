"""Reliability in the test command: the C core, the generated code of the three robots, the C
tests, the plant and the controller built with AddressSanitizer + UndefinedBehaviorSanitizer, and
short fuzz runs of the description parser and generator, the loop's message decoding (the
plant's command check) and the generated entry points. The long runs are separate commands
(`scdd fuzz --long`, `scdd longrun`, `scdd hil --duration 600`)."""
import json

import pytest

from scdd.loop import hil

from scdd.verify import reliability


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("fuzz") / "fuzz.json"
    rep = reliability.fuzz(short=True, seed=1, quiet=True, out=out)
    print("\n" + json.dumps(rep["targets"], indent=1))
    return rep


def test_c_tests_and_fuzzers_clean_under_the_sanitizers(report):
    """reliability.fuzz raises on any sanitizer report, broken contract or non-zero exit: reaching
    here means test_linalg, test_consistency (3 robots), the dynamics fuzzers and the message fuzzer
    ran clean. What they covered must be what was asked for."""
    t = report["targets"]
    for r in reliability.ROBOTS:
        out = t[f"dynamics_{r}"]["output"]
        assert out[0] == f"{t[f'dynamics_{r}']['inputs']} inputs"
        # the inputs reached both sides of the contract: successes and each input error
        forward = dict(kv.split(":") for kv in out[1].split()[1:])
        assert int(forward["0"]) > 0 and int(forward["-2"]) > 0 and int(forward["-6"]) > 0
    msg = t["messages_five_bar"]["output"]
    for what in ("accepted", "undecodable", "bad value", "stale"):
        n = int(msg.split(what)[1].split()[0].strip(",;"))
        assert n > 0, what


def test_mutated_descriptions_end_in_a_clear_error_or_valid_code(report):
    d = report["targets"]["descriptions"]
    assert d["inputs"] >= 100 and d["valid"] > 0 and d["rejected"] > 0 and d["compiled"] > 0


def test_loop_under_the_sanitizers(tmp_path):
    """Plant and controller built with ASan + UBSan run the loop (with bad commands injected):
    no sanitizer report in their output, and the loop's figures are those of a working loop."""
    m = hil.run("five_bar", duration=2.0, out=tmp_path, rate=1000.0, watchdog_ms=50.0, quiet=True, sanitize=True,
                inject=[("nan_command", 0.6), ("truncated", 0.8), ("stale", 1.0)])
    for prog in ("plant", "controller"):
        err = (tmp_path / f"{prog}.stderr").read_text()
        assert "Sanitizer" not in err and "runtime error" not in err, err[-2000:]
    assert m["accepted_commands"] > 1000 and m["rejected_commands"] >= 2 and m["decode_errors"] >= 1
