import math

import numpy as np
import pytest

import scdd
from scdd.states import random_inputs, random_state  # noqa: F401 (used by the tests)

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


def omega_max(r, q, qd):
    """Highest natural frequency of the linearized robot at q: sqrt(max eig(M_c^-1 K_c))."""
    r.forward(q, qd, np.zeros(r.n_ae), method="lda")
    n = r.n_ae
    Mc = np.array([r.data.Mc[k] for k in range(n * n)]).reshape(n, n)
    W = np.array([r.data.W[k] for k in range(r.n_v * n)]).reshape(r.n_v, n)
    K = np.zeros((r.n_v, r.n_v))
    for k in range(r.n_j):
        K[k, k] = r.params.stiffness[k]
    return math.sqrt(max(np.linalg.eigvals(np.linalg.solve(Mc, W.T @ K @ W)).real))


def stable_step(r, q, qd, wh=0.04):
    """A RK4 step with omega_max h = wh, and never above 1e-5 s."""
    return min(1e-5, wh / omega_max(r, q, qd))
