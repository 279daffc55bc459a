import errno
import os

# One BLAS thread per test process, set before numpy loads OpenBLAS: the suite runs two pytest
# workers (and the diagnosis battery two processes) on two cores, and OpenBLAS's own threads on top
# of them spin against each other (a HEXA diagnosis took 17 to 32 s with them, 11 to 12 s without,
# on the same loaded host; the results agree to rounding). A value the caller set is kept.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402 (after the thread count above)
import pytest

import scdd
from scdd.runtime.states import random_inputs, random_state  # noqa: F401 (used by the tests)
from scdd.verify.validate import omega_max, stable_step  # noqa: F401 (used by the tests)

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


class HalfWrittenFile:
    """A file whose disk fills in the middle of a write: half the data lands, then ENOSPC (the
    full-disk tests wrap a real file object in it)."""

    def __init__(self, f):
        self.f = f

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.f.close()

    def write(self, data):
        self.f.write(data[:len(data) // 2])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def write_state_log(path, m, st_cls, channel):
    """Measured data ``m`` (scdd.analysis.measured) as a loop's LCM log of state messages of class
    ``st_cls`` (lcm-gen's) on ``channel``."""
    import lcm

    log = lcm.EventLog(str(path), "w", overwrite=True)
    for k in range(len(m)):
        s = st_cls()
        s.utime, s.seq = int(round(m.t[k] * 1e6)), k
        s.q_a, s.tau_cmd = list(m.q[k]), list(m.tau[k])
        s.tip = list(m.ee[k]) + [0.0]
        s.arm_force = list(m.F[k])
        log.write_event(s.utime, channel, s.encode())
    log.close()


# the longest file first: make test runs two workers, a file per worker at a time (-n 2 --dist
# loadfile), so the diagnosis battery (its datasets on two processes of its own) starts at once
# and the other worker goes through every other file meanwhile
LONGEST_FIRST = ("test_diagnose.py",)


def pytest_collection_modifyitems(session, config, items):
    items.sort(key=lambda item: item.path.name not in LONGEST_FIRST)  # stable: the rest keep their order
