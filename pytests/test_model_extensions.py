"""The model extensions of a description: asymmetric Coulomb friction (coulomb_asymmetry), torque
ripple of the drives (ripple) and encoder calibration ([calibration] encoder_offset). Each on the
FIVE-BAR, its description written to tmp_path: the generated terms against their formulas
evaluated here in numpy (and the chain kernels against the NumParams evaluation of the same
model), inverse(forward) = command, the methods against each other, the float build, and the
errors of bad values."""
import numpy as np
import pytest

import scdd
from scdd.model import description as D
from scdd.model.kinematics import ChainModel, NumParams
from scdd.runtime.robot import ERR_NONFINITE_INPUT, Robot, StatusError
from scdd.runtime.states import random_inputs, random_state

EPS = 1e-3  # friction_eps default
FRICTION = {"th_a1": (0.2, 0.07), "th_a2": (0.0, -0.04), "th_p2": (0.05, 0.03)}  # joint: (coulomb, asymmetry)
RIPPLE = {"th_a1": (0.08, 12.0, 0.4), "th_a2": (0.05, 7.0, -1.1)}  # joint: (amplitude, periods, phase)
OFFSET = {"th_a2": 0.0123}
GAIN = [0.8, 1.25]


def _five_bar(tmp_path, friction=False, ripple=False, calibration=False, gain=False, name="five_bar.toml"):
    text = D.resolve("five_bar").read_text()
    extra = {}
    if friction:
        for j, (c, a) in FRICTION.items():
            extra.setdefault(j, []).append(f"coulomb = {c!r}\n  coulomb_asymmetry = {a!r}")
    if ripple:
        for j, (amp, n, ph) in RIPPLE.items():
            extra.setdefault(j, []).append(f"ripple = {{ amplitude = {amp!r}, periods = {n!r}, phase = {ph!r} }}")
    for j, lines in extra.items():
        old = f'name = "{j}"\n'
        assert text.count(old) == 1
        text = text.replace(old, old + "".join(f"  {ln}\n" for ln in lines))
    if calibration:
        text += "\n[calibration]\nencoder_offset = { " + ", ".join(f"{k} = {v!r}" for k, v in OFFSET.items()) + " }\n"
    if gain:
        text += f"\n[actuation]\ngain = {GAIN!r}\n"
    path = tmp_path / name
    path.write_text(text)
    return D.load(str(path))


_built = {}


def _robot(tmp_path_factory, real="double", **kw):
    key = (real, tuple(sorted(kw.items())))
    if key not in _built:
        desc = _five_bar(tmp_path_factory.mktemp("ext"), **kw)
        _built[key] = Robot(desc, real=real)
    return _built[key].reset()


@pytest.fixture
def friction_robot(tmp_path_factory):
    return _robot(tmp_path_factory, friction=True)


@pytest.fixture
def ripple_robot(tmp_path_factory):
    return _robot(tmp_path_factory, ripple=True, gain=True)


@pytest.fixture
def all_robot(tmp_path_factory):
    return _robot(tmp_path_factory, friction=True, ripple=True, calibration=True, gain=True)


def _slot(r, name):
    return r.input_names.index(name)


def _ripple_np(r, q):
    """A sin(N q + phi) per input slot (0 on the springs), from the description's numbers."""
    out = np.zeros(r.n_ae)
    for j, (amp, n, ph) in RIPPLE.items():
        out[_slot(r, j)] = amp * np.sin(n * q[r.joint_names.index(j)] + ph)
    return out


def _gain_slots(r):
    g = np.ones(r.n_ae)
    for k, a in enumerate(r.idx_a):
        g[list(r.idx_ae).index(a)] = GAIN[k]
    return g


# ---------------------------------------------------------------------------------------------
# the description


