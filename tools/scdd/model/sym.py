"""A small expression tape: straight-line code with constant folding and common subexpressions.

The dynamics algorithms in :mod:`scdd.model.kinematics` are written once over a generic scalar. Run on
plain floats they give numbers; run on :class:`Sym` values they record a tape from which
:func:`emit` writes straight-line C. Zeros and ones of the joint axes and placements fold away
at record time, identical subexpressions are shared (hash-consing), and only what the requested
outputs need is emitted. The tape also counts the operations by type (Table 2 of the chapter).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

_BINARY = {"add": "+", "sub": "-", "mul": "*", "div": "/"}
_UNARY = {"neg", "sin", "cos", "sqrt"}


@dataclass
class Tape:
    """Nodes in creation order (which is a topological order)."""

    nodes: list = field(default_factory=list)  # (op, args) ; args: node ids or C text for 'in'
    index: dict = field(default_factory=dict)
    small: set = field(default_factory=set)  # nodes that are small angles by design (SCDD_SINCOS_SMALL)
    tiny: set = field(default_factory=set)  # nodes that are elastic deflections (SCDD_SINCOS_TINY)

    def _node(self, op, args):
        key = (op, args)
        hit = self.index.get(key)
        if hit is not None:
            return Sym(self, hit)
        self.nodes.append(key)
        nid = len(self.nodes) - 1
        self.index[key] = nid
        return Sym(self, nid)

    def input(self, ctext: str) -> "Sym":
        """A runtime input, read in C as ``ctext`` (e.g. ``q[2]`` or ``p->mass[0]``)."""
        return self._node("in", ctext)


def _is_const(x):
    return isinstance(x, (int, float))


class Sym:
    __slots__ = ("tape", "id")

    def __init__(self, tape, nid):
        self.tape = tape
        self.id = nid

    # arithmetic with folding of the neutral and absorbing elements
    def __add__(self, o):
        return add(self, o)

    def __radd__(self, o):
        return add(o, self)

    def __sub__(self, o):
        return sub(self, o)

    def __rsub__(self, o):
        return sub(o, self)

    def __mul__(self, o):
        return mul(self, o)

    def __rmul__(self, o):
        return mul(o, self)

    def __truediv__(self, o):
        return div(self, o)

    def __rtruediv__(self, o):
        return div(o, self)

    def __neg__(self):
        return neg(self)


def _tape_of(*xs):
    for x in xs:
        if isinstance(x, Sym):
            return x.tape
    return None


def add(a, b):
    if _is_const(a) and _is_const(b):
        return a + b
    if _is_const(a) and a == 0:
        return b
    if _is_const(b) and b == 0:
        return a
    t = _tape_of(a, b)
    if isinstance(b, Sym) and t.nodes[b.id][0] == "neg":
        return sub(a, Sym(t, t.nodes[b.id][1][0]))
    if isinstance(a, Sym) and t.nodes[a.id][0] == "neg":
        return sub(b, Sym(t, t.nodes[a.id][1][0]))
    ia, ib = _ref(t, a), _ref(t, b)
    return t._node("add", tuple(sorted((ia, ib), key=str)))


def sub(a, b):
    if _is_const(a) and _is_const(b):
        return a - b
    if _is_const(b) and b == 0:
        return a
    if _is_const(a) and a == 0:
        return neg(b)
    t = _tape_of(a, b)
    if isinstance(a, Sym) and isinstance(b, Sym) and a.id == b.id:
        return 0.0
    if isinstance(b, Sym) and t.nodes[b.id][0] == "neg":
        return add(a, Sym(t, t.nodes[b.id][1][0]))
    if isinstance(a, Sym) and t.nodes[a.id][0] == "neg":  # -x - b = -(x + b): the sign moves on
        return neg(add(Sym(t, t.nodes[a.id][1][0]), b))
    if isinstance(a, Sym) and t.nodes[a.id][0] == "add" and _ref(t, b) in t.nodes[a.id][1]:
        # (b + x) - b = x: a point taken back off a position built from it (a link's offset from
        # its pivot, a placement constant); exact, where the difference rounds twice
        ia, ib = t.nodes[a.id][1]
        x = ib if ia == _ref(t, b) else ia
        return Sym(t, x) if isinstance(x, int) else x[1]
    return t._node("sub", (_ref(t, a), _ref(t, b)))


def mul(a, b):
    if _is_const(a) and _is_const(b):
        return a * b
    for x, y in ((a, b), (b, a)):
        if _is_const(x):
            if x == 0:
                return 0.0
            if x == 1:
                return y
            if x == -1:
                return neg(y)
    t = _tape_of(a, b)
    # a sign moves out of a product, so that it folds into the sum or difference that uses it
    # (x + (-y) is x - y) instead of costing a negation of its own
    na = isinstance(a, Sym) and t.nodes[a.id][0] == "neg"
    nb = isinstance(b, Sym) and t.nodes[b.id][0] == "neg"
    if na or nb:
        x = Sym(t, t.nodes[a.id][1][0]) if na else a
        y = Sym(t, t.nodes[b.id][1][0]) if nb else b
        return mul(x, y) if na and nb else neg(mul(x, y))
    ia, ib = _ref(t, a), _ref(t, b)
    return t._node("mul", tuple(sorted((ia, ib), key=str)))


def div(a, b):
    if _is_const(a) and _is_const(b):
        return a / b
    if _is_const(a) and a == 0:
        return 0.0
    if _is_const(b):
        if b == 1:
            return a
        return mul(a, 1.0 / b)
    t = _tape_of(a, b)
    return t._node("div", (_ref(t, a), _ref(t, b)))


def neg(a):
    if _is_const(a):
        return -a
    t = a.tape
    op, args = t.nodes[a.id]
    if op == "neg":
        return Sym(t, args[0])
    if op == "sub":
        return t._node("sub", (args[1], args[0]))
    return t._node("neg", (a.id,))


def _unary(name, fn, a):
    if _is_const(a):
        return fn(a)
    return a.tape._node(name, (a.id,))


def sin(a):
    return _unary("sin", math.sin, a)


def cos(a):
    return _unary("cos", math.cos, a)


def sqrt(a):
    return _unary("sqrt", math.sqrt, a)


def _ref(t, x):
    """Node id for a Sym, ``('c', value)`` for a constant."""
    if isinstance(x, Sym):
        return x.id
    return ("c", float(x))


def _ctext_const(v: float) -> str:
    r = repr(float(v))
    if "e" not in r and "." not in r and "inf" not in r and "nan" not in r:
        r += ".0"
    return f"SCDD_C({r})"


def emit(outputs, indent="    ", prefix="t", order="tape"):
    """Straight-line C for ``outputs``: a list of ``(lvalue, value)``.

    Returns ``(lines, counts)``: the C statements and the operation counts by type of what was
    emitted (only what the outputs need).

    ``order``: "tape", the values in the order of the recording and every store after the
    arithmetic (an output may alias an input); "dfs", output by output, each value right after the
    values it needs that are not yet written (a depth-first walk from the outputs) and its store
    right after it: a value then lives from its first use on and an output is not held until the
    end; "pressure", a list schedule that keeps few values alive (``_pressure_order``), each store
    right after its value unless the output array is also read (then at the end, as in "tape");
    "pressure_depth", the same schedule continuing the computation at hand first. The arithmetic
    of every value is the same in any order, so is every result; the order decides how much the
    compiler spills. Measured, x86-64 -O3 (instructions per forward call, against the previous
    choice of "tape" for the dynamics and platform kernels and "dfs" for the articulated ones):
    "pressure" is 1-4% fewer on every reference case (FIVE-BAR n_ek = 1: 1999 -> 1966, n_ek = 8:
    8333 -> 8242, TRIGLIDE 6439 -> 6186, HEXA 15579 -> 15366), so the dynamics and platform
    kernels use it; on the articulated kernels "pressure_depth" is 1.6% fewer again than
    "pressure" (FIVE-BAR n_ek = 8: 7261 -> 7143, n_ek = 16: 13034 -> 12952), on the dense ones it
    is mixed (n_ek = 4: 4207 -> 4235, TRIGLIDE 6164 -> 6113, HEXA 15148 -> 15218). The caller's
    arrays must not overlap across differently named parameters (the kernels' own calls never
    do).
    """
    tape = None
    for _, v in outputs:
        if isinstance(v, Sym):
            tape = v.tape
            break
    lines = []
    counts = {"+": 0, "-": 0, "*": 0, "/": 0, "sqrt": 0, "sin": 0, "cos": 0}
    if tape is None:
        for lv, v in outputs:
            lines.append(f"{indent}{lv} = {_ctext_const(v)};")
        return lines, counts
    need = _needed(tape, outputs)
    # sin and cos of one argument: one SCDD_SINCOS where the first of the two is needed
    trig = {}
    for n in need:
        op, args = tape.nodes[n]
        if op in ("sin", "cos"):
            trig.setdefault(args[0], {})[op] = n
    done = set()
    write, deps = _writers(tape, trig, lines, counts, done, indent, prefix)
    if order == "tape":
        for n in sorted(need):
            if n not in done:
                write(n)
    elif order in ("pressure", "pressure_depth"):
        return _emit_pressure(tape, outputs, need, trig, lines, write, deps, done, indent, prefix, order), counts
    return _emit_walk(outputs, lines, write, deps, done, indent, prefix, order), counts


def _needed(tape, outputs):
    """The tape's nodes that ``outputs`` need (a walk back from them)."""
    need = set()
    stack = [v.id for _, v in outputs if isinstance(v, Sym)]
    while stack:
        n = stack.pop()
        if n in need:
            continue
        need.add(n)
        op, args = tape.nodes[n]
        if op != "in":
            stack.extend(a for a in args if isinstance(a, int))
    return need


