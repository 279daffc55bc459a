"""Run a robot's generated C on an emulated Cortex-M4F and measure it: QEMU's mps2-an386 board
(Cortex-M4 with the single-precision FPU, hard float), the startup, linker script and
semihosting layer of target/, no heap, no stdio. A generated driver runs forward (SCDD, L-D'A,
KKT), inverse (17) and RK4 steps on states drawn on the host, prints the results as the bits of
doubles and the instruction count of each function, and the host compares them with its own
double run. Used by the tests and by `scdd embedded --run`.

Instruction counts: with ``-icount shift=0`` QEMU's virtual clock advances 1 ns per executed
instruction, and the mps2 boards clock the CPU (the SysTick's processor clock) at 25 MHz
(SYSCLK_FRQ in QEMU's hw/arm/mps2.c), so one SysTick count is 40 instructions. Every run
calibrates this: it times a loop of known length (target/startup.c, tgt_known_loop), and the
measurement is refused when the two disagree by more than CAL_TOLERANCE (trace_check also
compares it with an instruction trace). The count is of instructions, not cycles: a real
Cortex-M4F takes 1 cycle for most of them and more for loads, taken branches, divisions and
flash wait states, so the microseconds at 168 MHz are a lower estimate. Double precision has no
hardware on this core: it runs in libgcc's soft-float routines, counted instruction by
instruction like the rest."""
from __future__ import annotations

import re
import shutil
import struct
import subprocess
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ..runtime.build import INCLUDE, LIB_SOURCES, STRICT_FLAGS, WARN_FLAGS
from ..errors import TargetError  # noqa: F401 (raised here)
from ..generator import templating
from ..resources import TARGET
from .embedded import CORTEX_M4F

TARGET_DIR = TARGET
TARGET_SOURCES = [TARGET_DIR / "startup.c", TARGET_DIR / "semihost.c"]
LINKER_SCRIPT = TARGET_DIR / "mps2_an386.ld"
MACHINE = "mps2-an386"
TARGET = "QEMU mps2-an386, Cortex-M4F (fpv4-sp-d16, hard float), -O2"
SYSCLK_HZ = 25_000_000  # hw/arm/mps2.c SYSCLK_FRQ: the CPU clock, and the SysTick's with CLKSOURCE = 1
ICOUNT_SHIFT = 0  # 2^0 ns of virtual time per instruction
INSNS_PER_TICK = 1e9 / SYSCLK_HZ / 2 ** ICOUNT_SHIFT
CLOCK_ESTIMATE_MHZ = 168  # an STM32F4-class Cortex-M4F
CAL_TOLERANCE = 0.02
CAL_LOOPS = (100_000, 1_000_000)  # iterations of the known loop (2 n + 1 instructions)
METHODS = {"scdd": 0, "lda": 2, "kkt": 3}
INVERSE_FORM = 17
# heap, stdio and process-exit symbols that must not reach the linked program
HEAP = re.compile(r"^(malloc|calloc|realloc|free|_malloc_r|_free_r|_sbrk|_sbrk_r|sbrk|printf|_printf_r|puts|"
                  r"fwrite|exit|abort|_exit)$")
# Debian packages of the tools (gcc-arm-none-eabi brings binutils-arm-none-eabi)
PACKAGES = {"qemu-system-arm": "qemu-system-arm", "arm-none-eabi-gcc": "gcc-arm-none-eabi",
            "arm-none-eabi-size": "gcc-arm-none-eabi", "arm-none-eabi-nm": "gcc-arm-none-eabi"}


def _install_hint(pkgs):
    pkgs = sorted(set(pkgs))
    return f"install the Debian package{'s' if len(pkgs) > 1 else ''} {', '.join(pkgs)} " \
           f"(apt-get install {' '.join(pkgs)})"


