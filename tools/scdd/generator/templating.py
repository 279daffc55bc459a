"""The one way the generator writes C: Jinja2 templates in templates/, one Environment.

``StrictUndefined``: a name that a template reads and the context lacks fails the generation
(TemplateContextError naming the template and the name), never an empty string in the C.
``trim_blocks``/``lstrip_blocks``: a ``{% if %}`` line of its own leaves no line behind, so the
output is what the selected branches say, line for line. ``keep_trailing_newline``: a file ends
as its template does. No autoescape: the output is C, CMake and make, not HTML.

The generator builds one context per robot (codegen.context: its names, sizes, switches and the
generated bodies) and renders every file of the folder from it; the drivers of the target runs
and the timing harness render their own small contexts through the same Environment."""
from __future__ import annotations

import textwrap

import jinja2

from ..errors import TemplateContextError  # noqa: F401 (raised here)
from ..resources import TEMPLATES


def api_entry(text: str) -> tuple:
    """An entry of api.j2 (doc items one a line, an indented line continuing the item above; a line
    ---; the prototype on one or more lines) as (doc wrapped at 96 columns, its lines joined by
    "\\n * "; the prototype on one line)."""
    doc, proto = text.split("\n---\n")
    items = []
    for line in doc.strip("\n").split("\n"):
        if line.startswith(" ") and items:
            items[-1] += " " + line.strip()
        else:
            items.append(line)
    wrapped = []
    for item in items:
        wrapped += textwrap.wrap(item, 96, subsequent_indent="    " if item.startswith("@") else "")
    return "\n * ".join(wrapped), " ".join(x.strip() for x in proto.strip("\n").split("\n"))


def wrap_proto(proto: str, width: int = 100) -> str:
    """A prototype broken after commas, continuation lines aligned after the opening parenthesis."""
    head, rest = proto.split("(", 1)
    indent = " " * (len(head) + 1)
    parts = rest.split(", ")
    lines, cur = [], f"{head}({parts[0]}"
    for part in parts[1:]:
        if len(cur) + len(part) + 2 > width:
            lines.append(cur + ",")
            cur = indent + part
        else:
            cur = f"{cur}, {part}"
    lines.append(cur)
    return "\n".join(lines)


ENV = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), undefined=jinja2.StrictUndefined,
                         keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True, autoescape=False)
ENV.filters.update(api_entry=api_entry, wrap_proto=wrap_proto)


def render(name: str, context: dict, **extra) -> str:
    """Template ``name`` (a file in templates/) rendered with ``context`` and ``extra``."""
    try:
        return ENV.get_template(name).render({**context, **extra})
    except jinja2.UndefinedError as e:
        raise TemplateContextError(f"template {name}: {e} (the generator's context lacks it)") from None
    except jinja2.TemplateNotFound as e:
        raise TemplateContextError(f"template {e.name}: no such file in {TEMPLATES}") from None
