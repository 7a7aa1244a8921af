"""``bridgelang dataset build``: (image, task) pairs through a teacher planner into checked
Bridge-CoT records, the paper's 53,192 -> 38,660 made reproducible.

For each source episode: one frame sampled with a recorded seed (from the episode id, so a rerun
samples the same frame); the teacher (any registered planner, typically ``openai`` against a
vLLM server serving Qwen2.5-VL-72B) writes the three-part text with the shared prompt, through
the plan cache; then

- **structure**: the strict parser (``parse_strict``: tags once each and in order, item
  signatures, numbering, known verbs), each failure dropped with its code;
- **QC**: regexes of action-vocabulary consistency: every object a subgoal acts on, and every
  relation's two ends, are listed in ``<objects>`` (``names_listed`` says which other wordings
  of a listed name count: side, package, number, word order; never another colour).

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

from bridgelang.cot.review import sheet_html
from bridgelang.planners.cache import PlanCache
from bridgelang.text.plan import Plan, PlanError, parse_strict

RECORDS, DROPPED, CARD, SHEET = "records.jsonl", "dropped.jsonl", "README.md", "review.html"
RECHECKED = " Checks re-applied by `dataset recheck`."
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
    """Action-vocabulary consistency beyond the strict grammar: every name a subgoal uses, and
    every relation's two ends, name a listed object (or a part of one, or the table)."""
    listed = listed_forms(plan)
    sets = {frozenset(f.split("_")) for f in listed}
    out = []
    for r in plan.relations:
        for end in (r.subject, r.target):
            if end not in listed:
                out.append(f"qc:relation_names_unlisted_object:{end}")
    for s in plan.subgoals:
        named = [w for w in s.text.split()[1:] if "_" in w and _NAME.fullmatch(w)]  # names, not words
        out += [f"qc:subgoal_names_unlisted_object:{w}" for w in named if not names_listed(w, listed, sets)]
    return sorted(set(out))


PARTS = ("drawer", "door", "compartment", "knob", "handle", "lid", "shelf", "burner")
# how a subgoal may name one listed thing in other words; a colour or material word is not among
# them: "white_mug" against a listed porcelain_mug and white_yellow_mug is a real inconsistency
SIDES = ("left", "right", "front", "back", "near", "far", "first", "second", "other", "top", "bottom", "middle")
PACKAGING = ("box", "bottle", "can", "carton", "jar", "packet", "bag")


def _forms(name: str) -> set[str]:
    """A name and its other spellings of the same thing: without "and", and in the singular."""
    words = [w for w in name.split("_") if w != "and"] or [name]
    forms = {"_".join(words)}
    if len(words[-1]) > 3 and words[-1].endswith("s") and not words[-1].endswith("ss"):
        forms.add("_".join(words[:-1] + [words[-1][:-1]]))
    return forms


def listed_forms(plan: Plan) -> set[str]:
    """The listed objects as a subgoal may name them: "black_bowl" names the listed
    "akita_black_bowl" (a name's trailing words name it too), "cookie" names "cookies"."""
    listed = set()
    for o in plan.objects:
        words = o.name.split("_")
        for i in range(len(words)):
            listed |= {"_".join(words[i:])} | _forms("_".join(words[i:]))
    return listed


def names_listed(name: str, listed: set[str], sets: set[frozenset]) -> bool:
    """Whether ``name`` names a listed object: as listed; a part of one (``top_drawer``,
    ``middle_drawer_of_cabinet``); the table, which is the workspace and never listed
    (``table_center``); one of several told apart by side (``left_plate``); by its package
    (``cream_cheese_box``); in the plural (``moka_pots``); with its words in another order
    (``yellow_and_white_mug`` for ``white_yellow_mug``)."""
    words = name.split("_")
    if words[0] == "table" or _part(name, listed):
        return True
    while len(words) > 1 and words[0] in SIDES:
        words = words[1:]
    if len(words) > 1 and words[-1] in PACKAGING:
        words = words[:-1]
    return any(f in listed or frozenset(f.split("_")) in sets for f in _forms("_".join(words)) | {name})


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
        return self.summary_of(self.out)

    @staticmethod
    def summary_of(out: Path) -> dict:
        kept = read_jsonl(out / RECORDS)
        dropped = read_jsonl(out / DROPPED)
        reasons = Counter(r for row in dropped for r in row["reasons"][:1])  # the first reason decides
        return {"episodes": len(kept) + len(dropped), "kept": len(kept), "dropped": len(dropped),
                "reasons": dict(reasons.most_common())}