def check_tools():
    """Raise TargetError naming what to install when a tool, newlib or the board is missing."""
    missing = [t for t in PACKAGES if shutil.which(t) is None]
    if missing:
        raise TargetError(f"missing {', '.join(missing)}: {_install_hint(PACKAGES[t] for t in missing)}")
    r = subprocess.run(["arm-none-eabi-gcc", *CORTEX_M4F, "-print-file-name=libm.a"], capture_output=True,
                       text=True)
    if r.returncode != 0 or not Path(r.stdout.strip()).is_absolute():
        raise TargetError("newlib for arm-none-eabi (libm.a, libc.a) not found: "
                          + _install_hint(["libnewlib-arm-none-eabi"]))
    r = subprocess.run(["qemu-system-arm", "-M", "help"], capture_output=True, text=True, stdin=subprocess.DEVNULL)
    if MACHINE not in r.stdout:
        raise TargetError(f"qemu-system-arm has no {MACHINE} board (QEMU 6.1 or newer models it): "
                          + _install_hint(["qemu-system-arm"]))


def _cc(src: Path, obj: Path, flags):
    r = subprocess.run(["arm-none-eabi-gcc", *flags, "-c", str(src), "-o", str(obj)], capture_output=True, text=True)
    if r.returncode != 0:
        raise TargetError(f"arm-none-eabi-gcc failed on {src.name}:\n{r.stderr[-3000:]}")
    return obj


def build_elf(gen_dir, driver_c, out_dir, use_float=False, stack_size=None) -> Path:
    """Compile lib/*.c, the generated folder, the driver and the startup for the Cortex-M4F and
    link them with the board's linker script. Returns the ELF; the objects of lib/ and the
    generated folder stay in ``out_dir/code`` (their size is the robot's code size). With
    ``gen_dir`` None: the driver and the startup alone (no scdd code)."""
    driver_c, out = Path(driver_c), Path(out_dir)
    (out / "code").mkdir(parents=True, exist_ok=True)
    flags = [*CORTEX_M4F, "-O2", *WARN_FLAGS, f"-I{INCLUDE}", f"-I{TARGET_DIR}"]
    if gen_dir is not None:
        flags.append(f"-I{gen_dir}")
    if use_float:
        flags += ["-DSCDD_USE_FLOAT", "-Wdouble-promotion"]
    code = [] if gen_dir is None else LIB_SOURCES + sorted(Path(gen_dir).glob("*.c"))
    jobs = [(s, out / "code" / (s.stem + ".o")) for s in code]
    jobs += [(s, out / (s.stem + ".o")) for s in TARGET_SOURCES + [driver_c]]
    # the core and the generated code under the strict warnings, the driver and startup under the basic ones
    strict = [f for f in flags if f not in WARN_FLAGS] + STRICT_FLAGS
    n_code = len(code)
    with ThreadPoolExecutor() as ex:
        objs = list(ex.map(lambda ij: _cc(ij[1][0], ij[1][1], strict if ij[0] < n_code else flags), enumerate(jobs)))
    elf = out / (driver_c.stem + ".elf")
    link = ["arm-none-eabi-gcc", *CORTEX_M4F, "-nostartfiles", "-T", str(LINKER_SCRIPT), "-Wl,--gc-sections",
            f"-Wl,-Map={out / (driver_c.stem + '.map')}"]
    if stack_size:
        link.append(f"-Wl,--defsym=MAIN_STACK_SIZE={int(stack_size)}")
    r = subprocess.run([*link, *map(str, objs), "-lm", "-lc", "-lgcc", "-o", str(elf)], capture_output=True, text=True)
    if r.returncode != 0:
        raise TargetError(f"linking {elf.name} for {MACHINE} failed:\n{r.stderr[-3000:]}")
    r = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True)
    bad = sorted({ln.split()[-1] for ln in r.stdout.splitlines() if HEAP.match(ln.split()[-1])})
    if bad:
        raise TargetError(f"{elf.name} links heap or stdio code: {', '.join(bad)}")
    return elf


def code_objects(elf: Path):
    return sorted((elf.parent / "code").glob("*.o"))


def qemu_command(elf, extra=()):
    """The emulator's command line: no display, monitor or serial port; the semihosting console
    on stdout; virtual time from the instruction count."""
    return ["qemu-system-arm", "-M", MACHINE, "-display", "none", "-monitor", "none", "-serial", "none",
            "-chardev", "stdio,id=semihosting,signal=off",
            "-semihosting-config", "enable=on,target=native,chardev=semihosting",
            "-icount", f"shift={ICOUNT_SHIFT}", *extra, "-kernel", str(elf)]


