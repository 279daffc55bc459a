"""The `scdd` command line."""
from __future__ import annotations

import argparse
import json
import sys

from . import codegen
from . import description as _description


def _gen(a):
    desc = _description.load(a.robot)
    if a.rigid:
        desc = desc.rigid()
    m = codegen.generate(desc, a.out, prefix=a.prefix)
    print(f"scdd gen: {desc.source} -> {a.out} ({', '.join(m['sources'])} and {m['prefix']}.h)")
    print("sizes: " + ", ".join(f"{k}={v}" for k, v in m["sizes"].items()))


def _reproduce(a):
    from . import reproduce

    reproduce.run(a.robot, a.out, h=a.step)


def _check(a):
    desc = _description.load(a.robot)
    print(json.dumps({"robot": desc.name, "joints": [j.name for j in desc.joints], "n_t": desc.n_t,
                      "n_ae": len(desc.idx_ae), "n_c": desc.n_c}, indent=1))


def main(argv=None):
    ap = argparse.ArgumentParser(prog="scdd", description="real-time dynamics of elastic parallel robots")
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("gen", help="generate the C code of a robot")
    g.add_argument("robot", help="a name in robots/ or a path to a .toml description")
    g.add_argument("-o", "--out", required=True, help="output folder")
    g.add_argument("--prefix", help="symbol prefix (default: the robot's name)")
    g.add_argument("--rigid", action="store_true", help="lock the elastic joints (rigid model)")
    g.set_defaults(fn=_gen)
    r = sub.add_parser("reproduce", help="the chapter's verification move (Figs. 2-4)")
    r.add_argument("robot", nargs="?", default="five_bar")
    r.add_argument("--out", default="out/five_bar")
    r.add_argument("--step", type=float, default=1e-5, help="RK4 step, s")
    r.set_defaults(fn=_reproduce)
    c = sub.add_parser("check", help="validate a robot description")
    c.add_argument("robot")
    c.set_defaults(fn=_check)
    a = ap.parse_args(argv)
    try:
        a.fn(a)
    except _description.DescriptionError as e:
        print(f"scdd: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
