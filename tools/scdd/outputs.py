"""Writing what the commands produce: never through a symbolic link, every file whole or not at all.

``write_files(folder, {relative path: text or bytes}, force)`` is the writer of the generated
folders (`scdd gen`, its `--standalone` core, `scdd hilgen`); ``write_file`` the writer of single
output files (`--json`, `--out`, `-o`). Both:

- open every folder below the one the user gave without following a link (``O_NOFOLLOW`` relative
  to the parent's descriptor) and refuse a link where a file or a folder is to be written: a planted
  ``DIR/five_bar.h`` link does not get its target overwritten, a ``DIR/scdd`` link to another folder
  does not receive the core's files;
- replace an existing file only with ``force`` (the command line's ``--force``), and check every
  file before the first is written, so that a refusal leaves the folder as it was;
- write each file into a temporary file beside it and move it into place with an atomic
  ``os.replace``, after all of them are written: a full disk (ENOSPC) or any other write error
  leaves no truncated file, removes the temporaries and names the file it was writing.

``check_output`` is the check before the work: the path's folder exists or can be made.

Streaming outputs (a CSV of a long log, a figure) go through ``open_output``: a regular file (or
a new one) is written to a temporary file beside it and renamed over it, so a full disk or a
stopped process leaves the earlier file as it was (or none), never a truncated one; a link at the
path is refused; a path that is not a regular file (a device such as /dev/full, a pipe, named by
the user) is written directly. Every OSError carries the output's path as its filename.

Errors are ``OutputError`` (an ``OSError`` with the path as its ``filename``): the command line
prints ``scdd CMD: PATH: message`` and exits 2."""
from __future__ import annotations

import contextlib
import errno
import io
import os
import secrets
import stat
from pathlib import Path

from .errors import OutputError  # noqa: F401 (raised here)


def comment_safe(text) -> str:
    """``text`` (a file name, a path) as it may stand in a comment line of a generated file (C
    ``/* */``, ``#`` of a Makefile, CMakeLists.txt or TOML): printable ASCII only (a newline in a
    file name would end the comment and put the rest into the build file as a rule or a command),
    no ``*/`` that would close a C comment, no trailing backslash that would continue a ``#`` line."""
    out = "".join(c if " " <= c <= "~" else "?" for c in str(text)).replace("*/", "*?")
    return out[:-1] + "?" if out.endswith("\\") else out


LINK = "is a symbolic link: scdd writes no file through a link (remove it, or choose another folder)"


def _lstat(name, dir_fd):
    try:
        return os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
    except FileNotFoundError:
        return None


def _open_dir(name, dir_fd, shown):
    """The folder ``name`` inside ``dir_fd`` (created if missing), opened without following a link."""
    st = _lstat(name, dir_fd)
    if st is None:
        try:
            os.mkdir(name, 0o777, dir_fd=dir_fd)
        except FileExistsError:  # made meanwhile: checked below like any other
            pass
        st = _lstat(name, dir_fd)
    if st is not None and stat.S_ISLNK(st.st_mode):
        raise OutputError(errno.ELOOP, LINK, shown)
    if st is None or not stat.S_ISDIR(st.st_mode):
        raise OutputError(errno.ENOTDIR, "exists and is not a folder", shown)
    try:
        return os.open(name, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW, dir_fd=dir_fd)
    except OSError as e:
        raise OSError(e.errno, e.strerror, shown) from None


def _plan(root: Path, rel: str, force: bool):
    """Check one file to be written against what is on disk now, without changing anything:
    every existing folder on its way a real folder, the file itself missing or (with ``force``) a
    regular file. Returns True if the file exists."""
    parts = Path(rel).parts
    if not parts or Path(rel).is_absolute() or ".." in parts:
        raise ValueError(f"{rel!r}: not a relative path inside the output folder")
    fd = os.open(root, os.O_RDONLY | os.O_DIRECTORY)
    try:
        for i, name in enumerate(parts):
            shown = root.joinpath(*parts[:i + 1])
            st = _lstat(name, fd)
            if st is None:
                return False
            if stat.S_ISLNK(st.st_mode):
                raise OutputError(errno.ELOOP, LINK, str(shown))
            last = i == len(parts) - 1
            if not last:
                if not stat.S_ISDIR(st.st_mode):
                    raise OutputError(errno.ENOTDIR, "exists and is not a folder", str(shown))
                nfd = os.open(name, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW, dir_fd=fd)
                os.close(fd)
                fd = nfd
            elif not stat.S_ISREG(st.st_mode):
                raise OutputError(errno.EEXIST, "exists and is not a regular file", str(shown))
        return True
    finally:
        os.close(fd)


def _make_root(root: Path):
    if root.is_symlink() and not root.exists():
        raise OutputError(errno.ENOENT, "is a dangling symbolic link", str(root))
    root.mkdir(parents=True, exist_ok=True)  # the folder the user named (a file there: "File exists")


