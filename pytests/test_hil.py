"""The simulated real-time loop: plant and controller over LCM in a private network namespace."""
import csv
import json
import math

from pathlib import Path

import numpy as np
import pytest

from scdd.logs import columns
from scdd.loop import hil

RATE = 1000.0


@pytest.fixture(scope="module")
def run5(tmp_path_factory):
    out = tmp_path_factory.mktemp("hil5")
    # the watchdog is tested below; here it is long so that a stall of this shared machine (up to
    # ~0.1 s is seen) does not zero the torques in the middle of the move
    # exact sensors: the tracking and log tests below compare with the model itself
    m = hil.run("five_bar", duration=5.0, out=out, rate=RATE, watchdog_ms=300.0, quiet=True, miss_budget=None,
                ideal_sensors=True)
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
    n = columns.log2csv(out / "run.lcmlog", tmp_path / "run.csv")
    _, _, _, pydir = hil.build("five_bar")
    states, _, _ = hil.read_log(out / "run.lcmlog", "five_bar", pydir)
    with open(tmp_path / "run.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "tau_1", "tau_2", "q_1", "q_2", "x", "y", "F_1", "F_2"]
    # a row's input is the one acting from its time on: the next state's command in effect (the
    # state's own acted during the tick before it); a state whose successor is not logged has no row
    by_seq = {s.seq: s for s in states}
    kept = [s for s in states if s.seq + 1 in by_seq]
    assert n == len(kept) == len(rows) - 1 and len(kept) >= len(states) - 1 - m["log_state_seq_gaps"]
    for s, r in zip(kept[::97], rows[1::97]):
        got = np.array([float(v) for v in r])
        want = np.array([s.utime * 1e-6, *by_seq[s.seq + 1].tau_cmd, *s.q_a, *s.tip[:2], *s.arm_force])
        assert np.array_equal(got, want)


def _lcm_gen_classes(desc, folder):
    """The lcm-gen Python classes of a robot's messages (the independent reference of the layout
    decoder), generated into ``folder`` and loaded by file, so that nothing lands on sys.path."""
    import importlib.util
    import subprocess

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "m.lcm").write_text(hil.msg_types(desc))
    subprocess.run([str(hil.lcm_root() / "bin" / "lcm-gen"), "--python", "--ppath", str(folder), str(folder / "m.lcm")],
                   check=True, capture_output=True)
    out = []
    for kind in ("state", "command"):
        name = f"{desc.name}_{kind}"
        spec = importlib.util.spec_from_file_location(f"_ref_{name}", folder / "scdd_msgs" / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        out.append(getattr(mod, name))
    return out


def test_layout_decoder_agrees_with_lcm_gen(tmp_path):
    """scdd.logs.lcmmsg decodes the loop's messages from their layout (size, fingerprint, members) without
    importing anything: on random messages encoded by lcm-gen's own classes it returns every member
    exactly, for all three robots; bytes of another robot's type, truncated or extended by a byte,
    or with one fingerprint bit flipped are not decoded."""
    from scdd.model import description as D
    from scdd.logs import lcmmsg

    rng = np.random.default_rng(3)
    encoded = {}
    for name in ("five_bar", "triglide", "hexa"):
        desc = D.load(name)
        classes = _lcm_gen_classes(desc, tmp_path / name)
        for cls, dec in zip(classes, lcmmsg.decoders(desc)):
            msgs, datas = [], []
            for _ in range(20):
                m = cls()
                for member, typ, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
                    if typ == "double":
                        v = (rng.standard_normal(dims[0]) * 10.0 ** rng.integers(-300, 300, dims[0])).tolist() \
                            if dims else float(rng.standard_normal())
                    else:
                        bits = 31 if typ == "int32_t" else 63
                        v = int(rng.integers(-(1 << bits), 1 << bits))
                    setattr(m, member, v)
                msgs.append(m)
                datas.append(m.encode())
            assert dec.size == len(datas[0]) and all(dec.matches(d) for d in datas)
            got, bad = dec.decode_many(datas)
            assert bad == 0 and len(got) == len(msgs)
            for g, m in zip(got, msgs):
                for member in cls.__slots__:
                    want = getattr(m, member)
                    assert getattr(g, member) == (list(want) if isinstance(want, (list, tuple)) else want), member
                    assert type(getattr(g, member)) is type(want) or isinstance(want, (list, tuple))
            d = datas[0]
            flipped = bytes([d[0] ^ 0x10]) + d[1:]
            assert dec.decode_many([d[:-1], d + b"\0", flipped]) == ([], 3)
            encoded[(name, cls.__name__.split("_")[-1])] = d
    fb_state = lcmmsg.decoders(D.load("five_bar"))[0]
    assert not any(fb_state.matches(d) for k, d in encoded.items() if k != ("five_bar", "state"))


def _plant_a_log_folder(root, log, cfg, relative):
    """A log folder R as received from anyone: the log, and a hil_config.json whose pydir points at
    planted message modules that write a marker file when imported."""
    import json as json_

    folder = root / "R"
    folder.mkdir()
    (folder / "run.lcmlog").write_bytes(Path(log).read_bytes())
    marker = root / "marker"
    evil = root / "evil" / "scdd_msgs"
    evil.mkdir(parents=True)
    code = f"open({str(marker)!r}, 'a').write('imported')\n"
    (evil / "__init__.py").write_text(code)
    for kind in ("state", "command"):
        (evil / f"{cfg['robot']}_{kind}.py").write_text(code)
    cfg = dict(cfg, pydir="evil" if relative else str(root / "evil"))  # relative: against the reader's folder
    (folder / "hil_config.json").write_text(json_.dumps(cfg))
    return folder, marker


@pytest.mark.parametrize("relative", [False, True], ids=["absolute_pydir", "relative_pydir"])
def test_a_log_folder_names_no_code_to_import(run5, tmp_path, relative):
    """`scdd log2csv R/run.lcmlog`, run from R's parent, with a hil_config.json whose pydir points at
    planted scdd_msgs modules (absolute, or relative to the reader's folder): the planted code never
    runs (its marker file is not written), and the CSV holds the log's states, decoded here with the
    classes of scdd's own build, row for row and bit for bit."""
    import subprocess
    import sys

    out, _ = run5
    cfg = json.loads((out / "hil_config.json").read_text())
    folder, marker = _plant_a_log_folder(tmp_path, out / "run.lcmlog", cfg, relative)
    r = subprocess.run([sys.executable, "-m", "scdd", "log2csv", "R/run.lcmlog", "-o", "R/run.csv"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert not marker.exists(), "the planted module was imported"
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    _, _, _, pydir = hil.build("five_bar")  # scdd's own build: trusted
    states, commands, _ = hil.read_log(out / "run.lcmlog", "five_bar", pydir)
    by_seq = {s.seq: s for s in states}
    want = [[s.utime * 1e-6, *by_seq[s.seq + 1].tau_cmd, *s.q_a, *s.tip[:2], *s.arm_force]
            for s in states if s.seq + 1 in by_seq]
    with open(folder / "run.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "tau_1", "tau_2", "q_1", "q_2", "x", "y", "F_1", "F_2"]
    assert len(want) > 1000 and np.array_equal(np.array(rows[1:], dtype=float), np.array(want))


def test_diagnose_of_a_planted_log_folder_imports_nothing(tmp_path):
    """`scdd diagnose five_bar R/run.lcmlog` on a log folder whose hil_config.json points at planted
    modules (relative to the reader's folder): the planted code never runs, and the diagnosis of the
    log (a synthesized dataset with an actuator gain of 0.8, written with lcm-gen's classes) is the
    diagnosis of the same data as a CSV."""
    import subprocess
    import sys

    from conftest import write_state_log
    from scdd.model import description as D
    from scdd.analysis import measured, synth

    m, _ = synth.synth("five_bar", "actuator_gain", {"gain": 0.8}, seed=4, duration=3.0)
    st_cls, _ = _lcm_gen_classes(D.load("five_bar"), tmp_path / "ref")
    write_state_log(tmp_path / "made.lcmlog", m, st_cls, hil.CHANNEL_STATE)
    folder, marker = _plant_a_log_folder(tmp_path, tmp_path / "made.lcmlog", {"robot": "five_bar"}, relative=True)
    measured.write_csv(tmp_path / "d.csv", m)
    got = {}
    for name, data in (("log", "R/run.lcmlog"), ("csv", "d.csv")):
        r = subprocess.run([sys.executable, "-m", "scdd", "diagnose", "five_bar", data, "--out", f"out_{name}",
                            "--no-plots"], cwd=tmp_path, capture_output=True, text=True)
        assert not marker.exists(), "the planted module was imported"
        assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
        got[name] = json.loads((tmp_path / f"out_{name}" / "diagnosis.json").read_text())
    assert got["log"]["effect"] == got["csv"]["effect"] == "actuator_gain"
    assert got["log"]["parameters"] == got["csv"]["parameters"]


def test_fault_injection(tmp_path):
    """NaN commands and garbage bytes are rejected and counted; a killed controller puts the plant
    in safe mode within the watchdog limit, and the plant keeps running."""
    wd = 50.0
    m = hil.run("five_bar", duration=3.0, out=tmp_path, rate=RATE, watchdog_ms=wd, quiet=True, miss_budget=None,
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


def _states(out):
    _, _, _, pydir = hil.build("five_bar")
    parts = [out / "run.lcmlog", *sorted(out.glob("run.part*.lcmlog"))]
    return [s for p in parts for s in hil.read_log(p, "five_bar", pydir)[0]]


def test_bad_commands_are_rejected_and_the_loop_goes_on(tmp_path):
    """Out-of-limit torques, a stale timestamp, a replayed message, a wrong fingerprint and a
    truncated payload: each refused and counted (decode errors for the last two, stale for the
    replay and the old timestamp), none of them reaches the plant, and the commands around them keep
    it out of safe mode."""
    m = hil.run("five_bar", duration=3.0, out=tmp_path, rate=RATE, watchdog_ms=50.0, quiet=True, miss_budget=None,
                inject=[("out_of_limit", 0.8), ("stale", 1.0), ("replay", 1.2), ("wrong_fingerprint", 1.4),
                        ("truncated", 1.6)])
    assert m["stale_commands"] >= 2
    assert m["decode_errors"] >= 2
    assert m["rejected_commands"] >= 3  # out of limit, stale, replay
    states = _states(tmp_path)
    tau = np.array([s.tau_cmd for s in states])
    assert np.all(np.abs(tau) < 50.0) and np.all(np.isfinite(tau))  # nothing bad was applied
    status = np.array([s.status for s in states])
    started = int(np.argmax((status & 1) == 0))
    assert not np.any(status[started:] & 1), "a refused command must not starve the plant into safe mode"


def test_controller_killed_and_restarted(tmp_path):
    """Safe mode within the watchdog limit after the kill; the restarted controller counts its
    sequence from 0 again, and the plant takes its fresh commands and leaves safe mode."""
    wd = 50.0
    m = hil.run("five_bar", duration=4.0, out=tmp_path, rate=RATE, watchdog_ms=wd, quiet=True, miss_budget=None,
                inject=[("kill_controller", 1.2), ("restart_controller", 2.0)])
    states = _states(tmp_path)
    status = np.array([s.status for s in states])
    seq = np.array([s.cmd_seq for s in states])
    drop = int(np.argmax(np.diff(seq) < 0)) + 1  # the first state with the new controller's command
    assert seq[drop] < seq[drop - 1] and drop > 0
    started = int(np.argmax((status & 1) == 0))  # the first command ended the start-up's safe mode
    safe = started + np.flatnonzero(status[started:drop] & 1)
    assert safe.size > 0 and np.all(status[safe[0]:drop] & 1)  # safe from the trip until the restart
    assert not np.any(status[drop + 5:] & 1)  # and out of it with fresh commands
    assert m["watchdog_trips"] >= 1 and m["accepted_commands"] > 0


def test_logger_killed_and_restarted_loses_only_its_downtime(tmp_path):
    """The states logged by the two loggers cover every tick except those published while no
    logger ran; the metrics report exactly that gap."""
    m = hil.run("five_bar", duration=4.0, out=tmp_path, rate=RATE, watchdog_ms=50.0, quiet=True, miss_budget=None,
                inject=[("kill_logger", 1.5), ("restart_logger", 2.0)])
    assert m["log_files"] == ["run.lcmlog", "run.part2.lcmlog"]
    seqs = sorted({s.seq for s in _states(tmp_path)})
    gaps = [(a, b) for a, b in zip(seqs, seqs[1:]) if b > a + 1]
    assert len(gaps) >= 1
    biggest = max(b - a - 1 for a, b in gaps)
    # the downtime was 0.5 s of wall time; the plant's ticks in it, give or take the machine's stalls
    assert 0.3 * RATE <= biggest <= 0.8 * RATE
    assert m["log_missing_states"] == m["ticks"] - len(seqs)
    # nothing lost besides the downtime (and the few ticks after the last logged state at shutdown)
    assert m["log_missing_states"] - biggest <= 0.01 * m["ticks"]


def test_plant_started_in_a_singular_configuration(tmp_path):
    """The FIVE-BAR's forearms collinear (type II singularity) as the plant's start: every tick
    publishes a finite state with defined status bits, whatever the controller then does (the
    elastic arms keep SCDD's closure Jacobian full rank, so the dynamics has no error here)."""
    a = math.acos(0.8)  # elbows 0.6 m apart, tip between them (as in test_bad_input)
    q0 = np.array([math.pi - a, 0.0, -(math.pi - a), a, 0.0, math.pi - a])
    m = hil.run("five_bar", duration=2.0, out=tmp_path, rate=RATE, watchdog_ms=50.0, quiet=True, miss_budget=None, q0=q0)
    states = _states(tmp_path)
    assert len(states) >= 0.95 * m["ticks"]
    for s in states:
        vals = [*s.q_a, *s.qd_a, *s.tau_cmd, *s.tip, *s.arm_force, s.closure_error]
        assert all(math.isfinite(v) for v in vals), s.seq
        assert s.status & ~7 == 0
    assert abs(states[0].q_a[0] - q0[0]) < 1e-3  # it did start there


def test_real_time_scheduling_by_role(run5, tmp_path):
    """Plant, controller and logger ask for SCHED_FIFO by role (80 / 70 / 60), lock memory, pin
    plant and controller (to two CPUs where there are two), and say what they got; with rt_priority 0 all three stay SCHED_OTHER and say so."""
    import os

    _, m = run5
    rt = m["rt"]
    assert set(rt) == {"plant", "controller", "logger"}
    if os.geteuid() == 0:  # the privilege is there: granted
        assert rt["plant"].startswith("SCHED_FIFO 80,") and rt["controller"].startswith("SCHED_FIFO 70,")
        assert rt["logger"].startswith("SCHED_FIFO 60,") and "memory locked" in rt["logger"]
        assert "memory locked" in rt["plant"] and f"CPU {hil.default_cpu()}" in rt["plant"]
        # the controller on another CPU where there is one
        assert f"CPU {hil.controller_cpu(hil.default_cpu())}," in rt["controller"]
        assert len(os.sched_getaffinity(0)) == 1 or hil.controller_cpu(hil.default_cpu()) != hil.default_cpu()
    else:  # not granted: the loop runs and the note says why
        assert "refused" in rt["plant"] or rt["plant"].startswith("SCHED_FIFO")
    m0 = hil.run("five_bar", duration=1.0, out=tmp_path, rate=RATE, watchdog_ms=300.0, quiet=True, miss_budget=None, rt_priority=0, cpu=-1)
    assert all(v.startswith("SCHED_OTHER") for v in m0["rt"].values()), m0["rt"]
    assert "no CPU pinning" in m0["rt"]["plant"]
    with pytest.raises(hil.HilError, match="rt_priority"):
        hil.run("five_bar", duration=1.0, out=tmp_path, rt_priority=5)


def _start_launcher(out, duration=20, preexec_fn=None):
    """`scdd hil five_bar` started in the background; returns once its plant runs."""
    import subprocess
    import sys
    import time

    # --miss-budget 1: the stop is under test, not this host's wake-up latency (a busy machine must
    # not refuse the rate or fail the run's budget here; test_a_run_over_its_budget... tests that)
    p = subprocess.Popen([sys.executable, "-m", "scdd", "hil", "five_bar", "--duration", str(duration), "--out",
                          str(out), "--miss-budget", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=preexec_fn)
    t = time.monotonic()
    while not (out / "plant.stderr").exists() or "plant:" not in (out / "plant.stderr").read_text():
        assert time.monotonic() - t < 120 and p.poll() is None, p.communicate()
        time.sleep(0.1)
    return p


def _loop_processes(out):
    """Processes whose command line names the run's folder (inner launcher, logger, plant,
    controller all do), this one left out."""
    import os
    import subprocess

    left = subprocess.run(["pgrep", "-f", str(out)], capture_output=True, text=True).stdout.split()
    return [x for x in left if int(x) != os.getpid()]


def _ignore_sigint():
    import signal as signal_

    signal_.signal(signal_.SIGINT, signal_.SIG_IGN)


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT", "SIGINT_ignored_at_start"])
def test_stopped_launcher_stops_its_processes(tmp_path, sig):
    """A signal to `scdd hil` stops logger, plant and controller and still writes metrics.json for
    what ran, within the 2 s the issue asks (the children exit within a tick; the old launcher
    waited 5 s for a group whose reaped-late leader kept it alive); nothing is left running. The
    third case starts the launcher with SIGINT ignored, as a background job of a non-interactive
    shell is: it installs its own handler, so SIGINT still stops it."""
    import signal as signal_
    import time

    out = tmp_path / "run"
    p = _start_launcher(out, preexec_fn=_ignore_sigint if sig.endswith("ignored_at_start") else None)
    time.sleep(1.0)
    t = time.monotonic()
    p.send_signal(getattr(signal_, sig.split("_")[0]))
    _, err = p.communicate(timeout=60)
    took = time.monotonic() - t
    assert p.returncode != 0 and "stopped" in err and "Traceback" not in err, err
    assert took < 2.0, took
    assert _loop_processes(out) == []
    m = json.loads((out / "metrics.json").read_text())
    assert m["interrupted"] and m.get("ticks", 0) > 100


def test_killed_launcher_leaves_no_loop_process_and_the_folder_is_locked(tmp_path):
    """While a run holds --out, a second run into it is refused (naming the folder), even with
    --force, and the first one's log stays; SIGKILL of the launcher (no handler can run) takes the
    inner launcher, logger, plant and controller with it within 2 s (parent-death signals)."""
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    p = _start_launcher(out)
    r = subprocess.run([sys.executable, "-m", "scdd", "hil", "five_bar", "--duration", "1", "--out", str(out),
                        "--force"], capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "in use by another scdd hil run" in r.stderr and str(out) in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert (out / "run.lcmlog").stat().st_size > 0 and p.poll() is None  # the first run goes on
    assert len(_loop_processes(out)) >= 4  # inner launcher, logger, plant, controller
    p.kill()
    p.wait()
    t = time.monotonic()
    while _loop_processes(out) and time.monotonic() - t < 2.0:
        time.sleep(0.05)
    assert _loop_processes(out) == []


def test_loop_arguments_are_checked(tmp_path):
    for kw, what in ((dict(rate=20.0), "watchdog"), (dict(watchdog_ms=float("nan")), "watchdog"),
                     (dict(watchdog_ms=1e30), "watchdog"), (dict(duration=-1.0), "duration"),
                     (dict(duration=float("nan")), "duration")):
        with pytest.raises(hil.HilError, match=what):
            hil.run("five_bar", out=tmp_path / "x", quiet=True, miss_budget=None, **kw)
    # an earlier run's log is not overwritten unless asked
    (tmp_path / "y").mkdir()
    (tmp_path / "y" / "run.lcmlog").write_bytes(b"earlier")
    with pytest.raises(hil.HilError, match="--force"):
        hil.run("five_bar", duration=1.0, out=tmp_path / "y", quiet=True, miss_budget=None)
    assert (tmp_path / "y" / "run.lcmlog").read_bytes() == b"earlier"


def test_corrupt_logs_are_errors_with_the_offset(run5, tmp_path):
    """The log reader checks every event header against the file before using it: a huge length is
    an error naming the byte offset (LCM's own reader crashed on it), one flipped sync byte costs one
    event and is reported, corruption beyond 0.1% of the file is refused."""
    from scdd.logs import lcmlog
    from scdd.analysis.measured import MeasuredDataError

    out, _ = run5
    good = (out / "run.lcmlog").read_bytes()
    events, rep = lcmlog.read(out / "run.lcmlog")
    assert rep.skipped_bytes == 0 and rep.events == len(events) > 1000
    third = events[len(events) // 3].offset
    # a data length of 2^31 in one header
    bad = bytearray(good)
    bad[third + 24:third + 28] = (2 ** 31).to_bytes(4, "big")
    (tmp_path / "huge.lcmlog").write_bytes(bytes(bad))
    ev2, rep2 = lcmlog.read(tmp_path / "huge.lcmlog")
    assert rep2.first_bad_offset == third and len(ev2) == len(events) - 1
    # one flipped byte in a sync word: one event skipped, reported, the rest read
    bad = bytearray(good)
    bad[third] ^= 0xFF
    (tmp_path / "sync.lcmlog").write_bytes(bytes(bad))
    ev3, rep3 = lcmlog.read(tmp_path / "sync.lcmlog")
    assert len(ev3) == len(events) - 1 and rep3.skipped_regions == 1 and rep3.first_bad_offset == third
    # a tenth of the sync words flipped: refused with the offset
    bad = bytearray(good)
    for e in events[1::10]:
        bad[e.offset] ^= 0xFF
    (tmp_path / "many.lcmlog").write_bytes(bytes(bad))
    with pytest.raises(MeasuredDataError, match=f"first bad header at byte {events[1].offset}"):
        lcmlog.read(tmp_path / "many.lcmlog")
    # the command line says so and exits non-zero, for log2csv as for diagnose
    import subprocess
    import sys

    for cmd in (["log2csv", str(tmp_path / "many.lcmlog"), "-o", str(tmp_path / "x.csv"), "--robot", "five_bar"],
                ["diagnose", "five_bar", str(tmp_path / "many.lcmlog"), "--out", str(tmp_path / "d"), "--no-plots"]):
        r = subprocess.run([sys.executable, "-m", "scdd", *cmd], capture_output=True, text=True)
        assert r.returncode != 0 and "corrupt LCM log" in r.stderr and "Traceback" not in r.stderr, r.stderr
    # a log given as its own output is refused before anything is written
    before = (tmp_path / "sync.lcmlog").read_bytes()
    r = subprocess.run([sys.executable, "-m", "scdd", "log2csv", str(tmp_path / "sync.lcmlog"), "-o",
                        str(tmp_path / "sync.lcmlog"), "--robot", "five_bar"], capture_output=True, text=True)
    assert r.returncode == 2 and (tmp_path / "sync.lcmlog").read_bytes() == before


def test_plant_without_the_privilege_runs_and_says_so(tmp_path):
    """Run as an unprivileged user (setpriv), the plant's SCHED_FIFO request is refused: it runs
    SCHED_OTHER and says why, on stdout and in its statistics (inside a private network namespace,
    so its messages stay on that namespace's loopback)."""
    import os
    import shutil
    import subprocess

    if os.geteuid() != 0 or shutil.which("setpriv") is None:
        pytest.skip("needs root to drop privileges with setpriv")
    import tempfile

    _, plant, _, _ = hil.build("five_bar")
    # a folder the unprivileged user can write (pytest's are root's only)
    shared = Path(tempfile.mkdtemp(prefix="scdd-unpriv-"))
    os.chmod(shared, 0o777)
    stats = shared / "stats.json"
    script = ("ip link set lo up && ip route add 224.0.0.0/4 dev lo && "
              f"setpriv --reuid=65534 --regid=65534 --clear-groups --inh-caps=-all {plant} --rate 1000 "
              f"--rt-priority 80 --cpu -1 --max-seconds 0.5 --stats {stats}")
    r = subprocess.run(["unshare", "--net", "--", "sh", "-c", script], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "plant: SCHED_FIFO 80 refused (Operation not permitted" in r.stdout, r.stdout
    note = json.loads(stats.read_text())["rt"]
    assert note.startswith("SCHED_FIFO 80 refused") and "SCHED_OTHER" in note
    assert json.loads(stats.read_text())["ticks"] > 300  # it ran its half second
    shutil.rmtree(shared)


def test_sines_trajectory_on_two_robots_in_one_process(tmp_path):
    """The excitation trajectory starts at rest (faded in), so the FIVE-BAR, which has a static
    equilibrium only for zero inputs, starts; a second robot in the same process reads its own
    message types. Tracking below 1e-5 m: the sines move the tip by up to 5 mm. It ran the whole
    2 s: every period a tick or a counted deadline miss (a host that holds the process up, as a
    loaded shared machine does, costs ticks but not periods: the plant realigns and counts them),
    and every tick logged."""
    for name in ("five_bar", "triglide"):
        # exact sensors: the bound is the model's tracking (a quantum of encoder noise in the PD adds
        # about 2e-5 m)
        m = hil.run(name, duration=2.0, out=tmp_path / name, rate=RATE, watchdog_ms=300.0, quiet=True, miss_budget=None,
                    trajectory="sines", ideal_sensors=True)
        assert m["ticks"] + m["deadline_misses"] > 1900 and m["logged_states"] == m["ticks"], (name, m)
        assert m["tracking_error_rms"] < 1e-5, (name, m["tracking_error_rms"])


def test_lcm_log_mutation_fuzz(run5):
    """300 seeded mutations of a real log (bytes of headers flipped, length fields set to random
    values, sync words broken, the file cut anywhere): the checked reader returns only events that
    lie inside the file, with their sync word, or raises MeasuredDataError; nothing else."""
    import random

    from scdd.logs import lcmlog
    from scdd.analysis.measured import MeasuredDataError

    out, _ = run5
    good = (out / "run.lcmlog").read_bytes()
    events, _ = lcmlog.read(out / "run.lcmlog")
    offsets = [e.offset for e in events]
    rng = random.Random(7)
    path = out / "fuzz.lcmlog"
    outcomes = {"read": 0, "refused": 0}
    for _ in range(300):
        b = bytearray(good)
        for _ in range(rng.randint(1, 20)):
            off = rng.choice(offsets)
            kind = rng.randrange(4)
            if kind == 0:  # a header byte
                b[off + rng.randrange(lcmlog.HEADER.size)] ^= 1 << rng.randrange(8)
            elif kind == 1:  # a length field
                pos = off + (20 if rng.random() < 0.5 else 24)
                b[pos:pos + 4] = rng.randrange(2 ** 32).to_bytes(4, "big")
            elif kind == 2:  # the sync word
                b[off:off + 4] = rng.randbytes(4)
        if rng.random() < 0.3:
            b = b[:rng.randrange(len(b))]
        path.write_bytes(bytes(b))
        try:
            evs, rep = lcmlog.read(path)
        except MeasuredDataError as e:
            assert "byte" in str(e)
            outcomes["refused"] += 1
            continue
        outcomes["read"] += 1
        for e in evs:
            assert 0 <= e.offset and e.offset + lcmlog.HEADER.size + len(e.channel) + len(e.data) <= len(b)
            assert b[e.offset:e.offset + 4] == lcmlog.SYNC_BYTES
    print(outcomes)
    assert outcomes["read"] > 0 and outcomes["refused"] > 0  # both paths were reached


def test_c_name_check_against_an_independent_rule():
    """Random strings: c_name_problem accepts exactly the ASCII C identifiers that are no keyword,
    not reserved and at most 48 long (checked here with a regular expression)."""
    import random
    import re as re_

    from scdd.model.description import C_KEYWORDS, c_name_problem

    rng = random.Random(3)
    alphabet = "aZ_9/.-é $\\\"'<>" + "".join(chr(c) for c in range(ord("a"), ord("e")))
    ok_rule = re_.compile(r"[A-Za-z_][A-Za-z0-9_]{0,47}")
    for _ in range(3000):
        name = "".join(rng.choice(alphabet) for _ in range(rng.randint(0, 52)))
        if rng.random() < 0.05:
            name = rng.choice(sorted(C_KEYWORDS))
        valid = (ok_rule.fullmatch(name) is not None and name not in C_KEYWORDS and not name.startswith("__")
                 and not (name.startswith("_") and name[1:2].isupper()))
        assert (c_name_problem(name) is None) == valid, name


def test_diagnose_names_a_log_of_another_robot(run5, tmp_path):
    import subprocess
    import sys

    out, _ = run5
    r = subprocess.run([sys.executable, "-m", "scdd", "diagnose", "triglide", str(out / "run.lcmlog"), "--out",
                        str(tmp_path / "d"), "--no-plots"], capture_output=True, text=True)
    assert r.returncode != 0 and "no state of triglide in the log" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_effect_parameters_syntax():
    """--param NAME=VALUE names the only effect's parameter; with several effects EFFECT.NAME (or a
    bare name that one effect alone has); numbers as in scdd synth, a joint name stays text. The
    plant's build depends on the baked effects (the controller's does not)."""
    from scdd.model import description

    desc = description.load("five_bar")
    assert hil.parse_params(["mass=0.5"], ["payload"], desc) == {"payload": {"mass": 0.5}}
    assert hil.parse_params(["joint=th_a2", "offset=0.005"], ["encoder_offset"], desc) == {
        "encoder_offset": {"joint": "th_a2", "offset": 0.005}}
    p = hil.parse_params(["payload.mass=0.5", "delay=0.004", "vibration.joint=th_a1"],
                         ["payload", "torque_delay", "vibration"], desc)
    assert p == {"payload": {"mass": 0.5}, "torque_delay": {"delay": 0.004}, "vibration": {"joint": "th_a1"}}
    for texts, effects, what in ((["joint=th_a1"], ["encoder_offset", "vibration"], "EFFECT.joint"),
                                 (["stiffness.factor=2"], ["payload"], "not one of"),
                                 (["mass"], ["payload"], "NAME=VALUE"), (["mass=1,x"], ["payload"], "not a number"),
                                 (["mass=1", "payload.mass=2"], ["payload"], "twice")):
        with pytest.raises(hil.HilError, match=what):
            hil.parse_params(texts, effects, desc)
    drawn = hil.draw_effects(desc, ["payload", "encoder_offset"], {"payload": {"mass": 0.5}}, seed=3)
    assert drawn[0] == ("payload", {"mass": 0.5}) and drawn[1][0] == "encoder_offset"
    assert drawn == hil.draw_effects(desc, ["payload", "encoder_offset"], {"payload": {"mass": 0.5}}, seed=3)
    for effects, params, what in ((["wind"], {}, "unknown effect"), (["payload", "payload"], {}, "twice"),
                                  (["payload"], {"payload": {"mass": -1.0}}, "mass"),
                                  (["payload"], {"payload": {"colour": 1.0}}, "no parameter")):
        with pytest.raises(hil.HilError, match=what):
            hil.draw_effects(desc, effects, params)
    assert hil.build("five_bar", effects=[("payload", {"mass": 0.5})])[0] != hil.build("five_bar")[0]


def _hil_cli(out, *args):
    import subprocess
    import sys

    # deadline misses are the budget test's (a shared machine stalls); losing data still fails the run
    r = subprocess.run([sys.executable, "-m", "scdd", "hil", "five_bar", "--out", str(out), "--watchdog-ms", "300",
                        "--trajectory", "sines", "--miss-budget", "1", *args], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads((out / "truth.json").read_text())


@pytest.mark.parametrize("effect,params,check", [
    ("payload", ["mass=0.5"], {"mass": 0.5}),
    ("encoder_offset", ["joint=th_a2", "offset=0.005"], {"joint": "th_a2", "offset": 0.005}),
], ids=["payload", "encoder_offset"])
def test_loop_with_an_effect_is_diagnosed(tmp_path, effect, params, check):
    """Loop -> log -> diagnose: the plant carries the effect (baked into its dynamics, or its
    encoders), the nominal controller tracks 8 s of sines, and the diagnosis of the LCM log names
    the effect with its parameters within 10 %."""
    from scdd.analysis import diagnose

    out = tmp_path / effect
    truth = _hil_cli(out, "--effect", effect, *sum((["--param", p] for p in params), []), "--duration", "8")
    assert truth["effects"] == [{"effect": effect, "parameters": check}]
    assert json.loads((out / "hil_config.json").read_text())["effects"] == truth["effects"]
    m = json.loads((out / "metrics.json").read_text())
    # the log covers the 8 s (periods counted from the clock) with no safe-mode stretch; how many of
    # the periods a shared host misses is the budget tests' matter, not the diagnosis's (a CI host
    # missed 24% of them and the diagnosis still has to name the effect)
    assert m["budget"]["periods"] >= 0.99 * 8 * RATE and m["watchdog_trips"] == 0
    r = diagnose.diagnose("five_bar", out / "run.lcmlog", quiet=True, plots=False)
    found = {e["effect"]: e["parameters"] for e in r["effects"]}
    print(effect, r["verdict"], found.get(effect))
    assert effect in found, r["verdict"]
    for k, v in check.items():
        if isinstance(v, str):
            assert found[effect][k] == v
        else:
            assert found[effect][k] == pytest.approx(v, rel=0.10)


def test_vibration_outside_the_model_is_unexplained(tmp_path):
    """An effect outside the model is a plant option (here a 20 Hz input on motor 1): the loop runs
    with it and the diagnosis calls it unexplained, an oscillation at its frequency."""
    from scdd.analysis import diagnose

    out = tmp_path / "vib"
    truth = _hil_cli(out, "--effect", "vibration", "--param", "joint=th_a1", "--param", "frequency=20",
                     "--param", "amplitude=0.03", "--duration", "3", "--seed", "2")
    (eff,) = truth["effects"]
    assert eff["effect"] == "vibration" and eff["parameters"]["frequency"] == 20.0
    assert truth["plant_options"][0] == "--vibration" and truth["plant_options"][1].startswith("0,0.03,20.0,")
    r = diagnose.diagnose("five_bar", out / "run.lcmlog", quiet=True, plots=False)
    assert "unexplained" in r["verdict"], r["verdict"]
    assert any(abs(u.get("peak_hz", 0) - 20.0) < 1.0 for u in r["unexplained"]), r["unexplained"]


def test_a_rate_that_cannot_hold_is_refused_before_the_run(tmp_path):
    """Stiffness 5.464e16 (1e10 times the FIVE-BAR's axial springs) needs about 1.5 million RK4
    substeps per tick at 1 kHz: the run is refused before anything is built or started (exit 2),
    the message gives the substeps and the measured work per step; the old launcher ran it, made one
    tick in 2 s and reported no deadline miss."""
    import subprocess
    import sys

    from scdd.resources import ROBOTS

    text = (ROBOTS / "five_bar.toml").read_text()
    assert text.count("stiffness = 5.464e6") == 2
    (tmp_path / "stiff.toml").write_text(text.replace("stiffness = 5.464e6", "stiffness = 5.464e16"))
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "scdd", "hil", str(tmp_path / "stiff.toml"), "--duration", "2",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "cannot hold 1000 Hz" in r.stderr and "Traceback" not in r.stderr, r.stderr
    import re

    sub = int(re.search(r"(\d+) RK4 substeps per tick", r.stderr).group(1))
    # the independent figure: the stiffest axial mode, sqrt(k / m) with the forearm's mass, at least
    # sqrt(5.464e16 / 1 kg) = 2.3e8 rad/s, and w h <= 0.25 at h = 1 ms / sub
    assert sub >= 2.3e8 / (0.25 * 1000), sub
    assert not (out / "hil_config.json").exists() and not (out / "run.lcmlog").exists()


def test_a_run_over_its_budget_exits_nonzero_with_the_figures(tmp_path):
    """The plant held up for 50 ms (SIGSTOP, then SIGCONT) misses about 50 of 1500 periods at 1 kHz
    (3.3 %), beyond a 2 % budget: the run exits 3, the message and metrics.json give the figures.
    With --rt-priority 0 there is no host probe before the run (a noisy host's probe would refuse
    the rate with exit 2 before the stall is reached, as it did on a CI host at 5.2 %); a host's
    own misses only add to the stall's."""
    import subprocess
    import sys

    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "scdd", "hil", "five_bar", "--duration", "1.5", "--out", str(out),
                        "--watchdog-ms", "300", "--stall-plant-at", "0.7", "--miss-budget", "0.02",
                        "--rt-priority", "0"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 3 and "over its budget" in r.stderr and "Traceback" not in r.stderr, r.stdout + r.stderr
    m = json.loads((out / "metrics.json").read_text())
    b = m["budget"]
    assert b["verdict"].startswith("over") and b["missed"] >= 40  # 50 ms of 1 ms periods, less the wake-up
    assert b["missed_fraction"] == b["missed"] / b["periods"] > 0.02
    assert f"{b['missed']} of {b['periods']} periods missed" in r.stderr


@pytest.mark.parametrize("hogs", [0, 2])
def test_10_khz_holds_its_budget_or_is_refused_before_it_starts(tmp_path, hogs):
    """`scdd hil five_bar --rate 10000 --duration 5`, alone and beside two CPU hogs (busy loops, as
    `yes > /dev/null` twice): either the run misses at most 0.1 % of its periods and loses no state
    or command (exit 0), or the rate is refused before the loop starts (exit 2, the probe's figures,
    no log). A run that starts and then misses its budget (exit 3) is what this host's probe must
    foresee, and fails the test."""
    import subprocess
    import sys

    hog = [subprocess.Popen(["sh", "-c", "while :; do :; done"]) for _ in range(hogs)]
    try:
        out = tmp_path / "run"
        r = subprocess.run([sys.executable, "-m", "scdd", "hil", "five_bar", "--rate", "10000", "--duration", "5",
                            "--out", str(out)], capture_output=True, text=True, timeout=600)
    finally:
        for h in hog:
            h.kill()
            h.wait()
    assert "Traceback" not in r.stderr, r.stderr
    if r.returncode == 2:
        assert "10000 Hz cannot hold on this host within the budget" in r.stderr, r.stderr
        assert not (out / "run.lcmlog").exists()
        return
    assert r.returncode == 0, r.stdout + r.stderr
    b = json.loads((out / "metrics.json").read_text())["budget"]
    assert b["missed"] <= 0.001 * b["periods"] and not any(b["lost"].values()), b
    assert b["verdict"].startswith("within"), b


# The thresholds by hand: a host within a quarter of the 0.1 % budget misses on average
# lam = 0.00025 n of n periods. 10 kHz, n = 10000 (1 s), lam = 2.5: P(X >= 5) = 0.109,
# P(X >= 6) = 0.042; 1 kHz, n = 1000 (1 s), lam = 0.25: P(X >= 1) = 0.221, P(X >= 2) = 0.026
# (Poisson tails; refused below p = 0.05).
@pytest.mark.parametrize("rate,missed,refused", [(10000.0, 6, True), (10000.0, 5, False), (1000.0, 1, False),
                                                 (1000.0, 2, True), (1000.0, 0, False)])
def test_the_host_probe_refuses_a_rate_by_counted_misses(tmp_path, rate, missed, refused):
    """The probe (the plant's tick loop with the run's work per tick spun, no messages) refuses a
    rate when its misses are unlikely for a host within a quarter of the budget (the messages and
    the logger it lacks add misses): one late wake-up of a virtual machine in 1000 periods is no
    refusal, six in 10000 at 10 kHz are. A stand-in plant reports the counts and records the work
    it was given."""
    n = int(round(rate * hil.probe_seconds(rate)))
    fake = tmp_path / "plant"
    fake.write_text("#!/bin/sh\n"
                    f"echo \"$@\" > {tmp_path / 'argv'}\n"
                    f"echo '{{\"probe_periods\": {n}, \"probe_missed\": {missed}, \"probe_worst_us\": 900}}'\n")
    fake.chmod(0o755)
    if refused:
        with pytest.raises(hil.HilRefused, match=f"with its 23.5 us of work per tick and no messages, missed {missed} "
                                                 f"of {n} periods"):
            hil.probe_host(fake, rate, 80, 0, 0.001, work=23.5e-6)
    else:
        assert hil.probe_host(fake, rate, 80, 0, 0.001, work=23.5e-6)["probe_missed"] == missed
    assert (tmp_path / "argv").read_text().split()[-2:] == ["--probe-work-us", repr(23.5)]


def test_the_probe_also_asks_the_controllers_cpu(tmp_path, monkeypatch):
    """A 10 kHz run whose plant probe passed skipped 0.17% of its states (the controller, woken late
    on its own CPU, answered after the next state): the probe also runs on the controller's CPU, at
    the controller's priority and without the plant's work, and refuses when that CPU misses. A
    stand-in plant misses only when probed on CPU 0."""
    fake = tmp_path / "plant"
    fake.write_text("#!/bin/sh\n"
                    f"echo \"$@\" >> {tmp_path / 'argv'}\n"
                    "case \"$*\" in *'--cpu 0 '*) m=7;; *) m=0;; esac\n"
                    "echo \"{\\\"probe_periods\\\": 10000, \\\"probe_missed\\\": $m, \\\"probe_worst_us\\\": 900}\"\n")
    fake.chmod(0o755)
    monkeypatch.setattr(hil, "controller_cpu", lambda cpu: 0 if cpu == 1 else 1)
    with pytest.raises(hil.HilRefused, match=r"the controller's tick loop at its priority and CPU \(0\), with its 0 us"):
        hil.probe_loop(fake, 10000.0, 80, 1, 0.001, 12e-6)
    calls = (tmp_path / "argv").read_text().splitlines()
    assert len(calls) == 2 and "--rt-priority 80 --cpu 1 " in calls[0] and "--rt-priority 70 --cpu 0 " in calls[1]
    assert calls[0].split()[-1] == repr(12.0) and calls[1].split()[-1] == repr(0.0)
    # an external controller, or one on the plant's CPU, is not probed apart
    assert hil.probe_loop(fake, 10000.0, 80, 1, 0.001, 12e-6, "external")["controller"] is None
    monkeypatch.setattr(hil, "controller_cpu", lambda cpu: cpu)
    assert hil.probe_loop(fake, 10000.0, 80, 1, 0.001, 12e-6)["controller"] is None


def test_the_host_probe_spins_the_work(tmp_path):
    """The plant's probe spins the work per tick it is given: 300 periods at 1 kHz with 600 us each
    take at least half of their 0.18 s of CPU (the rest for a preempted spin on a busy host; real-time
    priority, as the runs), the same loop without work well under that; every period is counted
    (a late one as the periods it skipped). A work of more than a period is refused (the launcher's
    check_rate never asks for that)."""
    import os
    import subprocess

    _, plant, _, _ = hil.build("five_bar")
    cpu = {}
    for work in (0.0, 600.0):
        before = os.times()
        r = subprocess.run([str(plant), "--rate", "1000", "--rt-priority", "50", "--probe", "0.3", "--probe-work-us",
                            repr(work)], capture_output=True, text=True, timeout=30)
        after = os.times()
        assert r.returncode == 0, r.stderr
        res = json.loads(r.stdout.strip().splitlines()[-1])
        assert 300 <= res["probe_periods"] <= 302, res  # the duration's periods, late ones included
        cpu[work] = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    assert cpu[600.0] >= 0.5 * 300 * 600e-6 and cpu[0.0] < 0.3 * 300 * 600e-6, cpu
    r = subprocess.run([str(plant), "--rate", "1000", "--probe", "0.3", "--probe-work-us", "1500"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "--probe-work-us" in r.stderr


def test_a_pipe_a_device_or_a_huge_file_is_no_log(tmp_path, capsys):
    """`scdd log2csv` and `scdd diagnose` on a FIFO named run.lcmlog waited forever; a file larger
    than the memory (sparse, starting with the sync word) ended in a MemoryError traceback. Both are
    refused at once (exit 2), naming the file (no loop is run)."""
    import os

    from scdd import cli

    from scdd.logs import lcmlog
    from scdd.analysis.measured import MeasuredDataError

    fifo = tmp_path / "pipe" / "run.lcmlog"
    fifo.parent.mkdir()
    os.mkfifo(fifo)
    huge = tmp_path / "huge" / "run.lcmlog"
    huge.parent.mkdir()
    with open(huge, "wb") as f:
        f.write(lcmlog.SYNC_BYTES)
        f.truncate(lcmlog.MAX_LOG_BYTES + 1)
    for log, what in ((fifo, "not a regular file"), (huge, f"more than the {lcmlog.MAX_LOG_BYTES}")):
        with pytest.raises(MeasuredDataError, match=what):
            lcmlog.read(log)
        assert cli.main(["log2csv", str(log), "-o", str(tmp_path / "x.csv"), "--robot", "five_bar"]) == 2
        err = capsys.readouterr().err
        assert what in err and "Traceback" not in err, err
    with pytest.raises(MeasuredDataError, match="not a regular file"):
        lcmlog.check_is_log(fifo)


def test_a_stop_while_the_run_is_prepared_is_a_message(tmp_path, monkeypatch):
    """SIGTERM or SIGINT before the loop starts (building, probing the host, preparing: seconds)
    killed the launcher without its cleanup (the probe's SCHED_FIFO plant ran on as an orphan) or,
    with SIGINT ignored (a background job of a script), was lost and the run went its whole
    duration; a Ctrl-C gave a KeyboardInterrupt traceback. Now: a HilError naming the signal, the
    handlers as they were before."""
    import os
    import signal

    def stop_here(*a, **kw):
        os.kill(os.getpid(), signal.SIGINT)
        raise AssertionError("the signal did not stop the preparation")

    monkeypatch.setattr(hil, "check_rate", stop_here)
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as in a background job
    try:
        with pytest.raises(hil.HilError, match=r"stopped \(signal SIGINT\) outside the loop"):
            hil.run("five_bar", duration=1.0, out=tmp_path / "o", quiet=True, miss_budget=None)
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)


def test_negative_seed_is_a_usage_error(capsys):
    from scdd import cli

    for cmd in (["hil", "five_bar"], ["synth", "five_bar", "--effect", "payload", "-o", "x.csv"]):
        with pytest.raises(SystemExit) as e:
            cli.main([*cmd, "--seed", "-1"])
        assert e.value.code == 2 and "--seed" in capsys.readouterr().err


def test_the_inner_launcher_reads_no_file_of_the_output_folder(tmp_path, monkeypatch):
    """The namespace's launcher gets the run's configuration (the programs it starts, the message
    modules it imports for injections) from `scdd hil` on its standard input, not by a path into
    the output folder: hil_config.json there is a record of the run, and a file replaced in that
    folder while the run starts names no program and no module."""
    import subprocess

    seen = {}

    class Stand(subprocess.Popen):
        def __init__(self, args, **kw):
            seen["args"], seen["stdin"] = list(args), kw.get("stdin")
            super().__init__(["true"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)

        def communicate(self, input=None, timeout=None):
            seen["input"] = input
            return super().communicate(timeout=timeout)

    monkeypatch.setattr(hil.subprocess, "Popen", Stand)
    cfg = {"out": str(tmp_path), "pydir": "/elsewhere", "robot": "five_bar"}
    hil._run_inner(cfg, dict(**__import__("os").environ), timeout=30)
    assert seen["args"][-2:] == ["--inner", "-"] and seen["stdin"] == subprocess.PIPE
    assert not any(str(tmp_path) in a for a in seen["args"])
    assert json.loads(seen["input"]) == cfg
    with pytest.raises(hil.HilError, match="standard input only"):
        hil._inner(str(tmp_path / "hil_config.json"))


def _renamed(tmp_path, robot, name):
    """A reference robot's description under another name: a valid description of one's own."""
    from scdd.resources import ROBOTS

    text = (ROBOTS / f"{robot}.toml").read_text()
    assert text.count(f'name = "{robot}"') == 1
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(f'name = "{robot}"', f'name = "{name}"'))
    return path


def test_a_description_of_ones_own_runs_and_its_log_is_read(tmp_path):
    """`scdd hil my_robot.toml` (the FIVE-BAR under another name, no reference move) ended in
    KeyError: 'my_robot'. Now it runs synth's multisine excitation (its default here), keeps the
    description as R/my_robot.toml, and log2csv (robot looked up from hil_config.json: NAME.toml in
    the log's folder) and diagnose of the log work; the diagnosis of the log is that of its CSV.
    Tracking below 1e-4 m: the tip moves over about 9 cm, and a table whose rows or tip column were
    not the rigid model's along the excitation would be off by millimetres to centimetres."""
    import subprocess
    import sys

    path = _renamed(tmp_path, "five_bar", "my_robot")
    r = subprocess.run([sys.executable, "-m", "scdd", "hil", path.name, "--out", "R", "--duration", "2.5",
                        "--watchdog-ms", "300", "--miss-budget", "1", "--rt-priority", "0"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stdout + r.stderr
    R = tmp_path / "R"
    assert (R / "my_robot.toml").read_text() == path.read_text()
    assert json.loads((R / "hil_config.json").read_text())["robot"] == "my_robot"
    m = json.loads((R / "metrics.json").read_text())
    assert m["trajectory"] == "multisine" and json.loads((R / "truth.json").read_text())["trajectory"] == "multisine"
    assert m["tracking_error_rms"] < 1e-4 and m["watchdog_trips"] == 0, m
    table = np.fromfile(R / "trajectory.bin", dtype="<f8").reshape(-1, 4 + 4 + 2 + 3)
    assert np.ptp(table[:, -3], axis=0) > 0.01  # it moved: 1 cm at least
    r = subprocess.run([sys.executable, "-m", "scdd", "log2csv", "R/run.lcmlog", "-o", "run.csv"], cwd=tmp_path,
                       capture_output=True, text=True)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    with open(tmp_path / "run.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "tau_1", "tau_2", "q_1", "q_2", "x", "y", "F_1", "F_2"] and len(rows) > 0.9 * m["ticks"]
    got = {}
    for what, data in (("log", "R/run.lcmlog"), ("csv", "run.csv")):
        r = subprocess.run([sys.executable, "-m", "scdd", "diagnose", "R/my_robot.toml", data, "--out", f"d_{what}",
                            "--no-plots"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert "Traceback" not in r.stderr and (tmp_path / f"d_{what}" / "diagnosis.json").is_file(), r.stderr
        got[what] = json.loads((tmp_path / f"d_{what}" / "diagnosis.json").read_text())
    assert got["log"]["effect"] == got["csv"]["effect"] and got["log"]["parameters"] == got["csv"]["parameters"]


def test_the_triglide_under_another_name_runs(tmp_path):
    """A platform robot with linear drives under a name of its own: the multisine of its drives
    (0.04 m) assembles, the loop's controller takes the linear drives' gains, the log's CSV has its
    three inputs and the platform centre in x, y, z."""
    path = _renamed(tmp_path, "triglide", "my_triglide")
    m = hil.run(str(path), duration=1.5, out=tmp_path / "T", rate=RATE, watchdog_ms=300.0, quiet=True,
                miss_budget=None, rt_priority=0)
    assert m["trajectory"] == "multisine" and m["watchdog_trips"] == 0
    # the platform moves by about 4 cm; a controller with the rotary drives' gains (150 N/m) would let
    # the platform sag by centimetres under its weight
    assert m["tracking_error_rms"] < 1e-4, m["tracking_error_rms"]
    assert columns.log2csv(tmp_path / "T" / "run.lcmlog", tmp_path / "t.csv") > 0.9 * m["ticks"]
    header = (tmp_path / "t.csv").read_text().splitlines()[0].split(",")
    assert header == ["t", "tau_1", "tau_2", "tau_3", "q_1", "q_2", "q_3", "x", "y", "z", "F_1", "F_2", "F_3"]


def test_a_trajectory_the_robot_has_none_of_is_a_usage_error(tmp_path, capsys):
    """--trajectory reference or sines of a robot without a reference move: exit 2 before anything
    is built, the message names the robot and the trajectory to use; nothing is written. The same
    for killing the controller of a plant-only run (there is none)."""
    from scdd import cli

    path = _renamed(tmp_path, "five_bar", "my_robot")
    for kind in ("reference", "sines"):
        rc = cli.main(["hil", str(path), "--trajectory", kind, "--out", str(tmp_path / kind)])
        err = capsys.readouterr().err
        assert rc == 2 and "my_robot has no reference move" in err and "multisine" in err, err
        assert not (tmp_path / kind).exists()
    rc = cli.main(["hil", "five_bar", "--controller", "external", "--kill-controller-at", "1", "--out",
                   str(tmp_path / "k")])
    err = capsys.readouterr().err
    assert rc == 2 and "no controller is started" in err and not (tmp_path / "k").exists(), err


def test_plant_only_outside_a_loopback_only_namespace_is_refused(tmp_path, monkeypatch, capsys):
    """--controller external stays in the caller's network namespace; one with any link but lo is
    refused (exit 2, the message says how to start it), before anything is built or written."""
    from scdd import cli

    monkeypatch.setattr(hil, "_namespace_links", lambda: ["lo", "eth0"])
    rc = cli.main(["hil", "five_bar", "--controller", "external", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2 and "links other than lo (lo, eth0)" in err and "unshare --net" in err, err
    assert not (tmp_path / "x").exists()


def test_lcmmsg_encodes_what_lcm_gen_encodes(tmp_path):
    """scdd.logs.lcmmsg's encode (for a controller of one's own) gives the bytes of lcm-gen's own classes
    for the same members, on every robot; decode inverts it; a missing, unknown or mis-sized member
    is a ValueError naming it."""
    from scdd.model import description as D
    from scdd.logs import lcmmsg

    rng = np.random.default_rng(5)
    for name in ("five_bar", "triglide", "hexa"):
        desc = D.load(name)
        for cls, codec in zip(_lcm_gen_classes(desc, tmp_path / name), lcmmsg.codecs(desc)):
            for _ in range(5):
                ref = cls()
                vals = {}
                for member, typ, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
                    if typ == "double":
                        v = rng.standard_normal(dims[0]).tolist() if dims else float(rng.standard_normal())
                    else:
                        v = int(rng.integers(-2**31, 2**31))
                    setattr(ref, member, v)
                    vals[member] = v
                data = codec.encode(**vals)
                assert data == ref.encode()
                back = codec.decode(data)
                assert {k: getattr(back, k) for k in vals} == vals
                assert codec.encode(ref) == data
    st, cm = lcmmsg.codecs(D.load("five_bar"))
    for kw, what in (({"utime": 1, "seq": 0}, "tau not given"), ({"utime": 1, "seq": 0, "tau": [1.0]}, "wants 2"),
                     ({"utime": 1, "seq": 0, "tau": [1.0, 2.0], "colour": 3}, "no member colour"),
                     ({"utime": 1.5, "seq": 0, "tau": [1.0, 2.0]}, "utime: wants an integer")):
        with pytest.raises(ValueError, match=what):
            cm.encode(**kw)
    with pytest.raises(ValueError, match="bytes, not the"):
        cm.decode(cm.encode(utime=1, seq=0, tau=[0.0, 0.0])[:-1])


EXTERNAL_CONTROLLER = r'''
"""A controller of one's own, as a user would write it: PD of the FIVE-BAR's drives to 50 mrad
from where the plant starts, over LCM with scdd.logs.lcmmsg; it starts `scdd hil --controller external`
beside it (the same network namespace) and answers every state until the run ends."""
import json, subprocess, sys
import lcm
from scdd.model import description
from scdd.logs import lcmmsg

out, duration = sys.argv[1], sys.argv[2]
state, command = lcmmsg.codecs(description.load("five_bar"))
lc = lcm.LCM(lcmmsg.LCM_URL)
sent, target = [], []
KP, KD = 150.0, 3.0

def on_state(channel, data):
    s = state.decode(data)
    if not target:
        target.extend([q + 0.05 for q in s.q_a])
    tau = [KP * (t - q) - KD * v for t, q, v in zip(target, s.q_a, s.qd_a)]
    lc.publish(lcmmsg.CHANNEL_COMMAND, command.encode(utime=s.utime, seq=len(sent), tau=tau))
    sent.append(dict(utime=s.utime, seq=len(sent), tau=tau))

lc.subscribe(lcmmsg.CHANNEL_STATE, on_state)
p = subprocess.Popen([sys.executable, "-m", "scdd", "hil", "five_bar", "--controller", "external", "--out", out,
                      "--duration", duration, "--watchdog-ms", "300", "--miss-budget", "1", "--rt-priority", "0"])
while p.poll() is None:
    lc.handle_timeout(20)
json.dump(dict(target=target, sent=sent), open(out + "/sent.json", "w"))
sys.exit(p.returncode)
'''


def test_plant_only_driven_by_an_external_controller(tmp_path):
    """--controller external: no controller process; a PD written here in Python (lcm + scdd.logs.lcmmsg,
    in this test's own network namespace) drives the plant for 1.5 s. The plant took its commands:
    every state after the first command carries, as the command in effect, exactly the one the
    controller sent with that sequence number, and no watchdog trip; the log holds the commands as
    sent, bit for bit; and the drives reached the PD's target, 50 mrad from the start (zero torque
    would leave the FIVE-BAR, no gravity in its plane, at rest 50 mrad away): within 1 mrad, since
    PD 150 N m/rad, 3 N m s/rad on the arms settles within a few tenths of a second."""
    import subprocess
    import sys

    from scdd.model import description as D

    script = tmp_path / "controller.py"
    script.write_text(EXTERNAL_CONTROLLER)
    out = tmp_path / "R"
    out.mkdir()
    sh = f"ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec {sys.executable} {script} {out} 1.5"
    r = subprocess.run(["unshare", "--net", "--", "sh", "-c", sh], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stdout + r.stderr
    assert "plant-only" in r.stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["controller"] == "external" and m["namespace_links"] == ["lo"] and m["watchdog_trips"] == 0, m
    assert not (out / "controller_stats.json").exists()
    got = json.loads((out / "sent.json").read_text())
    sent, target = got["sent"], got["target"]
    assert len(sent) > 0.9 * m["ticks"] and m["accepted_commands"] > 0.9 * len(sent), (len(sent), m)
    states, commands, bad = columns.decode_log(out / "run.lcmlog", D.load("five_bar"))
    assert bad == 0 and len(commands) > 0.99 * len(sent)
    for c in commands:
        assert sent[c.seq] == dict(utime=c.utime, seq=c.seq, tau=c.tau)
    driven = [s for s in states if s.cmd_seq >= 0]
    assert len(driven) > 0.9 * len(states)
    for s in driven:
        assert s.status & 1 == 0 and s.tau_cmd == sent[s.cmd_seq]["tau"]
    start = np.array(states[0].q_a)
    assert np.allclose(np.array(target) - start, 0.05, atol=1e-6)  # the plant starts at rest
    assert np.max(np.abs(np.array(states[-1].q_a) - target)) < 1e-3, (states[-1].q_a, target)


def test_a_changed_reference_robot_in_a_log_folder_is_not_read_as_the_reference(tmp_path):
    """`scdd hil changed/five_bar.toml` (a reference robot's name, other values) keeps the file as
    OUT/five_bar.toml; a log folder whose robot is a reference robot's name, with a NAME.toml there
    that differs from it, is not read as the reference robot (the log is of the other one): a
    HilError naming the file and --robot. The reference robot's own text there is no such case."""
    from scdd.model import description as D
    from scdd.resources import ROBOTS

    text = (ROBOTS / "five_bar.toml").read_text()
    (tmp_path / "hil_config.json").write_text('{"robot": "five_bar"}')
    (tmp_path / "five_bar.toml").write_text(text)
    assert columns.config_robot(tmp_path / "run.lcmlog").source == str(ROBOTS / "five_bar.toml")
    (tmp_path / "five_bar.toml").write_text(text.replace("stiffness = 5.464e6", "stiffness = 6e6"))
    with pytest.raises(hil.HilError, match=r"differs from the reference robot 'five_bar'.*--robot"):
        columns.config_robot(tmp_path / "run.lcmlog")
    out = tmp_path / "out"
    out.mkdir()
    hil._keep_description(D.load(tmp_path / "five_bar.toml"), out)
    assert (out / "five_bar.toml").read_text() == (tmp_path / "five_bar.toml").read_text()
    assert hil._keep_description(D.load("five_bar"), out / "none") is None


def _sensor_columns(folder):
    cols = columns.log_columns(folder / "run.lcmlog", hil._description.load("five_bar"))
    return {k: np.asarray(v) for k, v in cols.items()}


def test_the_plant_measures_as_its_description_says(run5, tmp_path):
    """The loop's plant measures with the description's [sensors] (defaults: a 20-bit encoder with
    white noise of one quantum, the tip with 1e-5 m, the gauges with 0.5 N of white noise): its
    encoder readings are whole quanta of 2 pi / 2^20, and the white noise of tip and gauges shows in
    the second difference of their 1 kHz samples (the motion's own second difference is below 1e-3
    of a gauge's newton and 1e-6 m: the reference move's accelerations, up to about 0.5 m/s^2, times
    1 ms^2; so sd(second difference) / sqrt(6) is the noise, to 20 %).
    With --ideal-sensors (run5's loop is the same with exact sensors) none of it: readings between
    quanta, second differences far below the noise. truth.json says which."""
    out = tmp_path / "real"
    hil.run("five_bar", duration=2.0, out=out, rate=RATE, watchdog_ms=300.0, quiet=True, miss_budget=None, seed=4)
    truth = json.loads((out / "truth.json").read_text())
    s = hil._description.load("five_bar").sensors
    assert truth["sensors"]["encoder_quantum"] == pytest.approx([2 * math.pi / 2**20] * 2, rel=1e-15)
    assert truth["sensors"]["gauge_noise"] == s.gauge_noise == 0.5 and truth["sensors"]["tip_noise"] == 1e-5
    real = _sensor_columns(out)
    quantum = 2 * math.pi / 2**20
    frac = lambda x: np.abs(x / quantum - np.round(x / quantum))  # noqa: E731
    noise = lambda x: np.std(np.diff(x[200:], 2)) / math.sqrt(6)  # noqa: E731 (after the first 0.2 s)
    assert frac(real["q_1"]).max() < 1e-6 and frac(real["q_2"]).max() < 1e-6
    for k in ("F_1", "F_2"):
        assert noise(real[k]) == pytest.approx(0.5, rel=0.2), k
    assert noise(real["x"]) == pytest.approx(1e-5, rel=0.2) and noise(real["y"]) == pytest.approx(1e-5, rel=0.2)
    ideal_dir, _ = run5
    assert json.loads((ideal_dir / "truth.json").read_text())["sensors"] == "ideal"
    ideal = _sensor_columns(ideal_dir)
    assert np.median(frac(ideal["q_1"])) > 0.01  # exact joint angles fall between the quanta
    assert noise(ideal["F_1"]) < 0.01 and noise(ideal["x"]) < 1e-6


@pytest.mark.parametrize("table,field", [("encoder_bits = 4", "sensors.encoder_bits"),
                                         ("gauge_noise = -1.0", "sensors.gauge_noise"),
                                         ("linear_encoder_resolution = 0.0", "sensors.linear_encoder_resolution"),
                                         ("gauge_offset = [1.0, 2.0, 3.0]", "sensors.gauge_offset"),
                                         ("thermometer = 1", "sensors.thermometer")])
def test_a_sensors_table_out_of_range_names_the_field(tmp_path, table, field):
    text = hil._description.resolve("five_bar").read_text() + f"\n[sensors]\n{table}\n"
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(hil._description.DescriptionError, match=field.replace(".", r"\.")):
        hil._description.load(str(tmp_path / "s.toml"))
