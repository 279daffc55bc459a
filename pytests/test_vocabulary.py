"""One vocabulary (scdd.vocabulary): the C header's enumerations carry exactly its names and
numbers, the generated tables number joint roles as it does, and every place that names methods
takes them from it (an alias accepted in one place is accepted in all)."""
import re

import numpy as np
import pytest

from scdd.runtime import cenums

from scdd.generator import codegen

from scdd import vocabulary
from scdd.model import description as D
from scdd.resources import INCLUDE

HEADER = (INCLUDE / "scdd" / "scdd.h").read_text()


def _enum(c_prefix):
    return {m.group(1): int(m.group(2)) for m in re.finditer(rf"\b({c_prefix}_[A-Z0-9_]+)\s*=\s*(-?\d+)", HEADER)}


@pytest.mark.parametrize("terms,prefix,count", [(vocabulary.METHODS, "SCDD_METHOD", "SCDD_METHOD_COUNT"),
                                                (vocabulary.INTEGRATORS, "SCDD_INTEGRATOR", None),
                                                (vocabulary.INVERSE_FORMS, "SCDD_INVERSE", None)],
                         ids=["methods", "integrators", "inverse_forms"])
def test_header_enums_are_the_vocabulary(terms, prefix, count):
    assert _enum(prefix) == {t.c_name: t.value for t in terms}
    # the C name spells the Python name
    assert all(t.c_name == f"{prefix}_{t.name.upper()}" for t in terms)
    if count:
        assert re.search(rf"#define {count} {len(terms)}\b", HEADER)


def test_generated_tables_number_roles_as_the_vocabulary(tmp_path):
    desc = D.load("five_bar")
    codegen.generate(desc, tmp_path)
    h = (tmp_path / "five_bar.h").read_text()
    roles = [int(v) for v in re.search(r"#define FIVE_BAR_ROLE_INIT \{([^}]*)\}", h).group(1).split(",")]
    number = vocabulary.values(vocabulary.JOINT_ROLES)
    assert roles == [number[j.role] for j in desc.joints]
    # and the sizes' macros are the vocabulary's, with the description's values
    for s in vocabulary.SIZES:
        assert re.search(rf"#define FIVE_BAR_{s.macro} \d+", h), s.macro


def test_an_alias_is_accepted_everywhere(robot):
    """`paper` names the chapter loop in `scdd gen --methods`, `scdd.load(methods=)` and forward alike."""
    assert codegen.check_methods(["paper", "scdd"]) == ("scdd", "scdd_paper")
    q, qd = robot.assemble(robot.home[robot.idx_ae])
    tau = np.zeros(robot.n_ae)
    np.testing.assert_array_equal(robot.forward(q, qd, tau, method="paper"),
                                  robot.forward(q, qd, tau, method="scdd_paper"))
    with pytest.raises(ValueError, match="allowed are scdd, scdd_paper, lda, kkt"):
        codegen.check_methods(["dense"])
    with pytest.raises(ValueError, match="method must be one of scdd, scdd_paper, lda, kkt"):
        robot.forward(q, qd, tau, method="dense")
    assert cenums.METHODS == {t.name: t.value for t in vocabulary.METHODS}


def test_robot_sizes_are_the_vocabulary(robot):
    desc = robot.desc
    assert {s.name: getattr(robot, s.name) for s in vocabulary.SIZES} == vocabulary.sizes(desc)
    assert (robot.n_q, robot.n_v, robot.n_j, robot.n_ae, robot.n_a) == (desc.n_q, desc.n_v, desc.n_j, 4, 2)
    assert not hasattr(robot, "n_t")  # the old name meant joints in one place and velocities in another


def test_every_status_has_its_message(robot):
    """The status enum of scdd.h, SCDD_ERROR_COUNT, the core's message table and scdd.runtime.cenums agree:
    codes 0, -1, ..., -(count - 1), each with its own message (a code added to the enum without a
    message, e.g. SCDD_ERR_STEP_UNSTABLE, would read past the table or say "unknown")."""
    from scdd.runtime.cenums import STATUS

    count = int(re.search(r"#define SCDD_ERROR_COUNT (\d+)", HEADER).group(1))
    assert sorted(STATUS.values()) == list(range(-(count - 1), 1))
    assert {"step_unstable", "outside_model"} <= set(STATUS)
    messages = [robot.ffi.string(robot._error_message(c)).decode() for c in range(0, -count, -1)]
    assert len(set(messages)) == count and "unknown scdd error code" not in messages
    assert robot.ffi.string(robot._error_message(-count)).decode() == "unknown scdd error code"
    assert "substeps" in messages[-STATUS["step_unstable"]] and "left the model" in messages[-STATUS["outside_model"]]
