"""Running N shards of one benchmark and merging them: the scheduling is submitit's.

``bridgelang launch --executor slurm --shards 8 -- --suites libero_10 --episodes 50`` submits
a Slurm job array of eight ``pytest bench ... --shard i/8`` jobs; ``--executor local`` runs the
same jobs as local processes (submitit's LocalExecutor), which is how the tests run it. When
every shard has finished, their runs are merged into ``reports/<run-id>``. A failed shard is
reported with its log, and the merge still joins the shards that finished, so
``pytest bench --resume`` can complete the rest.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from bridgelang.core.store import RECORDS
from bridgelang.runner.merge import merge_runs

EXECUTORS = ("local", "slurm")
# what every shard's command sets itself: given again after --, one would silently lose
PER_SHARD = ("--shard", "--run-id", "--reports-dir", "--resume")


@dataclass(frozen=True)
class ShardJob:
    """One shard as a submitit job: runs ``pytest bench`` in the project's root."""

    root: str
    bench_args: tuple[str, ...]
    run_id: str
    reports_dir: str
    shard: str

    def __call__(self) -> int:
        cmd = [sys.executable, "-m", "pytest", "bench", "-q", "-p", "no:cacheprovider", *self.bench_args,
               "--shard", self.shard, "--run-id", self.run_id, "--reports-dir", self.reports_dir]
        print(" ".join(cmd), flush=True)
        return subprocess.run(cmd, cwd=self.root).returncode


def shard_run_id(run_id: str, index: int, count: int) -> str:
    return f"{run_id}-shard{index}of{count}"


@dataclass(frozen=True)
class LaunchResult:
    run_dir: str  # the merged run
    episodes: int  # episodes merged
    shard_exit_codes: tuple[int | None, ...]  # None: the shard's job crashed
    failed: tuple[str, ...]  # per failed shard: why, and its log
    shards: tuple[str, ...]  # the shards' run ids


def check_launch(bench_args: list[str], shards: int, executor: str) -> None:
    """Bad launch options, refused before any job is submitted."""
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; available: {', '.join(EXECUTORS)}")
    if shards < 1:
        raise ValueError(f"--shards {shards}: expected the number of shards, at least 1")
    for arg in bench_args:
        flag = arg.partition("=")[0]
        if flag == "--resume":
            raise ValueError(f"{arg} after --: launch plays new shard runs; continue one with "
                             "`pytest bench --resume <its run id>`, then `bridgelang merge` the shards")
        if flag in PER_SHARD:
            raise ValueError(f"{arg} after --: launch gives every shard its own {flag} (shard i of --shards N, "
                             f"numbered from 0; the run id and reports directory are launch's own --run-id and "
                             f"--reports-dir); drop it from the bench options")


def launch(bench_args: list[str], *, shards: int, run_id: str, reports_dir: Path, executor: str = "local",
           slurm: dict | None = None, root: Path | None = None) -> LaunchResult:
    """Run the shards, wait for them, merge what finished into ``reports_dir/run_id``."""
    check_launch(bench_args, shards, executor)
    import submitit

    reports_dir = Path(reports_dir).resolve()
    root = Path(root or Path(__file__).resolve().parents[2])
    folder = reports_dir / run_id / "launch"
    ex = submitit.AutoExecutor(folder=str(folder), cluster=None if executor == "slurm" else "local")
    params = {"timeout_min": 24 * 60, **(slurm or {})}
    ex.update_parameters(**params)
    jobs_spec = [ShardJob(str(root), tuple(bench_args), shard_run_id(run_id, i, shards), str(reports_dir), f"{i}/{shards}")
                 for i in range(shards)]
    with ex.batch():
        jobs = [ex.submit(spec) for spec in jobs_spec]
    codes, failed = [], []
    for spec, job in zip(jobs_spec, jobs):
        try:
            codes.append(job.result())
        except Exception as exc:  # noqa: BLE001 - a crashed shard is reported, the others still merge
            codes.append(None)
            failed.append(f"{spec.shard}: {type(exc).__name__}: {str(exc)[-500:]} (log: {job.paths.stdout})")
    finished = [reports_dir / s.run_id for s in jobs_spec if (reports_dir / s.run_id / RECORDS).exists()]
    n = merge_runs(finished, reports_dir / run_id)[1] if finished else 0
    return LaunchResult(str(reports_dir / run_id), n, tuple(codes), tuple(failed), tuple(s.run_id for s in jobs_spec))