def run_in_group(cmd, timeout_s):
    """subprocess.run(cmd, capture_output, text, timeout) with the command in its own process group
    (session), and on a timeout or an interrupt the whole group killed: a ``qemu-system-arm`` that is
    a wrapper script (a distribution's, a user's) would otherwise leave the emulator it started
    running after only the wrapper was killed. Raises subprocess.TimeoutExpired with the output so far."""
    p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        out, err = p.communicate(timeout=timeout_s)
    except BaseException as e:  # the timeout, KeyboardInterrupt, SIGTERM turned into an exception
        _kill_group(p.pid)
        out, err = p.communicate()
        if isinstance(e, subprocess.TimeoutExpired):
            raise subprocess.TimeoutExpired(cmd, timeout_s, output=out, stderr=err) from None
        raise
    # the leader exited by itself: a child it left behind in its group goes too
    _kill_group(p.pid)
    return subprocess.CompletedProcess(cmd, p.returncode, out, err)


def _kill_group(pgid):
    import os
    import signal

    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def run_elf(elf, timeout_s=30.0, extra=()):
    """Run an ELF on the emulated board; the semihosting output as a list of lines. Raises
    TargetError on a timeout, a fault report or a nonzero exit status."""
    elf = Path(elf)
    cmd = qemu_command(elf, extra)
    try:
        r = run_in_group(cmd, timeout_s)
    except subprocess.TimeoutExpired as e:
        out = e.stdout.decode(errors="replace") if isinstance(e.stdout, bytes) else (e.stdout or "")
        tail = " | ".join(out.strip().splitlines()[-3:]) or "no output"
        raise TargetError(f"{elf.name} did not finish within {timeout_s:g} s on {MACHINE} (hang or fault loop, "
                          f"or a limit too short for this robot: scdd embedded --timeout); last output: {tail}") from None
    lines = r.stdout.splitlines()
    faults = [ln for ln in lines if ln.startswith("FAULT")]
    if faults:
        raise TargetError(f"{elf.name} faulted on {MACHINE}: {faults[0]}")
    errs = [ln for ln in lines if ln.startswith("ERR")]
    if errs:
        raise TargetError(f"{elf.name}: a function returned an error on {MACHINE}: {errs[0]}")
    if r.returncode != 0:
        tail = " | ".join(lines[-3:] + r.stderr.strip().splitlines()[-3:]) or "no output"
        raise TargetError(f"{elf.name} exited with status {r.returncode} on {MACHINE}: {tail}")
    return lines


# ---- the driver ----
def _lit(x):
    return f"SCDD_C({float(x):.17g})"


def _tables(states, U, which):
    """The states' tables for target_tables.c.j2: (name, size macro, rows as C initializers)."""
    sizes = {"Q": ("q", "NQ"), "QD": ("qd", "NT"), "TAU": ("tau", "NAE"), "QDD_AE": ("qdd_ae", "NAE")}
    return [(name, f"{U}_{sizes[name][1]}", ["{" + ", ".join(_lit(v) for v in st[sizes[name][0]]) + "}" for st in states])
            for name in which]


def driver_source(desc, states, h, n_steps, reps=2) -> str:
    """C of the measuring driver (target_driver.c.j2): the states as literals (each precision rounds
    them itself), results as the bits of doubles, instruction counts as SysTick counts, stack bytes
    measured."""
    P, U = desc.name, desc.name.upper()
    return templating.render("target_driver.c.j2", dict(
        P=P, U=U, ns=len(states), reps=int(reps), n_steps=int(n_steps), H=_lit(h), cal_loops=CAL_LOOPS,
        methods=list(METHODS.items()), inverse_form=INVERSE_FORM,
        tables=_tables(states, U, ("Q", "QD", "TAU", "QDD_AE"))))


def _bits(h):
    return struct.unpack("<d", bytes.fromhex(h)[::-1])[0]


