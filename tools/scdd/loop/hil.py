"""`scdd hil ROBOT`: the simulated real-time loop. Plant and controller are separate C processes
that talk only over LCM, inside a private network namespace; a logger records everything.

    scdd hil five_bar --duration 5 --out out/hil   [--rate 1000] [--trajectory reference|sines]
    scdd hil five_bar --effect payload --param mass=0.5 [--effect ID2 --param ID2.NAME=V] [--seed N]

The launcher builds the per-robot LCM types (fixed-size arrays only) and the two programs, computes
the trajectory table and the plant's start state, then runs the inner launcher in a new network
namespace (unshare --net; lo up; multicast routed to lo), which starts logger, plant and controller
with LCM's default URL, stops them by process id after the duration, and leaves run.lcmlog. The
metrics come from the processes' own counters and from the log.

With --effect the plant carries effects of scdd.analysis.effects (its description baked, the rest done by
plant.c: encoder readings, torque delay, torque clip, vibration) while the controller stays
nominal: the log is measured data whose truth is in truth.json beside it.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import HilBudgetError, HilError, HilRefused, HilUsageError  # noqa: F401 (raised here)
from ..generator import codegen
from ..model import description as _description
from ..analysis import effects as _effects
from ..logs import lcmmsg as _lcmmsg
from .. import outputs as _outputs
from ..runtime.build import INCLUDE, LIB_SOURCES
from ..resources import FIRMWARE_SIM, PYTHONPATH_ROOT, cache_dir
from ..runtime.robot import Robot
from ..runtime.trajectory import MOVES, chain_ik, elastic_state_from_rigid, line, quintic, static_equilibrium

FW = FIRMWARE_SIM
CHANNEL_STATE = _lcmmsg.CHANNEL_STATE  # "SCDD_STATE" (docs/loop.md: the channels and the tick protocol)
CHANNEL_COMMAND = _lcmmsg.CHANNEL_COMMAND  # "SCDD_COMMAND"
CONTROLLERS = ("scdd", "external")  # the loop's own PD + feedforward, or none started (a user's own)
TRAJECTORIES = ("reference", "sines", "multisine")
# PD gains on the actuated joints (rad or m): stiff enough to track, soft against the arm modes
GAINS = {"five_bar": (150.0, 3.0), "triglide": (20000.0, 400.0), "hexa": (120.0, 2.0)}


def gains_for(desc):
    """(kp, kd) of the loop's controller: a reference robot's own, else by its drives: linear
    drives the TRIGLIDE's, rotary ones the FIVE-BAR's (the controller takes one pair for all)."""
    if desc.name in GAINS:
        return GAINS[desc.name]
    prismatic = any(desc.joints[g].type == "prismatic" for g in desc.idx_a)
    return GAINS["triglide"] if prismatic else GAINS["five_bar"]


# a run may miss at most this fraction of its periods (ticks + deadline misses) and lose no state
# or command (the figure); a run over it fails
MISS_BUDGET = 0.001
# the plant's dynamics may take at most this fraction of the period: the controller runs on the
# same CPU, and messages, the logger and the kernel need the rest
WORK_FRACTION = 0.5


def lcm_root() -> Path:
    """The PyPI lcm package's prefix (bin/, include/, lib/ at the root of site-packages)."""
    import lcm  # noqa: F401  (the Python package lives beside them)

    root = Path(lcm.__file__).resolve().parents[1]
    if not (root / "bin" / "lcm-gen").is_file():
        raise HilError(f"lcm-gen not found under {root}: install the pinned lcm package (scripts/setup.sh)")
    return root


def msg_types(desc) -> str:
    """LCM message definitions for a robot: fixed-size arrays only (sizes from the robot)."""
    na, nch = len(desc.idx_a), len(desc.chains)
    return f"""package scdd_msgs;

// the plant's measured state, one per tick
struct {desc.name}_state
{{
  int64_t utime;          // simulated time at the end of the tick (ticks x period), us
  int64_t seq;            // tick number
  double  q_a[{na}];        // actuated joint positions (encoders), rad or m
  double  qd_a[{na}];       // actuated joint velocities
  double  tau_cmd[{na}];    // the command in effect (0 in safe mode), N m or N
  int64_t cmd_seq;        // sequence number of the command in effect (-1: none yet)
  double  tip[3];         // end effector: chain 1's tip or the platform centre, m
  double  arm_force[{nch}]; // each chain's axial spring force (strain gauge), N
  double  closure_error;  // |h(q)|, m
  int32_t status;         // bits: 1 safe mode (watchdog), 2 last command rejected, 4 dynamics error
  double  compute_us;     // the tick's compute time, us
}}

// the controller's drive command
struct {desc.name}_command
{{
  int64_t utime;          // the state's utime this command answers
  int64_t seq;            // command number
  double  tau[{na}];        // actuated inputs, N m or N
}}
"""


def hil_header(desc, gauge_desc=None) -> str:
    """The per-robot configuration header of plant.c and controller.c (index tables, names).
    ``gauge_desc``: the description whose stiffness the strain gauges are calibrated with (the
    nominal one when the plant carries an effect; default ``desc``)."""
    rigid = desc.rigid()
    gauge_desc = gauge_desc or desc
    idx = list(desc.idx_ae)
    axial = []
    for sl, c in zip(desc.chain_slices(), desc.chains):
        ks = [sl.start + k for k, j in enumerate(c.joints) if j.role == "elastic" and j.type == "prismatic"]
        axial.append(ks[0] if ks else sl.start)
    init = lambda v: "{" + ", ".join(map(str, v)) + "}"  # noqa: E731
    m = f"scdd_msgs_{desc.name}"
    return "\n".join([
        f"/* GENERATED by scdd hilgen from {_outputs.comment_safe(Path(desc.source).name)}: loop configuration. "
        "Do not edit. */",
        f"#define MSG_PREFIX {m}", f'#define MSG_STATE_HEADER "{m}_state.h"', f'#define MSG_COMMAND_HEADER "{m}_command.h"',
        f'#define CHANNEL_STATE "{CHANNEL_STATE}"', f'#define CHANNEL_COMMAND "{CHANNEL_COMMAND}"',
        "/* actuated joints: tree index in the elastic and in the rigid model, position in tau_ae */",
        f"#define IDX_A_TREE_INIT {init(desc.idx_a)}",
        f"#define IDX_A_TREE_RIGID_INIT {init([k for k, j in enumerate(rigid.joints) if j.role == 'active'])}",
        f"#define IDX_A_POS_INIT {init([idx.index(g) for g in desc.idx_a])}",
        "/* each chain's axial spring (its strain gauge) */",
        f"#define IDX_AXIAL_INIT {init(axial)}",
        "/* the gauges' calibration: the nominal stiffness of each chain's axial spring (force = this x elongation) */",
        f"#define GAUGE_K_INIT {init([repr(float(gauge_desc.joints[k].stiffness)) for k in axial])}", ""])


def write_sources(desc, folder: Path, gauge_desc=None, force: bool = True):
    """The loop's generated inputs for a robot: its LCM types and configuration header (through
    scdd.outputs: no write through a link, whole files; existing ones replaced only with ``force``)."""
    from .. import outputs

    outputs.write_files(Path(folder), {f"{desc.name}.lcm": msg_types(desc),
                                       f"{desc.name}_hil.h": hil_header(desc, gauge_desc)},
                        force=force, what=f"the loop sources of {desc.name}")


