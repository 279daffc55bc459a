"""`scdd validate`: the numerical battery on one description (scdd.verify.validate), its table, JSON and
exit codes; it passes on the reference robots and a modified copy, and its checks can fail."""
import json
import subprocess
import sys

import pytest

import scdd
from conftest import get
from scdd import cli
from scdd.verify import validate
from scdd.model import description as D

FAST = dict(states=4, steps=500, drift_steps=2000)
FAST_ARGS = ["--states", "4", "--steps", "500", "--drift-steps", "2000"]


def _heavier(tmp_path, factor=1.3):
    """A copy of the FIVE-BAR description with heavier forearms (and tool), under another name."""
    text = D.resolve("five_bar").read_text()
    assert text.count("mass = 0.5, com = [0.15") == 2
    text = text.replace("mass = 0.5, com = [0.15", f"mass = {0.5 * factor!r}, com = [0.15")
    text = text.replace("tip_mass = 0.3", f"tip_mass = {0.3 * factor!r}")
    text = text.replace('name = "five_bar"', 'name = "five_bar_heavy"')
    path = tmp_path / "five_bar_heavy.toml"
    path.write_text(text)
    return path


def _by_name(rep):
    return {c.name: c for c in rep.checks}


@pytest.mark.parametrize("name", ["five_bar", "triglide", "hexa"])
def test_validate_passes_on_the_reference_robots(name):
    rep = validate.run(get(name), **FAST)
    print(rep.table())
    assert rep.ok, [(c.name, c.figure, c.bound, c.detail) for c in rep.failed()]
    got = _by_name(rep)
    # every battery is there and measured (peers where installed)
    for part in ("agreement scdd vs lda", "agreement kkt vs lda", "agreement scdd_paper (fixed point) vs lda",
                 "round trip inverse form (17)", "round trip inverse form (20)", "jacobian G vs finite differences",
                 "energy conserved scdd w h = 0.04", "energy RK4 order scdd", "energy never increases (damped)",
                 "closure drift with Baumgarte"):
        assert got[part].status == "pass" and got[part].figure is not None, part
    # the bounds are the tests' (not widened for the reference robots)
    assert got["agreement scdd vs lda"].bound == validate.REL
    assert got["closure drift with Baumgarte"].bound == validate.DRIFT_ABS
    try:
        import pinocchio  # noqa: F401
        assert got["peer Pinocchio constraintDynamics"].status == "pass"
        assert got["peer Pinocchio constraintDynamics"].bound == validate.PEER_REL
    except ImportError:
        assert got["peer Pinocchio constraintDynamics"].status == "skip"


def test_validate_passes_on_a_modified_copy(tmp_path):
    path = _heavier(tmp_path)
    rep = validate.run(str(path), **FAST)
    assert rep.robot == "five_bar_heavy" and rep.ok, rep.table()


def test_the_checks_can_fail_against_a_perturbed_model(tmp_path):
    """The comparisons are not vacuous: with a 30 % heavier forearm and tool standing in for the
    other side (the reference L-D'A, the inverse dynamics, the peers' models), the agreement,
    round-trip and peer checks fail, while the checks of the robot on its own still pass."""
    heavy = scdd.runtime.robot.Robot(D.load(str(_heavier(tmp_path))))
    rep = validate.run(get("five_bar"), reference=heavy, **FAST)
    print(rep.table())
    got = _by_name(rep)
    assert not rep.ok
    for name in ("agreement scdd vs lda", "agreement kkt vs lda", "round trip inverse form (17)",
                 "round trip inverse form (20)"):
        assert got[name].status == "fail" and got[name].figure > 1e-3, name
    for name in ("jacobian G vs finite differences", "energy conserved scdd w h = 0.04",
                 "closure drift with Baumgarte"):
        assert got[name].status == "pass", name
    for peer in ("peer Pinocchio constraintDynamics", "peer MuJoCo mj_forward"):
        assert got[peer].status in ("fail", "skip"), peer
        if got[peer].status == "skip":
            assert "not installed" in got[peer].reason


def test_a_check_fails_when_its_figure_breaks_the_bound():
    c = validate.Check("x", 2e-9, 1e-9, "why")
    assert c.status == "fail"
    assert validate.Check("x", 9, 8.0, "why", sense=">").status == "pass"
    assert validate.Check("x", float("nan"), 1.0, "why").status == "fail"
    assert validate.Check("x", None, None, "why").status == "skip"


def test_cli_table_json_and_exit_codes(tmp_path, capsys, monkeypatch):
    out = tmp_path / "v.json"
    assert cli.main(["validate", "five_bar", *FAST_ARGS, "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "agreement scdd vs lda" in text and "OK:" in text and "bound" in text
    data = json.loads(out.read_text())
    assert data["ok"] and data["robot"] == "five_bar" and data["settings"]["states"] == 4
    assert all({"name", "figure", "bound", "reason", "status"} <= set(c) for c in data["checks"])
    # a failing check gives exit code 1 (here: a bound tightened below round-off)
    monkeypatch.setattr(validate, "REL", 1e-30)
    assert cli.main(["validate", "five_bar", *FAST_ARGS, "--no-peers"]) == 1
    assert "FAILED" in capsys.readouterr().out


def test_cli_n_ek(capsys):
    assert cli.main(["validate", "five_bar", "--n-ek", "2", *FAST_ARGS, "--no-peers"]) == 0
    assert "five_bar_n2" in capsys.readouterr().out


def _run_cli(*args):
    return subprocess.run([sys.executable, "-m", "scdd", "validate", *args], capture_output=True, text=True)


def test_cli_bad_descriptions_exit_2_with_their_message(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[robot]\nname = "x"\n')
    p = _run_cli(str(bad))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    try:
        D.load(str(bad))
    except D.DescriptionError as e:
        assert str(e) in p.stderr
    broken = tmp_path / "broken.toml"
    broken.write_text("[robot\nname = ")
    p = _run_cli(str(broken))
    assert p.returncode == 2 and "Traceback" not in p.stderr and str(broken) in p.stderr
    p = _run_cli("no_such_robot")
    assert p.returncode == 2 and "no robot of that name" in p.stderr
    # more elastic DOF than a description without bending tables supports: its own message
    nob = tmp_path / "nobend.toml"
    nob.write_text("\n".join(l for l in D.resolve("five_bar").read_text().splitlines() if "bending =" not in l))
    p = _run_cli(str(nob), "--n-ek", "2")
    assert p.returncode == 2 and "n_ek" in p.stderr and "Traceback" not in p.stderr
    p = _run_cli("five_bar", "--states", "0")
    assert p.returncode == 2
