"""Store faults: a disk that fills up mid-run, a reports folder that is not writable, a merge
killed half-way. Each must end in one clear error naming the path and the cause (no traceback),
leave the records already written whole and readable, and let ``--resume`` (or the same merge
again) complete the run. The faults are stand-ins injected at the store's system calls
(``tests/store_faults.py``); the bench runs are the bench plugin as ``pytest bench`` loads it,
playing a stand-in session (named as one below) in place of ``BenchSession``: no simulator.
Each test prints the messages it got (``-s`` shows them)."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from bridgelang.core.errors import StoreError
from bridgelang.core.run import RunMeta
from bridgelang.core.store import (
    RECORDS,
    append_record,
    read_lines,
    read_run,
    recorded_case_ids,
    repair_torn_tail,
    write_meta,
)
from tests import store_faults as faults
from tests.factories import record

ROOT = Path(__file__).resolve().parents[1]
CASES = 20  # the stand-in bench's cases: libero_goal's 10 tasks x init state 0 x modes none, cleaned


def show(capsys, text: str) -> None:
    """Print past capsys, so ``-s`` shows the message while the test still reads what it captured."""
    with capsys.disabled():
        print(text)


def _records(n: int, run_id: str = "r") -> list:
    return [record(run_id=run_id, task_id=t, init_state=i, success=(t + i) % 3 != 0) for t in range(10)
            for i in range(3)][:n]


def _run(root: Path, name: str, recs: list, digest: str = "h1") -> Path:
    d = root / name
    write_meta(d, RunMeta(run_id=name, config_hash=digest, run_config={}))
    for r in recs:
        append_record(d / RECORDS, r)
    return d


# -- a full disk ----------------------------------------------------------------------------------
def test_a_full_disk_mid_append_names_the_path_and_keeps_every_record_before_it(tmp_path, monkeypatch, capsys):
    recs, path = _records(6), tmp_path / RECORDS
    faults.install(faults.FullDisk(RECORDS, 4), monkeypatch.setattr)
    for r in recs[:4]:
        append_record(path, r)
    with pytest.raises(StoreError) as err:
        append_record(path, recs[4])  # half its bytes reach the file, then ENOSPC
    message = str(err.value)
    show(capsys, f"full disk, store: {message}")
    assert message == (f"cannot append to {path}: the disk is full (no space left on device); "
                       "the line was not written, and the records before it are intact")
    assert path.read_bytes().endswith(b"\n")  # the half line was cut back off
    monkeypatch.undo()  # space is freed
    assert [r.case_id for r in read_run(tmp_path, need_meta=False)[1]] == [r.case_id for r in recs[:4]]
    assert "torn" not in capsys.readouterr().err
    for r in recs:  # what --resume does: append what is not recorded
        if r.case_id not in recorded_case_ids(tmp_path):
            append_record(path, r)
    assert [d["case_id"] for d in read_lines(path)] == [r.case_id for r in recs]  # each case once


def test_a_torn_line_the_store_could_not_cut_back_is_skipped_by_readers_and_cut_off_by_resume(tmp_path, monkeypatch,
                                                                                              capsys):
    recs, path = _records(5), tmp_path / RECORDS
    faults.install(faults.FullDisk(RECORDS, 3), monkeypatch.setattr)

    def no_truncate(fd, length):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(os, "ftruncate", no_truncate)
    for r in recs[:3]:
        append_record(path, r)
    with pytest.raises(StoreError) as err:
        append_record(path, recs[3])
    monkeypatch.undo()
    message = str(err.value)
    show(capsys, f"full disk, cut-back failed: {message}")
    assert message.startswith(f"cannot append to {path}: the disk is full (no space left on device); "
                              "a torn last line may remain: readers skip it and say so, and --resume cuts it off")
    assert not path.read_bytes().endswith(b"\n")
    assert [d["case_id"] for d in read_lines(path)] == [r.case_id for r in recs[:3]]
    warning = capsys.readouterr().err.strip()
    show(capsys, f"reader: {warning}")
    assert warning == f"warning: {path}:4: skipping a torn last line (the run was killed while writing it)"
    assert repair_torn_tail(path)
    append_record(path, recs[3])
    assert [d["case_id"] for d in read_lines(path)] == [r.case_id for r in recs[:4]]


STANDIN_CONFTEST = '''
import sys
sys.path.insert(0, {root!r})
from tests.store_faults import install_from_env
install_from_env()  # the stand-in fault $STORE_FAULT names, before the plugin writes anything
from bench.conftest import *  # noqa: F401,F403 - the bench plugin itself: options, hooks, fixtures
import pytest
from bench.conftest import _run_dir
from bridgelang.core.record import EpisodeRecord
from bridgelang.core.store import RECORDS, append_record


class StandInSession:
    """A stand-in for BenchSession (no simulator): every case succeeds at once, and its record
    is appended to the run's store as the real session appends it."""

    config_hash = "standin"

    def __init__(self, run_id, records_path):
        self.run_id, self.records_path = run_id, records_path

    def run(self, case):
        record = EpisodeRecord(case.suite, case.task_id, case.init_state, case.seed, case.mode, run_id=self.run_id,
                               config_hash=self.config_hash, success=True)
        append_record(self.records_path, record)
        return record