def parse_output(lines):
    """{'results': {tag: {state: array}}, 'timing': {tag: (ticks, calls, stack)}, 'cal': (...),
    'stack': (high water, size), 'real': 'float' | 'double'}."""
    out = dict(results={}, timing={}, cal=None, stack=None, real=None)
    done = False
    for ln in lines:
        f = ln.split()
        if not f:
            continue
        if f[0] == "BEGIN":
            out["real"] = f[2]
        elif f[0] == "R":
            out["results"].setdefault(f[1], {})[int(f[2])] = np.array([_bits(x) for x in f[3:]])
        elif f[0] == "T":
            out["timing"][f[1]] = (int(f[2]), int(f[3]), int(f[4]))
        elif f[0] == "C":
            out["cal"] = tuple(int(x) for x in f[1:4])
        elif f[0] == "S":
            out["stack"] = (int(f[1]), int(f[2]))
        elif f[0] == "DONE":
            done = True
    if not done or out["cal"] is None:
        raise TargetError("the target output is incomplete (no DONE line): " + " | ".join(lines[-3:]))
    return out


def calibration(cal) -> dict:
    """Check the tick-to-instruction conversion against the known loop; TargetError when off."""
    overhead, c1, c2 = cal
    n1, n2 = CAL_LOOPS
    known = 2 * n2 + 1
    measured = (c2 - overhead) * INSNS_PER_TICK
    slope = (c2 - c1) * INSNS_PER_TICK / (2 * (n2 - n1))
    err = measured / known - 1
    res = dict(method=f"-icount shift={ICOUNT_SHIFT} (1 instruction = {2 ** ICOUNT_SHIFT} ns), SysTick on the "
               f"{SYSCLK_HZ / 1e6:g} MHz CPU clock: {INSNS_PER_TICK:g} instructions per count; a loop of "
               f"2 n + 1 instructions timed for n = {n1} and {n2}",
               instructions_per_tick=INSNS_PER_TICK, known_instructions=known, measured_instructions=measured,
               relative_error=err, slope_relative_error=slope - 1,
               timer_overhead_instructions=overhead * INSNS_PER_TICK, tolerance=CAL_TOLERANCE)
    if abs(err) > CAL_TOLERANCE or abs(slope - 1) > CAL_TOLERANCE:
        raise TargetError(f"instruction-count calibration failed: the known loop of {known} instructions "
                          f"measured {measured:.0f} ({err:+.2%}, slope {slope - 1:+.2%}; tolerance "
                          f"{CAL_TOLERANCE:.0%}); the conversion assumes 2^{ICOUNT_SHIFT} ns per instruction and "
                          f"a {SYSCLK_HZ / 1e6:g} MHz SysTick clock on {MACHINE}: has this emulator another clock?")
    return res


def _symbol(elf, name):
    r = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True)
    for ln in r.stdout.splitlines():
        f = ln.split()
        if len(f) == 3 and f[2] == name:
            return int(f[0], 16) & ~1
    raise TargetError(f"{name} not found in {Path(elf).name}")


def trace_check(work_dir, timeout_s=60.0) -> dict:
    """The instruction count checked against an instruction trace (one instruction per
    translation block, every block logged): the traced instructions between the two timer
    reads of target/trace_check.c against the SysTick count times INSNS_PER_TICK. They agree
    to the timer's resolution when the conversion is right."""
    work = Path(work_dir)
    elf = build_elf(None, TARGET_DIR / "trace_check.c", work, use_float=False)
    log = work / "exec.log"
    lines = None
    for single in (["-accel", "tcg,one-insn-per-tb=on"], ["-singlestep"]):  # QEMU >= 8.1, then older
        try:
            lines = run_elf(elf, timeout_s, extra=[*single, "-d", "exec,nochain", "-D", str(log)])
            break
        except TargetError as e:
            if "one-insn-per-tb" not in str(e):
                raise
    x = next(ln.split() for ln in lines if ln.startswith("X "))
    timer = (int(x[2]) - int(x[1])) * INSNS_PER_TICK
    entry = _symbol(elf, "tgt_ticks")
    pcs = re.compile(r"^Trace \d+: 0x[0-9a-f]+ \[[0-9a-f]+/([0-9a-f]+)/")
    calls, n = [], 0
    with open(log) as f:
        for ln in f:
            m = pcs.match(ln)
            if not m:
                continue
            if int(m.group(1), 16) == entry:
                calls.append(n)
            n += 1
    log.unlink()
    if len(calls) < 2:
        raise TargetError(f"the instruction trace shows {len(calls)} calls of tgt_ticks, not 2")
    traced = calls[1] - calls[0]
    return dict(traced_instructions=traced, timer_instructions=timer, difference=timer - traced,
                resolution=INSNS_PER_TICK)


