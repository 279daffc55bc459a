"""`scdd hil ROBOT`: the simulated real-time loop. Plant and controller are separate C processes
that talk only over LCM, inside a private network namespace; lcm-logger records everything.

    scdd hil five_bar --duration 5 --out out/hil   [--rate 1000] [--trajectory reference|sines]

The launcher builds the per-robot LCM types (fixed-size arrays only) and the two programs, computes
the trajectory table and the plant's start state, then runs the inner launcher in a new network
namespace (unshare --net; lo up; multicast routed to lo), which starts logger, plant and controller
with LCM's default URL, stops them by process id after the duration, and leaves run.lcmlog. The
metrics come from the processes' own counters and from the log.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from . import codegen
from . import description as _description
from .build import INCLUDE, LIB_SOURCES, REPO
from .robot import Robot
from .trajectory import chain_ik, elastic_state_from_rigid, line, static_equilibrium

FW = REPO / "firmware_sim"
CHANNEL_STATE = "SCDD_STATE"
CHANNEL_COMMAND = "SCDD_COMMAND"
# PD gains on the actuated joints (rad or m): stiff enough to track, soft against the arm modes
GAINS = {"five_bar": (150.0, 3.0), "triglide": (20000.0, 400.0), "hexa": (120.0, 2.0)}


class HilError(RuntimeError):
    """The loop could not be built or run (missing LCM, no network namespace, a process failed)."""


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


def _key(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(p if isinstance(p, bytes) else str(p).encode())
    for f in [FW / "plant.c", FW / "controller.c", Path(__file__)]:
        h.update(f.read_bytes())
    h.update(codegen.generator_fingerprint().encode())
    for f in LIB_SOURCES:
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def build(robot_name: str):
    """Compile plant and controller for a robot; returns (folder, plant, controller, python types dir)."""
    desc = _description.load(robot_name)
    rigid = desc.rigid()
    root = lcm_root()
    out = REPO / "build" / "hil" / f"{desc.name}-{_key(repr(desc))}"
    plant, ctrl = out / "plant", out / "controller"
    if plant.is_file() and ctrl.is_file():
        return out, plant, ctrl, out / "py"
    tmp = out.with_name(out.name + f".tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "msg").mkdir(parents=True)
    (tmp / "msg" / f"{desc.name}.lcm").write_text(msg_types(desc))
    run = lambda cmd, **kw: subprocess.run(cmd, capture_output=True, text=True, **kw)  # noqa: E731
    r = run([str(root / "bin" / "lcm-gen"), "-c", "--c-cpath", str(tmp / "msg"), "--c-hpath", str(tmp / "msg"),
             "--python", "--ppath", str(tmp / "py"), str(tmp / "msg" / f"{desc.name}.lcm")])
    if r.returncode != 0:
        raise HilError(f"lcm-gen failed: {r.stderr}")
    codegen.generate(desc, tmp / "gen")
    codegen.generate(rigid, tmp / "gen_rigid")
    idx = list(desc.idx_ae)
    a_pos = [idx.index(g) for g in desc.idx_a]
    axial = []
    for sl, c in zip(desc.chain_slices(), desc.chains):
        ks = [sl.start + k for k, j in enumerate(c.joints) if j.role == "elastic" and j.type == "prismatic"]
        axial.append(ks[0] if ks else sl.start)
    init = lambda v: "{" + ", ".join(map(str, v)) + "}"  # noqa: E731
    common = ["-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{INCLUDE}", f"-I{tmp / 'msg'}",
              f"-I{root / 'include'}", f"-DMSG_PREFIX=scdd_msgs_{desc.name}",
              f'-DMSG_STATE_HEADER="scdd_msgs_{desc.name}_state.h"', f'-DMSG_COMMAND_HEADER="scdd_msgs_{desc.name}_command.h"',
              f'-DCHANNEL_STATE="{CHANNEL_STATE}"', f'-DCHANNEL_COMMAND="{CHANNEL_COMMAND}"']
    msgs = [str(tmp / "msg" / f"scdd_msgs_{desc.name}_state.c"), str(tmp / "msg" / f"scdd_msgs_{desc.name}_command.c")]
    link = [f"-L{root / 'lib'}", "-llcm", f"-Wl,-rpath,{root / 'lib'}", "-lm"]
    lib = [str(s) for s in LIB_SOURCES]
    for exe, src, d_, gen in ((tmp / "plant", FW / "plant.c", desc, tmp / "gen"),
                              (tmp / "controller", FW / "controller.c", rigid, tmp / "gen_rigid")):
        ra = [k for k, j in enumerate(d_.joints) if j.role == "active"]
        flags = [f"-I{gen}", f'-DROBOT_HEADER="{d_.name}.h"', f"-DROBOT_PREFIX={d_.name}",
                 f"-DROBOT_UPPER={d_.name.upper()}", f"-DIDX_A_TREE_INIT={init(ra)}",
                 f"-DIDX_A_POS_INIT={init(a_pos)}", f"-DIDX_AXIAL_INIT={init(axial)}"]
        srcs = [str(src), *[str(s) for s in sorted(gen.glob('*.c'))], *lib, *msgs]
        r = run(["cc", *common, *flags, *srcs, "-o", str(exe), *link])
        if r.returncode != 0:
            raise HilError(f"compiling {src.name} for {d_.name} failed:\n{r.stderr[-3000:]}")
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


def trajectory_table(robot_name, duration, rate, kind="reference"):
    """Desired rigid states at the controller rate: rows [q (NQ), qd (NT), qdd_ae (NAE), x (3)]."""
    from .reproduce import MOVES

    rigid = Robot(_description.load(robot_name).rigid())
    mv = MOVES[rigid.desc.name.replace("_rigid", "")]
    n = int(round(duration * rate)) + 1
    t = np.arange(n) / rate
    pA, pE = np.asarray(mv["pA"], float), np.asarray(mv["pE"], float)
    if kind == "reference":
        X, Xd, Xdd = line(pA, pE, mv["T"], t)
    elif kind == "sines":
        amp = (pE - pA) / 4
        f = np.array([1.3, 1.9, 2.3][:len(pA)])
        X = (pA + pE) / 2 + amp * np.sin(2 * np.pi * np.outer(t, f))
        Xd = amp * 2 * np.pi * f * np.cos(2 * np.pi * np.outer(t, f))
        Xdd = -amp * (2 * np.pi * f) ** 2 * np.sin(2 * np.pi * np.outer(t, f))
    else:
        raise ValueError(f"trajectory must be 'reference' or 'sines', got {kind!r}")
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


def run(robot_name="five_bar", duration=5.0, out="out/hil", rate=1000.0, trajectory="reference",
        watchdog_ms=20.0, inject=(), quiet=False):
    """Run the loop; returns the metrics dict (also written to out/metrics.json)."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        raise HilError("unshare and ip are needed for the private network namespace (scripts/setup.sh)")
    if not (0 < rate <= 10000):
        raise HilError(f"rate must be in (0, 10000] Hz, got {rate}")
    if duration * rate > 59000:
        raise HilError("duration x rate is limited to 59000 ticks (the controller's static table)")
    desc = _description.load(robot_name)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    folder, plant, ctrl, pydir = build(robot_name)
    table, rigid = trajectory_table(robot_name, duration + 0.5, rate, trajectory)
    table.astype("<f8").tofile(out / "trajectory.bin")
    elastic = Robot(desc)
    tau0 = rigid.inverse(table[0, :rigid.n_q], table[0, rigid.n_q:rigid.n_q + rigid.n_v], table[0, rigid.n_q + rigid.n_v:rigid.n_q + rigid.n_v + rigid.n_ae])
    q0 = static_equilibrium(elastic, elastic_state_from_rigid(elastic, table[0, :rigid.n_q]), tau0)
    q0.astype("<f8").tofile(out / "q0.bin")
    sub = substeps_for(elastic, rate)
    kp, kd = GAINS.get(desc.name, (100.0, 2.0))
    cfg = dict(duration=duration, out=str(out.resolve()), logger=str(lcm_root() / "bin" / "lcm-logger"),
               plant=[str(plant), "--rate", str(rate), "--substeps", str(sub), "--watchdog-ms", str(watchdog_ms),
                      "--q0", str((out / "q0.bin").resolve()), "--stats", str((out / "plant_stats.json").resolve())],
               controller=[str(ctrl), "--table", str((out / "trajectory.bin").resolve()), "--dt", str(1.0 / rate),
                           "--kp", str(kp), "--kd", str(kd), "--stats", str((out / "controller_stats.json").resolve())],
               pydir=str(pydir), robot=desc.name, inject=list(inject), channel_command=CHANNEL_COMMAND)
    (out / "hil_config.json").write_text(json.dumps(cfg, indent=1))
    for f in ("run.lcmlog", "plant_stats.json", "controller_stats.json", "namespace_links.txt"):
        (out / f).unlink(missing_ok=True)
    env = dict(os.environ, PYTHONPATH=str(REPO / "tools") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run(["unshare", "--net", "--", sys.executable, "-m", "scdd.hil", "--inner", str(out / "hil_config.json")],
                       capture_output=True, text=True, env=env, timeout=duration + 60)
    if r.returncode != 0:
        raise HilError(f"the loop failed (exit {r.returncode}):\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    metrics = _metrics(out, desc, rate, sub, pydir)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    _plots(out, desc, pydir, table, rate)
    if not quiet:
        print(f"scdd hil {desc.name}: {duration:g} s at {rate:g} Hz ({sub} RK4 substeps per tick), log {out / 'run.lcmlog'}")
        for k in ("ticks", "deadline_misses", "period_jitter_us", "compute_us", "lost_states", "lost_commands",
                  "rejected_commands", "watchdog_trips", "tracking_error_rms"):
            print(f"  {k:20s} {metrics[k]}")
    return metrics


# LCM's default multicast group and port (ttl 0: never routed), with a larger receive buffer so
# that a receiver stalled by the machine (tens of ms are seen here) does not drop the burst
LCM_URL = "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=8388608"


def _inner(cfg_path):
    """Inside the new network namespace: lo up, multicast to lo, start, wait, stop by pid."""
    cfg = json.loads(Path(cfg_path).read_text())
    out = Path(cfg["out"])
    os.environ["LCM_DEFAULT_URL"] = LCM_URL  # (the kernel caps it at net.core.rmem_max)
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    subprocess.run(["ip", "route", "add", "224.0.0.0/4", "dev", "lo"], check=True)
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True, check=True).stdout
    (out / "namespace_links.txt").write_text(links)
    procs, logs = {}, {}
    for name in ("logger", "plant", "controller"):
        logs[name] = open(out / f"{name}.stderr", "w")  # files, never a pipe nobody reads
    procs["logger"] = subprocess.Popen([cfg["logger"], "-f", str(out / "run.lcmlog")],
                                       stdout=logs["logger"], stderr=logs["logger"])
    time.sleep(0.3)
    procs["plant"] = subprocess.Popen(cfg["plant"], stdout=logs["plant"], stderr=logs["plant"])
    procs["controller"] = subprocess.Popen(cfg["controller"], stdout=logs["controller"], stderr=logs["controller"])
    t0 = time.monotonic()
    events = sorted(cfg["inject"], key=lambda e: e[1])
    lc = None
    for kind, at in events:
        time.sleep(max(0.0, at - (time.monotonic() - t0)))
        if kind == "kill_controller":
            procs["controller"].kill()  # by process id, the way a crash looks
            procs["controller"].wait()
        else:
            import lcm

            sys.path.insert(0, cfg["pydir"])
            mod = __import__(f"scdd_msgs.{cfg['robot']}_command", fromlist=["x"])
            msg_cls = getattr(mod, f"{cfg['robot']}_command")
            lc = lc or lcm.LCM()
            if kind == "nan_command":
                m = msg_cls()
                m.seq = 10 ** 12
                m.tau = [float("nan")] * len(m.tau)
                lc.publish(cfg["channel_command"], m.encode())
            elif kind == "garbage":
                lc.publish(cfg["channel_command"], b"\x00garbage, not a command")
    time.sleep(max(0.0, cfg["duration"] - (time.monotonic() - t0)))
    for name in ("controller", "plant"):
        p = procs[name]
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            p.wait(timeout=10)
    time.sleep(0.2)
    procs["logger"].send_signal(signal.SIGINT)
    procs["logger"].wait(timeout=10)
    for f in logs.values():
        f.close()
    failed = [f"{n}: exit {p.returncode}: {(out / f'{n}.stderr').read_text()[-500:]}" for n, p in procs.items()
              if p.returncode not in (0, -signal.SIGKILL, -signal.SIGINT, -signal.SIGTERM)]
    if failed:
        print("\n".join(failed), file=sys.stderr)
        return 1
    return 0


def read_log(path, robot_name, pydir):
    """(states, commands): the messages of a run's log, decoded, in log order."""
    import lcm

    sys.path.insert(0, str(pydir))
    st_cls = getattr(__import__(f"scdd_msgs.{robot_name}_state", fromlist=["x"]), f"{robot_name}_state")
    cm_cls = getattr(__import__(f"scdd_msgs.{robot_name}_command", fromlist=["x"]), f"{robot_name}_command")
    states, commands, bad = [], [], 0
    for ev in lcm.EventLog(str(path), "r"):
        try:
            if ev.channel == CHANNEL_STATE:
                states.append(st_cls.decode(ev.data))
            elif ev.channel == CHANNEL_COMMAND:
                commands.append(cm_cls.decode(ev.data))
        except ValueError:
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
    states, commands, bad = read_log(out / "run.lcmlog", desc.name, pydir)
    cmd_seqs = [c.seq for c in commands if c.seq < 10 ** 11]
    m = dict(robot=desc.name, rate_hz=rate, substeps=sub, ticks=ps["ticks"], deadline_misses=ps["deadline_misses"],
             period_jitter_us=ps["period_jitter_us"], compute_us=ps["compute_us"],
             lost_states=cs.get("lost_states"), lost_commands=ps["lost_commands"],
             rejected_commands=ps["rejected_commands"], decode_errors=ps["decode_errors"],
             watchdog_trips=ps["watchdog_trips"], tracking_error_rms=cs.get("tracking_error_rms"),
             logged_states=len(states), logged_commands=len(commands), logged_undecodable=bad,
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
    k = np.clip(np.round(t * rate).astype(int), 0, len(table) - 1)
    des = table[k, -3:]
    err = np.linalg.norm(tip - des, axis=1)
    fig, axs = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    axs[0].plot(t, err * 1e6)
    axs[0].set_ylabel("tracking error [um]")
    axs[1].plot(t, [s.compute_us for s in states], ".", ms=1)
    axs[1].set_ylabel("compute per tick [us]")
    axs[2].plot(t, [s.status for s in states])
    axs[2].set_ylabel("status bits")
    axs[2].set_xlabel("t [s]")
    axs[0].set_title(f"scdd hil {desc.name}")
    fig.tight_layout()
    fig.savefig(out / "hil.png", dpi=100)
    plt.close(fig)


def log2csv(log, out_csv, robot_name=None):
    """The measured-data CSV from a run's log: t, tau_1..n, q_1..n, x, y[, z], F_1..n."""
    import csv

    log = Path(log)
    cfgp = log.with_name("hil_config.json")
    if robot_name is None:
        if not cfgp.exists():
            raise HilError(f"{log}: no hil_config.json beside it: name the robot (--robot)")
        robot_name = json.loads(cfgp.read_text())["robot"]
    desc = _description.load(robot_name)
    _, _, _, pydir = build(robot_name)
    states, _, _ = read_log(log, desc.name, pydir)
    na = len(desc.idx_a)
    dims = "xyz" if desc.platform is not None or desc.closure.type != "point2d" else "xy"
    with open(out_csv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", *(f"tau_{k + 1}" for k in range(na)), *(f"q_{k + 1}" for k in range(na)), *dims,
                    *(f"F_{k + 1}" for k in range(len(desc.chains)))])
        for s in states:
            w.writerow([repr(s.utime * 1e-6), *(repr(v) for v in s.tau_cmd), *(repr(v) for v in s.q_a),
                        *(repr(v) for v in s.tip[:len(dims)]), *(repr(v) for v in s.arm_force)])
    return len(states)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--inner":
        sys.exit(_inner(sys.argv[2]))
    print("usage: python -m scdd.hil --inner CONFIG (the launcher is `scdd hil`)", file=sys.stderr)
    sys.exit(2)
