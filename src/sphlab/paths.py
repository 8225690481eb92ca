"""Output paths: what a command may write, and the names of the files it writes beside it.

An output must be a path to a regular file (or to nothing yet): an existing directory,
device, FIFO or socket, or a symbolic link where the output is written to a new file
renamed onto the path (which would replace the link; a log appended to may be a link), is
refused, as is a path ending in a slash, an empty path, and a path that is
one of the command's own inputs (the same file, through any link). The files a command
writes or reads beside its output (a checkpoint, a partial record) must be regular files
too, where they exist: a FIFO there would block the command opening it. Files written
beside an output keep their names within the file system's limit of 255 bytes.
"""

from __future__ import annotations

import hashlib
import os
import stat
from collections.abc import Iterable
from pathlib import Path

NAME_MAX = 255


class OutputPathError(ValueError):
    """An output path that must not be written (the message names it and says why)."""


def _kind(mode: int) -> str:
    for test, word in ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return word
    return "not a regular file"


def check_output(path: str | os.PathLike, inputs: Iterable[str | os.PathLike] = (),
                 option: str = "-o/--output", beside: Iterable[str] = (),
                 inputs_are: str = "one of the command's inputs",
                 netcdf: bool = False, replaced: bool = True) -> Path:
    """The output ``path`` as a Path, or OutputPathError saying why it must not be
    written. ``beside``: suffixes of the files the command also writes (or removes) next
    to it (:func:`sibling`), which must not be one of the inputs either. ``inputs_are``:
    what the message calls the ``inputs``. ``netcdf``: the output is a netCDF file,
    whose library refuses a path holding a backslash. ``replaced``: the command writes
    a new file and renames it onto the path, which would replace a symbolic link there
    (refused); False for a file appended to in place (a log), which a link may name."""
    inputs = [inp for inp in inputs if inp is not None]
    text = os.fspath(path)
    if not text.strip():
        raise OutputPathError(f"{option}: got an empty path; expected a file path")
    if text.endswith(("/", os.sep)):
        raise OutputPathError(f"{option}: got {text!r}, a directory path; expected a file path")
    if netcdf and "\\" in text:
        raise OutputPathError(f"{option}: got {text!r}; expected a path without '\\' (the "
                              "netCDF library refuses to create a file whose path holds one)")
    p = Path(text)
    if len(os.fsencode(p.name)) > NAME_MAX:
        raise OutputPathError(f"{option}: the file name is {len(os.fsencode(p.name))} bytes; "
                              f"expected at most {NAME_MAX}")
    if replaced and os.path.islink(p):
        raise OutputPathError(f"{option}: {text!r} is a symbolic link (to "
                              f"{os.readlink(p)!r}); expected a regular file path (the "
                              "file written would replace the link; give the path it "
                              "points to; the link is left untouched)")
    try:
        st = os.stat(p)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputPathError(f"{option}: cannot use {text!r} ({exc.strerror})") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OutputPathError(f"{option}: {text!r} is {_kind(st.st_mode)}; expected a regular "
                              "file path (it is left untouched)")
    for suffix in beside:
        side = sibling(p, suffix)
        try:
            side_st = os.lstat(side)
        except OSError:
            continue
        if not stat.S_ISREG(side_st.st_mode):
            kind = ("a symbolic link" if stat.S_ISLNK(side_st.st_mode)
                    else _kind(side_st.st_mode))
            raise OutputPathError(f"{option}: {str(side)!r}, which the command writes and "
                                  f"reads beside {text!r}, is {kind}; expected a regular "
                                  "file or nothing there (it is left untouched)")
    for inp in inputs:
        if _same(p, inp):
            raise OutputPathError(f"{option}: {text!r} is {inputs_are}; expected a "
                                  "different file")
    for suffix in beside:
        side = sibling(p, suffix)
        for inp in inputs:
            if _same(side, inp):
                raise OutputPathError(f"{option}: the command writes {str(side)!r} next to "
                                      f"{text!r}, and that is one of its inputs; expected "
                                      "an output whose side files are not inputs")
    parent = p.parent if str(p.parent) else Path(".")
    probe = parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise OutputPathError(f"{option}: {str(probe)!r} is not a directory")
    if probe.exists() and not os.access(probe, os.W_OK | os.X_OK):
        raise OutputPathError(f"{option}: cannot write in {str(probe)!r} (permission denied "
                              "or a read-only file system)")
    return p


def _same(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether a and b name the same file (through any link) or the same path."""
    try:
        if os.path.samefile(a, b):
            return True
    except OSError:
        pass
    return os.path.abspath(a) == os.path.abspath(b)


def sibling(path: str | os.PathLike, suffix: str, hidden: bool = False) -> Path:
    """A file next to ``path``, named after it with ``suffix`` (and a leading dot when
    ``hidden``), shortened with a hash of the name where it would pass 255 bytes."""
    path = Path(path)
    lead = "." if hidden else ""
    name = f"{lead}{path.name}{suffix}"
    if len(os.fsencode(name)) > NAME_MAX:
        digest = hashlib.sha1(os.fsencode(path.name)).hexdigest()[:16]
        room = NAME_MAX - len(lead) - len(suffix) - len(digest) - 1
        stem = os.fsencode(path.name)[:room].decode("utf-8", "ignore")
        name = f"{lead}{stem}-{digest}{suffix}"
    return path.with_name(name)


def temp_prefix(path: str | os.PathLike, room: int = 16) -> str:
    """A prefix for a hidden temporary file next to ``path`` (``room`` bytes left for the
    random part and the suffix that tempfile adds)."""
    base = sibling(path, "." + "x" * room, hidden=True).name
    return base[: len(base) - room]
