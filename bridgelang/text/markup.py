"""Markup as chat models and their front ends mangle it, undone before the sections are read.

- HTML-escaped answers (``&lt;subgoals&gt; ... &lt;/subgoals&gt;``, ``&amp;``, escaped twice as
  ``&amp;lt;``): a chat UI or a JSON-to-HTML log escaped the model's tags.
- Invisible characters (``INVISIBLE``: zero-width space, ZWJ, ZWNJ, BOM, soft hyphen) inside object
  names, which split ``black_bowl`` into two words without showing it.
- Section tags named otherwise: ``<sub_goals>``, ``<sub-goals>``, ``<Sub Goals>``, singular
  ``<subgoal>`` / ``<object>`` / ``<relation>``, or with attributes (``<subgoals type="list">``).

Each returns the text rewritten and whether it changed anything, so the parser can report it.
"""

from __future__ import annotations

import html
import re

from bridgelang.text.plan import INVISIBLE

_ENTITY = re.compile(r"&(?:#\d{1,7}|#[xX][0-9a-fA-F]{1,6}|[a-zA-Z]{2,8});")
_ESCAPED_MARKUP = re.compile(r"(?i)&(?:lt|gt|amp|quot|apos|#\d{1,7}|#x[0-9a-f]{1,6});")
MAX_UNESCAPES = 3  # an answer escaped twice (&amp;lt;) needs two passes; a third finds nothing
_INVISIBLE = re.compile(f"[{INVISIBLE}]")

# name="value" pairs a model puts in a tag; only these, so "<a few things>" is never a tag
ATTRIBUTES = r"(?:\s+[a-zA-Z_][\w:.-]*(?:\s*=\s*(?:\"[^\"<>]*\"|'[^'<>]*'|[^\s<>\"']+))?)*"
_SECTION_TAG = re.compile(
    rf"<\s*(?P<close>/?)\s*(?P<name>sub[\s_-]?goals?|objects?|relations?)(?P<attrs>{ATTRIBUTES})\s*/?\s*>",
    re.IGNORECASE)
SINGULAR = {"subgoal": "subgoals", "object": "objects", "relation": "relations"}


def unescape_html(text: str) -> tuple[str, bool]:
    """Entities decoded when the text holds escaped markup; ``&copy`` with no ``;`` or a bare
    ``&`` stays as written (``html.unescape`` alone would read "&not" in prose as "¬")."""
    if not _ESCAPED_MARKUP.search(text):
        return text, False
    out = text
    for _ in range(MAX_UNESCAPES):
        decoded = _ENTITY.sub(lambda m: html.unescape(m.group()), out)
        if decoded == out:
            break
        out = decoded
    return out, out != text


def remove_invisible(text: str) -> tuple[str, bool]:
    out = _INVISIBLE.sub("", text)
    return out, out != text


def canonical_tags(text: str) -> tuple[str, list[str]]:
    """Section tags renamed to ``<objects>``, ``<relations>``, ``<subgoals>``; returns the text and
    each tag renamed, as written.

    A plural variant (``<sub_goals>``, ``<subgoals type="list">``) names its section wherever it
    stands. A singular one (``<subgoal>``) is renamed only where the text has no plural tag of
    that section (inside ``<subgoals>``, ``<subgoal>`` wraps one step); written once per step
    (``<subgoal>grasp x</subgoal> <subgoal>...``), its first opening and last closing tag become
    the section and the inner ones stay step breaks. A singular ``<object>`` or ``<relation>``
    counts only before the subgoals open: after that it wraps a word of a step."""
    tags = list(_SECTION_TAG.finditer(text))
    renames: dict[int, str] = {}
    for match in tags:
        name = _plural(match.group("name"))
        if name and (match.group("attrs").strip() or match.group("name").lower() != name):
            renames[match.start()] = name
    for singular, plural in SINGULAR.items():  # subgoal first: where the subgoals open decides the others
        if any(_plural(t.group("name")) == plural for t in tags):
            continue
        ends = len(text) if plural == "subgoals" else _first_open(tags, "subgoals", renames)
        same = [t for t in tags if _squeezed(t.group("name")) == singular and ends is not None and t.start() < ends]
        opens, closes = [t for t in same if not t.group("close")], [t for t in same if t.group("close")]
        if not opens:
            continue
        renames[opens[0].start()] = plural
        if closes and closes[-1].start() > opens[0].start():
            renames[closes[-1].start()] = plural
    if not renames:
        return text, []
    return _rewrite(text, tags, renames), [t.group() for t in tags if t.start() in renames]


def _squeezed(name: str) -> str:
    return re.sub(r"[\s_-]", "", name.lower())


def _plural(name: str) -> str | None:
    """The section a tag name means when it is plural (``sub-goals`` -> ``subgoals``), else None."""
    squeezed = _squeezed(name)
    return squeezed if squeezed in SINGULAR.values() else None


def _first_open(tags, section: str, renames: dict[int, str]) -> int | None:
    for t in tags:
        if not t.group("close") and (renames.get(t.start()) == section or _plural(t.group("name")) == section):
            return t.start()
    return None


def _rewrite(text: str, tags, renames: dict[int, str]) -> str:
    out, pos = [], 0
    for t in tags:
        if t.start() in renames:
            out.append(text[pos:t.start()])
            out.append(f"<{'/' if t.group('close') else ''}{renames[t.start()]}>")
            pos = t.end()
    out.append(text[pos:])
    return "".join(out)