def _writers(tape, trig, lines, counts, done, indent, prefix):
    """(write, deps) of emit: ``write(n)`` appends node n's statement to ``lines`` (a sin/cos pair
    of one argument as one SCDD_SINCOS), counts its operations and marks it done; ``deps(n)``: the
    nodes n's statement reads."""
    def arg(a):
        return f"{prefix}{a}" if isinstance(a, int) else _ctext_const(a[1])

    def write(n):
        op, args = tape.nodes[n]
        if op in ("sin", "cos") and len(trig[args[0]]) == 2:
            ns, nc = trig[args[0]]["sin"], trig[args[0]]["cos"]
            lines.append(f"{indent}scdd_real {prefix}{ns}, {prefix}{nc};")
            macro = ("SCDD_SINCOS_TINY" if args[0] in tape.tiny else
                     "SCDD_SINCOS_SMALL" if args[0] in tape.small else "SCDD_SINCOS")
            lines.append(f"{indent}{macro}({arg(args[0])}, &{prefix}{ns}, &{prefix}{nc});")
            counts["sin"] += 1
            counts["cos"] += 1
            done.update((ns, nc))
            return
        if op == "in":
            rhs = args
        elif op in _BINARY:
            rhs = f"{arg(args[0])} {_BINARY[op]} {arg(args[1])}"
            counts[_BINARY[op]] += 1
        elif op == "neg":
            rhs = f"-{arg(args[0])}"
            counts["-"] += 1
        else:
            rhs = f"SCDD_{op.upper()}({arg(args[0])})"
            counts[op] += 1
        lines.append(f"{indent}const scdd_real {prefix}{n} = {rhs};")
        done.add(n)

    def deps(n):
        op, args = tape.nodes[n]
        if op == "in":
            return []
        d = [a for a in args if isinstance(a, int)]
        if op in ("sin", "cos") and len(trig[args[0]]) == 2:
            d = [args[0]]
        return d

    return write, deps


