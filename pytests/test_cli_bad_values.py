"""Every subcommand's numeric and path options with bad values, table-driven: each gives a message
and a non-zero exit, never a traceback and never exit 0; the same for descriptions that are too
large or too deep and for CSV files in another encoding."""
import subprocess
import sys

import pytest

import scdd
from scdd import description as D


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
