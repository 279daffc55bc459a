"""`scdd diagnose` on data it must not explain: data of another robot, torques reversed or shifted
in time or random, dead gauges, a constant channel (verdict `inconsistent`, nothing named, no
extended.toml); the loop's own reference move, which excites too little (`insufficient_excitation`,
exit code 4, no traceback); and a vibration above the old 100 Hz limit of the spectral search.

Each garbage dataset is one nominal FIVE-BAR dataset of `scdd synth` (3 s) with one thing broken;
the same dataset unbroken is the control: it passes every check and names nothing."""
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from scdd.analysis import diagnose, measured, synth

ROBOT = "five_bar"


@pytest.fixture(scope="module")
def nominal():
    m, _ = synth.synth(ROBOT, "none", seed=11, duration=3.0)
    return m


def _copy(m, **kw):
    d = dict(source=m.source, t=m.t, tau=m.tau.copy(), q=m.q.copy(), ee=None if m.ee is None else m.ee.copy(),
             F=None if m.F is None else m.F.copy())
    d.update(kw)
    return measured.Measured(**d)


def _rng_torque(m):
    rng = np.random.default_rng(5)
    return rng.standard_normal(m.tau.shape) * m.tau.std(axis=0)


# (name, how the nominal dataset is broken, a word the message must hold: what is wrong)
GARBAGE = [
    ("time-reversed torques", lambda m: _copy(m, tau=m.tau[::-1].copy()), "tau_1 does not cause the motion"),
    ("torques shifted by 1 s", lambda m: _copy(m, tau=np.roll(m.tau, int(round(1.0 * m.rate)), axis=0)),
     "shifted in time"),
    ("random torques", lambda m: _copy(m, tau=_rng_torque(m)), "does not cause the motion"),
    ("dead gauges", lambda m: _copy(m, F=np.zeros_like(m.F)), "constant channels (F_1 = 0, F_2 = 0"),
    ("a constant torque", lambda m: _copy(m, tau=np.column_stack([m.tau[:, 0], np.full(len(m), 0.3)])),
     "constant channels (tau_2 = 0.3"),
]


@pytest.mark.parametrize("name,broken,word", GARBAGE, ids=[g[0] for g in GARBAGE])
def test_garbage_names_nothing(nominal, tmp_path, name, broken, word):
    r = diagnose.diagnose(ROBOT, broken(nominal), out=tmp_path, quiet=True, plots=False)
    assert r["verdict"] == ["inconsistent"] and r["effect"] == "inconsistent" and r["effects"] == [], r["verdict"]
    assert r["message"].startswith(f"data inconsistent with {ROBOT}: ") and word in r["message"], r["message"]
    assert not (tmp_path / "extended.toml").exists()
    assert json.loads((tmp_path / "diagnosis.json").read_text())["verdict"] == ["inconsistent"]


def test_a_model_that_fails_on_the_held_out_data_is_withheld(nominal, tmp_path, monkeypatch):
    """The last line of defence, with the cause check switched off: torques reversed in time get
    effects fitted on the first 70% that do worse than nominal on the rest; every one is withheld
    (verdict `inconsistent`, both errors in the message, no extended.toml)."""
    monkeypatch.setattr(diagnose, "_check_cause", lambda *a: ([], []))
    r = diagnose.diagnose(ROBOT, GARBAGE[0][1](nominal), out=tmp_path, quiet=True, plots=False)
    assert r["verdict"] == ["inconsistent"] and r["effects"] == [], r["verdict"]
    assert "does not beat the nominal one on the held-out data" in r["message"] and r["checks"]["withheld"], r
    assert not (tmp_path / "extended.toml").exists()


def test_the_unbroken_dataset_passes_the_checks(nominal, tmp_path):
    """The control: the dataset the garbage is made of is consistent, names nothing, and its torque
    causes its motion at lag zero (the share the cause check judges is near 1)."""
    r = diagnose.diagnose(ROBOT, nominal, out=tmp_path, quiet=True, plots=False)
    assert r["verdict"] == [] and r["effect"] == "none", r["evidence"]
    judged = [c for c in r["checks"]["cause"] if c["judged"]]
    assert len(judged) == 2 and min(c["explained"] for c in judged) > 0.9, judged
    vif = [v for e in diagnose.VIF_JUDGED for v in r["checks"]["excitation"][e].values()]
    assert max(vif) < diagnose.VIF_MAX, r["checks"]["excitation"]


def test_data_of_another_robot(tmp_path):
    """TRIGLIDE data given as the FIVE-BAR's: its extra columns (a third motor, z, a third gauge) are
    named, nothing else is said; the command line exits 3 with the message and no traceback."""
    m, _ = synth.synth("triglide", "none", seed=2, duration=2.5)
    csv = tmp_path / "triglide.csv"
    measured.write_csv(csv, m)
    out = tmp_path / "diag"
    p = subprocess.run([sys.executable, "-m", "scdd", "diagnose", ROBOT, str(csv), "--out", str(out), "--no-plots"],
                       capture_output=True, text=True)
    assert p.returncode == 3, p.stderr
    assert "scdd diagnose: data inconsistent with five_bar: columns tau_3, q_3, z, F_3 are not five_bar's" in p.stderr
    assert "Traceback" not in p.stderr and not (out / "extended.toml").exists()
    assert json.loads((out / "diagnosis.json").read_text())["effects"] == []