# ---- states and the host reference ----
def host_robot(desc):
    from ..runtime.robot import Robot

    return Robot(desc)


def draw_states(robot, n=3, seed=0, spread=1.0):
    """Consistent states near home (random actuated coordinates, spring deflections and
    velocities, dependent coordinates by the closure), random drive inputs, and for the inverse
    the independent accelerations that SCDD gives for them."""
    from ..runtime.robot import StatusError

    rng = np.random.default_rng(seed)
    robot.reset()
    pos = [list(robot.idx_ae).index(g) for g in robot.idx_a]
    states = []
    for _ in range(100 * n):
        if len(states) == n:
            break
        q_ae = robot.home[robot.idx_ae].copy()
        qd_ae = np.zeros(robot.n_ae)
        for k, g in enumerate(robot.idx_ae):
            j = robot.desc.joints[g]
            lin = j.type == "prismatic"
            if j.role == "elastic":
                q_ae[k] = rng.uniform(-1, 1) * (2e-5 if lin else 2e-4)
                qd_ae[k] = rng.uniform(-1, 1) * (0.02 if lin else 0.2)
            else:
                q_ae[k] += rng.uniform(-1, 1) * spread * (0.02 if lin else 0.1)
                qd_ae[k] = rng.uniform(-1, 1) * (0.1 if lin else 1.0)
        try:
            q, qd = robot.assemble(q_ae, qd_ae)
        except StatusError:
            continue
        tau = np.zeros(robot.n_ae)
        tau[pos] = rng.uniform(-2, 2, len(pos))
        qdd = robot.forward(q, qd, tau, method="scdd")
        states.append(dict(q=np.array(q, float), qd=np.array(qd, float), tau=tau,
                           qdd_ae=np.array(qdd, float)[robot.idx_ae]))
    if len(states) < n:
        raise TargetError(f"no {n} consistent random states of {robot.desc.name} found near its home pose")
    return states


def host_reference(robot, states, h, n_steps):
    """The host's double results, tagged as the driver tags them."""
    robot.reset()
    ref = {f"forward_{m}": {s: robot.forward(st["q"], st["qd"], st["tau"], method=m) for s, st in enumerate(states)}
           for m in METHODS}
    ref["inverse"] = {s: robot.inverse(st["q"], st["qd"], st["qdd_ae"], form=INVERSE_FORM)
                      for s, st in enumerate(states)}
    robot.set_baumgarte(("default", h))
    _, Q, QD = robot.simulate(states[0]["q"], states[0]["qd"], states[0]["tau"], h, n_steps, method="scdd",
                              integrator="rk4")
    robot.reset()
    ref["step_q"], ref["step_qd"] = {0: Q[-1]}, {0: QD[-1]}
    return ref


def rel_error(x, ref):
    x, ref = np.asarray(x, float), np.asarray(ref, float)
    scale = np.max(np.abs(ref))
    return float(np.max(np.abs(x - ref)) / (scale if scale > 0 else 1.0))


def _max_err(res, ref, tags):
    errs = [rel_error(res[t][s], ref[t][s]) for t in tags for s in ref[t]]
    return max(errs)


def default_step(desc):
    from .reproduce import MOVES

    return MOVES.get(desc.name, {}).get("h", 1e-5)


