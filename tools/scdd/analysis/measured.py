"""Measured data of a parallel robot: reading and checking the CSV (or a loop's LCM log), and the
Savitzky-Golay filters that turn sampled positions into velocities and accelerations.

CSV columns (header row, SI units): ``t`` (s, increasing, fixed rate), ``tau_1..tau_n`` (commanded
actuator inputs, tree order of the actuated joints), ``q_1..q_n`` (measured actuated-joint
positions), optionally ``x,y[,z]`` (measured tip or platform centre) and ``F_1..F_m`` (one arm
force per chain from its strain gauge: elongation times the description's nominal stiffness)."""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import HilError, MeasuredDataError  # noqa: F401 (raised here)

MIN_DURATION = 2.0  # s: shorter data cannot separate effects that act at motion frequencies
MIN_SAMPLES = 200


MIN_RATE = 100.0  # Hz: the Savitzky-Golay filters span 11 ms
MAX_ABS_VALUE = 1e6  # no torque (N m), angle (rad), position (m) or force (N) of a robot is beyond this
MIN_MOTION = 1e-4  # rad or m, peak to peak of the most moving actuated joint: 25 encoder steps at 20 bit


@dataclass
class Measured:
    source: str
    t: np.ndarray  # (N,)
    tau: np.ndarray  # (N, n_a) commanded
    q: np.ndarray  # (N, n_a) measured actuated positions
    ee: np.ndarray | None  # (N, 2 or 3) measured tip / platform centre
    F: np.ndarray | None  # (N, n_chains) gauge forces
    # columns of the data that are not this robot's: those named like measured data (tau_k, q_k,
    # F_k, x, y, z) that another robot would have (``foreign``), and any other (``other``)
    foreign: tuple = ()
    other: tuple = ()

    @property
    def rate(self):
        return 1.0 / float(np.median(np.diff(self.t)))

    def __len__(self):
        return self.t.size


def end_effector_dims(desc):
    return 3 if desc.platform is not None or desc.closure.type != "point2d" else 2


def from_columns(cols: dict, desc, source="<data>") -> Measured:
    """Check and wrap named columns (each a 1-D array) against the robot description."""
    n_a = len(desc.idx_a)
    need = ["t", *(f"tau_{k + 1}" for k in range(n_a)), *(f"q_{k + 1}" for k in range(n_a))]
    missing = [c for c in need if c not in cols]
    if missing:
        raise MeasuredDataError(f"{source}: missing columns {', '.join(missing)} (robot {desc.name!r} has {n_a} "
                                f"actuated joints: needs t, tau_1..tau_{n_a}, q_1..q_{n_a})")
    n_f = len(desc.chains)
    has_f = [f"F_{k + 1}" in cols for k in range(n_f)]
    if any(has_f) and not all(has_f):
        raise MeasuredDataError(f"{source}: arm forces must be given for all {n_f} chains (F_1..F_{n_f}) or none")
    if desc.idx_e and not all(has_f):
        raise MeasuredDataError(f"{source}: missing columns F_1..F_{n_f}: robot {desc.name!r} has elastic "
                                "coordinates, and the arm forces are what measures them")
    dims = "xyz"[:end_effector_dims(desc)]
    has_ee = [c in cols for c in dims]
    if any(has_ee) and not all(has_ee):
        raise MeasuredDataError(f"{source}: end-effector columns must be {', '.join(dims)} together")
    t = np.asarray(cols["t"], float)
    n = t.size
    for name, c in cols.items():
        c = np.asarray(c, float)
        if c.shape != (n,):
            raise MeasuredDataError(f"{source}: column {name!r} has {c.size} values, t has {n}")
        bad = np.flatnonzero(~np.isfinite(c))
        if bad.size:
            raise MeasuredDataError(f"{source}: column {name!r} is not a finite number in data row {bad[0] + 1} "
                                    f"(and {bad.size - 1} more): remove or repair those rows")
    if n < MIN_SAMPLES:
        raise MeasuredDataError(f"{source}: {n} samples; at least {MIN_SAMPLES} are needed")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0])
        raise MeasuredDataError(f"{source}: time is not increasing at data row {k + 2} (t = {float(t[k + 1])!r} after "
                                f"{float(t[k])!r})")
    med = float(np.median(dt))
    if np.max(np.abs(dt - med)) > 0.01 * med:
        k = int(np.argmax(np.abs(dt - med)))
        raise MeasuredDataError(f"{source}: the sampling is not at a fixed rate: step {float(dt[k])!r} s at data row "
                                f"{k + 2}, median {med!r} s (1% allowed); resample first")
    if t[-1] - t[0] < MIN_DURATION:
        raise MeasuredDataError(f"{source}: {t[-1] - t[0]:.3g} s of data; at least {MIN_DURATION} s are needed")
    if 1.0 / med < MIN_RATE:
        raise MeasuredDataError(f"{source}: sampled at {1.0 / med:.3g} Hz; the diagnosis needs at least {MIN_RATE:g} Hz "
                                "(its filters span about 11 ms; is t in seconds?)")
    for name, c in cols.items():
        if name == "t":
            continue
        c = np.asarray(c, float)
        k = int(np.argmax(np.abs(c)))
        if abs(c[k]) > MAX_ABS_VALUE:
            raise MeasuredDataError(f"{source}: column {name!r} is {float(c[k])!r} in data row {k + 1}: beyond "
                                    f"{MAX_ABS_VALUE:g}, no robot's torque, angle or force: a unit or scaling error?")
    moves = [float(np.ptp(np.asarray(cols[f"q_{k + 1}"], float))) for k in range(n_a)]
    if max(moves) < MIN_MOTION:
        raise MeasuredDataError(f"{source}: the actuated joints do not move (peak-to-peak at most {max(moves):.3g} rad "
                                f"or m, below {MIN_MOTION:g}): a diagnosis needs motion that excites the model "
                                "(a move or the excitation of `scdd synth`)")
    tau = np.column_stack([np.asarray(cols[f"tau_{k + 1}"], float) for k in range(n_a)])
    q = np.column_stack([np.asarray(cols[f"q_{k + 1}"], float) for k in range(n_a)])
    ee = np.column_stack([np.asarray(cols[c], float) for c in dims]) if all(has_ee) else None
    F = np.column_stack([np.asarray(cols[f"F_{k + 1}"], float) for k in range(n_f)]) if all(has_f) else None
    known = set(need) | {f"F_{k + 1}" for k in range(n_f)} | set(dims)
    foreign = tuple(c for c in cols if c not in known and re.fullmatch(r"(tau|q|F)_[0-9]+|[xyz]", c))
    other = tuple(c for c in cols if c not in known and c not in foreign)
    return Measured(source, t, tau, q, ee, F, foreign, other)