@pytest.fixture(scope="session")
def bench_session(pytestconfig):
    yield StandInSession(pytestconfig._bridgelang_run_id, _run_dir(pytestconfig) / RECORDS)
'''


def _bench(tmp_path, reports: Path, *args, fault: str = ""):
    where = tmp_path / "standin_bench"
    if not where.exists():
        where.mkdir()
        (where / "conftest.py").write_text(textwrap.dedent(STANDIN_CONFTEST.format(root=str(ROOT))))
        (where / "test_libero.py").write_text((ROOT / "bench" / "test_libero.py").read_text())
    cmd = [sys.executable, "-m", "pytest", str(where), "-q", "-p", "no:cacheprovider", "--rootdir", str(where),
           "--reports-dir", str(reports), "--suites", "libero_goal", "--modes", "none,cleaned", "--episodes", "1",
           "--plan-cache", "off", *args]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "STORE_FAULT": fault}
    return subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=1200, env=env, cwd=tmp_path)


def _lines_with(text: str, *needles: str) -> list[str]:
    return [line for line in text.splitlines() if any(n in line for n in needles)]


def test_the_bench_stops_at_a_full_disk_with_the_path_and_resume_completes_the_run(tmp_path):
    reports = tmp_path / "reports"
    path = reports / "full" / RECORDS
    # two workers share the disk: it fills once the run's records file holds 7 lines
    out = _bench(tmp_path, reports, "--run-id", "full", "-n", "2", fault=f"full:{RECORDS}:7")
    text = out.stdout + out.stderr
    shown = _lines_with(text, "cannot append", "Interrupted", "stopped:", "recorded before it", "gate:")
    print("full disk, bench:\n" + "\n".join(shown))
    assert out.returncode == 2, text[-4000:]  # pytest's "interrupted": the run stopped, not an internal error
    assert "Traceback" not in text and "INTERNALERROR" not in text
    cause = (f"cannot append to {path}: the disk is full (no space left on device); the line was not written, "
             f"and the records before it are intact; the run stopped: make room or fix the folder, then continue "
             f"it with --resume full")
    assert f"stopped: {cause}" in text and f"episode played but not recorded: {cause}" in text
    assert f"recorded before it, whole and readable: 7 episodes in {path}" in text
    assert path.read_bytes().endswith(b"\n") and len(read_lines(path)) == 7
    resumed = _bench(tmp_path, reports, "--resume", "full")
    text = resumed.stdout + resumed.stderr
    print("resume:\n" + "\n".join(_lines_with(text, "resumed:", "passed", "records:")))
    assert resumed.returncode == 0, text[-4000:]
    assert "resumed: 7 cases were already recorded and were not played again" in text
    assert f"{CASES - 7} passed, 7 deselected" in text
    ids = [d["case_id"] for d in read_lines(path)]
    assert len(ids) == CASES and len(set(ids)) == CASES  # every case, exactly once
    assert {i.split("-")[-1] for i in ids} == {"none", "cleaned"} and len(read_run(reports / "full")[0].resumed) == 1


# -- a reports folder that is not writable --------------------------------------------------------
def test_a_read_only_reports_folder_is_refused_by_the_bench_before_any_episode(tmp_path):
    reports = tmp_path / "reports"
    reports.mkdir()
    reports.chmod(0o555)  # what stops a user; root (as the tests run here) passes it, so the stand-in refuses too
    try:
        out = _bench(tmp_path, reports, "--run-id", "ro", fault=f"readonly:{reports}")
    finally:
        reports.chmod(0o755)
    text = out.stdout + out.stderr
    print("read-only reports folder, bench: " + "\n".join(_lines_with(text, "cannot write")))
    assert out.returncode == 4, text[-4000:]  # pytest's usage error, at configure time
    assert (f"ERROR: cannot write {reports / 'ro' / RECORDS}: {reports} is not writable (Permission denied); "
            "no episode was played (--reports-dir names where runs are written)") in out.stderr
    assert "Traceback" not in text and "passed" not in text
    assert list(reports.iterdir()) == []


def test_a_run_folder_that_stops_taking_files_fails_the_append_naming_it(tmp_path, monkeypatch):
    run = _run(tmp_path, "r", _records(2))
    (run / RECORDS).rename(run / "kept.jsonl")  # the records file must be made again, in a folder that refuses it
    faults.install(faults.ReadOnlyDir(run), monkeypatch.setattr)
    with pytest.raises(StoreError) as err:
        append_record(run / RECORDS, _records(3)[2])
    print(f"read-only run folder, store: {err.value}")
    assert str(err.value) == f"cannot append to {run / RECORDS}: {run} is not writable (Permission denied)"


def test_merge_into_a_read_only_folder_is_one_error_line_and_leaves_nothing(tmp_path, monkeypatch, capsys):
    from bridgelang.cli import main

    a, b = _run(tmp_path, "a", _records(4)), _run(tmp_path, "b", _records(8)[4:])
    out = tmp_path / "merged"
    out.mkdir()
    faults.install(faults.ReadOnlyDir(out), monkeypatch.setattr)
    assert main(["merge", str(a), str(b), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    show(capsys, f"read-only merge folder, CLI: {err}")
    assert err == (f"bridgelang: error: cannot write {out / RECORDS}: {out} is not writable (Permission denied); "
                   f"nothing was merged ({out} holds no run) and the runs merged from are untouched")
    assert list(out.iterdir()) == []


# -- a merge killed half-way ----------------------------------------------------------------------
def test_a_merge_killed_half_way_leaves_no_half_run_and_the_same_merge_completes_it(tmp_path, capsys):
    from bridgelang.cli import main

    recs = _records(12)
    a, b = _run(tmp_path, "a", recs[:8]), _run(tmp_path, "b", recs[5:])
    before = {d: (d / RECORDS).read_bytes() for d in (a, b)}
    out = tmp_path / "merged"
    code = ("import sys; from tests.store_faults import install_from_env; install_from_env(); "
            "from bridgelang.cli import main; sys.exit(main(sys.argv[1:]))")
    killed = subprocess.run([sys.executable, "-c", code, "merge", str(a), str(b), "--out", str(out)], check=False,
                            capture_output=True, text=True, timeout=600, cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT), "STORE_FAULT": f"kill:{RECORDS}.tmp:5"})
    assert killed.returncode == -9, killed.stdout + killed.stderr  # SIGKILL, mid-merge
    partial = (out / f"{RECORDS}.tmp").read_text().splitlines()
    left = sorted(p.name for p in out.iterdir())
    show(capsys, f"killed merge: exit {killed.returncode} with {len(partial)} of 12 records in its temporary file; "
                 f"{out} holds {left}")
    assert len(partial) == 5 and left == [f"{RECORDS}.tmp"]  # killed half-way; no run.json, no episodes.jsonl
    with pytest.raises(FileNotFoundError) as err:
        read_run(out)
    show(capsys, f"killed merge, reader: {err.value}")
    assert str(err.value) == (f"{out / RECORDS} not found: expected a run directory written by `pytest bench` "
                              "(reports/<run-id>)")
    assert main(["merge", str(a), str(b), "--out", str(out)]) == 0
    done = capsys.readouterr().out.strip()
    show(capsys, f"merge again: {done}")
    assert done == f"merged 2 runs into {out}: 12 episodes, config h1"
    meta, merged = read_run(out)
    assert sorted(r.case_id for r in merged) == sorted(r.case_id for r in recs) and len(merged) == 12
    assert [m.run_id for m in meta.merged_from] == ["a", "b"] and not (out / f"{RECORDS}.tmp").exists()
    assert {d: (d / RECORDS).read_bytes() for d in (a, b)} == before  # the merged runs were only read


def test_a_merge_on_a_full_disk_leaves_no_run_and_the_same_merge_completes_it_once_there_is_room(tmp_path, monkeypatch,
                                                                                                capsys):
    from bridgelang.cli import main

    recs = _records(10)
    a, b = _run(tmp_path, "a", recs[:6]), _run(tmp_path, "b", recs[6:])
    out = tmp_path / "merged"
    faults.install(faults.FullDisk(f"{RECORDS}.tmp", 4), monkeypatch.setattr)
    assert main(["merge", str(a), str(b), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    show(capsys, f"full disk, merge CLI: {err}")
    assert err == (f"bridgelang: error: cannot write {out / RECORDS}: the disk is full (no space left on device); "
                   f"nothing was merged ({out} holds no run) and the runs merged from are untouched")
    assert "Traceback" not in err and list(out.iterdir()) == []  # nor the temporary file
    monkeypatch.undo()
    assert main(["merge", str(a), str(b), "--out", str(out)]) == 0
    assert len(read_run(out)[1]) == 10
