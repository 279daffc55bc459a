"""`scdd reproduce five_bar`: the chapter's verification files, checked against invariants."""
import csv
import json

import numpy as np
import pytest

from scdd.verify import reproduce


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    # h = 2e-5 s keeps omega h ~ 0.08 for the 600 Hz arm modes (RK4 error ~ (omega h)^5 / 120 per
    # step) and halves the test's run time against the command's default 1e-5 s
    meta = reproduce.run("five_bar", out, h=2e-5, quiet=True)
    return out, meta


def test_files_and_columns(run):
    out, meta = run
    for f in ("reference_move.csv", "summary.json", "fig2_trajectory.png", "fig3_forces.png", "fig4_closure.png"):
        assert (out / f).stat().st_size > 0, f
    with open(out / "reference_move.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["t", "method", "x", "y", "tau_1", "tau_2", "F_1", "F_2", "closure_error"]
    methods = {r["method"] for r in rows}
    assert methods == {"lda", "scdd", "scdd_baumgarte", "scdd_paper"}
    t = np.array([float(r["t"]) for r in rows if r["method"] == "lda"])
    assert np.allclose(np.diff(t), 1e-3) and abs(t[-1] - 0.5) < 1e-9
    assert json.loads((out / "summary.json").read_text())["methods"].keys() == methods


def test_start_and_end_on_the_line(run):
    out, _ = run
    with open(out / "reference_move.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["method"] == "lda"]
    p0 = np.array([float(rows[0]["x"]), float(rows[0]["y"])])
    p300 = np.array([float(rows[300]["x"]), float(rows[300]["y"])])
    assert np.allclose(p0, (-0.08, 0.38), atol=1e-12)
    # elastic arms and rigid feedforward: the tip ends near p_E, off by the arm deflection
    # (|F| / c ~ 3 N / 5.5e6 N/m ~ 1e-6 m) amplified by the geometry: within 1e-4 m
    assert np.linalg.norm(p300 - (0.10, 0.42)) < 1e-4
    # the springs start undeflected
    assert float(rows[0]["F_1"]) == 0.0 and float(rows[0]["F_2"]) == 0.0


def test_method_comparison(run):
    _, meta = run
    m = meta["methods"]
    # the exact SCDD solves the same equations as L-D'A: the trajectories agree to round-off and
    # the integrator's error difference between tree and independent coordinates (1e-9 m bound)
    assert m["scdd"]["max_tip_difference_to_lda_m"] < 1e-9
    assert m["scdd_baumgarte"]["max_tip_difference_to_lda_m"] < 1e-9
    # L-D'A cannot drift (passive joints re-solved each stage to the Newton tolerance)
    assert m["lda"]["max_closure_error_m"] < 1e-12
    assert m["scdd_baumgarte"]["max_closure_error_m"] < 1e-12
    # the chapter's lagged loop (k = 0) drifts far more (Fig. 4)
    assert m["scdd_paper"]["max_closure_error_m"] > 100 * m["scdd"]["max_closure_error_m"]
    # and its forces still agree with L-D'A in frequency, amplitude and phase (Fig. 3): within 5 %
    peak = max(m["lda"]["peak_abs_F_N"])
    assert m["scdd_paper"]["max_F_difference_to_lda_N"] < 0.05 * peak
    # rigid feedforward of a straight line: the tip leaves the line only by the elastic deflection
    assert m["lda"]["max_line_deviation_m"] < 1e-5


@pytest.mark.parametrize("name", ["triglide", "hexa"])
def test_spatial_reference_moves(tmp_path, name):
    meta = reproduce.run(name, tmp_path, quiet=True)
    m = meta["methods"]
    with open(tmp_path / "reference_move.csv") as f:
        header = next(csv.reader(f))
    n = 3 if name == "triglide" else 6
    assert header == ["t", "method", "x", "y", "z", *(f"tau_{k + 1}" for k in range(n)),
                      *(f"F_{k + 1}" for k in range(n)), "closure_error"]
    for label in ("scdd", "scdd_baumgarte"):
        assert m[label]["failed"] is None and abs(m[label]["simulated_to_s"] - 0.5) < 1e-9
        assert m[label]["max_tip_difference_to_lda_m"] < 1e-9
    assert m["scdd_baumgarte"]["max_closure_error_m"] < 1e-12
    # rigid feedforward, elastic arms: the platform leaves the line by micrometres, not more
    assert m["lda"]["max_line_deviation_m"] < 1e-4
    # the chapter's lagged loop is unstable on these robots (its sweep map expands, see
    # test_agreement): the run stops with a defined error instead of producing NaN
    assert m["scdd_paper"]["failed"] and m["scdd_paper"]["simulated_to_s"] < 0.01