def read_csv(path, desc) -> Measured:
    path = Path(path)
    if not path.is_file():
        raise MeasuredDataError(f"{path}: no such file")
    try:
        # utf-8-sig: a byte-order mark (spreadsheet exports) is not part of the first column's name
        with open(path, newline="", encoding="utf-8-sig") as f:
            rows = list(csv.reader(f))
    except UnicodeDecodeError as e:
        raise MeasuredDataError(f"{path}: not UTF-8 text (byte {e.start}): save the CSV as UTF-8") from None
    except OSError as e:
        raise MeasuredDataError(f"{path}: cannot read: {e.strerror}") from None
    if not rows:
        raise MeasuredDataError(f"{path}: empty file (needs a header row and data)")
    head = [h.strip() for h in rows[0]]
    if len(set(head)) != len(head):
        raise MeasuredDataError(f"{path}: duplicate column names in the header")
    vals = np.full((len(rows) - 1, len(head)), np.nan)
    for i, r in enumerate(rows[1:]):
        if len(r) != len(head):
            raise MeasuredDataError(f"{path}: data row {i + 1} has {len(r)} fields, the header {len(head)}")
        for j, v in enumerate(r):
            try:
                vals[i, j] = float(v)
            except ValueError:
                raise MeasuredDataError(f"{path}: data row {i + 1}, column {head[j]!r}: not a number: {v!r}") from None
    return from_columns({h: vals[:, j] for j, h in enumerate(head)}, desc, str(path))


def write_csv(path, m: Measured):
    n_a = m.tau.shape[1]
    head = ["t", *(f"tau_{k + 1}" for k in range(n_a)), *(f"q_{k + 1}" for k in range(n_a))]
    cols = [m.t, *m.tau.T, *m.q.T]
    if m.ee is not None:
        head += list("xyz"[:m.ee.shape[1]])
        cols += list(m.ee.T)
    if m.F is not None:
        head += [f"F_{k + 1}" for k in range(m.F.shape[1])]
        cols += list(m.F.T)
    from .. import outputs

    with outputs.open_output(path) as f:  # a failed write names the path and leaves no truncated file
        f.write(",".join(head) + "\r\n")
        for row in np.column_stack(cols):
            f.write(",".join(repr(float(v)) for v in row) + "\r\n")


def read(path, desc) -> Measured:
    """A CSV, or an LCM log of `scdd hil` (converted on the fly)."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return read_csv(path, desc)
    if not path.is_file():
        raise MeasuredDataError(f"{path}: no such file")
    with open(path, "rb") as f:
        magic = f.read(4)
    if magic != bytes.fromhex("eda1da01"):  # the sync word of every LCM log event
        raise MeasuredDataError(f"{path}: neither a .csv file nor an LCM log")
    from ..logs import columns

    try:
        cols = columns.log_columns(path, desc)  # decoded by the messages' layout: nothing is imported
    except HilError as e:  # e.g. a log of another robot
        raise MeasuredDataError(str(e)) from None
    m = from_columns(cols, desc, f"{path} (as CSV)")  # its rows are those `scdd log2csv` writes
    m.source = str(path)
    return m


# ---- Savitzky-Golay: local polynomial least squares --------------------------------------------

def savgol_coeffs(window: int, order: int, deriv: int, h: float) -> np.ndarray:
    """Convolution weights (applied with np.convolve(x, w[::-1], 'valid')) for the deriv-th
    derivative at the window's centre of a least-squares polynomial of the given order."""
    if window % 2 == 0 or window <= order:
        raise ValueError("window must be odd and larger than the order")
    m = window // 2
    j = np.arange(-m, m + 1, dtype=float)
    A = np.vander(j, order + 1, increasing=True)
    return np.linalg.pinv(A)[deriv] * math.factorial(deriv) / h ** deriv


def savgol(x: np.ndarray, window: int, order: int, deriv: int, h: float) -> np.ndarray:
    """Filtered column(s) of x on the interior samples (window // 2 lost at each end)."""
    w = savgol_coeffs(window, order, deriv, h)
    x = np.asarray(x, float)
    if x.ndim == 1:
        return np.convolve(x, w[::-1], "valid")
    return np.column_stack([np.convolve(c, w[::-1], "valid") for c in x.T])
