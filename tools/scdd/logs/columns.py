"""A run's LCM log as measured data: its messages decoded by their layout (``scdd.logs.lcmmsg``,
computed from the robot's description: nothing in the log's folder is imported), the robot it is
of (from the ``hil_config.json`` beside it, a name only), and its columns or CSV (`scdd log2csv`,
`scdd diagnose` on a log)."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from .. import outputs
from ..errors import HilError
from ..model import description as _description
from . import lcmlog, lcmmsg
from .lcmmsg import CHANNEL_COMMAND, CHANNEL_STATE


def decode_log(path, desc):
    """(states, commands, undecodable) of a run's log, decoded with the message layout computed
    from ``desc`` (scdd.logs.lcmmsg): nothing is imported, whatever the log's folder holds. A message of
    the wrong size or fingerprint (another robot's, truncated, garbage) is counted, not decoded."""
    

    st, cm = lcmmsg.decoders(desc)
    events, _ = lcmlog.read(path)  # every header checked before it is used (LCM's reader trusts them)
    states, bad_s = st.decode_many([ev.data for ev in events if ev.channel == CHANNEL_STATE])
    commands, bad_c = cm.decode_many([ev.data for ev in events if ev.channel == CHANNEL_COMMAND])
    return states, commands, bad_s + bad_c


MAX_CONFIG_BYTES = 1 << 20  # a hil_config.json that scdd hil writes is a few kB


def config_robot(log):
    """The description of the robot named by the ``robot`` of the hil_config.json beside ``log``.
    The name is only a key: a reference robot (robots/NAME.toml) or NAME.toml in the log's own
    folder; never a path, and nothing else of the file (its pydir, its programs) is used. A
    missing, unreadable or malformed file, or a name that is neither, is a HilError saying what
    to fix (or to name the robot with --robot)."""
    log = Path(log)
    cfgp = log.with_name("hil_config.json")
    fix = "name the robot with --robot"
    if not cfgp.exists():
        raise HilError(f"{log}: no hil_config.json beside it: {fix}")
    if not cfgp.is_file():  # a folder, a pipe (reading it would wait forever), a device
        raise HilError(f"{cfgp}: not a regular file: {fix}")
    try:
        if cfgp.stat().st_size > MAX_CONFIG_BYTES:
            raise HilError(f"{cfgp}: {cfgp.stat().st_size} bytes, more than the {MAX_CONFIG_BYTES} of a loop's "
                           f"configuration: {fix}")
        cfg = json.loads(cfgp.read_bytes().decode("utf-8"))
    except OSError as e:
        raise HilError(f"{cfgp}: cannot read: {e.strerror}: {fix}") from None
    except UnicodeDecodeError as e:
        raise HilError(f"{cfgp}: not UTF-8 text (byte {e.start}): {fix}") from None
    except json.JSONDecodeError as e:
        raise HilError(f"{cfgp}: not valid JSON ({e.msg} at line {e.lineno}, column {e.colno}): {fix}") from None
    except RecursionError:
        raise HilError(f"{cfgp}: not valid JSON for a loop's configuration (nested too deeply): {fix}") from None
    if not isinstance(cfg, dict) or "robot" not in cfg:
        raise HilError(f"{cfgp}: no field \"robot\" (the robot's name, as scdd hil writes it): {fix}")
    name = cfg["robot"]
    refs = sorted(x.stem for x in _description.ROBOTS_DIR.glob("*.toml"))
    if not isinstance(name, str):
        raise HilError(f"{cfgp}: \"robot\" must be a robot's name (a string), got a JSON {type(name).__name__}: {fix}")
    problem = _description.c_name_problem(name)
    if problem:
        raise HilError(f"{cfgp}: \"robot\" is not a robot's name: {problem}: {fix}")
    here = log.parent / f"{name}.toml"
    inside = here.is_file() and here.resolve().is_relative_to(log.parent.resolve())  # no link out of the folder
    for cand in (_description.ROBOTS_DIR / f"{name}.toml", *([here] if inside else [])):
        if cand.is_file():
            desc = _description.load(cand)
            if desc.name != name:
                raise HilError(f"{cand}: describes the robot {desc.name!r}, not the {name!r} of {cfgp}: {fix}")
            if inside and cand != here and not _same_robot(desc, _description.load(here)):
                # scdd hil keeps a description it ran as NAME.toml: one under a reference robot's name
                # that is not the reference robot must not be read as it
                raise HilError(f"{here}: describes a robot {name!r} that differs from the reference robot {name!r} "
                               f"(the log is of the one in its folder): name it with --robot {here}")
            return desc
    raise HilError(f"{cfgp}: \"robot\" {name!r} is neither a reference robot ({', '.join(refs)}) nor a description "
                   f"{name}.toml in {log.parent}: {fix}")


def _same_robot(a, b) -> bool:
    """Two descriptions of the same robot, wherever their files are."""
    return dataclasses.replace(a, source="") == dataclasses.replace(b, source="")


def log_columns(log, desc):
    """The measured-data columns of a run's log ({name: list}: t, tau_1..n, q_1..n, x, y[, z],
    F_1..n); each row's tau is the command that acts from the row's time on (see _aligned)."""
    states, commands, bad = decode_log(log, desc)
    if not states:
        raise HilError(f"{log}: no state of {desc.name} in the log ({len(commands)} commands, {bad} messages that do "
                       f"not decode as {desc.name}'s: a log of another robot, or not of scdd hil?)")
    na = len(desc.idx_a)
    dims = "xyz" if desc.platform is not None or desc.closure.type != "point2d" else "xy"
    rows = _aligned(states, bool(commands))
    cols = {"t": [s.utime * 1e-6 for s, _ in rows]}
    for k in range(na):
        cols[f"tau_{k + 1}"] = [tau[k] for _, tau in rows]
    for k in range(na):
        cols[f"q_{k + 1}"] = [s.q_a[k] for s, _ in rows]
    for k, c in enumerate(dims):
        cols[c] = [s.tip[k] for s, _ in rows]
    for k in range(len(desc.chains)):
        cols[f"F_{k + 1}"] = [s.arm_force[k] for s, _ in rows]
    return cols


def log2csv(log, out_csv, robot_name=None):
    """The measured-data CSV from a run's log: t, tau_1..n, q_1..n, x, y[, z], F_1..n; each row's tau
    is the command that acts from the row's time on (see _aligned). Returns the number of rows.
    ``robot_name``: a name, a description path or a Description (default: the ``robot`` of the
    hil_config.json beside the log, see config_robot). The messages are decoded by their layout (decode_log): a
    log's folder never names code to import."""
    if robot_name is None:
        desc = config_robot(log)
    elif isinstance(robot_name, _description.Description):
        desc = robot_name
    else:
        desc = _description.load(robot_name)
    cols = log_columns(log, desc)
    names = list(cols)
    n = len(cols["t"])
    with outputs.open_output(out_csv) as f:  # beside, then renamed: a failure names the path, keeps the old file
        f.write(",".join(names) + "\r\n")
        for k in range(n):
            f.write(",".join(repr(cols[c][k]) for c in names) + "\r\n")
    return n


def _aligned(states, loop):
    """(state, the input that acts from the state's time on) per row. In a loop's log (it holds the
    controller's commands) a state's tau_cmd is the command that acted during the tick ending at
    its time; the one acting from its time on is the next state's (the answer to this state, or the
    previous command if the answer came late): rows whose next state is not logged are left out,
    and the last state. A log of states alone (a recorded dataset) is taken as it is."""
    if not loop:
        return [(s, s.tau_cmd) for s in states]
    by_seq = {s.seq: s for s in states}
    return [(s, by_seq[s.seq + 1].tau_cmd) for s in states if s.seq + 1 in by_seq]