def test_fields_parse_and_survive_rigid_and_elastic_dof(tmp_path):
    d = _five_bar(tmp_path, friction=True, ripple=True, calibration=True)
    by = {j.name: j for j in d.joints}
    for j, (c, a) in FRICTION.items():
        assert (by[j].coulomb, by[j].coulomb_asymmetry) == (c, a)
    for j, (amp, n, ph) in RIPPLE.items():
        assert by[j].ripple == D.Ripple(amp, n, ph)
    assert by["th_p1"].ripple is None and by["e1"].coulomb_asymmetry == 0.0
    assert d.has_ripple
    names = [d.joints[g].name for g in d.idx_a]
    assert d.encoder_offset == tuple(OFFSET.get(n, 0.0) for n in names)
    for variant in (d.rigid(), d.with_elastic_dof(4), d.with_elastic_dof(3).rigid()):
        vb = {j.name: j for j in variant.joints}
        for j, (c, a) in FRICTION.items():
            assert vb[j].coulomb_asymmetry == a
        for j, rp in RIPPLE.items():
            assert vb[j].ripple == D.Ripple(*rp)
        assert variant.encoder_offset == d.encoder_offset
    plain = D.load("five_bar")
    assert not plain.has_ripple and plain.encoder_offset == (0.0, 0.0)
    assert all(j.coulomb_asymmetry == 0.0 and j.ripple is None for j in plain.joints)


BAD = [
    ('name = "th_a1"\n', '  coulomb_asymmetry = "big"\n', "chain[0].joint[0].coulomb_asymmetry"),
    ('name = "th_a1"\n', '  coulomb_asymmetry = nan\n', "chain[0].joint[0].coulomb_asymmetry"),
    ('name = "th_p1"\n', '  ripple = { amplitude = 0.1, periods = 4 }\n', "chain[0].joint[2].ripple"),
    ('name = "e1"\n', '  ripple = { amplitude = 0.1, periods = 4 }\n', "chain[0].joint[1].ripple"),
    ('name = "th_a1"\n', '  ripple = { amplitude = -0.1, periods = 4 }\n', "chain[0].joint[0].ripple.amplitude"),
    ('name = "th_a1"\n', '  ripple = { amplitude = 0.1, periods = 0 }\n', "chain[0].joint[0].ripple.periods"),
    ('name = "th_a1"\n', '  ripple = { amplitude = 0.1, periods = -3 }\n', "chain[0].joint[0].ripple.periods"),
    ('name = "th_a1"\n', '  ripple = { amplitude = 0.1 }\n', "chain[0].joint[0].ripple.periods"),
    ('name = "th_a1"\n', '  ripple = { amplitude = 0.1, periods = 4, phase = inf }\n',
     "chain[0].joint[0].ripple.phase"),
    ('name = "th_a1"\n', '  ripple = { amplitude = 0.1, periods = 4, shift = 1 }\n', "chain[0].joint[0].ripple.shift"),
    ('name = "th_a1"\n', '  ripple = 0.1\n', "chain[0].joint[0].ripple"),
    (None, "[calibration]\nencoder_offset = { th_a3 = 0.1 }\n", "calibration.encoder_offset.th_a3"),
    (None, "[calibration]\nencoder_offset = { e1 = 0.1 }\n", "calibration.encoder_offset.e1"),
    (None, "[calibration]\nencoder_offset = { th_p2 = 0.1 }\n", "calibration.encoder_offset.th_p2"),
    (None, '[calibration]\nencoder_offset = { th_a1 = "0.1" }\n', "calibration.encoder_offset.th_a1"),
    (None, "[calibration]\nencoder_offset = { th_a1 = nan }\n", "calibration.encoder_offset.th_a1"),
    (None, "[calibration]\nencoder_offset = [0.1, 0.2]\n", "calibration.encoder_offset"),
    (None, "[calibration]\noffset = { th_a1 = 0.1 }\n", "calibration.offset"),
]


@pytest.mark.parametrize("after, line, field", BAD, ids=[f"{b[2]}-{k}" for k, b in enumerate(BAD)])
def test_bad_values_name_file_and_field(tmp_path, after, line, field):
    text = D.resolve("five_bar").read_text()
    text = text + "\n" + line if after is None else text.replace(after, after + line, 1)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(D.DescriptionError) as e:
        D.load(str(path))
    msg = str(e.value)
    assert msg.startswith(f"{path}: {field}:"), msg


def test_asymmetry_alone_and_any_sign_is_allowed(tmp_path):
    text = D.resolve("five_bar").read_text().replace('name = "th_a1"\n', 'name = "th_a1"\n  coulomb_asymmetry = -0.5\n')
    (tmp_path / "a.toml").write_text(text)
    d = D.load(str(tmp_path / "a.toml"))
    assert d.joints[0].coulomb == 0.0 and d.joints[0].coulomb_asymmetry == -0.5