def run_robot(desc, states=None, h=None, n_steps=10, timeout_s=120.0, work_dir=None, reals=("double", "float"),
              n_states=3, seed=0, gen_dir=None):
    """Generate, build and run the measuring driver of a robot in each precision; compare with
    the host's double run. ``states``: dicts of q, qd, tau (n_ae) and qdd_ae (the inverse's
    input); default: ``n_states`` drawn by draw_states. Forward and inverse run with Baumgarte
    off (as from Python), the ``n_steps`` RK4 steps with the default gains of ``h``. Returns
    {real: {'cases': [...], 'code': {...}, 'calibration': {...}, 'stack_high_water': ..., ...}}."""
    from ..generator import codegen
    from . import embedded

    robot = host_robot(desc)
    h = h or default_step(desc)
    if states is None:
        states = draw_states(robot, n_states, seed)
    ref = host_reference(robot, states, h, n_steps)
    tmp = None
    if work_dir is None:
        tmp = tempfile.TemporaryDirectory()
        work_dir = tmp.name
    work = Path(work_dir)
    try:
        if gen_dir is None:
            gen_dir = work / "gen"
            codegen.generate(desc, gen_dir)
        drv = work / f"{desc.name}_target.c"
        drv.write_text(driver_source(desc, states, h, n_steps))
        res = {}
        for real in reals:
            elf = build_elf(gen_dir, drv, work / real, use_float=real == "float")
            out = parse_output(run_elf(elf, timeout_s))
            cal = calibration(out["cal"])
            code = embedded.code_size(code_objects(elf), "arm-none-eabi-size")
            cases = []
            groups = [("forward", m, [f"forward_{m}"], f"forward_{m}") for m in METHODS]
            groups += [("inverse", f"form {INVERSE_FORM}", ["inverse"], "inverse"),
                       ("step", "rk4 scdd", ["step_q", "step_qd"], "step")]
            for fn, method, tags, ttag in groups:
                ticks, calls, stack = out["timing"][ttag]
                insns = ticks * INSNS_PER_TICK / calls
                cases.append(dict(real=real, function=fn, method=method,
                                  max_rel_error_vs_host_double=_max_err(out["results"], ref, tags),
                                  instructions_per_call=round(insns),
                                  us_at_168mhz_estimate=round(insns / CLOCK_ESTIMATE_MHZ, 2),
                                  code_bytes=code["text"], stack_bytes=stack))
            res[real] = dict(cases=cases, code=code, calibration=cal, stack_high_water=out["stack"][0],
                             stack_size=out["stack"][1], h=h, n_steps=n_steps, n_states=len(states))
            if tmp is None:
                res[real]["elf"] = str(elf)
        return res
    finally:
        if tmp is not None:
            tmp.cleanup()


PROFILED = ("forward", "step")  # float, by profile(): where the instructions go, the floating-point floor


def report(desc, h=None, n_steps=10, timeout_s=120.0, work_dir=None, static=None, trace=True,
           profiles=PROFILED) -> dict:
    """The JSON figures of a robot on the emulated Cortex-M4F: one case per precision and
    function, the calibration (and, with ``trace``, its check against an instruction trace).
    ``static``: the figures of embedded.report (computed when True), whose worst-stack estimate
    each case carries beside the measured stack."""
    from . import embedded

    tmp = None
    if work_dir is None:
        tmp = tempfile.TemporaryDirectory()
        work_dir = tmp.name
    try:
        res = run_robot(desc, h=h, n_steps=n_steps, timeout_s=timeout_s, work_dir=work_dir)
        tr = trace_check(Path(work_dir) / "trace", timeout_s) if trace else None
        prof = {w: profile(desc, w, "float", calls=1, h=h, work_dir=Path(work_dir) / f"profile_{w}",
                           timeout_s=timeout_s, gen_dir=Path(work_dir) / "gen") for w in profiles}
    finally:
        if tmp is not None:
            tmp.cleanup()
    st = embedded.report(desc) if static is True else static
    cases = []
    for real, r in res.items():
        for c in r["cases"]:
            if st:
                c["static_stack_bytes"] = st[real]["stack"][c["function"]]
            cases.append(c)
    first = next(iter(res.values()))
    cal = {real: r["calibration"] for real, r in res.items()}
    if tr is not None:
        cal["trace_check"] = tr
    return {"target": TARGET, "clock_estimate_mhz": CLOCK_ESTIMATE_MHZ, "robot": desc.name,
            "h": first["h"], "n_steps": first["n_steps"], "n_states": first["n_states"], "cases": cases,
            "calibration": cal, "profile": prof,
            "memory": {real: dict(code=r["code"], stack_high_water=r["stack_high_water"], stack_size=r["stack_size"])
                       for real, r in res.items()}}