def _key(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(p if isinstance(p, bytes) else str(p).encode())
    for f in [FW / "plant.c", FW / "controller.c", FW / "logger.c", FW / "hil_common.h", FW / "hil_rt.h", FW / "hil_udpm.h",
              FW / "command_check.h", Path(__file__)]:
        h.update(f.read_bytes())
    h.update(codegen.generator_fingerprint().encode())
    # the programs' run path names the LCM library they were linked with: a build linked with
    # another installation's (another venv, since removed) must not be taken from the cache
    h.update(str(lcm_root()).encode())
    for f in LIB_SOURCES:
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g"]


def build(robot_name: str, sanitize=False, effects=()):
    """Compile plant and controller for a robot; returns (folder, plant, controller, python types dir).
    sanitize: with AddressSanitizer + UndefinedBehaviorSanitizer (a separate build). ``effects``:
    [(effect, parameters), ...] of the menu (scdd.analysis.effects), baked into the plant's description
    (its generated code and default parameters); the controller stays the nominal rigid model."""
    nominal = _description.load(robot_name)
    rigid = nominal.rigid()
    desc = _effects.bake(nominal, list(effects)) if effects else nominal
    root = lcm_root()
    key = _key(repr(desc)) if not effects else _key(repr(desc), repr(nominal))
    out = cache_dir("hil") / f"{desc.name}-{key}{'-asan' if sanitize else ''}"
    plant, ctrl = out / "plant", out / "controller"
    if plant.is_file() and ctrl.is_file() and (out / "logger").is_file():
        return out, plant, ctrl, out / "py"
    tmp = out.with_name(out.name + f".tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    write_sources(desc, tmp / "msg", gauge_desc=nominal)
    run = lambda cmd, **kw: subprocess.run(cmd, capture_output=True, text=True, **kw)  # noqa: E731
    r = run([str(root / "bin" / "lcm-gen"), "-c", "--c-cpath", str(tmp / "msg"), "--c-hpath", str(tmp / "msg"),
             "--python", "--ppath", str(tmp / "py"), str(tmp / "msg" / f"{desc.name}.lcm")])
    if r.returncode != 0:
        raise HilError(f"lcm-gen failed: {r.stderr}")
    codegen.generate(desc, tmp / "gen")
    codegen.generate(rigid, tmp / "gen_rigid")
    common = ["-O1" if sanitize else "-O2", *(SANITIZE if sanitize else []), "-std=c99", "-Wall", "-Wextra", "-Werror",
              f"-I{INCLUDE}", f"-I{tmp / 'msg'}", f"-I{root / 'include'}", f'-DHIL_HEADER="{desc.name}_hil.h"']
    msgs = [str(tmp / "msg" / f"scdd_msgs_{desc.name}_state.c"), str(tmp / "msg" / f"scdd_msgs_{desc.name}_command.c")]
    link = [f"-L{root / 'lib'}", "-llcm", f"-Wl,-rpath,{root / 'lib'}", "-lm"]
    lib = [str(s) for s in LIB_SOURCES]
    for exe, src, d_, gen in ((tmp / "plant", FW / "plant.c", desc, tmp / "gen"),
                              (tmp / "controller", FW / "controller.c", rigid, tmp / "gen_rigid")):
        flags = [f"-I{gen}", f'-DROBOT_HEADER="{d_.name}.h"', f"-DROBOT_PREFIX={d_.name}",
                 f"-DROBOT_UPPER={d_.name.upper()}"]
        srcs = [str(src), *[str(s) for s in sorted(gen.glob('*.c'))], *lib, *msgs]
        r = run(["cc", *common, *flags, *srcs, "-o", str(exe), *link])
        if r.returncode != 0:
            raise HilError(f"compiling {src.name} for {d_.name} failed:\n{r.stderr[-3000:]}")
    r = run(["cc", *common[:-4], str(FW / "logger.c"), "-o", str(tmp / "logger")])
    if r.returncode != 0:
        raise HilError(f"compiling logger.c failed:\n{r.stderr[-3000:]}")
    try:
        tmp.rename(out)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
    return out, out / "plant", out / "controller", out / "py"


def substeps_for(robot: Robot, rate: float, wh: float = 0.25) -> int:
    """RK4 substeps per tick so that w_max h <= wh (w_max: the linearized robot's highest mode)."""
    q, qd = robot.assemble(robot.home[robot.idx_ae])
    robot.forward(q, qd, np.zeros(robot.n_ae), method="lda")
    n = robot.n_ae
    Mc = np.array([robot.data.Mc[k] for k in range(n * n)]).reshape(n, n)
    W = np.array([robot.data.W[k] for k in range(robot.n_v * n)]).reshape(robot.n_v, n)
    K = np.diag([robot.params.stiffness[k] for k in range(robot.n_j)] + [0.0] * robot.desc.dx)
    w = math.sqrt(max(np.linalg.eigvals(np.linalg.solve(Mc, W.T @ K @ W)).real))
    return max(1, math.ceil(w / (wh * rate)))


def default_trajectory(desc) -> str:
    """The trajectory of a run that names none: the robot's reference move (scdd reproduce) where
    it has one, else the multisine excitation (a description of one's own)."""
    return "reference" if desc.name in MOVES else "multisine"


# the multisine excitation of a robot without a reference move: synth's amplitudes about the home
# pose (scdd.analysis.synth.multisine), halved up to this many times until the rigid model assembles along it
MULTISINE_HALVINGS = 4


def _multisine_rows(rigid, duration, rate, seed):
    """(t, q, qd, qdd_ae) of scdd.analysis.synth's excitation of the actuated joints about the home pose:
    random multi-sines (0.3 to 3.5 Hz) faded in over 1 s, so that the move starts at rest; the
    amplitude (synth's: 0.3 rad, 0.04 m) halved until the rigid model's closure assembles at every
    sample. HilUsageError when even 1/16 of it leaves the robot's assembly."""
    from ..analysis import synth
    from ..runtime.robot import StatusError

    desc = rigid.desc
    joints = desc.joints
    prism = np.array([joints[g].type == "prismatic" for g in desc.idx_a])
    home_a = np.array([desc.home[g] for g in desc.idx_a])
    amp = np.where(prism, 0.04, synth.AMPLITUDE.get(desc.name.removesuffix("_rigid"), 0.3))
    for _ in range(MULTISINE_HALVINGS + 1):
        t, Qa, Qad, Qadd = synth.multisine(np.random.default_rng(seed), len(desc.idx_a), duration, rate, amp)
        Qa = Qa + home_a
        rows, guess = [], np.array(rigid.home)
        try:
            for k in range(t.size):
                q, qd = rigid.assemble(Qa[k], Qad[k], guess=guess)
                guess = q
                rows.append((q, qd, Qadd[k]))
            return rows, amp
        except StatusError:
            amp = amp / 2
    raise HilUsageError(f"{desc.name}: the multisine excitation leaves the robot's assembly even at "
                        f"{_description.plain(float(amp.max() * 2))} (rad or m) about the home pose: check [home]")


def trajectory_table(robot_name, duration, rate, kind="reference", seed=0):
    """Desired rigid states at the controller rate: rows [q (NQ), qd (NT), qdd_ae (NAE), x (3)].
    ``robot_name``: a name, a path or a Description. ``kind``: "reference" (the move of scdd
    reproduce), "sines" (about its middle) or "multisine" (scdd.analysis.synth's excitation about the home
    pose, drawn with ``seed``: any robot); the first two only for a robot with a reference move."""
    desc = robot_name if isinstance(robot_name, _description.Description) else _description.load(robot_name)
    rigid = Robot(desc.rigid())
    if kind not in TRAJECTORIES:
        raise HilUsageError(f"trajectory must be one of {', '.join(TRAJECTORIES)}, got {kind!r}")
    if kind == "multisine":
        rows, _ = _multisine_rows(rigid, duration, rate, seed)
        out = []
        for q, qd, qdd in rows:
            x3 = np.zeros(3)
            if rigid.desc.platform is not None:
                x3[:] = q[rigid.n_j:rigid.n_j + 3]
            else:
                x3[:] = np.asarray(rigid.chain(0, "kinematics", q[rigid.slices[0]])["tip"])[:3]
            out.append(np.concatenate([q, qd, qdd, x3]))
        return np.array(out), rigid
    if desc.name not in MOVES:
        raise HilUsageError(f"trajectory {kind!r}: {desc.name} has no reference move (the reference robots "
                            f"{', '.join(MOVES)} have one): use the multisine excitation (--trajectory multisine, "
                            f"the default for it)")
    mv = MOVES[desc.name]
    n = int(round(duration * rate)) + 1
    t = np.arange(n) / rate
    pA, pE = np.asarray(mv["pA"], float), np.asarray(mv["pE"], float)
    if kind == "reference":
        X, Xd, Xdd = line(pA, pE, mv["T"], t)
    elif kind == "sines":
        # sines about the middle of the move, faded in over the first 0.5 s (a quintic ramp), so
        # that the move starts at rest: the plant starts from a static equilibrium, which a robot
        # with no gravity in its plane (the FIVE-BAR) has only for zero inputs
        amp = (pE - pA) / 4
        f = np.array([1.3, 1.9, 2.3][:len(pA)])
        w = 2 * np.pi * f
        sn, cs = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))
        r, rd, rdd = (v[:, None] for v in quintic(t, 0.5))
        X = (pA + pE) / 2 + amp * r * sn
        Xd = amp * (rd * sn + r * w * cs)
        Xdd = amp * (rdd * sn + 2 * rd * w * cs - r * w ** 2 * sn)
    q = rigid.home.copy()
    if rigid.desc.platform is not None:
        q[rigid.n_j:rigid.n_j + 3] = X[0]
    rows = []
    for x, xd, xdd in zip(X, Xd, Xdd):
        q, qd, qdd = chain_ik(rigid, x, xd, xdd, q)
        x3 = np.zeros(3)
        x3[:len(x)] = x
        rows.append(np.concatenate([q, qd, qdd[rigid.idx_ae], x3]))
    return np.array(rows), rigid


