"""The durable store of a run: ``reports/<run-id>/`` with ``run.json`` and ``episodes.jsonl``.

Every episode is appended as one JSON line under an exclusive lock (xdist workers share the
file), then flushed and fsynced, so a run killed at any moment loses at most the episodes in
flight. A kill in the middle of a write leaves a torn last line: readers skip it and say so,
and the next writer (``--resume``) cuts it off before appending.

A write that fails (a full disk, a folder that is not writable) raises ``StoreError`` naming the
path and the cause. An append that fails part-way is cut back to where the line began, under
the lock, so the records before it stay whole; ``run.json`` and a merged run's records are
written to a temporary file beside them and renamed into place, so a reader sees the old file
or the new one, never half of one.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import secrets
import subprocess
import sys
import time
from pathlib import Path

from bridgelang.core.errors import StoreError
from bridgelang.core.record import EpisodeRecord
from bridgelang.core.run import META, RunMeta

RECORDS = "episodes.jsonl"
VIDEOS = "videos.jsonl"
DISK_FULL = frozenset({errno.ENOSPC, errno.EDQUOT})
NOT_WRITABLE = frozenset({errno.EACCES, errno.EPERM, errno.EROFS})


def new_run_id() -> str:
    return time.strftime("%Y%m%d-%H%M%S") + "-" + secrets.token_hex(3)


def git_commit() -> str | None:
    """The checkout's commit, with "+dirty" when tracked files have uncommitted changes."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def store_error(path: Path, exc: OSError, doing: str) -> StoreError:
    """The one wording of a failed write: what was being written, and the cause in words."""
    if exc.errno in DISK_FULL:
        cause = "the disk is full (no space left on device)"
    elif exc.errno in NOT_WRITABLE:
        cause = f"{_unwritable(Path(exc.filename or path))} is not writable ({exc.strerror})"
    else:
        cause = exc.strerror or str(exc)
    return StoreError(f"cannot {doing} {path}: {cause}")


def _unwritable(path: Path) -> Path:
    """The file or folder a refused write names: a file that exists, else the folder it would be made in."""
    return path if path.exists() else path.parent


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:  # os.write may write less than asked (a filling disk does)
        view = view[os.write(fd, view):]


def append_line(path: Path, line: str) -> None:
    """Append one line durably: locked, flushed and fsynced before returning. A failed write is
    cut back to where the line began, so the file never keeps half a line it can avoid."""
    path = Path(path)
    data = (line.rstrip("\n") + "\n").encode("utf-8")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    except OSError as exc:
        raise store_error(path, exc, "append to") from exc
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        start = os.fstat(fd).st_size  # under the lock no other writer moves the end
        try:
            _write_all(fd, data)
            os.fsync(fd)
        except OSError as exc:
            error = store_error(path, exc, "append to")
            raise StoreError(f"{error}; {_cut_back(fd, start)}") from exc
    finally:
        os.close(fd)  # and with it the lock


def _cut_back(fd: int, start: int) -> str:
    """Truncate a failed append back to where its line began; says what the file holds now."""
    try:
        os.ftruncate(fd, start)
        os.fsync(fd)
    except OSError:
        return ("a torn last line may remain: readers skip it and say so, and --resume cuts it off; "
                "the records before it are intact")
    return "the line was not written, and the records before it are intact"


def append_record(path: Path, record: EpisodeRecord) -> None:
    append_line(path, record.to_json())


def read_lines(path: Path, *, while_written: bool = False) -> list[dict]:
    """The JSON lines of ``path``. A torn last line (a write cut off by a kill) is skipped with a
    warning; a corrupt line anywhere else is an error naming the line. ``while_written``: the
    file is being appended to (xdist workers): read it under a shared lock, so a line in the
    middle of being written is never mistaken for a torn one."""
    if while_written:
        with open(path, encoding="utf-8") as fh:
            fcntl.flock(fh, fcntl.LOCK_SH)
            try:
                text = fh.read()
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)
    else:
        text = Path(path).read_text(encoding="utf-8")
    lines = text.split("\n")
    out = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError as exc:
            if n == len(lines) and not text.endswith("\n"):
                print(f"warning: {path}:{n}: skipping a torn last line (the run was killed while writing it)",
                      file=sys.stderr)
                continue
            raise ValueError(f"{path}:{n}: not a JSON record ({exc.msg})") from exc
    return out


