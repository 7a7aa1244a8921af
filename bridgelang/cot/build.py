"""``bridgelang dataset build``: (image, task) pairs through a teacher planner into checked
Bridge-CoT records, the paper's 53,192 -> 38,660 made reproducible.

For each source episode: one frame sampled with a recorded seed (from the episode id, so a rerun
samples the same frame); the teacher (any registered planner, typically ``openai`` against a
vLLM server serving Qwen2.5-VL-72B) writes the three-part text with the shared prompt, through
the plan cache; then

- **structure**: the strict parser (``parse_strict``: tags once each and in order, item
  signatures, numbering, known verbs), each failure dropped with its code;
- **QC**: regexes of action-vocabulary consistency: every object a subgoal acts on, and every
  relation's two ends, are listed in ``<objects>``.

Empty instructions, teacher errors and degenerate output are dropped with their reason too, and
the card counts every reason. Records are appended to ``records.jsonl`` and drops to
``dropped.jsonl`` as they are made, so an interrupted build resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import random
import re
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridgelang.planners.cache import PlanCache
from bridgelang.text.plan import Plan, PlanError, parse_strict

RECORDS, DROPPED, CARD, SHEET = "records.jsonl", "dropped.jsonl", "README.md", "review.html"
BATCH = 32  # episodes planned together: the teacher's plan_many keeps its concurrency busy
_NAME = re.compile(r"[a-z0-9_]+(?:-[a-z0-9_]+)*")


@dataclass(frozen=True)
class BuildConfig:
    seed: int = 0  # samples each episode's frame and the review sample
    review_fraction: float = 0.05

    def __post_init__(self):
        if not 0.0 <= self.review_fraction <= 1.0:
            raise ValueError(f"review_fraction must be in [0, 1], got {self.review_fraction!r}")


def frame_index(episode_id: str, n_frames: int, seed: int) -> int:
    """The sampled frame of an episode: seeded by (seed, id), so it never depends on order."""
    digest = hashlib.sha256(f"{seed}|{episode_id}".encode()).digest()
    return random.Random(int.from_bytes(digest[:8], "big")).randrange(n_frames)


def qc_reasons(plan: Plan) -> list[str]:
    """Action-vocabulary consistency beyond the strict grammar."""
    # "black_bowl" names the listed "akita_black_bowl": a name's trailing words name it too
    listed = {"_".join(o.name.split("_")[i:]) for o in plan.objects for i in range(len(o.name.split("_")))}
    out = []
    for r in plan.relations:
        for end in (r.subject, r.target):
            if end not in listed:
                out.append(f"qc:relation_names_unlisted_object:{end}")
    for s in plan.subgoals:
        named = [w for w in s.text.split()[1:] if "_" in w and _NAME.fullmatch(w)]  # names, not words
        out += [f"qc:subgoal_names_unlisted_object:{w}" for w in named if w not in listed and not _part(w, listed)]
    return sorted(set(out))


PARTS = ("drawer", "door", "compartment", "knob", "handle", "lid", "shelf", "burner")


def _part(name: str, listed: set[str]) -> bool:
    """A part of a listed thing: ``middle_drawer_of_cabinet``, or a part a fixture has (``top_drawer``)."""
    owner = name.split("_of_")[-1] if "_of_" in name else None
    return (owner in listed) if owner else name.split("_")[-1] in PARTS


def check(task: str, result) -> tuple[list[str], Plan | None]:
    """(reasons to drop, strict plan): no reasons means the record is kept."""
    if not task.strip():
        return ["empty_instruction"], None
    if result.status == "error":
        return [f"teacher_error:{(result.error or '').split(':', 1)[0]}"], None
    if result.status == "degenerate":
        return [f"degenerate:{result.degenerate}"], None
    try:
        plan = parse_strict(result.raw.strip())
    except PlanError as exc:
        return [f"structure:{exc.code}"], None
    return qc_reasons(plan), plan


class Builder:
    def __init__(self, reader, teacher, out: str | Path, config: BuildConfig = BuildConfig(), batch: int = BATCH):
        self.reader, self.teacher, self.out, self.config, self.batch = reader, teacher, Path(out), config, batch
        self.out.mkdir(parents=True, exist_ok=True)

    def done_ids(self) -> set[str]:
        ids = set()
        for name in (RECORDS, DROPPED):
            path = self.out / name
            if path.exists():
                for line in path.read_text(encoding="utf-8").splitlines():
                    try:
                        ids.add(json.loads(line)["id"])
                    except (ValueError, KeyError):
                        continue  # a line torn by a kill: that episode is made again
        return ids

    def run(self, progress=None) -> dict:
        done = self.done_ids()
        start, batch, skipped = time.perf_counter(), [], len(done)
        for episode in self.reader.episodes():
            if episode.id in done:
                continue
            batch.append(episode)
            if len(batch) >= self.batch:
                self._flush(batch, progress)
                batch = []
        if batch:
            self._flush(batch, progress)
        summary = self.summary()
        summary["resumed_past"] = skipped
        summary["build_s"] = round(time.perf_counter() - start, 1)
        write_card(self.out, summary, self.reader.name, self.teacher)
        write_sheet(self.out, self.config)
        return summary

    def _flush(self, episodes: list, progress) -> None:
        items, picked = [], []
        for ep in episodes:
            image, index, path = self._frame(ep)
            picked.append((index, path))
            items.append((image, ep.task, ep.scene))
        if isinstance(self.teacher, PlanCache):  # resumable, and the misses planned together
            results = self.teacher.plan_many(items)
        else:
            results = [self.teacher.plan(*it) for it in items]
        teacher_id = f"{self.teacher.info.name}:{self.teacher.config_hash}"
        with open(self.out / RECORDS, "a", encoding="utf-8") as kept, open(self.out / DROPPED, "a", encoding="utf-8") as dropped:
            for ep, (index, path), result in zip(episodes, picked, results):
                reasons, _ = check(ep.task, result)
                row = {"id": ep.id, "image": path, "frame_index": index, "task": ep.task, "text": result.raw,
                       "teacher": teacher_id}
                if reasons:
                    dropped.write(json.dumps({**row, "reasons": reasons}) + "\n")
                else:
                    kept.write(json.dumps({**row, "checks": {"structure": "strict", "qc": "ok"}}) + "\n")
                if progress is not None:
                    progress.update(1)

    def _frame(self, ep):
        if ep.image is not None:  # rendered: kept beside the records, which point at it
            return np.asarray(ep.image), 0, self._keep(ep.id, ep.image)
        if ep.stored is not None and len(ep.stored):  # inside the source's files: the picked one kept likewise
            index = frame_index(ep.id, len(ep.stored), self.config.seed)
            image = np.asarray(ep.stored[index])
            return image, index, self._keep(ep.id, image)
        if not ep.frames:
            return None, -1, None
        from PIL import Image

        index = frame_index(ep.id, len(ep.frames), self.config.seed)
        path = ep.frames[index]
        return np.asarray(Image.open(path).convert("RGB")), index, str(path)

    def _keep(self, episode_id: str, image) -> str:
        from PIL import Image

        path = self.out / "images" / (re.sub(r"[^A-Za-z0-9_.-]+", "_", episode_id) + ".png")
        path.parent.mkdir(exist_ok=True)
        Image.fromarray(np.asarray(image, dtype=np.uint8)).save(path)
        return str(path)

    def summary(self) -> dict:
        kept = _lines(self.out / RECORDS)
        dropped = _lines(self.out / DROPPED)
        reasons = Counter(r for row in dropped for r in row["reasons"][:1])  # the first reason decides
        return {"episodes": len(kept) + len(dropped), "kept": len(kept), "dropped": len(dropped),
                "reasons": dict(reasons.most_common())}


def _lines(path: Path) -> list[dict]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue
    return rows


def review_sample(out: Path, config: BuildConfig) -> list[dict]:
    """A seeded ``review_fraction`` of the kept records (at least one, when any are kept)."""
    kept = sorted(_lines(out / RECORDS), key=lambda r: r["id"])
    if not kept or config.review_fraction == 0:
        return []
    k = max(1, round(config.review_fraction * len(kept)))
    return sorted(random.Random(config.seed).sample(kept, k), key=lambda r: r["id"])


def write_card(out: Path, summary: dict, source: str, teacher) -> None:
    lines = ["# Bridge-CoT build", "",
             f"Source: `{source}`. Teacher: `{teacher.info.name}` (config `{teacher.config_hash}`). "
             f"Records: `{RECORDS}` (kept), `{DROPPED}` (dropped, with reasons); review sheet: `{SHEET}`.", "",
             f"- episodes: {summary['episodes']}", f"- kept: {summary['kept']}", f"- dropped: {summary['dropped']}", "",
             "| reason | episodes |", "|---|---:|"]
    lines += [f"| {reason} | {n} |" for reason, n in summary["reasons"].items()] or ["| (none) | 0 |"]
    (out / CARD).write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_sheet(out: Path, config: BuildConfig) -> Path:
    from bridgelang.cot.review import sheet_html

    path = out / SHEET
    path.write_text(sheet_html(review_sample(out, config)), encoding="utf-8")
    return path
