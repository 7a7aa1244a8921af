"""Stand-in store faults, injected at the system calls the store makes (``os.write``, ``os.open``,
``os.mkdir``, ``os.replace``, ``os.unlink``): a disk that fills up, a folder that refuses new
entries, a process killed half-way through a file. A test cannot fill the machine's disk, and it
runs as root, where a folder's mode 0555 stops nothing; these make the kernel's answers happen
(the same errno, the same short write) at the moment a test chooses. Python's own file objects
do not go through ``os.write``, so only the store's writes meet them.

A subprocess installs one from ``$STORE_FAULT`` (``install_from_env``):
``full:NAME:N`` (the disk fills once the file NAME holds N lines), ``readonly:DIR``,
``kill:NAME:N`` (SIGKILL at the write after N writes to NAME).
"""

from __future__ import annotations

import errno
import os
import signal
from pathlib import Path

REAL = {name: getattr(os, name) for name in ("write", "open", "mkdir", "replace", "rename", "unlink")}


def _name_of(fd: int) -> str:
    try:
        return os.path.basename(os.readlink(f"/proc/self/fd/{fd}"))
    except OSError:
        return ""


class FullDisk:
    """The disk fills up once the file ``name`` holds ``lines`` lines (counted in the file, so
    every process writing it meets the same full disk): the first write past that writes half its
    bytes and returns the short count, as a filling disk does, and every later write to the file
    raises ENOSPC."""

    def __init__(self, name: str, lines: int):
        self.name, self.lines, self.full = name, lines, False

    def write(self, fd, data):
        if _name_of(fd) != self.name:
            return REAL["write"](fd, data)
        if self.full:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        if _recorded(fd) < self.lines:
            return REAL["write"](fd, data)
        self.full = True
        return REAL["write"](fd, bytes(data[: max(1, len(data) // 2)]))

    def patches(self) -> dict:
        return {"write": self.write}


def _recorded(fd: int) -> int:
    """The whole lines in the file behind ``fd`` (an append-only fd cannot be read: reopen it)."""
    with open(f"/proc/self/fd/{fd}", "rb") as fh:
        return fh.read().count(b"\n")


class ReadOnlyDir:
    """``folder`` refuses new entries as the kernel refuses them in a folder of mode 0555 to
    anyone but root: making, renaming into or out of, or removing an entry raises EACCES with the
    entry's path. Files already in it stay writable, as they do."""

    def __init__(self, folder):
        self.folder = os.path.realpath(folder)

    def _inside(self, path) -> bool:
        return os.path.realpath(os.path.dirname(os.path.abspath(os.fspath(path)))) == self.folder

    def _refuse(self, path):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), os.fspath(path))

    def mkdir(self, path, mode=0o777, *, dir_fd=None):
        if self._inside(path):
            self._refuse(path)
        return REAL["mkdir"](path, mode)

    def open(self, path, flags, mode=0o777, *, dir_fd=None):
        if flags & os.O_CREAT and self._inside(path) and not os.path.exists(path):
            self._refuse(path)
        return REAL["open"](path, flags, mode)

    def replace(self, src, dst, **kw):
        if self._inside(src) or self._inside(dst):
            self._refuse(src)
        return REAL["replace"](src, dst, **kw)

    def unlink(self, path, **kw):
        if self._inside(path):
            self._refuse(path)
        return REAL["unlink"](path, **kw)

    def patches(self) -> dict:
        return {"mkdir": self.mkdir, "open": self.open, "replace": self.replace, "rename": self.replace,
                "unlink": self.unlink}


class KillAfter:
    """The process is SIGKILLed (no cleanup, no flush, no ``finally``) at the write that follows
    ``writes`` writes to the file ``name``: a command killed half-way through writing it."""

    def __init__(self, name: str, writes: int):
        self.name, self.left = name, writes

    def write(self, fd, data):
        if _name_of(fd) == self.name:
            if self.left == 0:
                os.kill(os.getpid(), signal.SIGKILL)
            self.left -= 1
        return REAL["write"](fd, data)

    def patches(self) -> dict:
        return {"write": self.write}


def install(fault, setattr_=setattr) -> None:
    """Put ``fault``'s calls in place of ``os``'s (``monkeypatch.setattr`` in-process)."""
    for name, func in fault.patches().items():
        setattr_(os, name, func)


def from_spec(spec: str):
    kind, _, rest = spec.partition(":")
    if kind == "readonly":
        return ReadOnlyDir(Path(rest))
    name, _, n = rest.rpartition(":")
    if kind == "full":
        return FullDisk(name, int(n))
    if kind == "kill":
        return KillAfter(name, int(n))
    raise ValueError(f"STORE_FAULT: expected full:NAME:N, readonly:DIR or kill:NAME:N, got {spec!r}")


def install_from_env() -> None:
    spec = os.environ.get("STORE_FAULT")
    if spec:
        install(from_spec(spec))
