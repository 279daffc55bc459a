"""Reliability: the C under AddressSanitizer + UndefinedBehaviorSanitizer, fuzzing of the
description parser and generator, of the loop's message decoding and of the generated entry
points, and long runs.

`scdd fuzz` (short: the test suite's budget; `--long`: the separate long run) and `scdd longrun`
call into this module; pytests/test_reliability.py runs the short forms."""
from __future__ import annotations

import json
import os
import random
import re
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

from ..errors import SanitizerFailure  # noqa: F401 (raised here)
from ..generator import codegen
from ..model import description as _description
from ..runtime.build import INCLUDE, LIB_SOURCES, WARN_FLAGS
from ..resources import C_TESTS, FIRMWARE_SIM, FUZZ

SAN = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g", "-O1"]
ROBOTS = ("five_bar", "triglide", "hexa")
# the generated code and the core never touch the heap: leaks would be ours; LCM's are not
SAN_ENV = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=1", "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}


def _say(msg):
    """A progress line of long work: to stderr, so that stdout keeps the results."""
    print(f"scdd: {msg}", file=sys.stderr, flush=True)


def _cc(srcs, exe, includes=(), defines=(), libs=(), flags=()):
    cmd = [os.environ.get("CC", "cc"), *WARN_FLAGS, *SAN, *flags, f"-I{INCLUDE}", *(f"-I{i}" for i in includes),
           *(f"-D{d}" for d in defines), *map(str, srcs), "-o", str(exe), *libs, "-lm"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SanitizerFailure(f"sanitizer build of {exe.name} failed:\n{r.stderr[-3000:]}")
    return exe


def _robot_defines(name):
    return [f'ROBOT_HEADER="{name}.h"', f"ROBOT_PREFIX={name}", f"ROBOT_UPPER={name.upper()}"]


def build_robot_tools(name, folder: Path):
    """(consistency test, dynamics fuzzer) of a robot, both with the sanitizers."""
    desc = _description.load(name)
    gen = folder / f"gen_{name}"
    codegen.generate(desc, gen)
    srcs = sorted(gen.glob("*.c")) + LIB_SOURCES
    cons = _cc([codegen.TEMPLATE_DIR / "consistency.c", *srcs], folder / f"consistency_{name}", [gen],
               _robot_defines(name))
    fz = _cc([FUZZ / "fuzz_dynamics.c", *srcs], folder / f"fuzz_dynamics_{name}", [gen], _robot_defines(name))
    return cons, fz


def build_message_fuzzer(name, folder: Path):
    from ..loop import hil

    out, _, _, _ = hil.build(name)
    msg = out / "msg"  # the build keeps the message sources beside the programs
    if not msg.is_dir():
        raise SanitizerFailure(f"no message sources in {out}")
    root = hil.lcm_root()
    srcs = [FUZZ / "fuzz_messages.c", *sorted(msg.glob("*.c"))]
    m = f"scdd_msgs_{name}"
    return _cc(srcs, folder / f"fuzz_messages_{name}", [msg, FIRMWARE_SIM, root / "include"],
               [f'HIL_HEADER="{name}_hil.h"', f"MSG_PREFIX={m}", f'MSG_STATE_HEADER="{m}_state.h"',
                f'MSG_COMMAND_HEADER="{m}_command.h"'],
               [f"-L{root / 'lib'}", "-llcm", f"-Wl,-rpath,{root / 'lib'}"], flags=["-Wno-unused-function"])


def run_checked(cmd, what, env_extra=None, timeout=3600):
    env = dict(os.environ, **SAN_ENV, **(env_extra or {}))
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=env, timeout=timeout)
    if r.returncode != 0:
        raise SanitizerFailure(f"{what}: exit {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}")
    return r.stdout


# ---- the description parser and generator --------------------------------------------------------

