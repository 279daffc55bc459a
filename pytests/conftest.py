import numpy as np
import pytest

import scdd
from scdd.states import random_inputs, random_state  # noqa: F401 (used by the tests)
from scdd.validate import omega_max, stable_step  # noqa: F401 (used by the tests)

# the battery runs on every reference robot, and with many elastic DOF per chain (n_ek) on the
# FIVE-BAR and the HEXA (the arm split into n_ek segments with bending springs)
CASES = [("five_bar", 1), ("five_bar", 4), ("five_bar", 16), ("triglide", 1), ("triglide", 4),
         ("hexa", 1), ("hexa", 4), ("hexa", 16)]
BASE = [c for c in CASES if c[1] == 1]

_cache = {}


def get(name, n_ek=1, rigid=False):
    key = (name, n_ek, rigid)
    if key not in _cache:
        _cache[key] = scdd.load(name, n_ek=n_ek, rigid=rigid)
    return _cache[key].reset()


def case_id(c):
    return f"{c[0]}-n{c[1]}"


@pytest.fixture(params=CASES, ids=case_id)
def case(request):
    return get(*request.param)


@pytest.fixture(params=BASE, ids=case_id)
def base_case(request):
    return get(*request.param)


@pytest.fixture
def robot():
    """The elastic FIVE-BAR with fresh parameters and options (tests may change them)."""
    return get("five_bar")


@pytest.fixture
def rigid():
    return get("five_bar", rigid=True)