RT_PRIORITY = 80  # the plant's SCHED_FIFO priority; the controller runs 10 below, the logger 20 below


def default_cpu() -> int:
    """The CPU the plant and the controller are pinned to: the last one this process may use."""
    return max(os.sched_getaffinity(0))


def controller_cpu(cpu) -> int:
    """The controller's CPU: another one than the plant's where this process has one (measured at
    10 kHz under two CPU hogs: 57 missed periods and 70 skipped states in 5 s, against 229 and 593
    with both on one CPU, whose time the plant's sends and the controller's wake-ups then share);
    the plant's on a single CPU; -1 (no pinning) stays -1."""
    others = sorted(c for c in os.sched_getaffinity(0) if c != cpu)
    return cpu if cpu < 0 or not others else others[-1]


def parse_params(texts, effects, desc=None):
    """``--param`` texts as {effect: {name: value}}. NAME=VALUE[,VALUE...] (numbers, as ``scdd
    synth``; a single non-number, e.g. a joint name, stays text) names a parameter of the only
    effect; with several effects it is EFFECT.NAME=VALUE (e.g. payload.mass=0.5), or a bare NAME
    that exactly one of the effects has."""
    effects = [e for e in effects if e != "none"]
    out = {e: {} for e in effects}
    for text in texts or ():
        if "=" not in text:
            raise HilError(f"--param wants [EFFECT.]NAME=VALUE[,VALUE...], got {text!r}")
        k, v = text.split("=", 1)
        try:
            val = [float(x) for x in v.split(",")]
            val = val[0] if len(val) == 1 else val
        except ValueError:
            if "," in v or not v:
                raise HilError(f"--param {k}: not a number: {v!r}") from None
            val = v
        if "." in k:
            e, name = k.split(".", 1)
            if e not in out:
                raise HilError(f"--param {text}: {e!r} is not one of the --effect given ({', '.join(effects) or 'none'})")
        else:
            name = k
            has = [e for e in effects if name in _effect_param_names(desc, e)]
            if len(effects) == 1:
                e = effects[0]
            elif len(has) == 1:
                e = has[0]
            else:
                raise HilError(f"--param {text}: with several effects write EFFECT.{name}=VALUE "
                               f"({', '.join(has or effects)} could have it)")
        if name in out[e]:
            raise HilError(f"--param {e}.{name} given twice")
        out[e][name] = val
    return out


def _effect_param_names(desc, effect):
    """The parameter names of an effect: those that scdd.analysis.effects.draw returns."""
    try:
        return set(_effects.draw(desc or _description.load("five_bar"), effect, np.random.default_rng(0)))
    except _effects.EffectError:
        return set()


def draw_effects(desc, effects, params=None, seed=0):
    """[(effect, parameters), ...]: each effect's parameters given in ``params`` ({effect: {name:
    value}}, see parse_params) or drawn by scdd.analysis.effects.draw with one generator seeded ``seed``, in
    the order the effects are given (as ``scdd synth``)."""
    rng = np.random.default_rng(seed)
    params = params or {}
    out = []
    for e in effects:
        if e not in _effects.ALL:
            raise HilError(f"unknown effect {e!r}; allowed: {', '.join(_effects.ALL)}")
        if e == "none":
            continue
        if any(e == x for x, _ in out):
            raise HilError(f"effect {e!r} given twice")
        try:
            out.append((e, _effects.draw(desc, e, rng, params.get(e))))
        except _effects.EffectError as err:
            raise HilError(f"--effect {e}: {err}") from None
    unknown = set(params) - {e for e, _ in out}
    if unknown:
        raise HilError(f"parameters for effects not given: {', '.join(sorted(unknown))}")
    return out


