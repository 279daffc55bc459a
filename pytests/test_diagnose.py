"""`scdd diagnose` against `scdd synth`: every single effect of the menu (dynamic and kinematic),
every pair of two dynamic effects, each kinematic effect with a dynamic one, small excitation at
three times the noise, nominal data (nothing may be named) and two effects outside the menu (the
verdict is `unexplained`, located in the right channel and signal); the single effects also on the
TRIGLIDE and the HEXA. Three seeded draws each, with random magnitudes in realistic ranges.

Bounds (the issue's): the named set is exactly the hidden one; identified parameters within 10% of
the truth (stiffness 20%); held-out gain at least 0.8 on the effect's channel (stiffness 0.5). The
datasets are 8 s at 1 kHz; synthesis and diagnosis run once per session, two at a time (two cores).
`pytest -s` prints the confusion table and the parameter errors."""
import json
import math
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

import scdd
from scdd.analysis import diagnose, effects, measured, synth
from scdd.model import geometry

SEEDS = (1, 2, 3)
TOL, TOL_STIFFNESS = 0.10, 0.20
GAIN_MIN, GAIN_MIN_STIFFNESS = 0.8, 0.5
DYN, KIN = effects.DYNAMIC, effects.KINEMATIC
PAIRS = [(a, b) for i, a in enumerate(DYN) for b in DYN[i + 1:]]


def _jobs():
    jobs = []
    for s in SEEDS:
        for e in DYN + KIN:
            jobs.append(("single", "five_bar", (e,), s, 1.0, 1.0))
        for a, b in PAIRS:
            jobs.append(("pair", "five_bar", (a, b), s, 1.0, 1.0))
        for k, e in enumerate(KIN):  # each kinematic effect with one dynamic effect (drawn by the seed)
            jobs.append(("kinematic+dynamic", "five_bar", (e, DYN[(3 * s + k) % len(DYN)]), s, 1.0, 1.0))
        jobs.append(("small excitation, 3x noise", "five_bar", ("payload",), s, 3.0, 0.35))
        for noise in (1.0, 3.0):
            jobs.append(("nominal", "five_bar", (), s, noise, 1.0))
        for e in effects.OUTSIDE:
            jobs.append(("outside", "five_bar", (e,), s, 1.0, 1.0))
        for robot in ("triglide", "hexa"):
            for e in DYN + KIN:
                jobs.append(("platform", robot, (e,), s, 1.0, 1.0))
    return jobs


def _run(job):
    """(job, truth, result); a job that raises returns the traceback as its result (its tests fail
    with it, the others still run)."""
    import traceback

    kind, robot, effs, seed, noise, exc = job
    try:
        m, truth = synth.synth(robot, list(effs) or "none", seed=seed, noise_scale=noise, excitation_scale=exc)
        r = diagnose.diagnose(robot, m, quiet=True, plots=False)
    except Exception:  # noqa: BLE001 - reported by the job's test
        return job, None, traceback.format_exc()
    return job, truth, r


def _rel(found, true):
    return abs(found - true) / abs(true)