def _emit_pressure(tape, outputs, need, trig, lines, write, deps, done, indent, prefix, order):
    """emit's "pressure" and "pressure_depth" orders: the statements and stores of ``outputs``."""
    partner = {}
    for pair in trig.values():
        if len(pair) == 2:
            partner[pair["sin"]], partner[pair["cos"]] = pair["cos"], pair["sin"]
    # an output may alias an input (an array both read and written): its stores wait for the end
    read = {str(tape.nodes[n][1]).split("[")[0].strip() for n in need if tape.nodes[n][0] == "in"}
    store_of, late = {}, []
    for lv, v in outputs:
        if isinstance(v, Sym):
            if lv.split("[")[0].strip() in read:
                late.append(f"{indent}{lv} = {prefix}{v.id};")
            else:
                store_of.setdefault(v.id, []).append(lv)

    def on_written(m):
        for lv in store_of.get(m, ()):
            lines.append(f"{indent}{lv} = {prefix}{m};")

    _pressure_order(tape, need, deps, write, done, partner, on_written, depth=order == "pressure_depth")
    for lv, v in outputs:  # an input stored as it is (no consumer scheduled it)
        if isinstance(v, Sym) and v.id not in done:
            write(v.id)
            on_written(v.id)
    for lv, v in outputs:
        if not isinstance(v, Sym):
            late.append(f"{indent}{lv} = {_ctext_const(v)};")
    return lines + late