def run(robot_name="five_bar", duration=5.0, out="out/hil", rate=1000.0, trajectory=None,
        watchdog_ms=20.0, inject=(), quiet=False, q0=None, sanitize=False, rt_priority=RT_PRIORITY, cpu=None,
        force=False, effects=(), params=None, seed=0, miss_budget="auto", controller="scdd", ideal_sensors=False):
    """Run the loop; returns the metrics dict (also written to out/metrics.json). ``robot_name``: a
    reference robot or a path to any valid description (its file is kept as out/NAME.toml, which
    log2csv and diagnose of the log read). ``trajectory``: "reference", "sines" (robots with a
    reference move) or "multisine" (scdd.analysis.synth's excitation, any robot, drawn with ``seed``);
    default: the reference move where the robot has one, else the multisine.
    ``controller``: "scdd" (the loop's PD + feedforward process) or "external" (plant-only: no
    controller is started, a controller of one's own drives the plant over LCM, see docs/loop.md;
    the run then stays in this process's network namespace, which must hold nothing but loopback:
    HilUsageError otherwise). ``q0``: the plant's start instead of the move's static equilibrium.
    ``effects``: effect names of scdd.analysis.effects.ALL injected into the plant (the controller
    stays nominal), parameters from ``params`` ({effect: {name: value}}) or drawn with ``seed``;
    the truth goes to out/truth.json (and hil_config.json).
    ``rt_priority``: SCHED_FIFO priority of the plant (controller 10 below, logger 20 below; 0: all
    SCHED_OTHER), granted where the process may; ``cpu``: the CPU of the plant (default the last
    one; the controller takes another one, see controller_cpu; -1: no pinning); metrics["rt"].
    ``miss_budget``: the fraction of periods the run may miss (HilBudgetError beyond it, or when a
    state or command was lost; metrics["budget"]); None: not checked; "auto": MISS_BUDGET, or None
    with fault injections (``inject``) or without real-time scheduling (rt_priority 0).
    ``ideal_sensors``: exact encoders, tip and gauges, instead of the description's [sensors]
    (sensor_options; the noise drawn with ``seed``; truth.json says which).
    A rate whose dynamics cannot fit the period (see WORK_FRACTION) is a HilRefused before the run."""
    if controller not in CONTROLLERS:
        raise HilUsageError(f"controller must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
    if controller == "external" and any(k in ("kill_controller", "restart_controller") for k, _ in inject):
        raise HilUsageError("--kill-controller-at: with --controller external no controller is started")
    if miss_budget == "auto":
        miss_budget = MISS_BUDGET if not inject and rt_priority else None
    if miss_budget is not None and not (0 <= miss_budget <= 1):
        raise HilError(f"miss_budget must be a fraction in [0, 1] or None, got {miss_budget}")
    if not (0 <= int(rt_priority) <= 99) or (rt_priority and rt_priority < 21):
        raise HilError(f"rt_priority must be 0 (off) or in 21..99, got {rt_priority}")
    cpu = default_cpu() if cpu is None else int(cpu)
    if cpu >= 0 and cpu not in os.sched_getaffinity(0):
        raise HilError(f"cpu {cpu} is not available to this process (have: {sorted(os.sched_getaffinity(0))})")
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        raise HilError("unshare and ip are needed for the private network namespace (scripts/setup.sh)")
    if not (0 < rate <= 10000):
        raise HilError(f"rate must be in (0, 10000] Hz, got {rate}")
    if not (math.isfinite(duration) and duration > 0):
        raise HilError(f"duration must be a positive number of seconds, got {duration}")
    if not (math.isfinite(watchdog_ms) and 2000.0 / rate <= watchdog_ms <= 60000.0):
        raise HilError(f"watchdog_ms must be at least two periods ({2000.0 / rate:g} ms at {rate:g} Hz) and at most "
                       f"60000, got {watchdog_ms}: a watchdog shorter than the period trips on every tick")
    if duration * rate > (1 << 20) - 1000:
        raise HilError("duration x rate is limited to about 1e6 ticks (the plant's static statistics)")
    desc = _description.load(robot_name)
    trajectory = default_trajectory(desc) if trajectory is None else trajectory
    if trajectory not in TRAJECTORIES:
        raise HilUsageError(f"trajectory must be one of {', '.join(TRAJECTORIES)}, got {trajectory!r}")
    if trajectory != "multisine" and default_trajectory(desc) == "multisine":
        trajectory_table(desc, 0.01, 2 * rate, trajectory)  # the message: no reference move
    if controller == "external":
        _check_loopback_only()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise HilError(f"--out {out} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    lock_fd = _lock_out(out)

    def on_stop(signum, frame):
        raise _Stop(f"signal {signal.Signals(signum).name}")

    # SIGTERM and SIGINT from here on (also where SIGINT is ignored, a background job of a script):
    # while building, probing the host and preparing (the loop's own stop is _run_inner's), a stop
    # ends what runs (a probe's plant: subprocess.run kills it) and says so
    old = {sig: signal.signal(sig, on_stop) for sig in (signal.SIGTERM, signal.SIGINT)} if _in_main_thread() else {}
    try:
        return _run_locked(robot_name, desc, out, lock_fd, duration, rate, trajectory, watchdog_ms, inject, quiet, q0,
                           sanitize, rt_priority, cpu, force, effects, params, seed, miss_budget, controller,
                           ideal_sensors)
    except _Stop as e:
        raise HilError(f"stopped ({e}) outside the loop, while preparing or reporting the run: nothing it started "
                       f"runs on") from None
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        os.close(lock_fd)


LOCK_NAME = "hil.lock"


def _lock_out(out):
    """An exclusive lock on the output folder (flock on OUT/hil.lock), held for the run by this
    process and the inner launcher: a second run into the same folder is refused while it runs."""
    import fcntl

    path = out / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
    except OSError as e:
        raise HilError(f"--out {out}: cannot create its lock file {path}: {e.strerror}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise HilError(f"--out {out} is in use by another scdd hil run (it holds the lock {path}): wait for it "
                       f"to end or give another --out") from None
    return fd


def _namespace_links():
    """The names of this process's network namespace's links (``ip -o link``)."""
    r = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True)
    if r.returncode != 0:
        raise HilError(f"ip -o link failed: {r.stderr.strip()}")
    return [ln.split(":")[1].strip().split("@")[0] for ln in r.stdout.splitlines() if ln.count(":") >= 2]


def _check_loopback_only():
    """HilUsageError unless this network namespace has no link but lo: a plant-only run stays in
    the caller's namespace (its controller must reach the plant), and nothing may leave it."""
    links = _namespace_links()
    if links != ["lo"]:
        raise HilUsageError(
            f"--controller external runs the plant in this process's network namespace (so that your controller "
            f"reaches it), and this one has links other than lo ({', '.join(links)}): start both in a namespace of "
            f"their own, e.g. unshare --net -- sh -c 'ip link set lo up; ip route add 224.0.0.0/4 dev lo; "
            f"YOUR_CONTROLLER & scdd hil ROBOT --controller external' (docs/loop.md)")


def _keep_description(desc, out):
    """The description as run, as out/NAME.toml: log2csv and diagnose of the log look a robot up by
    the name in hil_config.json, as a reference robot or NAME.toml in the log's folder. A reference
    robot's own file is not copied; a description of another robot under a reference robot's name
    is (diagnose names it then: see config_robot)."""
    src = _description.resolve(desc.source)
    ref = _description.ROBOTS_DIR / f"{desc.name}.toml"
    if ref.is_file() and src.resolve() == ref.resolve():
        return None
    _outputs.write_files(out, {f"{desc.name}.toml": src.read_bytes().decode("utf-8")}, force=True,
                         what=f"the description of {desc.name}")
    return out / f"{desc.name}.toml"


def _run_locked(robot_name, desc, out, lock_fd, duration, rate, trajectory, watchdog_ms, inject, quiet, q0,
                sanitize, rt_priority, cpu, force, effects, params, seed, miss_budget, controller="scdd",
                ideal_sensors=False):
    if (out / "run.lcmlog").exists() and not force:
        raise HilError(f"{out} holds the log of an earlier run (run.lcmlog): give another --out, or --force to "
                       f"replace it")
    drawn = draw_effects(desc, effects, params, seed)
    menu = [(e, p) for e, p in drawn if e not in _effects.OUTSIDE]
    outside = dict((e, p) for e, p in drawn if e in _effects.OUTSIDE)
    plant_desc = _effects.bake(desc, menu) if menu else desc
    elastic = Robot(plant_desc)
    sub = substeps_for(elastic, rate)
    work = check_rate(elastic, rate, sub)  # before anything is built or started
    folder, plant, ctrl, pydir = build(robot_name, sanitize=sanitize, effects=menu)
    probe = (probe_loop(plant, rate, rt_priority, cpu, miss_budget, work, controller)
             if miss_budget is not None and rt_priority else None)
    # two rows per tick: at the state's time (PD) and half a tick later (feedforward, see controller.c)
    # the controller's static table holds up to 59000 ticks; a longer run holds the move's end
    table, rigid = trajectory_table(desc, min(duration + 0.5, 59000 / rate), 2 * rate, trajectory, seed)
    table.astype("<f8").tofile(out / "trajectory.bin")
    if q0 is None:
        q0 = _start_state(desc, elastic, rigid, table, bool(menu))
    np.asarray(q0, dtype="<f8").tofile(out / "q0.bin")
    # torque limit of the plant: ten times the largest feedforward of the move (at least 50 N m or N)
    nq, nv, na = rigid.n_q, rigid.n_v, rigid.n_ae
    ff = [rigid.inverse(r[:nq], r[nq:nq + nv], r[nq + nv:nq + nv + na]) for r in table[::20]]
    tau_limit = max(50.0, 10.0 * float(np.abs(ff).max()))
    plant_opts = _plant_options(desc, rigid, table, outside) + ([] if ideal_sensors else sensor_options(desc, seed))
    truth = dict(robot=desc.name, effects=[dict(effect=e, parameters=p) for e, p in drawn],
                 effect="+".join(e for e, _ in drawn) or "none", seed=seed, duration=duration, rate=rate,
                 trajectory=trajectory, controller=controller, plant_options=plant_opts,
                 sensors="ideal" if ideal_sensors else desc.sensors.as_dict(desc),
                 note="encoder readings = joint - offset; the command acts torque_delay late; outside-the-model "
                      "effects are plant options")
    cfg = _loop_config(out, folder, plant, ctrl, pydir, desc, truth, duration=duration, rate=rate, sub=sub,
                       watchdog_ms=watchdog_ms, tau_limit=tau_limit, rt_priority=rt_priority, cpu=cpu,
                       plant_opts=plant_opts, gains=gains_for(desc), inject=inject, seed=seed, trajectory=trajectory,
                       controller=controller)
    _keep_description(desc, out)
    (out / "hil_config.json").write_text(json.dumps(cfg, indent=1))
    (out / "truth.json").write_text(json.dumps(truth, indent=1))
    for f in ("run.lcmlog", "plant_stats.json", "controller_stats.json", "namespace_links.txt",
              "plant.stderr", "controller.stderr", "logger.stderr", "logger_stats.json"):
        (out / f).unlink(missing_ok=True)
    env = dict(os.environ, PYTHONPATH=str(PYTHONPATH_ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if sanitize:  # a report ends the process with exit 23 and goes to its .stderr file (LCM's leaks are not ours)
        env.update(ASAN_OPTIONS="detect_leaks=0:exitcode=23", UBSAN_OPTIONS="halt_on_error=1:exitcode=23:print_stacktrace=1")
    if controller == "external" and not quiet:
        print(f"scdd hil {desc.name}: plant-only: the plant publishes {CHANNEL_STATE} and takes {CHANNEL_COMMAND} on "
              f"{LCM_URL} in this network namespace for {duration:g} s (docs/loop.md)", flush=True)
    rc, so, se, interrupted = _run_inner(cfg, env, duration + 60, lock_fd, netns=controller != "external")
    if interrupted:
        # every child stopped; what ran is measured and kept
        try:
            metrics = _metrics(out, desc, rate, sub, pydir)
        except Exception:  # noqa: BLE001 (a partial run may lack any part)
            metrics = {}
        metrics.update(interrupted=interrupted, rt=_rt_notes(out))
        (out / "metrics.json").write_text(json.dumps(metrics, indent=1, default=str))
        raise HilError(f"the loop was stopped ({interrupted}); its processes are stopped, metrics.json has what ran")
    if rc != 0:
        raise HilError(f"the loop failed (exit {rc}):\n{so[-2000:]}\n{se[-2000:]}")
    metrics = _metrics(out, desc, rate, sub, pydir)
    metrics.update(controller=controller, trajectory=trajectory, tau_limit=tau_limit, effects=truth["effects"],
                   rt=_rt_notes(out))
    if controller == "external":
        metrics["rt"]["controller"] = "external (not started by scdd hil)"
    metrics["budget"] = budget = _budget(metrics, miss_budget)
    budget["host_probe"] = probe
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    _plots(out, desc, pydir, table if controller != "external" else None, rate)
    if not quiet:
        _print_metrics(metrics, desc, duration, rate, sub, out)
    if budget["verdict"].startswith("over"):
        raise HilBudgetError(f"{desc.name} at {rate:g} Hz: the run is over its budget: {budget['verdict']} "
                             f"({out / 'metrics.json'})")
    return metrics


def _loop_config(out, folder, plant, ctrl, pydir, desc, truth, *, duration, rate, sub, watchdog_ms, tau_limit,
                  rt_priority, cpu, plant_opts, gains, inject, seed, trajectory, controller):
    """The inner launcher's configuration (hil_config.json): each process's command line (the
    logger 20 and the controller 10 priorities below the plant), the channels and what the log's
    readers need (the robot's name, the effects, the mode)."""
    kp, kd = gains
    return dict(duration=duration, out=str(out.resolve()),
                logger=[str(folder / "logger"), "--stats", str((out / "logger_stats.json").resolve()),
                        "--rt-priority", str(max(0, int(rt_priority) - 20) if rt_priority else 0)],
                plant=[str(plant), "--rate", str(rate), "--substeps", str(sub), "--watchdog-ms", str(watchdog_ms),
                       "--tau-limit", repr(tau_limit),
                       "--q0", str((out / "q0.bin").resolve()), "--stats", str((out / "plant_stats.json").resolve()),
                       "--rt-priority", str(int(rt_priority)), "--cpu", str(cpu),
                       "--max-seconds", repr(float(duration) + 30.0), *plant_opts],
                controller=None if controller == "external" else [str(ctrl), "--table", str((out / "trajectory.bin").resolve()), "--dt", str(1.0 / rate),
                            "--kp", str(kp), "--kd", str(kd), "--stats", str((out / "controller_stats.json").resolve()),
                            "--rt-priority", str(max(0, int(rt_priority) - 10) if rt_priority else 0), "--cpu",
                            str(controller_cpu(cpu))],
                pydir=str(pydir), robot=desc.name, inject=list(inject), channel_command=CHANNEL_COMMAND,
                effects=truth["effects"], seed=seed, trajectory=trajectory, controller_mode=controller,
                tau_limit=tau_limit, watchdog_ms=watchdog_ms, channels=dict(state=CHANNEL_STATE, command=CHANNEL_COMMAND),
                lcm_url=LCM_URL)

def _start_state(desc, elastic, rigid, table, baked):
    """The plant's start: the elastic state at the move's first pose, at rest under its holding
    inputs (the rigid model's, or with effects baked in the plant's own: its payload, gravity...,
    as synth)."""
    nq, nv = rigid.n_q, rigid.n_v
    tau0 = rigid.inverse(table[0, :nq], table[0, nq:nq + nv], table[0, nq + nv:nq + nv + rigid.n_ae])
    qs = elastic_state_from_rigid(elastic, table[0, :nq])
    if baked:
        pos_a = [list(elastic.idx_ae).index(g) for g in desc.idx_a]
        tau0 = elastic.inverse(qs, np.zeros(elastic.n_v), np.zeros(elastic.n_ae))[pos_a]
    return static_equilibrium(elastic, qs, tau0)


def _plant_options(desc, rigid, table, outside):
    """The effects outside the model as plant options (the menu's are in its generated code):
    a torque limit at a fraction of the move's peak feedforward per motor (as scdd synth; its
    limits go into ``outside``), a vibration on one motor."""
    nq, nv, na = rigid.n_q, rigid.n_v, rigid.n_ae
    plant_opts = []
    names_a = [desc.joints[g].name for g in desc.idx_a]
    if "torque_limit" in outside:
        ff_all = np.abs([rigid.inverse(r[:nq], r[nq:nq + nv], r[nq + nv:nq + nv + na]) for r in table[::2]])
        clip = outside["torque_limit"]["fraction"] * ff_all.max(axis=0)
        outside["torque_limit"]["limits"] = [float(x) for x in clip]
        plant_opts += ["--torque-clip", ",".join(repr(float(max(x, 1e-9))) for x in clip)]
    if "vibration" in outside:
        v = outside["vibration"]
        plant_opts += ["--vibration", ",".join([str(names_a.index(v["joint"])), repr(float(v["amplitude"])),
                                                repr(float(v["frequency"])), repr(float(v["phase"]))])]
    return plant_opts


def sensor_options(desc, seed) -> list:
    """The plant's options for the description's [sensors] (its noise drawn from ``seed``)."""
    s = desc.sensors
    return ["--sensors", ",".join([str(int(seed) % (1 << 31)), repr(float(s.encoder_noise)), repr(float(s.tip_noise)),
                                   repr(float(s.gauge_noise))]),
            "--encoder-quantum", ",".join(repr(float(x)) for x in s.encoder_quantum(desc)),
            "--gauge-offset", ",".join(repr(float(x)) for x in s.offsets(desc))]


def _print_metrics(metrics, desc, duration, rate, sub, out):
    print(f"scdd hil {desc.name}: {duration:g} s at {rate:g} Hz ({sub} RK4 substeps per tick), log {out / 'run.lcmlog'}")
    print("  real-time: " + "; ".join(f"{k} {v}" for k, v in metrics["rt"].items()))
    for k in ("ticks", "deadline_misses", "period_jitter_us", "compute_us", "lost_states", "skipped_states",
              "lost_commands", "rejected_commands", "watchdog_trips", "tracking_error_rms"):
        print(f"  {k:20s} {metrics[k]}")
    print(f"  {'budget':20s} {metrics['budget']['verdict']}")


def _budget(m, miss_budget):
    """The run against its budget: the fraction of periods missed (a missed deadline is a period
    with no tick) and every state and command accounted for (received by the controller, taken by
    the plant, written to the log)."""
    periods = m["ticks"] + m["deadline_misses"]
    frac = m["deadline_misses"] / periods if periods else 1.0
    lost = {k: m.get(k) for k in ("lost_states", "lost_commands", "log_missing_states", "log_command_seq_gaps",
                                  "logger_dropped_datagrams")}
    skipped = m.get("skipped_states") or 0  # received by the controller, superseded before it answered
    b = dict(miss_budget=miss_budget, periods=periods, missed=m["deadline_misses"], missed_fraction=frac, lost=lost,
             skipped_states=skipped)
    if miss_budget is None:
        b["verdict"] = "not checked (fault injection, no real-time scheduling, or asked)"
        return b
    over = []
    if frac > miss_budget:
        over.append(f"{m['deadline_misses']} of {periods} periods missed ({100 * frac:.3g}%, budget "
                    f"{100 * miss_budget:.3g}%)")
    if skipped > miss_budget * max(1, m["ticks"]):
        over.append(f"{skipped} of {m['ticks']} states skipped by the controller (answered late; budget "
                    f"{100 * miss_budget:.3g}%)")
    if m["lost_states"] is None and m.get("controller") != "external":
        over.append("the controller's statistics are missing")
    lost_any = {k: v for k, v in lost.items() if v}
    if lost_any:
        over.append("lost " + ", ".join(f"{k} {v}" for k, v in lost_any.items()))
    b["verdict"] = ("over: " + "; ".join(over)) if over else (
        f"within: {m['deadline_misses']} of {periods} periods missed ({100 * frac:.3g}%, budget "
        f"{100 * miss_budget:.3g}%), nothing lost")
    return b


def step_seconds(robot, h, n=2000, repeats=3):
    """Measured wall time of one RK4 step of SCDD exact (the plant's step), s: the fastest of
    ``repeats`` runs of ``n`` steps in C (robot.simulate) from the home pose at rest."""
    q, qd = robot.assemble(robot.home[robot.idx_ae])
    tau = np.zeros(robot.n_ae)
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        try:
            robot.simulate(q, qd, tau, h, n, method="scdd", integrator="rk4", stride=n)
        except Exception:  # noqa: BLE001 (the cost is what is measured; an error is the plant's to report)
            pass
        best = min(best, (time.perf_counter() - t) / n)
    return best


# the host probe: the run's tick loop with its measured work per tick spun and no messages, for
# PROBE_SECONDS, or PROBE_PERIODS periods where that is longer (up to PROBE_SECONDS_MAX: 1 s at
# 10 kHz), at the run's rate and priority, on the plant's CPU and on the controller's (a controller
# woken late skips a state, which the budget counts as a plant's miss is). It refuses the rate when
# the misses on either CPU make it unlikely (below PROBE_ALPHA) that the run stays within
# PROBE_MARGIN of its budget: the probe has no messages and no logger, which add misses it cannot
# see (measured: a 10 kHz run whose plant probe passed missed 0.094% of its periods and skipped
# 0.17% of its states), so it asks for a quarter of the budget. Misses are counted as a Poisson
# process (a host's stalls are rare and independent at these rates): at 1 kHz (1000 periods, 0.1 %
# budget) two misses refuse, at 10 kHz (10000 periods) six; the run's own budget, checked at its
# end, judges the run
PROBE_SECONDS = 0.5
PROBE_SECONDS_MAX = 1.0
PROBE_PERIODS = 10_000
PROBE_MARGIN = 0.25
PROBE_ALPHA = 0.05


def probe_seconds(rate) -> float:
    return min(max(PROBE_SECONDS, PROBE_PERIODS / float(rate)), PROBE_SECONDS_MAX)


def probe_refuses(missed: int, periods: int, miss_budget: float) -> bool:
    """True when ``missed`` of ``periods`` is unlikely (P < PROBE_ALPHA) for a host that misses at
    most PROBE_MARGIN x ``miss_budget`` of its periods: the Poisson tail P(X >= missed)."""
    lam = PROBE_MARGIN * miss_budget * periods
    if missed <= 0:
        return False
    term, below = math.exp(-lam), 0.0  # P(X = k), P(X < missed)
    for k in range(missed):
        below += term
        term *= lam / (k + 1)
    return 1.0 - below < PROBE_ALPHA


def probe_loop(plant, rate, rt_priority, cpu, miss_budget, work, controller="scdd"):
    """The host probe (probe_host) on the plant's CPU with the run's work, and, where the loop's
    controller runs on a CPU of its own, on that one at the controller's priority: {"plant": figures,
    "controller": figures or None}."""
    res = {"plant": probe_host(plant, rate, rt_priority, cpu, miss_budget, work), "controller": None}
    ccpu = controller_cpu(cpu)
    if controller == "scdd" and ccpu != cpu and rt_priority > 10:
        res["controller"] = probe_host(plant, rate, rt_priority - 10, ccpu, miss_budget, 0.0, "the controller's")
    return res


def probe_host(plant, rate, rt_priority, cpu, miss_budget, work=0.0, whose="the plant's"):
    """HilRefused when this host misses more periods than the budget allows (probe_refuses) for the
    run's tick loop with ``work`` seconds of work per tick (the plant's --probe: the loop at the rate,
    priority and CPU of the run, the work spun, no messages, for probe_seconds(rate)). Returns the
    probe's figures."""
    try:
        r = subprocess.run([str(plant), "--rate", repr(float(rate)), "--rt-priority", str(int(rt_priority)), "--cpu",
                            str(cpu), "--probe", repr(probe_seconds(rate)), "--probe-work-us", repr(work * 1e6)],
                           capture_output=True, text=True, timeout=30)
        res = json.loads(r.stdout.strip().splitlines()[-1])
    except (OSError, subprocess.TimeoutExpired, ValueError, IndexError) as e:
        raise HilError(f"the plant's probe of the host did not run: {e}") from None
    n, missed = res["probe_periods"], res["probe_missed"]
    res["probe_work_us"] = work * 1e6
    if probe_refuses(missed, n, miss_budget):
        raise HilRefused(
            f"{rate:g} Hz cannot hold on this host within the budget ({100 * miss_budget:.3g}% of the periods): "
            f"{whose} tick loop at its priority and CPU ({cpu}), with its {work * 1e6:.3g} us of work per tick and no "
            f"messages, missed {missed} of {n} periods in {probe_seconds(rate):g} s ({100 * missed / n:.3g}%, the "
            f"latest wake-up {res['probe_worst_us'] / 1e3:.3g} ms after its deadline), more than a host within a "
            f"quarter of the budget misses (Poisson, p < {PROBE_ALPHA:g}): the host's wake-up latency; lower --rate, "
            f"unload the machine, or give --miss-budget")
    return res


def check_rate(robot, rate, sub):
    """HilRefused unless sub x (measured work per step) fits WORK_FRACTION of the period."""
    step = step_seconds(robot, 1.0 / (rate * sub))
    work, period = sub * step, 1.0 / rate
    if work > WORK_FRACTION * period:
        raise HilRefused(
            f"{robot.desc.name} cannot hold {rate:g} Hz: {sub} RK4 substeps per tick (its stiffest mode wants "
            f"w_max h <= 0.25) x {step * 1e6:.3g} us per step (measured) = {work * 1e3:.4g} ms of work per tick, "
            f"more than {100 * WORK_FRACTION:g}% of the {period * 1e3:.4g} ms period (the controller shares the "
            f"CPU); lower --rate or the stiffness")
    return work


class _Stop(BaseException):
    """A stop signal (SIGTERM, SIGINT) as an exception; not an Exception, so that no ``except
    Exception`` on its way swallows it."""


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _child_setup(sig=signal.SIGKILL):
    """A preexec_fn for the loop's processes: the child gets ``sig`` when its parent dies
    (prctl(PR_SET_PDEATHSIG); it survives exec), SIGINT back at its default (a background job's
    SIG_IGN is inherited through exec otherwise), and it ends at once if the parent died between
    fork and prctl. PDEATHSIG fires when the *thread* that forked ends: call Popen from the thread
    that waits for the child (as _run_inner and _inner do)."""
    import ctypes

    prctl = ctypes.CDLL(None, use_errno=True).prctl  # looked up before the fork
    parent = os.getpid()

    def setup():
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        if os.getppid() != parent:
            os._exit(1)
    return setup


def _run_inner(cfg, env, timeout, lock_fd=None, netns=True):
    """The namespace's launcher in a process group of its own, so that every exit path (a timeout,
    SIGINT or SIGTERM to this process, an exception) stops logger, plant and controller too: SIGTERM
    to the inner launcher, which stops its children in order and reaps them (they write their
    statistics), SIGKILL to what is left of the group after STOP_GRACE s. A SIGKILL of this process
    takes the inner launcher with it (parent-death signal), and it takes its children. SIGINT gets a
    handler of its own here, also where it was ignored (a background job of a script).
    ``cfg``: the run's configuration, handed to the inner launcher on its standard input (the
    hil_config.json in the output folder is a record of the run, never read back: the programs it
    starts and the message modules it imports come from this process, not from a file).
    ``lock_fd``: the output folder's lock, passed on so that it is held until the inner launcher ends.
    ``netns``: in a new network namespace (unshare --net); False: in this one (plant-only runs, whose
    caller checked that it holds nothing but loopback).
    Returns (exit code, stdout, stderr, None or what stopped it)."""
    def on_stop(signum, frame):
        raise _Stop(f"signal {signal.Signals(signum).name}")

    main = _in_main_thread()
    old = {sig: signal.signal(sig, on_stop) for sig in (signal.SIGTERM, signal.SIGINT)} if main else {}
    reason = None
    proc = None
    try:
        proc = subprocess.Popen([*(["unshare", "--net", "--"] if netns else []), sys.executable, "-m", "scdd.loop.hil",
                                 "--inner", "-"],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, env=env, start_new_session=True, preexec_fn=_child_setup(),
                                pass_fds=() if lock_fd is None else (lock_fd,))
        so, se = proc.communicate(input=json.dumps(cfg), timeout=timeout)
        return proc.returncode, so, se, None
    except subprocess.TimeoutExpired:
        reason = f"timeout after {timeout:g} s"
    except KeyboardInterrupt:
        reason = "signal SIGINT"
    except _Stop as e:
        reason = str(e)
    finally:
        # a second signal while stopping must not cut the stop short
        for sig in old:
            signal.signal(sig, signal.SIG_IGN)
        if proc is not None and (proc.poll() is None or reason is not None):
            _stop_group(proc)
        for sig, h in old.items():
            signal.signal(sig, h)
    return (proc.returncode if proc is not None else None), "", "", reason


def _in_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _group_members(pgid):
    """The live processes of a process group (zombies left out: an orphan's zombie waits for its
    reaper, not for us)."""
    pids = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) ": state ppid pgrp ...
        if int(fields[2]) == pgid and fields[0] != "Z":
            pids.append(int(d))
    return pids


def _group_gone(pgid, wait, proc=None):
    """True once no live process of the group is left, polling for up to ``wait`` s; ``proc`` (the
    group's leader, our child) is reaped on the way, so that its zombie does not count."""
    t = time.monotonic()
    while True:
        if proc is not None:
            proc.poll()
        if not _group_members(pgid):
            return True
        if time.monotonic() - t >= wait:
            return False
        time.sleep(0.02)


STOP_GRACE = 1.2  # s for the inner launcher to stop its children in order before SIGKILL


def _stop_group(proc):
    """SIGTERM to the inner launcher (it stops and reaps its children), SIGKILL to what is left of
    its group after STOP_GRACE s."""
    try:
        os.kill(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    if not _group_gone(proc.pid, STOP_GRACE, proc):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        _group_gone(proc.pid, 1.0, proc)
    try:
        proc.communicate(timeout=1.0)
    except (subprocess.TimeoutExpired, ValueError):
        pass


def _rt_notes(out):
    notes = {}
    for name in ("plant", "controller"):
        try:
            notes[name] = json.loads((out / f"{name}_stats.json").read_text()).get("rt", "unknown")
        except (OSError, ValueError):
            notes[name] = "unknown (no statistics)"
    try:
        notes["logger"] = json.loads((out / "logger_stats.json").read_text()).get("rt", "unknown")
    except (OSError, ValueError):
        notes["logger"] = "unknown (no statistics)"
    return notes


# LCM's default multicast group and port (ttl 0: never routed), with a larger receive buffer so
# that a receiver stalled by the machine (tens of ms are seen here) does not drop the burst
LCM_URL = _lcmmsg.LCM_URL


def _inner(source):
    """Inside the new network namespace: lo up, multicast to lo, start, wait, stop by pid. The
    configuration comes from the launcher on standard input (``source`` "-"), never from a file."""
    if source != "-":
        raise HilError("the inner launcher takes its configuration on standard input only (--inner -)")
    cfg = json.loads(sys.stdin.read())
    out = Path(cfg["out"])
    os.environ["LCM_DEFAULT_URL"] = LCM_URL  # (the kernel caps it at net.core.rmem_max)
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    # replace: a plant-only run's namespace may have the route already (its controller needs it too)
    subprocess.run(["ip", "route", "replace", "224.0.0.0/4", "dev", "lo"], check=True)
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True, check=True).stdout
    (out / "namespace_links.txt").write_text(links)
    procs, logs = {}, {}
    stopped = []

    def on_stop(signum, frame):
        stopped.append(signal.Signals(signum).name)
        raise _Stop(stopped[0])

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, on_stop)
    for name in ("logger", "plant", "controller"):
        logs[name] = open(out / f"{name}.stderr", "w")  # files, never a pipe nobody reads
    # every child dies with this process (SIGKILL by parent-death signal), so that nothing of the
    # loop outlives a launcher that was killed
    def start(cmd, name):
        return subprocess.Popen(cmd, stdout=logs[name], stderr=logs[name], preexec_fn=_child_setup())

    try:
        procs["logger"] = start([*cfg["logger"], "-f", str(out / "run.lcmlog")], "logger")
        time.sleep(0.3)
        # the controller first, so that it answers the plant's first state (a platform robot in safe
        # mode, zero torque, falls under gravity)
        if cfg["controller"] is not None:  # None: plant-only, a controller of one's own
            procs["controller"] = start(cfg["controller"], "controller")
            time.sleep(0.3)
        procs["plant"] = start(cfg["plant"], "plant")
        _inner_events(cfg, out, procs, logs, start)
    except _Stop:
        pass
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):  # the stop below runs to its end
            signal.signal(sig, signal.SIG_IGN)
        _stop_children(procs, quick=bool(stopped))
        for f in logs.values():
            f.close()
    if stopped:
        return 1
    failed = [f"{n}: exit {p.returncode}: {(out / f'{n}.stderr').read_text()[-500:]}" for n, p in procs.items()
              if p.returncode not in (0, -signal.SIGKILL, -signal.SIGINT, -signal.SIGTERM)]
    if failed:
        print("\n".join(failed), file=sys.stderr)
        return 1
    return 0