def read_jsonl(path: Path) -> list[dict]:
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
    kept = sorted(read_jsonl(out / RECORDS), key=lambda r: r["id"])
    if not kept or config.review_fraction == 0:
        return []
    k = max(1, round(config.review_fraction * len(kept)))
    return sorted(random.Random(config.seed).sample(kept, k), key=lambda r: r["id"])


def recheck(out: str | Path, config: BuildConfig = BuildConfig()) -> dict:
    """The checks applied again to a finished build's texts, as they stand now: every kept record
    and every structure or QC drop is parsed and QC'd afresh and lands in ``records.jsonl`` or
    ``dropped.jsonl`` accordingly; nothing is planned again. Drops for other reasons (empty
    instruction, teacher error, degenerate output) stay as they were. Returns the summary with
    ``moved``: how many went each way."""
    out = Path(out)
    kept, dropped, moved = [], [], Counter()
    for row in read_jsonl(out / RECORDS) + read_jsonl(out / DROPPED):
        before = row.get("reasons", [])
        if before and not before[0].startswith(("structure:", "qc:")):
            dropped.append(row)
            continue
        try:
            reasons = qc_reasons(parse_strict(row["text"].strip()))
        except PlanError as exc:
            reasons = [f"structure:{exc.code}"]
        base = {k: v for k, v in row.items() if k not in ("reasons", "checks")}
        (dropped if reasons else kept).append({**base, "reasons": reasons} if reasons else
                                              {**base, "checks": {"structure": "strict", "qc": "ok"}})
        moved[f"{'dropped' if before else 'kept'} -> {'dropped' if reasons else 'kept'}"] += 1
    for name, rows in ((RECORDS, kept), (DROPPED, dropped)):
        tmp = out / (name + ".tmp")
        tmp.write_text("".join(json.dumps(r) + "\n" for r in rows), encoding="utf-8")
        tmp.replace(out / name)  # whole or not at all: a kill leaves the old files
    summary = {**Builder.summary_of(out), "moved": dict(sorted(moved.items()))}
    card = (out / CARD).read_text(encoding="utf-8").splitlines() if (out / CARD).exists() else []
    line = next((x for x in card if x.startswith("Source:")), "Source: (unknown: no card).")
    source = line.split(" Records:")[0].replace(RECHECKED, "").rstrip()
    _write_card(out, summary, f"{source}{RECHECKED}")
    write_sheet(out, config)
    return summary


def write_card(out: Path, summary: dict, source: str, teacher) -> None:
    _write_card(out, summary, f"Source: `{source}`. Teacher: `{teacher.info.name}` (config `{teacher.config_hash}`).")


def _write_card(out: Path, summary: dict, header: str) -> None:
    lines = ["# Bridge-CoT build", "",
             f"{header} Records: `{RECORDS}` (kept), `{DROPPED}` (dropped, with reasons); review sheet: `{SHEET}`.", "",
             f"- episodes: {summary['episodes']}", f"- kept: {summary['kept']}", f"- dropped: {summary['dropped']}", "",
             "| reason | episodes |", "|---|---:|"]
    lines += [f"| {reason} | {n} |" for reason, n in summary["reasons"].items()] or ["| (none) | 0 |"]
    (out / CARD).write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_sheet(out: Path, config: BuildConfig) -> Path:
    path = out / SHEET
    path.write_text(sheet_html(review_sample(out, config)), encoding="utf-8")
    return path
