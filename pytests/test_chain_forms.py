"""SCDD's two forms of the per-chain quantities (codegen.chain_forms): the dense form (M by the
CRBA, its Cholesky factor) and the articulated-body form (M = F D F^T by the articulated-body
recursion, M never formed). One robot generated with each form must give the same accelerations
and multipliers to round-off."""
import json

import numpy as np
import pytest

import scdd
from scdd.generator import codegen, opcount
from scdd.model import description
from scdd.runtime.states import random_inputs, random_state

EPS = np.finfo(float).eps
DENSE, ARTICULATED = 10 ** 6, 1  # articulated_min forcing either form on every chain


def _desc(name, n_ek):
    d = description.load(name)
    return d.with_elastic_dof(n_ek) if n_ek > 1 else d


@pytest.mark.parametrize("name,n_ek", [("five_bar", 1), ("five_bar", 4), ("five_bar", 16), ("hexa", 4)])
def test_forms_agree_to_round_off(name, n_ek):
    """Both forms solve the same symmetric positive definite chain systems M_i x = b by a backward
    stable elimination (Cholesky from the base, the articulated-body recursion a symmetric
    elimination from the tip), each with a backward error of order n_i eps: the forward error of
    either is bounded by about n_i eps cond(M_i) relative, and so is their difference, which the
    coupling carries into qdd and the multipliers. Bound: n_max eps max_i cond(M_i) (measured: 1e-16
    at the FIVE-BAR's 3 joints, 4e-11 at its 18 joints where cond(M_i) is 6e6, three orders below)."""
    d = _desc(name, n_ek)
    ra = scdd.Robot(d, articulated_min=ARTICULATED)
    rd = scdd.Robot(d, articulated_min=DENSE)
    assert json.loads((ra.gen_dir / "manifest.json").read_text())["chain_forms"] == ["articulated"] * len(d.chains)
    assert json.loads((rd.gen_dir / "manifest.json").read_text())["chain_forms"] == ["dense"] * len(d.chains)
    rng = np.random.default_rng(7)
    n_max = max(len(c.joints) for c in d.chains)
    for _ in range(8):
        q, qd = random_state(rd, rng)
        tau = random_inputs(rd, rng)
        b = rd.forward(q, qd, tau, method="scdd")
        lam_b = rd.multipliers()
        a = ra.forward(q, qd, tau, method="scdd")
        lam_a = ra.multipliers()
        kappa = max(np.linalg.cond(rd.chain(i, "dynamics", q[sl], qd[sl])["M"])
                    for i, sl in enumerate(d.chain_slices()))
        tol = n_max * EPS * kappa
        assert np.linalg.norm(a - b) <= tol * np.linalg.norm(b)
        assert np.linalg.norm(lam_a - lam_b) <= tol * np.linalg.norm(lam_b)


def test_default_form_by_chain_length(tmp_path):
    """The generator's choice: the dense form below ARTICULATED_MIN_JOINTS joints, from there on the
    form of fewer operations; the manifest records it and the operation counts follow it."""
    k = codegen.ARTICULATED_MIN_JOINTS
    short = _desc("five_bar", 1)
    long_ = _desc("five_bar", 16)
    assert all(len(c.joints) < k for c in short.chains) and all(len(c.joints) >= k for c in long_.chains)
    m = codegen.generate(short, tmp_path / "short")
    assert m["chain_forms"] == ["dense", "dense"]
    m = codegen.generate(long_, tmp_path / "long")
    assert m["chain_forms"] == ["articulated", "articulated"]
    art = opcount.total(opcount.method_counts(long_, m)["scdd"])
    m_dense = codegen.generate(long_, tmp_path / "dense", articulated_min=DENSE)
    assert m_dense["chain_forms"] == ["dense", "dense"]
    assert art < opcount.total(opcount.method_counts(long_, m_dense)["scdd"])
    # the block form of forward_batch takes dense chains only: a stub for the articulated ones
    src = (tmp_path / "long" / f"{long_.name}.c").read_text()
    assert "SCDD in blocks: not for this robot" in src
    # only SCDD has the choice: without it every chain is dense (the other methods read M)
    assert codegen.chain_forms(long_, ("lda", "kkt")) == ["dense", "dense"]
    # the choice follows the operation counts, not the joints alone: 7 joints of the (3-D) HEXA stay
    # dense, where the FIVE-BAR's planar chains of 7 take the articulated form (of 6 not: there
    # the dense form is 1.5% fewer instructions, codegen's table)
    assert codegen.chain_forms(_desc("hexa", 4)) == ["dense"] * 6
    assert codegen.chain_forms(_desc("five_bar", 5)) == ["articulated"] * 2
    assert codegen.chain_forms(_desc("five_bar", 4)) == ["dense"] * 2


def test_articulated_form_reports_a_pivot_that_is_not_positive():
    """A joint that moves no mass (its link's mass and inertia, its rotor inertia and the chain's tip
    mass zero: each in its physical range) makes a pivot D_k of the articulated-body factorization
    zero: SCDD reports SCDD_ERR_NOT_POSITIVE_DEFINITE as the dense form's Cholesky does, outputs
    zeroed. (A negative inertia, which made the pivot negative, is refused as a parameter first.)"""
    d = _desc("five_bar", 4)
    for amin in (ARTICULATED, DENSE):
        r = scdd.Robot(d, articulated_min=amin)
        q, qd = random_state(r, np.random.default_rng(1))
        tau = random_inputs(r, np.random.default_rng(2))
        last = d.chain_slices()[0].stop - 1
        with pytest.raises(scdd.ParameterError, match=r"rotor_inertia\[\d+\] \(joint th_p1\) = -10: must be >= 0"):
            r.p.rotor_inertia = np.where(np.arange(r.n_j) == last, -10.0, r.p.rotor_inertia)
        r.p.mass[last] = r.p.rotor_inertia[last] = r.p.tip_mass[0] = 0.0
        r.p.inertia[last] = 0.0
        with pytest.raises(scdd.StatusError) as e:
            r.forward(q, qd, tau, method="scdd")
        assert e.value.code == -3  # SCDD_ERR_NOT_POSITIVE_DEFINITE
