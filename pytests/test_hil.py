"""The simulated real-time loop: plant and controller over LCM in a private network namespace."""
import csv
import json

import numpy as np
import pytest

from scdd import hil

RATE = 1000.0


@pytest.fixture(scope="module")
def run5(tmp_path_factory):
    out = tmp_path_factory.mktemp("hil5")
    # the watchdog is tested below; here it is long so that a stall of this shared machine (up to
    # ~0.1 s is seen) does not zero the torques in the middle of the move
    m = hil.run("five_bar", duration=5.0, out=out, rate=RATE, watchdog_ms=300.0, quiet=True)
    return out, m


def test_only_loopback_in_the_namespace(run5):
    _, m = run5
    assert m["namespace_links"] == ["lo"]


def test_sequence_numbers_in_the_log(run5):
    """The log holds the plant's states and the controller's commands in order, with their
    sequence numbers. On this machine the logger has been seen to miss a burst of a few ms (0 to
    25 of ~4500 messages in a 5 s run; the receivers themselves lost none): the test allows 1 %
    and the metrics report the gaps."""
    out, m = run5
    _, _, _, pydir = hil.build("five_bar")
    states, commands, bad = hil.read_log(out / "run.lcmlog", "five_bar", pydir)
    print({k: m[k] for k in ("ticks", "deadline_misses", "period_jitter_us", "compute_us", "lost_states",
                             "lost_commands", "watchdog_trips", "tracking_error_rms", "log_state_seq_gaps",
                             "log_command_seq_gaps")})
    assert bad == 0
    s = [x.seq for x in states]
    c = [x.seq for x in commands]
    assert s == sorted(set(s)) and c == sorted(set(c))  # in order, no duplicates
    assert s[0] == 0 and s[-1] == m["ticks"] - 1
    assert len(s) >= 0.99 * m["ticks"] and len(c) >= 0.99 * (c[-1] - c[0] + 1)
    assert m["log_state_seq_gaps"] == m["ticks"] - len(s)
    assert m["lost_states"] <= 0.01 * m["ticks"] and m["lost_commands"] <= 0.01 * m["ticks"]
    # the plant ran the whole time (generous: this machine is shared; misses realign the clock)
    assert m["ticks"] > 0.5 * 5.0 * RATE
    assert m["period_jitter_us"]["p50"] < 1000 and m["compute_us"]["p50"] < 1000


def test_tracking(run5):
    """PD plus rigid inverse-dynamics feedforward tracks the reference move of the elastic robot:
    open loop the rigid feedforward alone leaves 2.6e-7 m (scdd reproduce); the bound 1e-3 m is
    generous for a shared machine whose stalls delay commands."""
    _, m = run5
    assert m["tracking_error_rms"] < 1e-3


def test_log2csv_round_trip(run5, tmp_path):
    out, m = run5
    n = hil.log2csv(out / "run.lcmlog", tmp_path / "run.csv")
    _, _, _, pydir = hil.build("five_bar")
    states, _, _ = hil.read_log(out / "run.lcmlog", "five_bar", pydir)
    with open(tmp_path / "run.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "tau_1", "tau_2", "q_1", "q_2", "x", "y", "F_1", "F_2"]
    assert n == len(states) == len(rows) - 1
    for s, r in zip(states[::97], rows[1::97]):
        got = np.array([float(v) for v in r])
        want = np.array([s.utime * 1e-6, *s.tau_cmd, *s.q_a, *s.tip[:2], *s.arm_force])
        assert np.array_equal(got, want)


def test_fault_injection(tmp_path):
    """NaN commands and garbage bytes are rejected and counted; a killed controller puts the plant
    in safe mode within the watchdog limit, and the plant keeps running."""
    wd = 50.0
    m = hil.run("five_bar", duration=3.0, out=tmp_path, rate=RATE, watchdog_ms=wd, quiet=True,
                inject=[("nan_command", 0.8), ("garbage", 1.0), ("kill_controller", 1.5)])
    assert m["rejected_commands"] >= 1 and m["decode_errors"] >= 1
    _, _, _, pydir = hil.build("five_bar")
    states, _, _ = hil.read_log(tmp_path / "run.lcmlog", "five_bar", pydir)
    cmd_seq = np.array([s.cmd_seq for s in states])
    status = np.array([s.status for s in states])
    last = int(np.argmax(cmd_seq == cmd_seq.max()))  # first tick that saw the last command
    after = status[last:]
    # safe mode within the watchdog limit (in ticks, plus one for the check's own tick) and it stays
    k = int(np.argmax(after & 1))
    assert after[k] & 1 and k <= wd * RATE / 1000 + 1
    assert np.all(after[k:] & 1)
    assert len(after) - k > 100  # the plant went on publishing
    assert m["watchdog_trips"] >= 1
    assert json.loads((tmp_path / "metrics.json").read_text())["namespace_links"] == ["lo"]
