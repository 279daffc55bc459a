"""The C API's enumerations as Python dicts. Methods, integrators and inverse-dynamics forms come
from scdd.vocabulary (pytests/test_vocabulary.py checks them against include/scdd/scdd.h); the
status codes and warning bits are read from the header, so that Python keeps no copy of them."""
from __future__ import annotations

import re

from .. import vocabulary
from ..resources import INCLUDE

_TEXT = (INCLUDE / "scdd" / "scdd.h").read_text()


def header_values(prefix: str) -> dict:
    """{lowercase name after the prefix: value} of the enum members SCDD_<prefix>_NAME = value."""
    return {m.group(1).lower(): int(m.group(2))
            for m in re.finditer(rf"\bSCDD_{prefix}_([A-Z0-9_]+)\s*=\s*(-?\d+)", _TEXT)}


METHODS = vocabulary.values(vocabulary.METHODS)          # {"scdd": 0, "scdd_paper": 1, "lda": 2, "kkt": 3}
INTEGRATORS = vocabulary.values(vocabulary.INTEGRATORS)  # {"rk4": 0, "semi_implicit_euler": 1}
INVERSE_FORMS = {t.value: t.name for t in vocabulary.INVERSE_FORMS}  # {17: "tree", 20: "compact"}
STATUS = {"ok": 0, **header_values("ERR")}     # {"ok": 0, "null": -1, "nonfinite_input": -2, ...}
WARNINGS = {m.group(1).lower(): int(m.group(2))
            for m in re.finditer(r"#define SCDD_WARN_([A-Z_]+) (\d+)u", _TEXT)}

if len(STATUS) < 2 or not WARNINGS:
    raise ImportError("scdd: the status codes and warnings of include/scdd/scdd.h could not be read")
