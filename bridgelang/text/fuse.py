"""Fusion: the instruction a policy receives for a task and a plan, by mode name.

| mode            | what the policy receives                                               |
|-----------------|------------------------------------------------------------------------|
| `none`          | the task alone                                                         |
| `cleaned`       | `<task>? <cleaned subgoals>.` (the paper's template and default)       |
| `raw`           | `<task>? <numbered subgoal text>.`, uncleaned                          |
| `full`          | `<task>? <the whole three-part tagged text>.`                          |
| `random`        | `<task>? <random letters, as long as the cleaned subgoals>.`           |
| `common_action` | `<task>? <common action words, as long as the cleaned subgoals>.`      |
| `blank`         | nothing: the empty instruction (what the policy does from the scene)   |
| `shuffled`      | `<task>? <the cleaned subgoals in a seeded random order>.`             |
| `other_plan`    | `<task>? <the cleaned subgoals of another task of the suite>.`         |
| `subgoals_only` | `<cleaned subgoals>.`, without the task sentence                       |

The last four separate one factor each from the paper's six: the scene alone (`blank`), order
and logic with the words kept (`shuffled`), content with the domain's words and a comparable
length kept (`other_plan`: the plan the planner made for ``core.case.donor_task``'s case, which
the caller passes as ``plan`` and ``cleaned``), and the task sentence (`subgoals_only`).
Controls are seeded from (task, init state, seed), so every run of a case gets the same text.

A sequenced delivery (``core.case.DELIVERIES``) sends one cleaned subgoal at a time instead
(``subgoal_instruction``): `sequenced` the subgoal alone (`<subgoal>.`), `sequenced_task` after
the task sentence (`<task>? <subgoal>.`, the `cleaned` template with one clause).
"""

from __future__ import annotations

import random
import string

from bridgelang.core.case import DEFAULT_SEED, MODES, PAPER_MODES, PLANLESS
from bridgelang.core.seeds import derive_seed
from bridgelang.registry import check_name
from bridgelang.text.clean import SEPARATOR
from bridgelang.text.plan import Plan, render

PLANLESS_MODES = PLANLESS  # the modes that need no plan
PLAN_MODES = tuple(m for m in MODES if m not in PLANLESS_MODES)
MODE_SETS = {"all": MODES, "paper": PAPER_MODES}
COMMON_ACTIONS = ("take", "place", "put", "move", "pick", "push", "lift", "open", "close", "turn", "grasp", "drop")
_END = ".?!;,: "


def check_modes(spec: str) -> tuple[str, ...]:
    """Parse ``"a,b"``, ``"all"`` (every mode) or ``"paper"`` (the paper's six) into mode
    names, rejecting unknown ones."""
    names = []
    for part in (m.strip() for m in spec.split(",") if m.strip()):
        names += MODE_SETS.get(part, (part,))
    if not names:
        raise ValueError(f"no fusion mode given in {spec!r}; available: {', '.join(MODES)}, or all, paper")
    return tuple(dict.fromkeys(check_name("fusion mode", m, list(MODES)) for m in names))


def template(task: str, text: str) -> str:
    """``<task>? <text>.`` without doubling the task's or the text's own end punctuation."""
    if not text.strip(_END):
        raise ValueError(f"nothing to append to {task!r}: the plan's subgoal text is empty")
    return f"{task.rstrip(_END)}? {text.strip().rstrip(_END)}."


def control_rng(task: str, init_state: int, seed: int, mode: str) -> random.Random:
    return random.Random(derive_seed(task, init_state, seed, mode, nbytes=8, sep="|"))


def random_string(length: int, rng: random.Random) -> str:
    """Letters and single spaces, exactly ``length`` long, starting and ending with a letter."""
    if length <= 0:
        return ""
    chars = [rng.choice(string.ascii_lowercase)]
    while len(chars) < length:
        space_ok = chars[-1] != " " and len(chars) < length - 1
        chars.append(" " if space_ok and rng.random() < 0.18 else rng.choice(string.ascii_lowercase))
    return "".join(chars)


def common_action_string(length: int, rng: random.Random, avoid: str = "") -> str:
    """Common action words joined by spaces, cut to exactly ``length`` characters."""
    banned = set(avoid.lower().split())
    words = [w for w in COMMON_ACTIONS if w not in banned] or list(COMMON_ACTIONS)
    out = ""
    while len(out) < length:
        out = (out + " " + rng.choice(words)) if out else rng.choice(words)
    out = out[:length]
    if out.endswith(" "):  # never end on a space: replace it with a letter of the last word
        out = out[:-1] + "s"
    return out


def shuffled_clauses(cleaned: str, rng: random.Random) -> str:
    """The cleaned subgoals in a random order other than their own (where there is one: a single
    clause, or identical ones, stay as they are)."""
    clauses = cleaned.split(SEPARATOR)
    order = list(range(len(clauses)))
    rng.shuffle(order)
    out = [clauses[i] for i in order]
    if out == clauses and len(set(clauses)) > 1:  # the draw kept the order: rotate it by one
        out = clauses[1:] + clauses[:1]
    return SEPARATOR.join(out)


def fuse(task: str, mode: str, plan: Plan | None = None, cleaned: str | None = None, *, init_state: int = 0,
         seed: int = DEFAULT_SEED) -> str:
    """The instruction for ``mode``. ``cleaned`` is the plan's cleaned subgoals
    (``text.clean.clean_plan``), cleaned once by the caller, which records it: the ``cleaned``
    mode appends it, ``random`` and ``common_action`` match its length."""
    check_name("fusion mode", mode, list(MODES))
    if mode == "none":
        return task
    if mode == "blank":
        return ""
    if plan is None or cleaned is None:
        raise ValueError(f"fusion mode {mode!r} needs a plan and its cleaned subgoals; only 'none' and 'blank' work "
                         "without one")
    if mode in ("cleaned", "other_plan"):
        return template(task, cleaned)
    if mode == "subgoals_only":
        if not cleaned.strip(_END):
            raise ValueError(f"nothing to send for {task!r}: the plan's subgoal text is empty")
        return cleaned.strip().rstrip(_END) + "."
    if mode == "raw":
        return template(task, plan.subgoal_text())
    if mode == "full":
        return template(task, render(plan))
    rng = control_rng(task, init_state, seed, mode)
    if mode == "shuffled":
        return template(task, shuffled_clauses(cleaned, rng))
    if mode == "random":
        return template(task, random_string(len(cleaned), rng))
    return template(task, common_action_string(len(cleaned), rng, avoid=task))


def subgoal_instruction(task: str, delivery: str, subgoal: str) -> str:
    """What a sequenced delivery tells the policy while ``subgoal`` is the current one."""
    if delivery == "sequenced_task":
        return template(task, subgoal)
    if delivery != "sequenced":
        raise ValueError(f"delivery {delivery!r} sends no single subgoal; expected sequenced or sequenced_task")
    if not subgoal.strip(_END):
        raise ValueError(f"nothing to send for {task!r}: the subgoal is empty")
    return subgoal.strip().rstrip(_END) + "."