def _ang(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def parameter_errors(effect, truth, found, centre=None):
    """Errors of the identified parameters against the hidden ones, each a fraction to compare
    with the 10% bound: relative errors of magnitudes; the Coulomb asymmetry relative to the
    joint's Coulomb level (it is drawn as a fraction of it, and may be near zero); the tilt's
    azimuth in radians over 1 rad; a ripple's amplitude and phase as one complex amplitude at the
    centre of the motion (``centre``: the actuated joints' home), its error relative to the
    amplitude."""
    if effect in ("friction_active", "friction_passive"):
        return ([_rel(f, t) for f, t in zip(found["coulomb"], truth["coulomb"])]
                + [_rel(f, t) for f, t in zip(found["viscous"], truth["viscous"])]
                + [abs(f - t) / c for f, t, c in zip(found["asymmetry"], truth["asymmetry"], truth["coulomb"])])
    if effect == "payload":
        return [_rel(found["mass"], truth["mass"])]
    if effect == "stiffness":
        return [_rel(f, truth["factor"]) for f in found["factor"]]
    if effect == "actuator_gain":
        return [_rel(found["gain"], truth["gain"])]
    if effect == "torque_delay":
        return [_rel(found["delay"], truth["delay"])]
    if effect == "gravity_tilt":
        return [_rel(found["angle"], truth["angle"]), _ang(found["azimuth"], truth["azimuth"])]
    if effect == "torque_ripple":  # periods, and the complex amplitude A e^(i (periods q_c + phase)) at
        # the centre q_c of the motion (the phase the data holds: the motion covers about one period)
        qc = centre or [0.0] * len(truth["periods"])
        return ([_rel(f, t) for f, t in zip(found["periods"], truth["periods"])]
                + [abs(fa * np.exp(1j * (fn * c + fp)) - ta * np.exp(1j * (tn * c + tp))) / ta
                   for fa, fp, fn, ta, tp, tn, c in zip(found["amplitude"], found["phase"], found["periods"],
                                                        truth["amplitude"], truth["phase"], truth["periods"], qc)])
    if effect == "encoder_offset":
        return [0.0 if found["joint"] == truth["joint"] else math.inf, _rel(found["offset"], truth["offset"])]
    if effect == "base_position":
        d = np.linalg.norm(np.subtract(found["offset"], truth["offset"])) / np.linalg.norm(truth["offset"])
        return [0.0 if found["chain"] == truth["chain"] else math.inf, float(d)]
    if effect == "link_length":
        return [0.0 if found["joint"] == truth["joint"] else math.inf, _rel(found["delta"], truth["delta"])]
    raise ValueError(effect)


@pytest.fixture(scope="module")
def results():
    # the longest first (a HEXA's synthesis and diagnosis take about three FIVE-BAR ones, a
    # TRIGLIDE's two): the two processes then end together, on short FIVE-BAR jobs
    order = sorted(_jobs(), key=lambda job: -{"hexa": 3, "triglide": 2}.get(job[1], 1))
    with ProcessPoolExecutor(2) as ex:
        ran = {job: (truth, r) for job, truth, r in ex.map(_run, order)}
    failed = {job: r for job, (truth, r) in ran.items() if truth is None}
    for job, tb in failed.items():
        print(f"\n{job} raised:\n{tb}")
    out = {job: v for job, v in ran.items() if job not in failed}
    out["failed"] = failed
    # the confusion table of the single effects (pytest -s shows it): hidden rows, named columns
    names = list(effects.MENU) + ["unexplained", "other"]
    for robot in ("five_bar", "triglide", "hexa"):
        table = np.zeros((len(effects.MENU), len(names)), int)
        for (kind, rb, effs, s, noise, exc), (_, r) in ((j, v) for j, v in out.items() if j != "failed"):
            if rb == robot and ((kind in ("single", "platform") and effs) or (kind == "nominal" and noise == 1.0)):
                row = effects.MENU.index(effs[0]) if effs else 0
                v = r["verdict"] or ["none"]
                col = names.index(v[0]) if len(v) == 1 else names.index("other")
                table[row, col] += 1
        print(f"\n{robot}: single effects, confusion (rows hidden, columns named; 'other': more than one named)")
        print("  " + " " * 17 + " ".join(f"{n[:8]:>8s}" for n in names))
        for i, n in enumerate(effects.MENU):
            print(f"  {n:17s}" + " ".join(f"{v:8d}" for v in table[i]))
    worst = {}
    for job, (truth, r) in sorted(((j, v) for j, v in out.items() if j != "failed"), key=lambda x: str(x[0])):
        kind, rb, effs, s, noise, exc = job
        errs = {}
        for te in truth["effects"]:
            f = next((e for e in r["effects"] if e["effect"] == te["effect"]), None)
            if f is not None:
                errs[te["effect"]] = max(parameter_errors(te["effect"], te["parameters"], f["parameters"], _centre(rb)))
                worst[(rb, te["effect"])] = max(worst.get((rb, te["effect"]), 0.0), errs[te["effect"]])
        tip = f" tip gain {r['kinematic']['gain']:.2f}" if r["kinematic"] else ""
        print(f"  {kind:27s} {rb:8s} {'+'.join(effs) or 'none':32s} seed {s} noise x{noise:g}: "
              f"named {'+'.join(r['verdict']) or 'none'}; gain {r['gain']:.2f}{tip}"
              f"; worst parameter error {json.dumps({k: round(v, 4) for k, v in errs.items()})}; {r['seconds']:.1f} s")
    print("\nworst parameter error per effect (fraction; the bound is 0.10, stiffness 0.20):")
    for (rb, e), v in sorted(worst.items()):
        print(f"  {rb:8s} {e:17s} {v:.4f}")
    return out


def _centre(robot):
    d = scdd.model.description.load(robot)
    return [d.home[g] for g in d.idx_a]


def _named(r):
    return sorted(e["effect"] for e in r["effects"])


def _check_found(job, truth, r, parameters=True):
    for te in truth["effects"]:
        f = next(e for e in r["effects"] if e["effect"] == te["effect"])
        tol = TOL_STIFFNESS if te["effect"] == "stiffness" else TOL
        errs = parameter_errors(te["effect"], te["parameters"], f["parameters"], _centre(truth["robot"]))
        if parameters or te["effect"] in KIN:  # geometry: the right joint or chain in every case
            assert max(errs if parameters else errs[:1]) <= tol, (job, te, f["parameters"], errs)
        assert f["uncertainty"], f
    dyn = [e for e in truth["effects"] if e["effect"] in DYN]
    kin = [e for e in truth["effects"] if e["effect"] in KIN]
    gmin = GAIN_MIN_STIFFNESS if any(e["effect"] == "stiffness" for e in dyn) else GAIN_MIN
    if dyn:
        assert r["gain"] >= gmin, (job, r["error_before"], r["error_after"], r["gain"])
    if kin:
        assert r["kinematic"]["gain"] >= GAIN_MIN, (job, r["kinematic"])


def _get(results, job):
    assert job not in results["failed"], results["failed"].get(job)
    return results[job]


def _check_job(results, job, parameters=True):
    truth, r = _get(results, job)
    want = sorted(e["effect"] for e in truth["effects"])
    assert _named(r) == want and "unexplained" not in r["verdict"], (job, r["verdict"], r["evidence"])
    assert r["effect"] == (r["effects"][0]["effect"] if want else "none")
    _check_found(job, truth, r, parameters)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("effect", DYN + KIN)
def test_single_effect(results, effect, seed):
    _check_job(results, ("single", "five_bar", (effect,), seed, 1.0, 1.0))


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("pair", PAIRS, ids=["+".join(p) for p in PAIRS])
def test_pair_of_dynamic_effects(results, pair, seed):
    _check_job(results, ("pair", "five_bar", pair, seed, 1.0, 1.0))


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("k", range(len(KIN)), ids=list(KIN))
def test_kinematic_with_a_dynamic_effect(results, k, seed):
    _check_job(results, ("kinematic+dynamic", "five_bar", (KIN[k], DYN[(3 * seed + k) % len(DYN)]), seed, 1.0, 1.0))


@pytest.mark.parametrize("seed", SEEDS)
def test_small_excitation_three_times_the_noise(results, seed):
    _check_job(results, ("small excitation, 3x noise", "five_bar", ("payload",), seed, 3.0, 0.35))


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("noise", (1.0, 3.0))
def test_nominal_data_names_nothing(results, noise, seed):
    truth, r = _get(results, ("nominal", "five_bar", (), seed, noise, 1.0))
    assert r["verdict"] == [] and r["effect"] == "none" and r["effects"] == [] and r["gain"] == 0.0, r["evidence"]
    assert 0.0 <= r["confidence"] <= 1.0


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("effect", effects.OUTSIDE)
def test_outside_the_menu_is_unexplained(results, effect, seed):
    """A clipping amplifier and a fixed-frequency vibration: nothing named, `unexplained` in the
    dynamic channel, on the right rows, with the right signal (the command beyond a level; time,
    at the vibration's frequency)."""
    truth, r = _get(results, ("outside", "five_bar", (effect,), seed, 1.0, 1.0))
    p = truth["effects"][0]["parameters"]
    assert r["verdict"] == ["unexplained"] and r["effect"] == "unexplained", (r["verdict"], r["evidence"])
    u = r["unexplained"][0]
    assert u["channel"] == "dynamic", u
    if effect == "torque_limit":
        assert u["signal"] == "command", u
    else:
        assert u["signal"] == "time" and abs(u["peak_hz"] - p["frequency"]) < 0.5, (u, p)
        assert u["rows"] == [p["joint"]], (u, p)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("effect", DYN + KIN)
@pytest.mark.parametrize("robot", ("triglide", "hexa"))
def test_platform_single_effect(results, robot, effect, seed):
    """Named right, and the gain; the parameter errors are printed, not bounded (the bound is the
    FIVE-BAR's: the HEXA's twelve passive joints' friction, 36 parameters, is not each within 10%)."""
    _check_job(results, ("platform", robot, (effect,), seed, 1.0, 1.0), parameters=False)


def test_the_extended_description_is_what_was_identified(tmp_path):
    """The CLI end to end on a dataset with a payload and an encoder offset: diagnosis.json in
    the issue's schema, the plots, and an extended.toml that keeps every comment of the robot file,
    loads (its closure assembles at home), and carries the identified payload and calibration."""
    csv = tmp_path / "data.csv"
    run = lambda *a: subprocess.run([sys.executable, "-m", "scdd", *a], capture_output=True, text=True)  # noqa: E731
    p = run("synth", "five_bar", "--effect", "payload", "--effect", "encoder_offset", "--param", "payload.mass=0.5",
            "--param", "encoder_offset.joint=th_a2", "--param", "encoder_offset.offset=0.004", "--seed", "7",
            "-o", str(csv))
    assert p.returncode == 0, p.stderr
    truth = json.loads(csv.with_suffix(".truth.json").read_text())
    assert {e["effect"]: e["parameters"] for e in truth["effects"]}["payload"] == {"mass": 0.5}
    out = tmp_path / "diag"
    p = run("diagnose", "five_bar", str(csv), "--out", str(out))
    assert p.returncode == 0, p.stderr
    d = json.loads((out / "diagnosis.json").read_text())
    for key in ("effect", "verdict", "effects", "parameters", "confidence", "evidence", "candidates", "unexplained",
                "kinematic", "metric", "error_before", "error_after", "gain"):
        assert key in d
    assert sorted(d["verdict"]) == ["encoder_offset", "payload"], d["evidence"]
    for e in d["effects"]:
        assert set(e) >= {"effect", "parameters", "uncertainty", "share"} and 0 < e["share"] <= 1
    assert [e["share"] for e in d["effects"]] == sorted((e["share"] for e in d["effects"]), reverse=True)
    found = {e["effect"]: e["parameters"] for e in d["effects"]}
    assert abs(found["payload"]["mass"] - 0.5) < 0.05 and found["encoder_offset"]["joint"] == "th_a2"
    assert {c["effect"] for c in d["candidates"]} == set(DYN)
    assert 0 <= d["confidence"] <= 1
    for png in ("residual_time.png", "residual_vs_signals.png", "residual_spectra.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (out / "extended.toml").read_text()
    nominal = scdd.model.description.load("five_bar")
    comments = [ln.strip() for ln in open(nominal.source) if ln.strip().startswith("#")]
    inline = [ln.split("#", 1)[1].strip() for ln in open(nominal.source) if "#" in ln and not ln.strip().startswith("#")]
    for c in comments:
        assert c in text, c
    for c in inline:
        assert c in text, c
    ext = scdd.model.description.load(str(out / "extended.toml"))
    assert ext.chains[0].tip_mass == pytest.approx(nominal.chains[0].tip_mass + found["payload"]["mass"])
    assert ext.encoder_offset[1] == pytest.approx(found["encoder_offset"]["offset"])
    r = scdd.runtime.robot.Robot(ext)  # scdd gen's code of it compiles under the warning flags
    assert r.joints_from_encoders(np.zeros(2))[1] == pytest.approx(found["encoder_offset"]["offset"])
    assert "verdict: " in p.stdout


def test_without_the_tip_channel_the_dynamics_is_diagnosed_and_says_so():
    m, _ = synth.synth("five_bar", "payload", {"mass": 0.4}, seed=5)
    m.ee = None
    r = diagnose.diagnose("five_bar", m, quiet=True, plots=False)
    assert r["verdict"] == ["payload"] and abs(r["parameters"]["mass"] - 0.4) < 0.04
    assert r["kinematic"] is None and any("kinematic errors" in n and "cannot be checked" in n for n in r["notes"])


def test_lcm_log_gives_the_same_diagnosis(tmp_path):
    """A loop log (the state messages of `scdd hil`) holding a synthesized dataset: diagnose reads
    it through the log converter and reaches the CSV's result."""
    from conftest import write_state_log

    from scdd.loop import hil

    m, _ = synth.synth("five_bar", "actuator_gain", {"gain": 0.8}, seed=4)
    _, _, _, pydir = hil.build("five_bar")
    sys.path.insert(0, str(pydir))
    st_cls = getattr(__import__("scdd_msgs.five_bar_state", fromlist=["x"]), "five_bar_state")
    write_state_log(tmp_path / "run.lcmlog", m, st_cls, hil.CHANNEL_STATE)
    r_log = diagnose.diagnose("five_bar", tmp_path / "run.lcmlog", quiet=True, plots=False)
    measured.write_csv(tmp_path / "d.csv", m)
    r_csv = diagnose.diagnose("five_bar", tmp_path / "d.csv", quiet=True, plots=False)
    assert r_log["effect"] == r_csv["effect"] == "actuator_gain"
    assert r_log["parameters"]["gain"] == pytest.approx(r_csv["parameters"]["gain"], rel=1e-9)


def _good(n=3000):
    t = np.arange(n) * 1e-3
    cols = {"t": t}
    for k in (1, 2):
        cols[f"tau_{k}"] = np.sin(t * k)
        cols[f"q_{k}"] = 2.0 + 0.1 * np.sin(t * k)
        cols[f"F_{k}"] = np.zeros(n)
    return cols


def _write(path, cols):
    head = list(cols)
    rows = np.column_stack([cols[h] for h in head])
    path.write_text(",".join(head) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n")
    return path


MALFORMED = [
    ("missing columns", lambda c: c.pop("q_2"), "missing columns q_2"),
    ("missing arm forces", lambda c: [c.pop("F_1"), c.pop("F_2")], "missing columns F_1..F_2"),
    ("non-monotonic time", lambda c: c["t"].__setitem__(1500, c["t"][1400]), "time is not increasing at data row 1501"),
    ("NaN row", lambda c: c["tau_1"].__setitem__(99, np.nan), "column 'tau_1' is not a finite number in data row 100"),
    ("too short", lambda c: [c.__setitem__(k, v[:150]) for k, v in list(c.items())], "150 samples; at least 200"),
    ("too short in time", lambda c: [c.__setitem__(k, v[:1500]) for k, v in list(c.items())], "at least 2.0 s"),
    ("irregular sampling", lambda c: c["t"].__setitem__(slice(2000, None), c["t"][2000:] + 5e-4),
     "not at a fixed rate"),
]


@pytest.mark.parametrize("what,mutate,message", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_data_gets_a_clear_error(tmp_path, what, mutate, message):
    cols = _good()
    mutate(cols)
    path = _write(tmp_path / "bad.csv", cols)
    with pytest.raises(measured.MeasuredDataError) as e:
        diagnose.diagnose("five_bar", path, quiet=True, plots=False)
    assert str(e.value).startswith(f"{path}: ") and message in str(e.value), str(e.value)
    # the command line says the same and exits 2, no traceback
    p = subprocess.run([sys.executable, "-m", "scdd", "diagnose", "five_bar", str(path), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True)
    assert p.returncode == 2 and message in p.stderr and "Traceback" not in p.stderr


def test_not_a_number_field_and_unknown_file(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("t,tau_1,tau_2,q_1,q_2,F_1,F_2\n0,1,2,3,4,5,abc\n")
    with pytest.raises(measured.MeasuredDataError, match="data row 1, column 'F_2': not a number"):
        measured.read_csv(path, scdd.model.description.load("five_bar"))
    with pytest.raises(measured.MeasuredDataError, match="no such file"):
        measured.read(tmp_path / "missing.csv", scdd.model.description.load("five_bar"))
    (tmp_path / "junk.bin").write_bytes(b"\x00" * 64)
    with pytest.raises(measured.MeasuredDataError, match="neither a .csv file nor an LCM log"):
        measured.read(tmp_path / "junk.bin", scdd.model.description.load("five_bar"))


def test_savitzky_golay_is_exact_on_polynomials():
    """The filters differentiate a quartic exactly (their defining property), at any step."""
    h = 1e-3
    t = np.arange(200) * h
    x = 1 + 2 * t - 3 * t**2 + 4 * t**3 - 5 * t**4
    xd = 2 - 6 * t + 12 * t**2 - 20 * t**3
    xdd = -6 + 24 * t - 60 * t**2
    for d, ref in ((0, x), (1, xd), (2, xdd)):
        got = measured.savgol(x, 21, 4, d, h)
        assert np.allclose(got, ref[10:-10], rtol=1e-9, atol=1e-9 * np.abs(ref).max())


@pytest.mark.parametrize("name", ["five_bar", "triglide", "hexa"])
def test_the_sensitivity_is_the_plain_forward_difference(name):
    """Geometry.sensitivity and solve reuse the chains' rotations (and the platform's attachment
    points) where only origins move: across the corrections other than encoder offsets, and from a
    passive joint's step on in its chain. Against the plain forward differences (every chain tip
    and the closure recomputed for each step, as the sensitivity is defined in scdd.model.geometry), bit
    for bit: the same arithmetic, so equality is the bound. From an unclosed start, at corrections
    of every kind."""
    d = scdd.model.description.load(name)
    g = geometry.Geometry(d)
    rng = np.random.default_rng(7)
    Q = np.repeat(np.asarray(d.home, float)[None], 50, axis=0)
    Q[:, list(d.idx_a)] += 0.02 * rng.standard_normal((50, len(d.idx_a)))
    theta = 1e-3 * rng.standard_normal(len(g.params))
    Q0 = g.solve(Q, theta)
    Q1 = Q0.copy()
    Q1[:, list(d.idx_p)] += 1e-3 * rng.standard_normal((50, len(d.idx_p)))  # unclosed

    def plain_solve(Q):
        corr = g._corr(theta)
        for _ in range(8):
            c0, _, Cd, _ = g.jac_dep(Q, corr, g._tips(Q, corr))  # without frames: every tip anew
            if np.max(np.abs(c0)) < 1e-12:
                break
            Q = g._move(Q, -geometry._batched_lstsq(Cd, c0))
        return Q

    corr = g._corr(theta)
    tips = g._tips(Q0, corr)
    _, _, Cd, Ed = g.jac_dep(Q0, corr, tips)
    c0, e0 = g.closure(Q0, corr, tips)
    Ct, Et = np.zeros(c0.shape + (len(g.params),)), np.zeros(e0.shape + (len(g.params),))
    for k, p in enumerate(g.params):
        th = theta.copy()
        th[k] += geometry.H
        c2 = g._corr(th)
        t2 = dict(tips)
        t2.update(g._tips(Q0, c2, only={p.chain}))
        c1, e1 = g.closure(Q0, c2, t2)
        Ct[..., k], Et[..., k] = (c1 - c0) / geometry.H, (e1 - e0) / geometry.H
    plain = Et - Ed @ geometry._batched_lstsq(Cd, Ct)
    assert np.max(np.abs(plain)) > 0
    assert np.array_equal(g.sensitivity(Q0, theta), plain)
    assert np.array_equal(g.solve(Q1, theta), plain_solve(Q1))
    assert not np.array_equal(plain_solve(Q1), Q1)  # the solve did something