# ---- where the instructions go: an instruction trace of one function's calls ----
PROFILE_CALLS = {
    "forward": "{P}_forward(&p, &o_off, SCDD_METHOD_SCDD, Q[s], QD[s], TAU[s], out, &d)",
    "step": "{P}_step(&p, &o_h, SCDD_METHOD_SCDD, SCDD_INTEGRATOR_RK4, H, TAU[0], TAU[0], sq, sqd, &d)",
}
# Cortex-M4F floating-point instructions by what they compute (VFPv4-SP, f32); a fused or
# chained multiply-add (vfma, vfms, vfnma, vfnms, vmla, vmls, vnmla, vnmls) is one multiply and one add
FP_CLASS = {"vadd": "add", "vsub": "add", "vmul": "mul", "vnmul": "mul", "vdiv": "div", "vsqrt": "sqrt",
            "vfma": "fma", "vfms": "fma", "vfnma": "fma", "vfnms": "fma", "vmla": "fma", "vmls": "fma",
            "vnmla": "fma", "vnmls": "fma"}
LIBM_CALLS = ("sinf", "cosf", "sincosf", "sqrtf", "sin", "cos", "sincos", "sqrt")


def profile_source(desc, states, h, what, calls) -> str:
    """A driver (target_profile.c.j2) that makes ``calls`` calls of one function (PROFILE_CALLS)
    between two reads of the timer, for an instruction trace of exactly those calls."""
    P, U = desc.name, desc.name.upper()
    return templating.render("target_profile.c.j2", dict(
        P=P, U=U, ns=len(states), H=_lit(h), what=what, calls=int(calls), call=PROFILE_CALLS[what].format(P=P),
        tables=_tables(states, U, ("Q", "QD", "TAU"))))


def _functions(elf):
    """Sorted (start, end, name) of the ELF's function symbols."""
    r = subprocess.run(["arm-none-eabi-nm", "-n", "-S", "--defined-only", str(elf)], capture_output=True, text=True,
                       check=True)
    out = []
    for ln in r.stdout.splitlines():
        f = ln.split()
        if len(f) == 4 and f[2] in "tTwW":
            a = int(f[0], 16) & ~1
            out.append((a, a + int(f[1], 16), f[3]))
    return out


def _mnemonics(elf):
    """{address: mnemonic} of the ELF's code (arm-none-eabi-objdump -d)."""
    r = subprocess.run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", str(elf)], capture_output=True,
                       text=True, check=True)
    pat = re.compile(r"^\s*([0-9a-f]+):\s+(\S+)")
    out = {}
    for ln in r.stdout.splitlines():
        m = pat.match(ln)
        if m:
            out[int(m.group(1), 16)] = m.group(2)
    return out


def _run_traced(elf, timeout_s, log):
    """Run the ELF with one instruction per translation block, every block logged into ``log``
    (QEMU >= 8.1's option, then the older -singlestep); its output lines."""
    for single in (["-accel", "tcg,one-insn-per-tb=on"], ["-singlestep"]):
        try:
            return run_elf(elf, timeout_s, extra=[*single, "-d", "exec,nochain", "-D", str(log)])
        except TargetError as e:
            if "one-insn-per-tb" not in str(e):
                raise
    return None


