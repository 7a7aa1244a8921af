"""What a subgoals section holds besides its steps, taken out before or after they are split.

- A label: a ``Subgoals:`` / ``**Steps**`` / ``### Plan`` line, or ``Subgoals:`` before the first step.
- A markdown table (``| # | action |``, a separator row, one row a step): its header and separator
  rows are dropped, each row becomes one step, numbered by its first cell when that is a number.
- Remarks after or between steps ("These steps complete the task.", "Note: be careful with the
  bowl."): a sentence that opens with a remark's label or with prose's own words (``REMARK_OPENERS``)
  and not with an action. A step with a verb the action list lacks ("Locate the bowl") is not a
  remark; neither is a step in another script.
"""

from __future__ import annotations

import re

from bridgelang.text.plan import plain_words
from bridgelang.text.steps import HEADS, tidy

LABELS = (r"(?:sub[ \t_-]?goals?|steps?|plan|action[ \t]+plan|actions?|task[ \t]+plan|procedure|sequence"
          r"|instructions?)")
_MARK = r"(?:\*\*|__|\*|_)?"  # markdown emphasis around a label
_LABEL_HEAD = (rf"[ \t]*(?:#{{1,6}}[ \t]*)?{_MARK}[ \t]*(?:here[ \t]+(?:is|are)[ \t]+)?(?:the[ \t]+|my[ \t]+)?"
               rf"{LABELS}(?:[ \t]+(?:to[ \t]+follow|for[ \t]+the[ \t]+task))?[ \t]*")
_LABEL_LINE = re.compile(rf"(?im)^{_LABEL_HEAD}:?[ \t]*{_MARK}[ \t]*:?[ \t]*$")
_LABEL_BEFORE_STEP = re.compile(rf"(?im)^{_LABEL_HEAD}{_MARK}[ \t]*:[ \t]*{_MARK}[ \t]*(?=\S)")

_SEPARATOR_ROW = re.compile(r"^\s*\|?\s*:?-+:?\s*(?:\|\s*:?-+:?\s*)*\|?\s*$")
_NUMBER_CELL = re.compile(r"(?i)^(?:step\s*)?#?\s*(\d{1,3})\s*[.:)]?$")

REMARK_LABELS = ("note", "notes", "nb", "remember", "tip", "caution", "warning", "important", "explanation",
                 "reason", "reasoning", "rationale", "summary", "result", "outcome", "comment")
REMARK_OPENERS = (
    "these", "this", "that", "those", "that's", "thus", "hence", "overall", "altogether", "done", "hope",
    "let me", "let's", "i hope", "i have", "i've", "i think", "we have", "we've", "the task", "the plan",
    "the goal", "the above", "the whole", "all steps", "all the steps", "by following", "following these",
    "after these", "once these", "with these", "with this", "in total", "in summary", "to summarize",
    "to summarise", "at this point", "at the end", "be careful", "make sure", "good luck", "in this way",
    "and that's",
)
_LABEL_ALTERNATIVES = "|".join(REMARK_LABELS)
_REMARK_LABEL = re.compile(rf"(?i)^\W*(?:{_LABEL_ALTERNATIVES})\s*[:\-–—]")
# Written with a capital inside a step's text (object names are lower case), a remark starts
# there even without a full stop before it: "2:place bowl on plate These steps complete the task."
_CAPITALISED = "|".join(re.escape(w[0].upper() + w[1:]) for w in REMARK_OPENERS) + "|" + "|".join(
    w.capitalize() + r"\s*:" for w in REMARK_LABELS)
_OPENER_WORDS = tuple(plain_words(w) for w in REMARK_OPENERS)  # "that's" as plain_words writes it: "that s"
_BREAK = re.compile(rf"(?<=[.!?])\s+|\n+|\s+(?=(?:{_CAPITALISED})(?![\w']))")


def drop_labels(body: str) -> tuple[str, bool]:
    """The section without its label lines and a label written before the first step."""
    out = _LABEL_BEFORE_STEP.sub("", _LABEL_LINE.sub("", body))
    return out, out != body


def unroll_tables(body: str) -> tuple[str, bool]:
    """Markdown table rows as step lines: ``| 2 | place bowl on plate |`` -> ``2: place bowl on plate``."""
    lines = body.split("\n")
    out: list[str] = []
    unrolled = False
    i = 0
    while i < len(lines):
        header_next = i + 1 < len(lines) and _is_separator(lines[i + 1]) and "|" in lines[i]
        if header_next or _is_separator(lines[i]):
            i += 2 if header_next else 1
            while i < len(lines) and "|" in lines[i]:
                step = _row_step(lines[i])
                if step:
                    out.append(step)
                i += 1
            unrolled = True
            continue
        out.append(lines[i])
        i += 1
    return ("\n".join(out), True) if unrolled else (body, False)


def _is_separator(line: str) -> bool:
    return "|" in line and _SEPARATOR_ROW.match(line) is not None


def _row_step(line: str) -> str:
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    cells = [c for c in cells if c.strip(" *_`")]
    if not cells:
        return ""
    number = _NUMBER_CELL.match(cells[0])
    if number:
        return f"{number.group(1)}: {' '.join(cells[1:])}" if cells[1:] else ""
    return " ".join(cells)


def drop_remarks(pieces) -> tuple[list[str], bool]:
    """Steps without the remarks written in or after them; a piece that is all remark goes."""
    kept: list[str] = []
    dropped = False
    for piece in pieces:
        parts = [p for p in _BREAK.split(piece) if p and p.strip()]
        steps = [p for p in parts if not is_remark(p)]
        if len(steps) == len(parts):
            kept.append(piece)
            continue
        dropped = True
        if steps:
            kept.append(" ".join(s.strip() for s in steps))
    return kept, dropped


def is_remark(sentence: str) -> bool:
    if _REMARK_LABEL.match(sentence):
        return True
    first = plain_words(tidy(sentence)).split()[:1]
    if not first or first[0] in HEADS:
        return False
    text = plain_words(sentence) + " "
    return any(text.startswith(opener + " ") for opener in _OPENER_WORDS)
