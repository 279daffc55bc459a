"""The C API's enumerations, read from the core header (include/scdd/scdd.h) so that Python never
keeps a copy of their values: methods, integrators, inverse-dynamics forms, status codes and
warning bits."""
from __future__ import annotations

import re

from .build import INCLUDE

_TEXT = (INCLUDE / "scdd" / "scdd.h").read_text()


def _values(prefix: str) -> dict:
    """{lowercase name after the prefix: value} of the enum members SCDD_<prefix>_NAME = value."""
    return {m.group(1).lower(): int(m.group(2))
            for m in re.finditer(rf"\bSCDD_{prefix}_([A-Z0-9_]+)\s*=\s*(-?\d+)", _TEXT)}


METHODS = _values("METHOD")              # {"scdd": 0, "scdd_paper": 1, "lda": 2, "kkt": 3}
INTEGRATORS = _values("INTEGRATOR")      # {"rk4": 0, "semi_implicit_euler": 1}
INVERSE_FORMS = {v: k for k, v in _values("INVERSE").items()}  # {17: "tree", 20: "compact"}
STATUS = {"ok": 0, **_values("ERR")}     # {"ok": 0, "null": -1, "nonfinite_input": -2, ...}
WARNINGS = {m.group(1).lower(): int(m.group(2))
            for m in re.finditer(r"#define SCDD_WARN_([A-Z_]+) (\d+)u", _TEXT)}

if not METHODS or not INTEGRATORS or not INVERSE_FORMS or len(STATUS) < 2 or not WARNINGS:
    raise ImportError("scdd: the enumerations of include/scdd/scdd.h could not be read")
