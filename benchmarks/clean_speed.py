"""Plans parsed and cleaned per second, against a bare baseline measured in the same run.

The bare baseline only splits the numbered subgoal text on its numbers and joins it with
"; " (what a naive script would do); the pipeline runs lenient parsing with its findings,
cleaning with rule-based de-duplication, and fusion into the paper's template.

    .venv/bin/python benchmarks/clean_speed.py [--n 20000]
"""

from __future__ import annotations

import argparse
import random
import re
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bridgelang.text.clean import clean_plan  # noqa: E402
from bridgelang.text.fuse import fuse  # noqa: E402
from bridgelang.text.lenient import parse_lenient  # noqa: E402
from bridgelang.text.plan import Plan, PlanObject, Relation, Subgoal, render  # noqa: E402

OBJECTS = ["black_bowl", "plate", "ramekin", "cookie_box", "wine_bottle", "cream_cheese", "basket", "moka_pot"]
VERBS = ["grasp", "place", "pick up", "open", "close", "push", "turn on"]


def sample_texts(n: int, rng: random.Random) -> list[str]:
    out = []
    for _ in range(n):
        objs = rng.sample(OBJECTS, 3)
        plan = Plan(
            tuple(PlanObject(o, "black", "1") for o in objs),
            (Relation(objs[0], "near", objs[1]),),
            tuple(Subgoal(f"{rng.choice(VERBS)} {o}") for o in objs + objs[:1]),
        )
        text = render(plan)
        if rng.random() < 0.3:  # some messy, VLM-like output
            text = "Sure! ```\n" + text.replace("1:", "Step 1: ").replace("<objects>", "<Objects>") + "\n```"
        out.append(text)
    return out


def bare(text: str) -> str:
    body = text.split("<subgoals>")[-1].split("</subgoals>")[0]
    return "; ".join(p.strip() for p in re.split(r"\d+:", body) if p.strip())


def pipeline(text: str) -> str:
    result = parse_lenient(text)
    if not result.plan:
        return clean_plan(Plan())
    return fuse("put the bowl on the plate", "cleaned", result.plan, clean_plan(result.plan))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000)
    n = ap.parse_args().n
    texts = sample_texts(n, random.Random(0))
    for name, fn in (("bare split", bare), ("parse+clean+fuse", pipeline)):
        start = time.perf_counter()
        for t in texts:
            fn(t)
        secs = time.perf_counter() - start
        print(f"{name:18s} {n / secs:10.0f} plans/s ({secs:.2f} s for {n})")


if __name__ == "__main__":
    main()