# ---------------------------------------------------------------------------------------------
# asymmetric Coulomb friction


def test_friction_term_matches_its_formula(friction_robot):
    """Inverse with the asymmetry minus inverse with it zeroed (runtime parameter) equals
    a s^2 at each actuated joint, s = qd / sqrt(qd^2 + eps^2) evaluated here; with asymmetry only
    on the actuated joints (the passive one's zeroed) nothing else changes."""
    r = friction_robot
    rng = np.random.default_rng(21)
    asym = r.param("coulomb_asymmetry")
    want_default = np.zeros(r.n_j)
    for j, (_, a) in FRICTION.items():
        want_default[r.joint_names.index(j)] = a
    assert np.array_equal(asym, want_default)  # defaults from the description
    asym[r.joint_names.index("th_p2")] = 0.0
    for _ in range(10):
        q, qd = random_state(r, rng)
        qdd = rng.uniform(-5, 5, r.n_ae)
        with_a = r.inverse(q, qd, qdd)
        saved = asym.copy()
        asym[:] = 0.0
        without = r.inverse(q, qd, qdd)
        asym[:] = saved
        want = np.zeros(r.n_ae)
        for k, g in enumerate(r.idx_ae):
            s = qd[g] / np.sqrt(qd[g] ** 2 + EPS ** 2)
            want[k] = asym[g] * s * s
        assert np.allclose(with_a - without, want, rtol=1e-9, atol=1e-12), (with_a - without, want)
        # moving forward the Coulomb level is c + a, backward c - a (|qd| >> eps: s = +-1)
        g = r.joint_names.index("th_a1")
        c, a = FRICTION["th_a1"]
        level = want[_slot(r, "th_a1")] + c * qd[g] / np.sqrt(qd[g] ** 2 + EPS ** 2)
        if abs(qd[g]) > 0.1:
            assert level == pytest.approx((c + a) if qd[g] > 0 else -(c - a), rel=1e-4)


def test_chain_kernels_match_the_numparams_model(friction_robot):
    """The generated per-chain RNEA (friction of every joint, the passive one's asymmetry
    included) against the same model evaluated in Python floats (NumParams)."""
    r = friction_robot
    rng = np.random.default_rng(22)
    for i, sl in enumerate(r.slices):
        cm = ChainModel(r.desc, i, NumParams(r.desc))
        for _ in range(5):
            n = sl.stop - sl.start
            q, qd, qdd = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n) * 0.01, rng.uniform(-3, 3, n)
            got = r.chain(i, "rnea", q, qd, qdd)
            ref, _ = cm.rnea(list(q), list(qd), list(qdd))
            assert np.allclose(got, ref, rtol=1e-12, atol=1e-12), (got, ref)


# ---------------------------------------------------------------------------------------------
# torque ripple


def test_ripple_code_only_with_a_ripple(ripple_robot):
    plain = scdd.load("five_bar")
    for f in ("five_bar.c", "five_bar.h"):
        assert "ripple" not in (plain.gen_dir / f).read_text()
        assert "ripple_amplitude" in (ripple_robot.gen_dir / f).read_text()
    with pytest.raises(KeyError):
        plain.param("ripple_amplitude")
    r = ripple_robot
    for j, (amp, n, ph) in RIPPLE.items():
        g = r.joint_names.index(j)
        assert (r.param("ripple_amplitude")[g], r.param("ripple_periods")[g], r.param("ripple_phase")[g]) == (amp, n, ph)