def _emit_walk(outputs, lines, write, deps, done, indent, prefix, order):
    """emit's stores of ``outputs``, each output's values written first in a depth-first walk (for
    "tape" they are all written already); "dfs": each store right after its value, else at the end."""
    stores = []
    for lv, v in outputs:
        if isinstance(v, Sym):
            # post-order walk without recursion (chains of a long kernel are deep)
            work = [(v.id, False)]
            while work:
                n, expanded = work.pop()
                if n in done:
                    continue
                if expanded:
                    write(n)
                    continue
                work.append((n, True))
                for a in reversed(deps(n)):
                    if a not in done:
                        work.append((a, False))
            rhs = f"{prefix}{v.id}"
        else:
            rhs = _ctext_const(v)
        stores.append(f"{indent}{lv} = {rhs};")
        if order == "dfs":
            lines.append(stores.pop())
    return lines + stores



def _pressure_order(tape, need, deps, write, done, partner, on_written, depth=False):
    """Writes every needed value in an order that keeps few values alive (a greedy list
    scheduler, as for the register allocation of straight-line code): of the values whose
    operands are all written, the next is the one that ends the most live ranges net of those it
    starts, ties to the one whose operands were written last (it continues the computation at
    hand), then to the first recorded; ``depth``: the other way round, the computation at hand
    continued first and the live ranges as the tie-break. An input (a load) is written right
    before its first consumer. ``partner``: the other half of a sin/cos pair (written together);
    ``on_written(n)``: called for each value once it is written (its stores follow it)."""
    import heapq
    units = {n: list(dict.fromkeys(deps(n))) for n in need if tape.nodes[n][0] != "in"}
    users = {n: [] for n in need}
    for n, d in units.items():
        for a in d:
            users[a].append(n)
    rem = {n: len(users[n]) for n in need}  # users not yet written
    waiting = {n: sum(1 for a in d if a in units) for n, d in units.items()}
    wtime, heap, key = {}, [], {}

    def made(n):  # the values writing n writes: n, and its sin/cos partner
        return [n, partner[n]] if n in partner else [n]

    def push(n):
        freed = sum(1 for a in units[n] if rem[a] == 1)
        starts = sum(1 for m in made(n) if users[m])
        net, rec = starts - freed, -max((wtime.get(a, -1) for a in units[n]), default=-1)
        k = (rec, net, n) if depth else (net, rec, n)
        key[n] = k
        heapq.heappush(heap, k)

    def finished(m):
        wtime[m] = len(wtime)
        on_written(m)
        for a in units.get(m, ()):
            rem[a] -= 1
            if rem[a] == 1:
                for u in users[a]:
                    if u not in done and waiting[u] == 0:
                        push(u)
        if m in units:
            for u in users[m]:
                waiting[u] -= 1
                if waiting[u] == 0:
                    push(u)

    for n, w in waiting.items():
        if w == 0:
            push(n)
    while heap:
        k = heapq.heappop(heap)
        n = k[2]
        if n in done or key.get(n) != k:
            continue
        for a in units[n]:
            if a not in done:
                write(a)  # an input
                finished(a)
        write(n)
        for m in made(n):
            finished(m)