def read_records(path: Path) -> list[EpisodeRecord]:
    return [EpisodeRecord.from_dict(d) for d in read_lines(path)]


def repair_torn_tail(path: Path) -> bool:
    """Cut a torn last line off ``path`` so that appends start on a line of their own."""
    if not path.exists():
        return False
    try:
        with open(path, "rb+") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            data = fh.read()
            if not data or data.endswith(b"\n"):
                return False
            fh.truncate(data.rfind(b"\n") + 1)
            fh.flush()
            os.fsync(fh.fileno())
            return True
    except OSError as exc:
        raise store_error(path, exc, "repair the torn last line of") from exc


def check_writable(run_dir: Path) -> None:
    """Raise ``StoreError`` now, before any episode is played, when the run's records could not be
    appended: its folder cannot be made or written, or its records file is not writable. A real
    probe (a file made and removed), since permission bits alone do not stop every writer."""
    run_dir = Path(run_dir)
    probe = run_dir / f".write-probe-{os.getpid()}"
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        os.unlink(probe)
    except OSError as exc:
        raise store_error(run_dir / RECORDS, exc, "write") from exc
    if (run_dir / RECORDS).exists():
        try:
            os.close(os.open(run_dir / RECORDS, os.O_WRONLY | os.O_APPEND))
        except OSError as exc:
            raise store_error(run_dir / RECORDS, exc, "append to") from exc


def write_atomic(path: Path, lines, *, before_rename=None) -> None:
    """Write ``lines`` (strings, each written as one line) to ``path`` through a temporary file
    beside it, fsynced and renamed into place: a reader, or a process killed half-way, sees the
    old file or the whole new one. ``before_rename`` runs once the temporary file is whole (a
    merge writes ``run.json`` there). A failure removes the temporary file and leaves ``path`` as
    it was."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
        try:
            for line in lines:
                _write_all(fd, (line.rstrip("\n") + "\n").encode("utf-8"))
            os.fsync(fd)
        finally:
            os.close(fd)
        if before_rename is not None:
            before_rename()
        os.replace(tmp, path)
    except StoreError:
        _remove(tmp)
        raise
    except OSError as exc:
        _remove(tmp)
        raise store_error(path, exc, "write") from exc
    _fsync_dir(path.parent)


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` survive a power cut (the directory entry is the folder's data).
    Best effort: the rename has happened, and every reader already sees the whole new file."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _remove(path: Path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass  # never made, or the folder refuses even that: the write's own error is the one to report


def read_meta(run_dir: Path) -> RunMeta:
    path = Path(run_dir) / META
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: expected a run directory written by `pytest bench` (reports/<run-id>)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    return RunMeta.from_dict(data, str(path))


def write_meta(run_dir: Path, meta: RunMeta) -> Path:
    """Write ``run.json`` atomically (a reader never sees half of it)."""
    path = Path(run_dir) / META
    write_atomic(path, [json.dumps(meta.to_dict(), indent=2, default=str)])
    return path


def read_run(run_dir: Path, *, need_meta: bool = True) -> tuple[RunMeta | None, list[EpisodeRecord]]:
    """A run directory's run.json (None when absent and not needed) and its records, each linked
    to its replay video when the run has one."""
    run_dir = Path(run_dir)
    records_path = run_dir / RECORDS
    if not records_path.exists():
        raise FileNotFoundError(f"{records_path} not found: expected a run directory written by `pytest bench` (reports/<run-id>)")
    meta = read_meta(run_dir) if need_meta or (run_dir / META).exists() else None
    records = read_records(records_path)
    videos = read_videos(run_dir)
    for r in records:
        r.video = videos.get(r.case_id)
    return meta, records


def recorded_case_ids(run_dir: Path) -> set[str]:
    path = Path(run_dir) / RECORDS
    return {d["case_id"] for d in read_lines(path)} if path.exists() else set()


def read_videos(run_dir: Path) -> dict[str, str]:
    """case id -> the video's path relative to the run directory."""
    path = Path(run_dir) / VIDEOS
    return {d["case_id"]: d["video"] for d in read_lines(path)} if path.exists() else {}