def test_inverse_subtracts_the_ripple_before_the_gain(ripple_robot):
    """command = (needed - A sin(N q + phi)) / gain: the difference to the same build with the
    amplitudes zeroed is -ripple / gain, the ripple evaluated here."""
    r = ripple_robot
    rng = np.random.default_rng(23)
    amp = r.param("ripple_amplitude")
    saved = amp.copy()
    gain = _gain_slots(r)
    for _ in range(10):
        q, qd = random_state(r, rng)
        qdd = rng.uniform(-5, 5, r.n_ae)
        for form in (17, 20):
            with_r = r.inverse(q, qd, qdd, form=form)
            amp[:] = 0.0
            without = r.inverse(q, qd, qdd, form=form)
            amp[:] = saved
            assert np.allclose(with_r - without, -_ripple_np(r, q) / gain, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("method", ["scdd", "scdd_paper", "lda", "kkt"])
def test_forward_adds_the_ripple(ripple_robot, method):
    """applied = gain x command + ripple: forward with the ripple equals forward of the build with
    the amplitudes zeroed and the command tau + ripple / gain."""
    r = ripple_robot
    rng = np.random.default_rng(24)
    amp = r.param("ripple_amplitude")
    saved = amp.copy()
    for _ in range(5):
        q, qd = random_state(r, rng)
        tau = random_inputs(r, rng)
        ref = r.forward(q, qd, tau, method="lda")
        got = r.forward(q, qd, tau, method=method, guess=ref[r.idx_ae])
        amp[:] = 0.0
        shifted = r.forward(q, qd, tau + _ripple_np(r, q) / _gain_slots(r), method=method, guess=ref[r.idx_ae])
        unshifted = r.forward(q, qd, tau, method=method, guess=ref[r.idx_ae])
        amp[:] = saved
        scale = np.abs(shifted).max()
        assert np.allclose(got, shifted, rtol=1e-9, atol=1e-9 * scale)
        # the ripple matters at these states far beyond the tolerance (the springs dominate qdd)
        assert np.abs(got - unshifted).max() > 1e-5 * scale


def test_simulate_applies_the_ripple(ripple_robot):
    """One short RK4 step of the C loop follows the forward dynamics with the ripple."""
    r = ripple_robot
    rng = np.random.default_rng(25)
    q, qd = random_state(r, rng)
    tau = random_inputs(r, rng)
    h = 1e-7
    qdd = r.forward(q, qd, tau, method="scdd")
    amp = r.param("ripple_amplitude")
    saved = amp.copy()
    amp[:] = 0.0
    qdd0 = r.forward(q, qd, tau, method="scdd")
    amp[:] = saved
    for method in ("scdd", "lda"):
        _, _, oqd = r.simulate(q, qd, tau, h, 1, method=method)
        rate = (oqd[-1] - qd) / h
        a = r.idx_a
        assert np.allclose(rate[a], qdd[a], rtol=1e-4, atol=1e-4 * np.abs(qdd[a]).max()), (rate[a], qdd[a])
        assert np.abs(rate[a] - qdd0[a]).max() > 1e-2 * np.abs(qdd[a]).max()


# ---------------------------------------------------------------------------------------------
# all extensions together: round trip, agreement of the methods, float


REL = 1e-9


def test_round_trip_inverse_of_forward_is_the_command(all_robot, friction_robot, ripple_robot):
    for r in (friction_robot, ripple_robot, all_robot):
        rng = np.random.default_rng(26)
        for _ in range(15):
            q, qd = random_state(r, rng)
            tau = random_inputs(r, rng)
            for method in ("scdd", "lda", "kkt"):
                qdd = r.forward(q, qd, tau, method=method)
                for form in (17, 20):
                    back = r.inverse(q, qd, qdd[r.idx_ae], form=form)
                    assert np.allclose(back, tau, rtol=1e-8, atol=1e-8 * np.abs(tau).max()), (r.desc.source, method,
                                                                                               form, back, tau)


def test_methods_agree_with_the_extensions(all_robot):
    r = all_robot
    rng = np.random.default_rng(27)
    for _ in range(20):
        q, qd = random_state(r, rng)
        tau = random_inputs(r, rng)
        ref = r.forward(q, qd, tau, method="lda")
        nrm = np.linalg.norm(ref)
        for m in ("scdd", "kkt"):
            assert np.linalg.norm(r.forward(q, qd, tau, method=m) - ref) < REL * nrm, m
        got = r.forward(q, qd, tau, method="scdd_paper", sweeps=0, guess=ref[r.idx_ae])
        assert np.linalg.norm(got - ref) < REL * nrm


def test_float_build_agrees(all_robot, tmp_path_factory):
    rf = _robot(tmp_path_factory, real="float", friction=True, ripple=True, calibration=True, gain=True)
    rd = all_robot
    rng = np.random.default_rng(28)
    q, qd = random_state(rd, rng)
    tau = random_inputs(rd, rng)
    # the same inputs in both builds: rounded to float once
    q, qd, tau = (np.float32(x).astype(float) for x in (q, qd, tau))
    for m in ("scdd", "lda", "kkt"):
        d, f = rd.forward(q, qd, tau, method=m), rf.forward(q, qd, tau, method=m)
        assert np.linalg.norm(f - d) <= 1e-3 * np.linalg.norm(d), m
    qdd = rd.forward(q, qd, tau, method="lda")[rd.idx_ae].astype(np.float32).astype(float)
    d, f = rd.inverse(q, qd, qdd), rf.inverse(q, qd, qdd)
    assert np.linalg.norm(f - d) <= 1e-3 * np.linalg.norm(d)
    enc = np.array([0.3, -1.7])
    assert np.allclose(rf.joints_from_encoders(enc), rd.joints_from_encoders(enc), rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# encoder calibration


def test_calibration_functions(all_robot):
    r = all_robot
    names = [r.joint_names[g] for g in r.idx_a]
    off = np.array([OFFSET.get(n, 0.0) for n in names])
    rng = np.random.default_rng(29)
    for _ in range(5):
        enc = rng.uniform(-3, 3, len(names))
        q_a = r.joints_from_encoders(enc)
        assert np.array_equal(q_a, enc + off)
        assert np.allclose(r.encoders_from_joints(q_a), enc, rtol=0, atol=4e-16 * np.abs(enc).max() + 1e-17)
        assert np.array_equal(r.encoders_from_joints(enc), enc - off)
    header = (r.gen_dir / "five_bar.h").read_text()
    assert f"#define FIVE_BAR_ENCODER_OFFSET_INIT {{{', '.join(f'SCDD_C({float(v)!r})' for v in off)}}}" in header
    assert "five_bar_joints_from_encoders" in header and "@param[in] enc [FIVE_BAR_NA]" in header
    for bad in (np.nan, np.inf):
        for fn in (r.joints_from_encoders, r.encoders_from_joints):
            with pytest.raises(StatusError) as e:
                fn([0.1, bad])
            assert e.value.code == ERR_NONFINITE_INPUT
    with pytest.raises(ValueError):
        r.joints_from_encoders([0.1, 0.2, 0.3])
    # the default robots: no offsets
    plain = scdd.load("five_bar")
    assert np.array_equal(plain.joints_from_encoders([0.5, -0.5]), [0.5, -0.5])


# ---------------------------------------------------------------------------------------------
# the embedded rules with every extension


@pytest.mark.parametrize("cross", [False, True], ids=["host-double", "cortex-m4f-float"])
def test_generated_code_follows_the_embedded_rules(tmp_path, cross):
    from scdd.generator import codegen
    from scdd.verify import embedded

    if cross and not embedded.have_cross():
        pytest.skip("arm-none-eabi-gcc missing")
    desc = _five_bar(tmp_path, friction=True, ripple=True, calibration=True, gain=True)
    gen = tmp_path / "gen"
    codegen.generate(desc, gen)
    banner = "/* GENERATED by scdd gen from five_bar.toml"
    # every file but the cffi declarations (not part of the product) carries the banner
    assert all(f.read_text().startswith(banner) for f in gen.glob("*.[ch]") if not f.name.endswith("_cdef.h"))
    out = tmp_path / "obj"
    cc, nm = ("arm-none-eabi-gcc", "arm-none-eabi-nm") if cross else ("cc", "nm")
    objs = embedded.compile_objects(gen, out, cc=cc, target=embedded.CORTEX_M4F if cross else (), use_float=cross)
    assert not embedded.forbidden_symbols(objs, nm)
    assert embedded.find_cycle(embedded.call_graph(out)) is None
    und = set().union(*embedded.undefined_symbols(objs, nm).values())
    ext = {s for s in und if not s.startswith(("scdd_", "five_bar_"))}
    allowed = ({"sinf", "cosf", "sincosf", "sqrtf"} if cross else {"sin", "cos", "sincos", "sqrt", "__stack_chk_fail"})
    assert ext <= allowed | {"memset", "memmove", "memcpy"}, ext
    if cross:
        assert all(q == "static" for _, q in embedded.stack_usage(out).values())
        size = embedded.code_size(objs, "arm-none-eabi-size")
        assert size["data"] == 0 and size["bss"] == 0