def write_files(root, files: dict, force: bool = False, what: str = "the files to write") -> list:
    """Write ``files`` ({path relative to ``root``: str or bytes}) into ``root`` (made if missing);
    see the module's doc. Returns the paths written."""
    root = Path(root)
    _make_root(root)
    existing = [rel for rel in files if _plan(root, rel, force)]
    if existing and not force:
        more = f" (and {len(existing) - 1} more of {what})" if len(existing) > 1 else ""
        raise OutputError(errno.EEXIST, f"exists{more}; --force replaces {'them' if more else 'it'}",
                          str(root / existing[0]))
    dir_fds = {}
    temps = []  # (dir fd, temporary name, final name, shown path)
    try:
        top = os.open(root, os.O_RDONLY | os.O_DIRECTORY)
        dir_fds[()] = top
        for rel, content in files.items():
            parts = Path(rel).parts
            fd = top
            for i in range(len(parts) - 1):
                key = parts[:i + 1]
                if key not in dir_fds:
                    dir_fds[key] = _open_dir(parts[i], fd, str(root.joinpath(*key)))
                fd = dir_fds[key]
            name = parts[-1]
            shown = str(root / rel)
            tmp = f".{name}.{secrets.token_hex(4)}.tmp"
            data = content.encode() if isinstance(content, str) else bytes(content)
            try:
                t = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o666, dir_fd=fd)
            except OSError as e:
                raise OSError(e.errno, e.strerror, shown) from None
            temps.append((fd, tmp, name, shown))
            try:
                with os.fdopen(t, "wb") as f:
                    f.write(data)
            except OSError as e:  # ENOSPC, EDQUOT, EIO: the temporary goes, the file is not touched
                raise OSError(e.errno, e.strerror, shown) from None
        for fd, tmp, name, shown in temps:
            try:  # replaces a link planted meanwhile by the file: never writes through it
                os.replace(tmp, name, src_dir_fd=fd, dst_dir_fd=fd)
            except OSError as e:
                raise OSError(e.errno, e.strerror, shown) from None
        temps = []
    finally:
        for fd, tmp, _name, _shown in temps:
            try:
                os.unlink(tmp, dir_fd=fd)
            except OSError:
                pass
        for fd in dir_fds.values():
            os.close(fd)
    return [root / rel for rel in files]


def read_file(root, rel: str):
    """The bytes of ``root/rel`` if it is a regular file reached without a link, else None."""
    root = Path(root)
    try:
        if not _plan(root, rel, True):
            return None
        fd = os.open(root, os.O_RDONLY | os.O_DIRECTORY)
        try:
            parts = Path(rel).parts
            for name in parts[:-1]:
                nfd = os.open(name, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW, dir_fd=fd)
                os.close(fd)
                fd = nfd
            f = os.open(parts[-1], os.O_RDONLY | os.O_NOFOLLOW, dir_fd=fd)
            with os.fdopen(f, "rb") as fh:
                return fh.read()
        finally:
            os.close(fd)
    except OSError:
        return None


def write_file(path, content, force: bool = True, make_parents: bool = True) -> Path:
    """One output file (``--json``, ``--out``, ``-o``), atomically: its folder made if missing
    (``make_parents``), a link at the path refused, an existing file replaced only with ``force``."""
    path = Path(path)
    if make_parents:
        path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_dir() and not path.is_symlink():
        raise OutputError(errno.EISDIR, "Is a directory", str(path))
    write_files(path.parent, {path.name: content}, force=force, what="")
    return path


def check_output(path, make_parents: bool = True, folder: bool = False) -> Path:
    """Before any work: ``path`` can be written, i.e. it is not a folder (or, with ``folder``, not
    a file), not a link (a folder named by the user may be one: the links refused are those
    below it), and its folder exists or can be made (the first existing folder above it
    is a writable folder). Raises OSError naming the path (FileNotFoundError, NotADirectoryError,
    ... as the write would; OutputError for a link)."""
    path = Path(path)
    if path.is_symlink() and not (folder and path.is_dir()):  # the folder named may be a link: the user's
        raise OutputError(errno.ELOOP, LINK, str(path))
    if path.exists():
        if folder and not path.is_dir():
            raise OSError(errno.EEXIST, "File exists", str(path))
        if not folder and path.is_dir():
            raise OSError(errno.EISDIR, "Is a directory", str(path))
        target = path if folder else path.parent
        if not os.access(target, os.W_OK | os.X_OK):
            raise OSError(errno.EACCES, "Permission denied", str(target))
        return path
    up = path.parent if path.parent != path else path
    while not up.exists() and not up.is_symlink():
        if not make_parents and up == path.parent:
            raise OSError(errno.ENOENT, "No such file or directory (the folder does not exist)", str(up))
        if up.parent == up:
            break
        up = up.parent
    if not up.is_dir():
        raise OSError(errno.ENOTDIR, "Not a directory (a file where a folder is wanted)", str(up))
    if not os.access(up, os.W_OK | os.X_OK):
        raise OSError(errno.EACCES, "Permission denied (cannot make the folder)", str(up))
    return path


# ---- streaming outputs: CSV of a log, figures, reports ----


def _named(e: OSError, path) -> OSError:
    """The same error (errno, subclass) with ``path`` as its file name."""
    return OSError(e.errno, e.strerror or str(e), str(path))


@contextlib.contextmanager
def open_output(path, binary=False):
    """A file object to write ``path`` with (text: UTF-8, newlines as written). The body should
    only write: an OSError inside it is reported as the output's."""
    path = Path(path)
    mode, kw = ("b", {}) if binary else ("", dict(encoding="utf-8", newline=""))
    if path.is_symlink():  # never through a link, as every writer of this module
        raise OutputError(errno.ELOOP, LINK, str(path))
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
