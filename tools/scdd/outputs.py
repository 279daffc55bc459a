"""Writing an output file so that a failure names its path and leaves nothing half-written.

A regular file (or a new one) is written to a temporary file beside it and renamed over it: a full
disk or a stopped process leaves the earlier file as it was (or none), never a truncated one, and a
symbolic link at the path is replaced, not written through. A path that is not a regular file (a
device such as /dev/null or /dev/full, a pipe) is written directly. Every OSError carries the
output's path as its filename, so the command line's message says which file (`scdd CMD: PATH:
No space left on device`)."""
from __future__ import annotations

import contextlib
import io
import os
import stat
from pathlib import Path


def _named(e: OSError, path) -> OSError:
    """The same error (errno, subclass) with ``path`` as its file name."""
    return OSError(e.errno, e.strerror or str(e), str(path))


@contextlib.contextmanager
def open_output(path, binary=False):
    """A file object to write ``path`` with (text: UTF-8, newlines as written). The body should
    only write: an OSError inside it is reported as the output's."""
    path = Path(path)
    mode, kw = ("b", {}) if binary else ("", dict(encoding="utf-8", newline=""))
    try:
        special = not stat.S_ISREG(os.stat(path).st_mode)
    except FileNotFoundError:
        special = False
    except OSError as e:  # a file where a folder is wanted, no permission, a name too long
        raise _named(e, path) from None
    target = path
    if not special:
        target = path.with_name(f".{path.name}.tmp{os.getpid()}")
        try:
            f = open(target, "x" + mode, **kw)  # exclusive: never through an existing file or link
        except PermissionError:  # a folder we may not create files in: the file itself may be writable
            target = path
        except OSError as e:
            raise _named(e, path) from None
    if target == path:
        try:
            f = open(path, "w" + mode, **kw)
        except OSError as e:
            raise _named(e, path) from None
    try:
        with f:
            yield f
        if target != path:
            os.replace(target, path)
    except OSError as e:
        if target != path:
            _remove(target)
        raise _named(e, path) from None
    except BaseException:
        if target != path:
            _remove(target)
        raise


def write_bytes(path, data: bytes) -> None:
    with open_output(path, binary=True) as f:
        f.write(data)


def write_text(path, text: str) -> None:
    with open_output(path) as f:
        f.write(text)


def save_figure(fig, path, **kw) -> None:
    """A matplotlib figure as PNG through write_bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", **kw)
    write_bytes(path, buf.getvalue())


def _remove(p: Path) -> None:
    try:
        p.unlink()
    except OSError:
        pass
