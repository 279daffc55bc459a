"""The project's vocabulary, defined once: the direct-dynamics methods, the integrators, the forms
of inverse dynamics, the joint roles and the size names, with what each means. Every other module
takes them from here; the C enumerations of include/scdd/scdd.h carry the same names and numbers
(pytests/test_vocabulary.py reads the header and checks it).

Size names follow Pinocchio's spelling (``n_q``, ``n_v``), the same in Python (``Robot.n_q``) and
the docs; the generated C spells them as macros ``<ROBOT>_<MACRO>`` (``FIVE_BAR_NQ``).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Term:
    name: str    # the Python and command-line spelling
    value: int   # the C enumerator's value
    c_name: str  # the C enumerator
    label: str   # how tables and plots name it
    doc: str


# scdd_method: in this order in every generated robot (a configuration carries some of them)
METHODS = (
    Term("scdd", 0, "SCDD_METHOD_SCDD", "SCDD",
         "SCDD, the exact per-chain form: each chain's own inertia matrix, chains coupled by tip forces"),
    Term("scdd_paper", 1, "SCDD_METHOD_SCDD_PAPER", "chapter loop",
         "SCDD as the chapter's loop, with k sweeps of lagged accelerations (a reproduction)"),
    Term("lda", 2, "SCDD_METHOD_LDA", "L-D'A",
         "Lagrange-D'Alembert: the dense reference, one solve in the independent coordinates"),
    Term("kkt", 3, "SCDD_METHOD_KKT", "KKT",
         "Lagrange's equations of the first type: one KKT solve with the closure multipliers"),
)
# spellings accepted for a method wherever a method is named (scdd gen --methods, scdd.load, forward)
METHOD_ALIASES = {"paper": "scdd_paper"}

# scdd_integrator
INTEGRATORS = (
    Term("rk4", 0, "SCDD_INTEGRATOR_RK4", "RK4", "classical explicit Runge-Kutta, 4th order"),
    Term("semi_implicit_euler", 1, "SCDD_INTEGRATOR_SEMI_IMPLICIT_EULER", "semi-implicit Euler",
         "symplectic Euler: qd += h qdd(q, qd); q += h qd"),
)

# scdd_inverse_form: the values are the chapter's equation numbers
INVERSE_FORMS = (
    Term("tree", 17, "SCDD_INVERSE_TREE", "tree (17)",
         "tree torques by RNEA, mapped to the independent coordinates by W^T"),
    Term("compact", 20, "SCDD_INVERSE_COMPACT", "compact (20)", "the compact form M_c qdd_ae + ..."),
)

# a joint's role in a chain, as the description's `role` field spells it and the generated tables
# number it (<ROBOT>_ROLE_INIT)
JOINT_ROLES = (
    Term("active", 0, "", "active", "driven by a motor: an independent coordinate with a torque input"),
    Term("elastic", 1, "", "elastic", "a lumped spring: an independent coordinate with a spring torque"),
    Term("passive", 2, "", "passive", "unactuated: a dependent coordinate, fixed by the closure"),
)


@dataclass(frozen=True)
class Size:
    name: str   # Python (Robot attribute) and docs
    macro: str  # the generated C's <ROBOT>_<macro>
    doc: str


SIZES = (
    Size("n_q", "NQ", "configuration coordinates of the tree (joint angles and slides, the platform's pose)"),
    Size("n_v", "NT", "velocity coordinates of the tree (q, qd, qdd)"),
    Size("n_j", "NJ", "joints of all chains"),
    Size("n_a", "NA", "actuated (active) joints"),
    Size("n_e", "NEL", "elastic joints"),
    Size("n_p", "NP", "passive joints"),
    Size("n_d", "ND", "dependent velocity coordinates (passive joints, the platform)"),
    Size("n_ae", "NAE", "independent coordinates: active and elastic joints, the inputs of forward"),
    Size("n_c", "NC", "closure equations"),
    Size("n_chains", "NCH", "chains"),
)


def sizes(desc) -> dict:
    """{size name: value} of a robot description (scdd.model.description.Description)."""
    return dict(n_q=desc.n_q, n_v=desc.n_v, n_j=desc.n_j, n_a=len(desc.idx_a), n_e=len(desc.idx_e),
                n_p=len(desc.idx_p), n_d=len(desc.idx_d), n_ae=len(desc.idx_ae), n_c=desc.n_c,
                n_chains=len(desc.chains))


def names(terms) -> tuple:
    return tuple(t.name for t in terms)


def values(terms) -> dict:
    return {t.name: t.value for t in terms}


METHOD_NAMES = names(METHODS)
LABELS = {t.name: t.label for t in METHODS}


def canonical_method(name: str) -> str:
    """The method's name (an alias resolved); ValueError naming the allowed ones."""
    m = METHOD_ALIASES.get(name, name)
    if m not in METHOD_NAMES:
        raise ValueError(f"method must be one of {', '.join(METHOD_NAMES)} "
                         f"(or {', '.join(METHOD_ALIASES)}), got {name!r}")
    return m
