"""The durable store of a run: ``reports/<run-id>/`` with ``run.json`` and ``episodes.jsonl``.

Every episode is appended as one JSON line under an exclusive lock (xdist workers share the
file), then flushed and fsynced, so a run killed at any moment loses at most the episodes in
flight. A kill in the middle of a write leaves a torn last line: readers skip it and say so,
and the next writer (``--resume``) cuts it off before appending.
"""

from __future__ import annotations

import fcntl
import json
import os
import secrets
import subprocess
import sys
import time
from pathlib import Path

from bridgelang.core.record import EpisodeRecord
from bridgelang.core.run import META, RunMeta

RECORDS = "episodes.jsonl"
VIDEOS = "videos.jsonl"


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


def append_line(path: Path, line: str) -> None:
    """Append one line durably: locked, flushed and fsynced before returning."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", encoding="utf-8") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            fh.write(line.rstrip("\n") + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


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
    with open(path, "rb+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        data = fh.read()
        if not data or data.endswith(b"\n"):
            return False
        fh.truncate(data.rfind(b"\n") + 1)
        fh.flush()
        os.fsync(fh.fileno())
        return True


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
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(meta.to_dict(), indent=2, default=str) + "\n")
    tmp.replace(path)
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
