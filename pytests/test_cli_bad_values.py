"""Every subcommand's numeric and path options with bad values, table-driven: each gives a message
and a non-zero exit, never a traceback and never exit 0; the same for descriptions that are too
large or too deep and for CSV files in another encoding."""
import subprocess
import sys

import pytest
from conftest import HalfWrittenFile

import scdd
from scdd.model import description as D


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "latin1.csv").write_bytes("t,tau_1\n0,1\n".encode("latin-1") + "\xe9".encode("latin-1"))
    fb = (D.ROBOTS_DIR / "five_bar.toml").read_text()
    (d / "huge_number.toml").write_text(fb.replace("gravity = [0.0, 0.0, -9.81]", "gravity = [0.0, 0.0, -" + "9" * 400 + "]"))
    (d / "nested.toml").write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    chains = "".join(fb[fb.index("[[chain]]"):fb.index("[closure]")] for _ in range(70))
    (d / "many_chains.toml").write_text(fb[:fb.index("[[chain]]")] + chains.replace('name = "left"', 'name = "c"')
                                        + fb[fb.index("[closure]"):])
    (d / "big.toml").write_text(fb + "#" * (1 << 20) + "\n")
    # measured data: a valid nominal dataset, then the same with no motion, a scaled command, t in ms
    subprocess.run([sys.executable, "-m", "scdd", "synth", "five_bar", "--effect", "none", "--duration", "3",
                    "-o", str(d / "ok.csv")], check=True, capture_output=True)
    import numpy as np

    head = (d / "ok.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(d / "ok.csv", delimiter=",", skiprows=1)

    def write(name, arr):
        np.savetxt(d / name, arr, delimiter=",", header=",".join(head), comments="", fmt="%.17g")

    frozen = data.copy()
    for k, h in enumerate(head):
        if h.startswith("q_"):
            frozen[:, k] = frozen[0, k]
        if h.startswith("tau_"):
            frozen[:, k] = 0.0
    write("frozen.csv", frozen)
    scaled = data.copy()
    scaled[:, head.index("tau_1")] *= 1e300
    write("scaled.csv", scaled)
    ms = data.copy()
    ms[:, 0] *= 1000.0
    write("ms.csv", ms)
    (d / "a_dir").mkdir()
    (d / "a_file").write_text("x")
    return d


CASES = [
    ("synth", ["five_bar", "--effect", "payload", "--duration", "-1", "-o", "{d}/s.csv"], "--duration"),
    ("synth", ["five_bar", "--effect", "payload", "--duration", "nan", "-o", "{d}/s.csv"], "--duration"),
    ("synth", ["five_bar", "--effect", "payload", "--noise-scale", "-2", "-o", "{d}/s.csv"], "--noise-scale"),
    ("synth", ["five_bar", "--effect", "payload", "--param", "mass=-5", "-o", "{d}/s.csv"], "mass"),
    ("synth", ["five_bar", "--effect", "actuator_gain", "--param", "gain=0", "-o", "{d}/s.csv"], "gain"),
    ("synth", ["five_bar", "--effect", "stiffness", "--param", "factor=0", "-o", "{d}/s.csv"], "factor"),
    ("synth", ["five_bar", "--effect", "torque_delay", "--param", "delay=-0.01", "-o", "{d}/s.csv"], "delay"),
    ("synth", ["five_bar", "--effect", "payload", "--param", "mass=nan", "-o", "{d}/s.csv"], "finite"),
    ("synth", ["five_bar", "--effect", "payload", "-o", "{d}/a_dir"], "Is a directory"),
    ("reproduce", ["five_bar", "--step", "-1", "--out", "{d}/r"], "--step"),
    ("reproduce", ["five_bar", "--step", "nan", "--out", "{d}/r"], "--step"),
    ("reproduce", ["five_bar", "--out", "{d}/a_file"], "File exists"),
    ("hil", ["five_bar", "--duration", "-1", "--out", "{d}/h"], "--duration"),
    ("hil", ["five_bar", "--rate", "0", "--out", "{d}/h"], "--rate"),
    ("hil", ["five_bar", "--watchdog-ms", "nan", "--out", "{d}/h"], "--watchdog-ms"),
    ("hil", ["five_bar", "--rate", "20", "--out", "{d}/h"], "watchdog"),
    ("hil", ["five_bar", "--rt-priority", "5", "--out", "{d}/h"], "rt_priority"),
    ("hil", ["five_bar", "--out", "{d}/a_file"], "is a file"),
    ("hil", ["five_bar", "--effect", "wind", "--out", "{d}/h"], "unknown effect"),
    ("hil", ["five_bar", "--effect", "payload", "--param", "mass=-1", "--out", "{d}/h"], "mass"),
    ("hil", ["five_bar", "--effect", "payload", "--effect", "torque_delay", "--param", "factor=2", "--out", "{d}/h"],
     "EFFECT.factor"),
    ("hil", ["five_bar", "--param", "mass=1", "--out", "{d}/h"], "without --effect"),
    ("timing", ["five_bar", "--calls", "-5"], "--calls"),
    ("timing", ["five_bar", "--sweeps", "-1"], "--sweeps"),
    ("export", ["five_bar", "--mjcf", "/nonexistent/x.xml"], "No such file"),
    ("export", ["five_bar", "--mjcf", "{d}/a_dir"], "Is a directory"),
    ("export", ["five_bar", "--mjcf", "{d}/x.xml", "--n-ek", "0"], "--n-ek"),
    ("import", ["{d}/a_file", "-o", "{d}/x.toml"], "unknown kind of file"),
    ("import", ["{d}/nonexistent.xml", "-o", "{d}/x.toml"], "cannot read"),
    ("import", ["{d}/nonexistent.urdf", "-o", "{d}/x.toml"], "cannot read"),
    ("import", ["{d}/latin1.csv", "-o", "{d}/x.toml"], "unknown kind of file"),
    ("gen", ["five_bar", "-o", "{d}/a_file"], "File exists"),
    ("gen", ["five_bar", "-o", "{d}/g", "--methods", "foo"], "methods"),
    ("gen", ["five_bar", "-o", "{d}/g", "--n-ek", "0"], "--n-ek"),
    ("gen", ["five_bar", "-o", "{d}/g", "--n-ek", "65"], "n_ek"),
    ("gen", ["five_bar", "-o", "{d}/g", "--n-ek", "2", "--rigid"], "--rigid"),
    ("longrun", ["--steps", "0"], "--steps"),
    ("bench", ["--calls", "0"], "--calls"),
    ("embedded", ["five_bar", "--timeout", "nan"], "--timeout"),
    ("diagnose", ["five_bar", "{d}/latin1.csv", "--out", "{d}/dg"], "not UTF-8"),
    ("diagnose", ["five_bar", "{d}/frozen.csv", "--out", "{d}/dg"], "do not move"),
    ("diagnose", ["five_bar", "{d}/scaled.csv", "--out", "{d}/dg"], "scaling error"),
    ("diagnose", ["five_bar", "{d}/ms.csv", "--out", "{d}/dg"], "is t in seconds"),
    ("check", ["{d}/huge_number.toml"], "a number or a nesting beyond"),
    ("gen", ["five_bar", "-o", "{d}/" + "x" * 300], "File name too long"),
    ("check", ["{d}/nested.toml"], "nested too deeply"),
    ("check", ["{d}/many_chains.toml"], "at most 64"),
    ("check", ["{d}/big.toml"], "at most"),
    ("log2csv", ["{d}/ok.csv", "-o", "{d}/y.csv"], "not an LCM log"),
    ("log2csv", ["{d}/ok.csv", "-o", "{d}/y.csv", "--robot", "five_bar"], "sync word"),
    ("log2csv", ["{d}/a_file", "-o", "{d}/y.csv", "--robot", "five_bar"], "not an LCM log"),
    ("log2csv", ["{d}/missing.lcm", "-o", "{d}/y.csv"], "No such file"),
]


@pytest.mark.parametrize("cmd,args,says", CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_bad_value_is_a_message_and_a_nonzero_exit(files, cmd, args, says):
    argv = [a.format(d=files) for a in args]
    r = subprocess.run([sys.executable, "-m", "scdd", cmd, *argv], capture_output=True, text=True, timeout=300)
    assert r.returncode != 0, r.stdout[-500:]
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    assert says in r.stderr, r.stderr[-1000:]


def test_python_api_bad_counts():
    r = scdd.load("five_bar")
    q, qd = r.assemble([2.1, 0, 0.98, 0])
    with pytest.raises(ValueError, match="sweeps"):
        r.forward(q, qd, [0.1, 0.0], method="scdd_paper", sweeps=2**40)
    with pytest.raises(ValueError, match="chain index"):
        r.chain(5, "kinematics", q[:3])


def _state_log(path, n=3, n_a=2, n_chains=2):
    """A small LCM log of FIVE-BAR-sized state messages (the layout of scdd.logs.lcmmsg), in the file
    format lcm-logger writes (sync word, event number, time, channel and data lengths)."""
    import struct

    import numpy as np

    from scdd.loop import hil

    from scdd.logs import lcmmsg

    dec = lcmmsg.Decoder(lcmmsg.state_members(n_a, n_chains))
    rec = np.zeros(n, dtype=dec.dtype)
    rec["_fingerprint"] = dec.fingerprint
    rec["utime"] = np.arange(n) * 1000
    rec["seq"] = np.arange(n)
    rec["q_a"] = 0.5
    ch = hil.CHANNEL_STATE.encode()
    out = b"".join(struct.pack(">IqqII", 0xEDA1DA01, k, k * 1000, len(ch), dec.size) + ch + rec[k].tobytes()
                   for k in range(n))
    path.write_bytes(out)


@pytest.mark.parametrize("config,says", [
    ("{not json", "not valid JSON"),
    ("[1, 2]", 'no field "robot"'),
    ('{"pydir": "x"}', 'no field "robot"'),
    ('{"robot": 5}', "must be a robot's name (a string), got a JSON int"),
    ('{"robot": ["five_bar"]}', "got a JSON list"),
    ('{"robot": "../../five_bar"}', "not a robot's name"),
    ('{"robot": "/etc/passwd"}', "not a robot's name"),
    ('{"robot": "no_such_bot"}',
     "neither a reference robot (five_bar, hexa, triglide) nor a description no_such_bot.toml"),
    (b"\xff\xfe{}", "not UTF-8"),
    (None, "not a regular file"),
], ids=["not_json", "a_list", "no_robot", "robot_a_number", "robot_a_list", "robot_a_path", "robot_absolute",
        "robot_unknown", "not_utf8", "a_pipe"])
def test_log2csv_names_what_is_wrong_with_hil_config(tmp_path, config, says):
    """`scdd log2csv LOG` without --robot reads the robot's name from the hil_config.json beside the
    log: a file that is not JSON, has no robot, or names one that is not a string, not a name, or
    neither a reference robot nor a description in the log's folder, or a named pipe in its place,
    is a one-line message naming the file and what to do (exit 2), never a traceback or a hang; no
    CSV is written."""
    _state_log(tmp_path / "run.lcmlog")
    cfg = tmp_path / "hil_config.json"
    if config is None:  # a named pipe nobody writes: reading it would wait forever
        import os

        os.mkfifo(cfg)
    else:
        cfg.write_bytes(config if isinstance(config, bytes) else config.encode())
    r = subprocess.run([sys.executable, "-m", "scdd", "log2csv", str(tmp_path / "run.lcmlog"), "-o",
                        str(tmp_path / "out.csv")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.startswith(f"scdd log2csv: {cfg}: ") and says in r.stderr and "--robot" in r.stderr, r.stderr
    assert not (tmp_path / "out.csv").exists()


def test_log2csv_takes_the_robot_of_the_folder_by_name_only(tmp_path):
    """A robot that is not a reference robot is looked up as NAME.toml in the log's own folder (and
    a NAME.toml that links out of the folder is not taken): the log's states come out under that
    description's columns."""
    folder = tmp_path / "R"
    folder.mkdir()
    _state_log(folder / "run.lcmlog", n=3)
    (folder / "hil_config.json").write_text('{"robot": "my_bot", "pydir": "/nowhere"}')
    text = (D.ROBOTS_DIR / "five_bar.toml").read_text().replace('name = "five_bar"', 'name = "my_bot"', 1)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "my_bot.toml").write_text(text)
    (folder / "my_bot.toml").symlink_to(elsewhere / "my_bot.toml")
    argv = [sys.executable, "-m", "scdd", "log2csv", str(folder / "run.lcmlog"), "-o", str(tmp_path / "o.csv")]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "neither a reference robot" in r.stderr, r.stderr
    (folder / "my_bot.toml").unlink()
    (folder / "my_bot.toml").write_text(text)
    r = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = (tmp_path / "o.csv").read_text().splitlines()
    # a log of states alone: every state is a row, its own tau_cmd (0 here) and q_a = 0.5
    assert rows[0] == "t,tau_1,tau_2,q_1,q_2,x,y,F_1,F_2" and rows[1:] == [
        f"{k * 1e-3!r},0.0,0.0,0.5,0.5,0.0,0.0,0.0,0.0" for k in range(3)]


def test_messages_show_numbers_not_numpy_reprs():
    """Values that arrive as numpy scalars or arrays are shown as numbers in messages ("t = 0.099"),
    never as numpy reprs ("np.float64(0.099)", "array([...])")."""
    import tomllib

    import numpy as np

    from scdd.analysis import effects, measured

    desc = D.load("five_bar")
    t = np.arange(3000) * 1e-3
    cols = {"t": t, **{f"{c}_{k}": np.zeros(3000) for c in ("tau", "F") for k in (1, 2)},
            **{f"q_{k}": np.sin(t) for k in (1, 2)}}
    msgs = []

    def say(call):
        try:
            call()
        except Exception as e:  # noqa: BLE001 (the message is what is checked)
            msgs.append(str(e))
        else:
            raise AssertionError("no error")

    t_rep = t.copy()
    t_rep[100] = t_rep[99]
    say(lambda: measured.from_columns({**cols, "t": t_rep}, desc))
    t_jit = t.copy()
    t_jit[100] += 0.5e-3
    say(lambda: measured.from_columns({**cols, "t": t_jit}, desc))
    say(lambda: measured.from_columns({**cols, "tau_1": np.full(3000, 3e6)}, desc))
    data = tomllib.loads(D.resolve("five_bar").read_text())
    say(lambda: D.parse({**data, "robot": {**data["robot"], "gravity": [0.0, 0.0, np.float64("nan")]}}, "x.toml"))
    say(lambda: D.parse({**data, "robot": {**data["robot"], "gravity": np.zeros(2)}}, "x.toml"))
    say(lambda: effects.check(desc, "payload", {"mass": np.float64(-1.0)}))
    say(lambda: effects.check(desc, "payload", {"mass": np.array([np.nan])}))
    r = scdd.load("five_bar")
    say(lambda: r.inverse(r.home, np.zeros(r.n_v), np.zeros(r.n_ae), form=np.int64(18)))
    say(lambda: r.chain(np.int64(5), "kinematics", np.zeros(3)))
    assert "t = 0.099 after 0.099" in msgs[0] and "step 0.0015" in msgs[1] and "is 3000000.0" in msgs[2], msgs
    for m in msgs:
        assert "np." not in m and "array(" not in m, m


def test_a_full_disk_names_the_output_and_keeps_the_earlier_file(files, tmp_path, monkeypatch):
    """A write that fails for lack of space (/dev/full, or a write refused halfway) is a message
    naming the output's path, exit 2, no traceback: `synth -o`, `log2csv -o`; `diagnose --out` with
    one of its files a link to /dev/full is refused by name (no output is written through a link).
    In a folder the file is written beside and renamed: the earlier file stays as it was and no
    temporary file is left."""
    import errno

    from scdd.analysis import measured, synth

    from scdd import outputs

    _state_log(tmp_path / "run.lcmlog")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "extended.toml").symlink_to("/dev/full")
    for argv, path in (
            (["synth", "five_bar", "--effect", "none", "--duration", "2", "-o", "/dev/full"], "/dev/full"),
            (["log2csv", str(tmp_path / "run.lcmlog"), "-o", "/dev/full", "--robot", "five_bar"], "/dev/full"),
            (["diagnose", "five_bar", str(files / "ok.csv"), "--out", str(tmp_path / "d"), "--no-plots"],
             str(tmp_path / "d" / "extended.toml"))):
        r = subprocess.run([sys.executable, "-m", "scdd", *argv], capture_output=True, text=True, timeout=300)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
        why = "is a symbolic link" if path.endswith(".toml") else "No space left on device"
        assert f"{path}: {why}" in r.stderr, r.stderr[-1000:]
    m, _ = synth.synth("five_bar", "none", {}, seed=1, duration=2.0)
    target = tmp_path / "data.csv"
    target.write_text("earlier\n")
    real_open = open

    monkeypatch.setattr(outputs, "open", lambda p, mode, **kw: HalfWrittenFile(real_open(p, mode, **kw)), raising=False)
    with pytest.raises(OSError) as e:
        measured.write_csv(target, m)
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(target)
    assert target.read_text() == "earlier\n" and sorted(p.name for p in tmp_path.iterdir()) == [
        "d", "data.csv", "run.lcmlog"]


def test_cli_usage_version_and_help_texts(capsys):
    """--version; an unknown option shows the subcommand's own usage; every option of every
    subcommand has a help text."""
    from scdd import cli

    r = subprocess.run([sys.executable, "-m", "scdd", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == f"scdd {scdd.__version__}"
    r = subprocess.run([sys.executable, "-m", "scdd", "gen", "five_bar", "-o", "x", "--bogus"], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "usage: scdd gen" in r.stderr and "--bogus" in r.stderr
    _, sub = cli.build_parser()
    missing = [f"{name} {a.dest}" for name, p in sub.choices.items() for a in p._actions
               if a.dest != "help" and not a.help]
    assert not missing, missing


def test_debug_shows_the_traceback(files):
    """scdd --debug CMD: the error's traceback instead of the one-line message (and still non-zero)."""
    argv = ["export", "five_bar", "--mjcf", "/nonexistent/x.xml"]
    plain = subprocess.run([sys.executable, "-m", "scdd", *argv], capture_output=True, text=True)
    debug = subprocess.run([sys.executable, "-m", "scdd", "--debug", *argv], capture_output=True, text=True)
    assert plain.returncode != 0 and "Traceback" not in plain.stderr
    assert debug.returncode != 0 and "Traceback" in debug.stderr and "FileNotFoundError" in debug.stderr


def test_progress_goes_to_stderr(tmp_path):
    """Long work reports its stages on stderr; stdout keeps the results."""
    r = subprocess.run([sys.executable, "-m", "scdd", "longrun", "--robots", "five_bar", "--steps", "200",
                        "--out", str(tmp_path / "l.json")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "scdd: longrun five_bar" in r.stderr and "200 of 200 steps" in r.stderr
    assert "scdd: " not in r.stdout and "closure error" in r.stdout
    r = subprocess.run([sys.executable, "-m", "scdd", "bench", "--batch", "--states", "64"], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "scdd: batch: 64 random FIVE-BAR states" in r.stderr and "scdd: batch: C harness" in r.stderr
    assert "ns per state" in r.stdout and "scdd: " not in r.stdout