def _mutations(rng: random.Random, data):
    """One random change of a parsed TOML document (in place): delete, retype or perturb a value,
    add an unknown key, shorten or lengthen a list, duplicate a table."""
    paths = []

    def walk(x, path):
        if isinstance(x, dict):
            for k, v in x.items():
                paths.append((x, k))
                walk(v, path + [k])
        elif isinstance(x, list):
            for i, v in enumerate(x):
                paths.append((x, i))
                walk(v, path + [i])

    walk(data, [])
    holder, key = rng.choice(paths)
    v = holder[key]
    op = rng.randrange(9)
    if op == 0 and isinstance(holder, dict):
        del holder[key]
    elif op == 1:
        holder[key] = rng.choice(["text", True, [], {}, [1, 2], -1, 0, 1e308, float("nan"), float("inf")])
    elif op == 2 and isinstance(v, (int, float)) and not isinstance(v, bool):
        holder[key] = v * rng.choice([-1, 0, 1e-12, 1e12, 1.0001]) + rng.choice([0, 1e-9, -1])
    elif op == 3 and isinstance(holder, dict):
        holder["unknown_" + str(rng.randrange(100))] = 1
    elif op == 4 and isinstance(v, list) and v:
        holder[key] = v[:-1] if rng.random() < 0.5 else v + [v[-1]]
    elif op == 5 and isinstance(v, str):
        holder[key] = rng.choice(["", "x y", "1abc", v + "_" + v, "ü"])
    elif op == 6 and isinstance(v, list) and v and isinstance(v[0], dict):
        v.append(json.loads(json.dumps(v[0])))
    elif op == 7 and isinstance(v, (int, float)) and not isinstance(v, bool):
        holder[key] = -abs(v) - 1.0
    else:
        if isinstance(v, list) and len(v) > 1:
            rng.shuffle(v)


def fuzz_descriptions(n=300, seed=1, compile_every=25, quiet=True):
    """Mutated reference descriptions (several changes each) and raw byte mutations of their text:
    every one must load as a valid description or raise DescriptionError (a message with file and
    field), never another exception; every compile_every-th valid one is generated and compiled
    with the warning flags. Returns counts."""
    import tomli_w

    rng = random.Random(seed)
    texts = {r: _description.resolve(r).read_text() for r in ROBOTS}
    stats = dict(inputs=0, valid=0, rejected=0, compiled=0, toml_errors=0)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for i in range(n):
            name = rng.choice(ROBOTS)
            path = tmp / f"m{i}.toml"
            if rng.random() < 0.25:  # raw text mutation: bytes replaced, deleted or duplicated
                t = bytearray(texts[name].encode())
                for _ in range(rng.randrange(1, 6)):
                    k = rng.randrange(len(t))
                    op = rng.randrange(3)
                    if op == 0:
                        t[k] = rng.randrange(256)
                    elif op == 1:
                        del t[k:k + rng.randrange(1, 20)]
                    else:
                        t[k:k] = t[k:k + rng.randrange(1, 20)]
                path.write_bytes(bytes(t))
            else:
                data = tomllib.loads(texts[name])
                for _ in range(rng.randrange(1, 4)):
                    _mutations(rng, data)
                try:
                    path.write_text(tomli_w.dumps(data, multiline_strings=False))
                except (TypeError, ValueError):  # a NaN key or such that TOML cannot hold
                    continue
            stats["inputs"] += 1
            try:
                desc = _description.load(str(path))
            except _description.DescriptionError as e:
                msg = str(e)
                if not msg.startswith(f"{path}: "):
                    raise SanitizerFailure(f"description error without the file name: {msg}") from None
                stats["toml_errors" if "not valid TOML" in msg else "rejected"] += 1
                continue
            except Exception as e:  # noqa: BLE001 - exactly what the fuzzer looks for
                raise SanitizerFailure(f"{path} ({name}, seed {seed}, input {i}): internal error "
                                       f"{type(e).__name__}: {e}\n{path.read_bytes()[:3000].decode(errors='replace')}") from e
            stats["valid"] += 1
            if stats["valid"] % compile_every == 1:
                gen = tmp / f"g{i}"
                try:
                    codegen.generate(desc, gen)
                except Exception as e:  # noqa: BLE001
                    raise SanitizerFailure(f"{path}: the generator failed on a valid description: {e}") from e
                srcs = sorted(gen.glob("*.c")) + LIB_SOURCES
                r = subprocess.run(["cc", *WARN_FLAGS, "-O0", "-c", f"-I{INCLUDE}", f"-I{gen}", *map(str, srcs)],
                                   capture_output=True, text=True, cwd=gen)
                if r.returncode != 0:
                    raise SanitizerFailure(f"{path}: the generated code does not compile:\n{r.stderr[-3000:]}")
                stats["compiled"] += 1
            if not quiet and i % 100 == 0:
                _say(f"fuzz: descriptions: {i} of {n}")
    return stats


def _parse_counts(text):
    return {k: int(v) for k, v in re.findall(r"(\w[\w ]*?) (\d+)", text)}


