"""A plan cache that wraps any planner: plans are made once and stored in SQLite.

The key is (planner id + config hash, task, hash of the first frame; for a planner that reads
the privileged scene instead of pixels, the hash of the simulator state at that frame). A hit re-parses the
stored raw text, so findings always come from the current parser. A corrupt or foreign file is
an error that names it; nothing is deleted. Writers from several processes (xdist workers) are
safe: SQLite serialises them, and a key written twice keeps its first plan.
"""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path

from bridgelang.planners.result import PlanResult, error_result, image_hash, result_from_text

SCHEMA = """CREATE TABLE IF NOT EXISTS plans (
    key TEXT PRIMARY KEY, planner_id TEXT, config_hash TEXT, task TEXT, image_hash TEXT,
    raw TEXT, status TEXT, error TEXT, latency_s REAL, created_at TEXT, generation TEXT)"""
OPEN_TIMEOUT_S = 30.0
COLUMNS = "key, planner_id, config_hash, task, image_hash, raw, status, error, latency_s, created_at, generation"


def frame_key(image, scene=None) -> str:
    """The first frame's hash; for a planner that reads no image (``scene``), the hash of the
    simulator state at that frame, so each init state still gets its own plan."""
    if image is None and scene is not None:
        return f"state:{scene.state_hash()}"
    return image_hash(image)


class PlanCacheError(RuntimeError):
    """The store cannot be used; the message names the file and what to do."""


class PlanCache:
    def __init__(self, planner, path: str | Path):
        self.planner = planner
        self.path = Path(path)
        self.calls = 0  # plans the wrapped planner had to make
        self.hits = 0
        self.info = planner.info
        self.config_hash = planner.config_hash
        self._db = self._open()

    def _open(self) -> sqlite3.Connection:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        deadline = time.monotonic() + OPEN_TIMEOUT_S
        while True:
            try:
                return self._connect()
            except sqlite3.OperationalError as exc:
                # workers opening a new store together: switching it to WAL can fail at once with
                # "locked" (SQLite's busy wait does not cover that lock); the first switch sticks
                if "locked" in str(exc) and time.monotonic() < deadline:
                    time.sleep(0.05)
                    continue
                raise self._unusable(exc) from exc
            except sqlite3.DatabaseError as exc:
                raise self._unusable(exc) from exc

    def _connect(self) -> sqlite3.Connection:
        db = sqlite3.connect(self.path, timeout=OPEN_TIMEOUT_S)
        try:
            db.execute("PRAGMA journal_mode=WAL")
            db.execute(SCHEMA)
            db.execute("SELECT key, raw, status FROM plans LIMIT 1").fetchall()
            columns = {row[1] for row in db.execute("PRAGMA table_info(plans)")}
            if "generation" not in columns:  # a cache from before finish_reason and usage were kept
                with db:
                    db.execute("ALTER TABLE plans ADD COLUMN generation TEXT")
            return db
        except BaseException:
            db.close()
            raise

    def _unusable(self, exc: Exception) -> PlanCacheError:
        return PlanCacheError(f"{self.path} is not a usable plan cache ({exc}); it was left untouched: "
                              "move it away or delete it to start a new cache")

    @property
    def planner_id(self) -> str:
        return f"{self.planner.info.name}:{self.planner.config_hash}"

    def key(self, image, task: str, scene=None) -> str:
        return f"{self.planner_id}|{task}|{frame_key(image, scene)}"

    def plan(self, image, task: str, scene=None) -> PlanResult:
        key = self.key(image, task, scene)
        row = self._db.execute("SELECT raw, status, error, latency_s, generation FROM plans WHERE key = ?",
                               (key,)).fetchone()
        if row is not None:
            self.hits += 1
            return self._from_row(row)
        self.calls += 1
        result = self.planner.plan(image, task, scene)
        if result.status != "error":  # a timeout or a dead server is retried next time
            self._store(key, task, frame_key(image, scene), result)
        return result

    def plan_many(self, items: list[tuple]) -> list[PlanResult]:
        """Plans for (image, task, scene) items in order: hits from the store, the misses made
        together (the wrapped planner's ``plan_many`` when it has one, else one by one)."""
        results: list[PlanResult | None] = [None] * len(items)
        missing = []
        for i, (image, task, scene) in enumerate(items):
            row = self._db.execute("SELECT raw, status, error, latency_s, generation FROM plans WHERE key = ?",
                                   (self.key(image, task, scene),)).fetchone()
            if row is not None:
                self.hits += 1
                results[i] = self._from_row(row)
            else:
                missing.append(i)
        if missing:
            self.calls += len(missing)
            if hasattr(self.planner, "plan_many") and all(items[i][2] is None for i in missing):
                made = self.planner.plan_many([items[i][:2] for i in missing])
            else:
                made = [self.planner.plan(*items[i]) for i in missing]
            for i, result in zip(missing, made):
                image, task, scene = items[i]
                if result.status != "error":
                    self._store(self.key(image, task, scene), task, frame_key(image, scene), result)
                results[i] = result
        return results

    def _from_row(self, row) -> PlanResult:
        raw, status, error, latency, generation = row
        ids = dict(planner_id=self.planner.info.name, config_hash=self.planner.config_hash, latency_s=latency)
        how = json.loads(generation) if generation else {}
        result = error_result(error, **ids) if status == "error" else \
            result_from_text(raw, **ids, finish_reason=how.get("finish_reason"), usage=how.get("usage"))
        return PlanResult(**{**result.__dict__, "cached": True})

    def _store(self, key, task, frame: str, result: PlanResult) -> None:
        with self._db:
            self._db.execute(
                f"INSERT OR IGNORE INTO plans ({COLUMNS}) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                (key, self.planner.info.name, self.planner.config_hash, task, frame, result.raw,
                 result.status, result.error, result.latency_s, time.strftime("%Y-%m-%dT%H:%M:%S"),
                 json.dumps({"finish_reason": result.finish_reason, "usage": result.usage})),
            )

    def __len__(self) -> int:
        return self._db.execute("SELECT COUNT(*) FROM plans").fetchone()[0]

    def close(self) -> None:
        self._db.close()