def test_a_stale_extended_model_is_removed(nominal, tmp_path):
    """A folder that holds an earlier diagnosis's extended.toml: inconsistent data leave none behind
    (it would read as this data's model); a file of the user's (not written by diagnose) stays."""
    (tmp_path / "extended.toml").write_text("# five_bar extended by scdd diagnose: payload\n[robot]\n")
    diagnose.diagnose(ROBOT, GARBAGE[3][1](nominal), out=tmp_path, quiet=True, plots=False)
    assert not (tmp_path / "extended.toml").exists()
    (tmp_path / "extended.toml").write_text("# my notes\n")
    diagnose.diagnose(ROBOT, GARBAGE[3][1](nominal), out=tmp_path, quiet=True, plots=False)
    assert (tmp_path / "extended.toml").read_text() == "# my notes\n"


def test_rank_safe_reductions_against_least_squares():
    """The chi^2 reductions of the ripple search: b^T G^+ b for each grid value, against the
    independent reference |P r|^2 (P: projection on the columns' span by least squares), for full
    rank, collinear (a motor that does not move: sin and cos of a constant) and zero columns. The
    old solve raised `Singular matrix` on the last two."""
    rng = np.random.default_rng(0)
    r = rng.standard_normal(50)
    C = rng.standard_normal((3, 50, 2))
    C[1, :, 1] = 2.5 * C[1, :, 0]  # collinear
    C[2] = 0.0  # nothing
    G = np.einsum("kmc,kmd->kcd", C, C)
    b = np.einsum("kmc,m->kc", C, r)
    got = diagnose._reductions(G, b)
    for k in range(3):
        fit = C[k] @ np.linalg.lstsq(C[k], r, rcond=None)[0]
        assert got[k] == pytest.approx(float(fit @ fit), rel=1e-9, abs=1e-12)
    X = np.column_stack([C[0], C[0][:, :1] * 3.0, np.zeros(50)])  # a repeated and a zero column
    Q = diagnose._span(X)
    assert Q.shape[1] == 2 and np.allclose(Q.T @ Q, np.eye(2))
    assert np.allclose(Q @ (Q.T @ X), X)


def test_vibration_at_150_hz_is_unexplained():
    """A 150 Hz, 0.5 N m input on one motor (above the old search limit of 0.1 of the sample rate):
    `unexplained`, at its frequency, on its row; the search covers up to the Nyquist frequency and the
    report says so, with the samples left out and why."""
    # the dataset: synth's default 8 s (a line's power over the noise grows with the duration)
    m, truth = synth.synth(ROBOT, "vibration", {"frequency": 150.0, "amplitude": 0.5}, seed=3)
    p = truth["effects"][0]["parameters"]
    r = diagnose.diagnose(ROBOT, m, quiet=True, plots=False)
    assert r["verdict"] == ["unexplained"], (r["verdict"], r["evidence"])
    (u,) = [u for u in r["unexplained"] if u["channel"] == "dynamic"]
    assert abs(u["peak_hz"] - 150.0) < 1.0 and u["rows"] == [p["joint"]], u
    assert r["data"]["spectral"]["band_hz"][1] == pytest.approx(m.rate / 2)
    lo = r["data"]["left_out"]
    assert lo["filter_edges"] + lo["between_used"] + r["data"]["used"] == len(m) and "filters' margins" in lo["reason"]
    text = diagnose.summary(r, __import__("scdd").load_description(ROBOT))
    assert "(the Nyquist frequency)" in text and "left out:" in text


def test_the_loops_reference_move_is_insufficient_excitation(tmp_path):
    """The loop's own log of its reference move (one line, then rest: every joint turns one way),
    with the plant's realistic sensors (encoder quanta and noise: the median velocity is then that of
    the noise, which the rest detection took for a drive that never turns and so reported no rest):
    `insufficient_excitation` saying how much of the data stands still and what motion to record
    instead; exit code 4, no traceback, no extended.toml."""
    from scdd.loop import hil

    run = tmp_path / "R"
    hil.run(ROBOT, duration=3.0, out=run, rate=1000.0, watchdog_ms=300.0, quiet=True, miss_budget=1.0)
    out = tmp_path / "D"
    p = subprocess.run([sys.executable, "-m", "scdd", "diagnose", ROBOT, str(run / "run.lcmlog"), "--out", str(out),
                        "--no-plots"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 4, p.stdout + p.stderr
    assert "scdd diagnose: insufficient excitation: " in p.stderr and "Traceback" not in p.stderr, p.stderr
    # with the plant's realistic sensors the drives' standing still is what the diagnosis sees first
    # (the move is 0.3 s of the 3 s: at least 80% of the data at rest, the filters' margins aside)
    still = re.search(r"the joints stand still in (\d+)% of the data", p.stderr)
    assert still and int(still.group(1)) >= 80 and "--trajectory sines" in p.stderr, p.stderr
    d = json.loads((out / "diagnosis.json").read_text())
    assert d["verdict"] == ["insufficient_excitation"] and d["effects"] == []
    assert not (out / "extended.toml").exists()