def fuzz(short=True, seed=1, quiet=False, out=None):
    """All fuzz targets; short: the test suite's budget, else the long run. Returns the report."""
    n_dyn, n_msg, n_desc = (2000, 20000, 120) if short else (300000, 5000000, 5000)
    rep = dict(seed=seed, short=short, targets={})
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if not quiet:
            _say("fuzz: test_linalg under ASan+UBSan")
        linalg = _cc([C_TESTS / "test_linalg.c", *LIB_SOURCES], tmp / "test_linalg")
        run_checked([linalg], "test_linalg under ASan+UBSan")
        rep["targets"]["c_tests"] = dict(programs=["test_linalg"] + [f"test_consistency ({r})" for r in ROBOTS])
        for r in ROBOTS:
            if not quiet:
                _say(f"fuzz: {r}: consistency test and {n_dyn} dynamics inputs under the sanitizers")
            cons, fz = build_robot_tools(r, tmp)
            run_checked([cons], f"test_consistency ({r}) under ASan+UBSan")
            o = run_checked([fz, n_dyn, seed], f"fuzz_dynamics ({r})")
            rep["targets"][f"dynamics_{r}"] = dict(inputs=n_dyn, crashes=0, output=o.strip().splitlines())
            if not quiet:
                _say(f"fuzz: dynamics {r}: {n_dyn} inputs, no violation, no sanitizer report")
        if not quiet:
            _say(f"fuzz: {n_msg} loop messages")
        mf = build_message_fuzzer("five_bar", tmp)
        o = run_checked([mf, n_msg, seed], "fuzz_messages (five_bar)")
        rep["targets"]["messages_five_bar"] = dict(inputs=n_msg, crashes=0, output=o.strip())
        if not quiet:
            _say(f"fuzz: messages: {o.strip()}")
    if not quiet:
        _say(f"fuzz: {n_desc} mutated descriptions")
    d = fuzz_descriptions(n_desc, seed, quiet=quiet)
    rep["targets"]["descriptions"] = dict(**d, crashes=0)
    if not quiet:
        _say(f"fuzz: descriptions: {d}")
    rep["seconds"] = time.perf_counter() - t0
    if out:
        Path(out).write_text(json.dumps(rep, indent=1))
    return rep


# ---- long runs --------------------------------------------------------------------------------------

def long_run(robot="five_bar", steps=10_000_000, h=None, chunk=200_000, quiet=False):
    """RK4 + SCDD exact + Baumgarte (the default gains of h) over ``steps`` steps from a consistent
    state in motion, with the damping and friction off and no input so that the energy must stay:
    the closure error and the energy drift at the end. Returns the figures."""
    from ..runtime.robot import Robot

    desc = _description.load(robot)
    r = Robot(desc)
    for g in range(r.n_j):
        r.params.damping[g] = 0.0
        r.params.coulomb[g] = 0.0
        r.params.viscous[g] = 0.0
    h = h or (1e-5 if robot != "hexa" else 5e-6)
    r.set_baumgarte(("default", h))
    rng = np.random.default_rng(0)
    y = np.array(desc.home)[r.idx_ae] + np.where([desc.joints[g].role == "elastic" for g in r.idx_ae], 1e-6, 0.02)
    v = np.where([desc.joints[g].role == "elastic" for g in r.idx_ae], 1e-4, 0.3) * rng.choice([-1, 1], r.n_ae)
    q, qd = r.assemble(y, v)
    e0 = sum(r.energy(q, qd))
    ek0 = r.energy(q, qd)[0]
    tau = np.zeros(r.n_ae)
    worst_e, worst_c, done = 0.0, 0.0, 0
    t0 = time.perf_counter()
    while done < steps:
        n = min(chunk, steps - done)
        _, Q, QD = r.simulate(q, qd, tau, h, n, stride=n)
        q, qd = Q[-1], QD[-1]
        done += n
        e = sum(r.energy(q, qd))
        c = float(np.abs(r.closure_error(q, qd)[0]).max())
        worst_e, worst_c = max(worst_e, abs(e - e0)), max(worst_c, c)
        if not quiet:
            _say(f"longrun {robot}: {done} of {steps} steps, closure {c:.2e} m, energy drift "
                 f"{(e - e0) / ek0:+.2e} of the kinetic")
    return dict(robot=robot, steps=steps, h=h, seconds=time.perf_counter() - t0, energy0=e0, kinetic0=ek0,
                energy_drift=float(sum(r.energy(q, qd)) - e0), energy_drift_max=worst_e,
                relative_energy_drift=float((sum(r.energy(q, qd)) - e0) / ek0),
                closure_error_final=float(np.abs(r.closure_error(q, qd)[0]).max()), closure_error_max=worst_c)