def _stop_children(procs, quick=False):
    """Controller and plant by SIGTERM (they write their statistics), then the logger by SIGINT
    once their last messages are out; each one waited for, SIGKILL after its grace. ``quick``: a
    stop by signal (the launcher waits STOP_GRACE s for all of it)."""
    grace = 0.4 if quick else 10.0
    for name in ("controller", "plant"):
        p = procs.get(name)
        if p is not None and p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for name in ("controller", "plant"):
        p = procs.get(name)
        if p is not None:
            try:
                p.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    p = procs.get("logger")
    if p is not None:
        time.sleep(0.05 if quick else 0.2)
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _inner_events(cfg, out, procs, logs, start):
    """The injections of cfg["inject"] at their times, then the rest of the duration."""
    t0 = time.monotonic()
    events = sorted(cfg["inject"], key=lambda e: e[1])
    lc, msg_cls, captured = None, None, []
    if events:
        import lcm

        msg_cls = _msg_class(cfg["pydir"], cfg["robot"], "command")
        lc = lcm.LCM()
        if any(k == "replay" for k, _ in events):  # keep a real command to send again later
            lc.subscribe(cfg["channel_command"], lambda ch, data: captured.append(data) if len(captured) < 50 else None)
    n_logs = 1
    for kind, at in events:
        while time.monotonic() - t0 < at:
            if lc is not None:
                lc.handle_timeout(5)
            else:
                time.sleep(0.005)
        fresh = msg_cls()
        fresh.seq = 10 ** 12  # newer than anything: only the value under test can reject it
        if kind == "kill_controller":
            procs["controller"].kill()  # by process id, the way a crash looks
            procs["controller"].wait()
        elif kind == "restart_controller":
            procs["controller"] = start(cfg["controller"], "controller")
        elif kind == "stall_plant":  # the plant held up for 50 ms, as a stalled host would
            procs["plant"].send_signal(signal.SIGSTOP)
            time.sleep(0.05)
            procs["plant"].send_signal(signal.SIGCONT)
        elif kind == "kill_logger":
            procs["logger"].kill()
            procs["logger"].wait()
        elif kind == "restart_logger":
            n_logs += 1
            procs["logger"] = start([*cfg["logger"], "-f", str(out / f"run.part{n_logs}.lcmlog")], "logger")
        elif kind == "nan_command":
            fresh.tau = [float("nan")] * len(fresh.tau)
            lc.publish(cfg["channel_command"], fresh.encode())
        elif kind == "out_of_limit":
            fresh.tau = [1e6] * len(fresh.tau)
            lc.publish(cfg["channel_command"], fresh.encode())
        elif kind == "stale":
            fresh.utime = 1  # answers the first state: long ago
            lc.publish(cfg["channel_command"], fresh.encode())
        elif kind == "replay":
            if captured:
                lc.publish(cfg["channel_command"], captured[0])
        elif kind == "wrong_fingerprint":
            b = bytearray(fresh.encode())
            b[:8] = bytes(x ^ 0xFF for x in b[:8])
            lc.publish(cfg["channel_command"], bytes(b))
        elif kind == "truncated":
            b = fresh.encode()
            lc.publish(cfg["channel_command"], b[:len(b) // 2])
        elif kind == "garbage":
            lc.publish(cfg["channel_command"], b"\x00garbage, not a command")
        else:
            raise ValueError(f"unknown injection {kind!r}")
    time.sleep(max(0.0, cfg["duration"] - (time.monotonic() - t0)))


def _msg_class(pydir, robot_name, kind):
    """The lcm-gen Python class of a robot's message: every robot's types are a package scdd_msgs
    in its own build folder, so a package imported from another robot's folder is dropped first."""
    import importlib

    pydir = str(pydir)
    pkg = sys.modules.get("scdd_msgs")
    if pkg is not None and not any(str(p).startswith(pydir) for p in getattr(pkg, "__path__", [])):
        for name in [m for m in sys.modules if m == "scdd_msgs" or m.startswith("scdd_msgs.")]:
            del sys.modules[name]
    if pydir in sys.path:
        sys.path.remove(pydir)
    sys.path.insert(0, pydir)
    importlib.invalidate_caches()
    return getattr(importlib.import_module(f"scdd_msgs.{robot_name}_{kind}"), f"{robot_name}_{kind}")


def read_log(path, robot_name, pydir):
    """(states, commands, undecodable): the messages of a run's log, decoded by the lcm-gen classes
    in ``pydir``, in log order. ``pydir`` must be scdd's own build (``build()``), never a path read
    from a file: a log from elsewhere is read by decode_log, which imports nothing."""
    from ..logs import lcmlog

    st_cls, cm_cls = (_msg_class(pydir, robot_name, kind) for kind in ("state", "command"))
    states, commands, bad = [], [], 0
    events, _ = lcmlog.read(path)  # every header checked before it is used (LCM's reader trusts them)
    for ev in events:
        try:
            if ev.channel == CHANNEL_STATE:
                states.append(st_cls.decode(ev.data))
            elif ev.channel == CHANNEL_COMMAND:
                commands.append(cm_cls.decode(ev.data))
        except (ValueError, struct.error):  # wrong fingerprint, truncated payload
            bad += 1
    return states, commands, bad


def _gaps(seqs):
    seqs = np.array(sorted(set(seqs)))
    if len(seqs) < 2:
        return 0
    return int(seqs[-1] - seqs[0] + 1 - len(seqs))


def _metrics(out, desc, rate, sub, pydir):
    ps = json.loads((out / "plant_stats.json").read_text())
    cs = json.loads((out / "controller_stats.json").read_text()) if (out / "controller_stats.json").exists() else {}
    ls = json.loads((out / "logger_stats.json").read_text()) if (out / "logger_stats.json").exists() else {}
    states, commands, bad = [], [], 0
    parts = [out / "run.lcmlog", *sorted(out.glob("run.part*.lcmlog"))]  # a restarted logger's files
    for part in parts:
        s_, c_, b_ = read_log(part, desc.name, pydir)
        states += s_
        commands += c_
        bad += b_
    cmd_seqs = [c.seq for c in commands if c.seq < 10 ** 11]
    m = dict(robot=desc.name, rate_hz=rate, substeps=sub, ticks=ps["ticks"], deadline_misses=ps["deadline_misses"],
             period_jitter_us=ps["period_jitter_us"], compute_us=ps["compute_us"],
             lost_states=cs.get("lost_states"), skipped_states=cs.get("skipped_states"),
             lost_commands=ps["lost_commands"], logger_dropped_datagrams=ls.get("dropped_datagrams"),
             rejected_commands=ps["rejected_commands"], stale_commands=ps["stale_commands"],
             accepted_commands=ps["accepted_commands"], dynamics_errors=ps["dynamics_errors"],
             decode_errors=ps["decode_errors"],
             watchdog_trips=ps["watchdog_trips"], tracking_error_rms=cs.get("tracking_error_rms"),
             logged_states=len(states), logged_commands=len(commands), logged_undecodable=bad,
             log_files=[p.name for p in parts], log_missing_states=max(0, ps["ticks"] - len({s.seq for s in states})),
             log_state_seq_gaps=_gaps([s.seq for s in states]), log_command_seq_gaps=_gaps(cmd_seqs),
             namespace_links=[ln.split(":")[1].strip() for ln in (out / "namespace_links.txt").read_text().splitlines()],
             measured_with="plant: CLOCK_MONOTONIC at each tick start (jitter = |period - nominal|) and around the "
                           "tick's work (compute); controller: sequence gaps of the states it received")
    return m


def _plots(out, desc, pydir, table, rate):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    states, _, _ = read_log(out / "run.lcmlog", desc.name, pydir)
    if not states:
        return
    t = np.array([s.utime for s in states]) * 1e-6
    tip = np.array([s.tip for s in states])
    fig, axs = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    if table is None:  # plant-only: no desired motion known here
        axs[0].plot(t, tip * 1e3)
        axs[0].set_ylabel("end effector [mm]")
    else:
        k = np.clip(2 * np.round(t * rate).astype(int), 0, len(table) - 1)
        err = np.linalg.norm(tip - table[k, -3:], axis=1)
        axs[0].plot(t, err * 1e6)
        axs[0].set_ylabel("tracking error [um]")
    axs[1].plot(t, [s.compute_us for s in states], ".", ms=1)
    axs[1].set_ylabel("compute per tick [us]")
    axs[2].plot(t, [s.status for s in states])
    axs[2].set_ylabel("status bits")
    axs[2].set_xlabel("t [s]")
    axs[0].set_title(f"scdd hil {desc.name}")
    fig.tight_layout()
    from .. import outputs

    outputs.save_figure(fig, out / "hil.png", dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--inner":
        sys.exit(_inner(sys.argv[2]))
    print("usage: python -m scdd.loop.hil --inner - (the configuration on stdin; the launcher is `scdd hil`)",
          file=sys.stderr)
    sys.exit(2)