def _attribute_trace(elf, log, per_pc=False):
    """The instructions of the trace ``log`` between the two calls of tgt_ticks: (their number,
    per function, per floating-point class (FP_CLASS), calls of libm's functions at their entry,
    per address when ``per_pc``)."""
    from bisect import bisect_right

    funcs = _functions(elf)
    starts = [f[0] for f in funcs]
    mn = _mnemonics(elf)
    entry = _symbol(elf, "tgt_ticks")
    libm = {n: a for a, _, n in funcs if n in LIBM_CALLS}
    pcs = re.compile(r"^Trace \d+: 0x[0-9a-f]+ \[[0-9a-f]+/([0-9a-f]+)/")
    by_fn, fp, lcalls, by_pc = {}, {}, {}, {}
    inside, n = 0, 0
    with open(log) as f:
        for ln in f:
            m = pcs.match(ln)
            if not m:
                continue
            pc = int(m.group(1), 16)
            if pc == entry:
                inside += 1
                if inside == 2:
                    break
                continue
            if inside != 1:
                continue
            n += 1
            if per_pc:
                by_pc[pc] = by_pc.get(pc, 0) + 1
            i = bisect_right(starts, pc) - 1
            name = funcs[i][2] if i >= 0 and pc < funcs[i][1] else "?"
            by_fn[name] = by_fn.get(name, 0) + 1
            op = mn.get(pc, "?").split(".")[0]
            if op in FP_CLASS:
                fp[FP_CLASS[op]] = fp.get(FP_CLASS[op], 0) + 1
            if name in libm and pc == libm[name]:
                lcalls[name] = lcalls.get(name, 0) + 1
    return n, by_fn, fp, lcalls, by_pc


def profile(desc, what="step", real="float", calls=3, states=None, h=None, work_dir=None, timeout_s=120.0,
            gen_dir=None, per_pc=False) -> dict:
    """Where the instructions of ``calls`` calls of ``what`` (forward by SCDD, or one RK4 step)
    go on the emulated Cortex-M4F: an instruction trace (one instruction per translation block)
    between two timer reads, each executed instruction attributed to its function (self counts)
    and classified by opcode (FP_CLASS: the floating-point work as executed), with the calls of
    libm's functions counted at their entry. Returns {'instructions_per_call', 'timer_per_call',
    'functions': {name: per call}, 'fp': {class: per call}, 'flops_per_call', 'libm_calls': {...}}."""
    from ..generator import codegen

    robot = host_robot(desc)
    h = h or default_step(desc)
    if states is None:
        states = draw_states(robot, 3, 0)
    tmp = None
    if work_dir is None:
        tmp = tempfile.TemporaryDirectory()
        work_dir = tmp.name
    work = Path(work_dir)
    try:
        if gen_dir is None:
            gen_dir = work / "gen"
            codegen.generate(desc, gen_dir)
        work.mkdir(parents=True, exist_ok=True)
        drv = work / f"{desc.name}_profile_{what}.c"
        drv.write_text(profile_source(desc, states, h, what, calls))
        elf = build_elf(gen_dir, drv, work / f"profile_{real}", use_float=real == "float")
        log = work / "exec.log"
        lines = _run_traced(elf, timeout_s, log)
        x = next(ln.split() for ln in lines if ln.startswith("X "))
        if int(x[3]):
            raise TargetError(f"{what} returned an error during the profile run")
        timer = (int(x[2]) - int(x[1])) * INSNS_PER_TICK
        n, by_fn, fp, lcalls, by_pc = _attribute_trace(elf, log, per_pc)
        log.unlink()
        # tgt_ticks's own instructions of the first read are inside; they are a few dozen
        fn = {k: v / calls for k, v in sorted(by_fn.items(), key=lambda kv: -kv[1]) if k != "tgt_ticks"}
        flops = sum(v * (2 if k == "fma" else 1) for k, v in fp.items())
        return dict(robot=desc.name, function=what, real=real, calls=calls, instructions_per_call=n / calls,
                    timer_per_call=timer / calls, functions=fn, fp={k: v / calls for k, v in fp.items()},
                    flops_per_call=flops / calls, libm_calls={k: v / calls for k, v in lcalls.items()},
                    instructions_per_flop=n / flops if flops else None,
                    **(dict(per_pc=by_pc, elf=str(elf)) if per_pc else {}))
    finally:
        if tmp is not None:
            tmp.cleanup()
