"""Lenient parsing of real VLM output into a ``Plan``; never raises.

Every deviation from the canonical text is reported as a ``Finding`` with a stable code:

    TOO_LONG UNICODE_NORMALISED CODE_FENCE TAG_CASE PROSE_OUTSIDE MISSING_SECTION
    DUPLICATE_SECTION NESTED_TAG TAG_ORDER MISSING_CLOSE WHITESPACE ITEM_CASE BAD_ITEM
    NUMBERING_STYLE ONE_PER_LINE RENUMBERED SUBGOAL_NORMALISED EMPTY_SUBGOAL UNKNOWN_VERB

Degenerate output is classified, not passed on as a plan: ``repetition`` (a token loop such as
the paper's ``bean : black : 1`` repeated until max tokens), ``truncation`` (the text stops
before its subgoals), ``empty_subgoals`` and ``no_plan`` (no tags at all).
"""

from __future__ import annotations

import re
import unicodedata

from bridgelang.text.plan import (
    MAX_TEXT,
    OBJECT_RE,
    RELATION_RE,
    SECTIONS,
    Finding,
    ParseResult,
    Plan,
    PlanObject,
    Relation,
    Subgoal,
    split_numbered,
    subgoal_verb,
)

# A loop: an n-gram repeated REPEAT_MIN times in a row that runs to the end of the text (the
# model was cut off while repeating), or LONG_LOOP times anywhere. A finished plan may repeat a
# word a few times ("grasp a a a a a" is valid); it does not run on like the paper's beans.
REPEAT_MIN = 5
LONG_LOOP = 12
END_SLACK = 3  # tokens after the loop's last repetition that still count as "to the end"
MAX_NGRAM = 8
_TAG = re.compile(r"<\s*(/?)\s*(objects|relations|subgoals)\s*>", re.I)
_CLOSE_SUBGOALS = re.compile(r"(?i)</\s*subgoals\s*>")
_FENCE = re.compile(r"```[a-zA-Z]*\n?")


def parse_lenient(text) -> ParseResult:
    findings: list[Finding] = []
    try:
        return _parse(text, findings)
    except Exception as exc:  # noqa: BLE001 - lenient parsing never raises; say what happened
        findings.append(Finding("INTERNAL", f"{type(exc).__name__}: {exc}"))
        return ParseResult(None, tuple(findings), "no_plan")


def _parse(text, findings: list[Finding]) -> ParseResult:
    if not isinstance(text, str):
        return ParseResult(None, (Finding("NOT_TEXT", f"expected a string, got {type(text).__name__}"),), "no_plan")
    text = _normalise(text, findings)
    loop = find_repetition(text)
    if loop is not None:
        findings.append(Finding("REPETITION", f"{loop[1]!r} repeated {loop[2]} times", loop[0]))
        return ParseResult(None, tuple(findings), "repetition")
    bodies = _sections(text, findings)
    if not any(bodies.values()) and not _TAG.search(text):
        findings.append(Finding("NO_TAGS", "no <objects>, <relations> or <subgoals> tag"))
        return ParseResult(None, tuple(findings), "no_plan")
    if bodies["subgoals"] is None:
        closed = text.rstrip().endswith(">")
        return ParseResult(None, tuple(findings), "empty_subgoals" if closed else "truncation")
    objects = tuple(_items(bodies["objects"] or "", "objects", OBJECT_RE, PlanObject, findings))
    relations = tuple(_items(bodies["relations"] or "", "relations", RELATION_RE, Relation, findings))
    subgoals = tuple(_subgoals(bodies["subgoals"], findings))
    if not subgoals:
        return ParseResult(None, tuple(findings), "empty_subgoals")
    return ParseResult(Plan(objects, relations, subgoals), tuple(findings), None)


def _normalise(text: str, findings: list[Finding]) -> str:
    if len(text) > MAX_TEXT:
        findings.append(Finding("TOO_LONG", f"{len(text)} characters, parsed the first {MAX_TEXT}"))
        text = text[:MAX_TEXT]
    normal = unicodedata.normalize("NFKC", text)
    if normal != text:
        findings.append(Finding("UNICODE_NORMALISED", "full-width or compatibility characters were normalised"))
    if _FENCE.search(normal):
        findings.append(Finding("CODE_FENCE", "markdown code fences removed", _FENCE.search(normal).start()))
        normal = _FENCE.sub(" ", normal)
    return normal


def find_repetition(text: str):
    """(position, n-gram, times) of the first degenerate loop (see REPEAT_MIN), or None."""
    spans = [(m.start(), m.group()) for m in re.finditer(r"[^\s:,;]+|[:,;]", text)]
    tokens = [t for _, t in spans]
    for n in range(1, MAX_NGRAM + 1):
        i = 0
        while i + n * REPEAT_MIN <= len(tokens):
            gram = tokens[i:i + n]
            times = 1
            while tokens[i + times * n: i + (times + 1) * n] == gram:
                times += 1
            rest = tokens[i + times * n:]
            cut_off = rest == gram[:len(rest)] or len(rest) <= END_SLACK  # a partial last repeat
            to_end = cut_off and not any(_CLOSE_SUBGOALS.match(t) for t in rest)
            if (times >= LONG_LOOP or (times >= REPEAT_MIN and to_end)) and not all(t in ":,;" for t in gram):
                return spans[i][0], " ".join(gram), times
            i += max(1, (times - 1) * n) if times > 1 else 1
    return None


def _sections(text: str, findings: list[Finding]) -> dict[str, str | None]:
    tags = [(m.start(), m.end(), m.group(1) == "/", m.group(2).lower(), m.group()) for m in _TAG.finditer(text)]
    for start, _, closing, name, raw in tags:
        if raw != (f"</{name}>" if closing else f"<{name}>"):
            findings.append(Finding("TAG_CASE", f"tag {raw!r} read as <{'/' if closing else ''}{name}>", start))
    bodies: dict[str, str | None] = {}
    spans = []
    opens_order = []
    for name in SECTIONS:
        opens = [t for t in tags if t[3] == name and not t[2]]
        if not opens:
            bodies[name] = None
            findings.append(Finding("MISSING_SECTION", f"no <{name}> section"))
            continue
        if len(opens) > 1:
            findings.append(Finding("DUPLICATE_SECTION", f"<{name}> opened {len(opens)} times; the first is used",
                                    opens[1][0]))
        start = opens[0][1]
        opens_order.append((opens[0][0], name))
        following = [t for t in tags if t[0] >= start]
        end_tag = following[0] if following else None
        if end_tag is None:
            findings.append(Finding("MISSING_CLOSE", f"<{name}> is never closed", start))
            end = len(text)
        else:
            if not (end_tag[2] and end_tag[3] == name):
                code = "MISSING_CLOSE" if not end_tag[2] else "NESTED_TAG"
                findings.append(Finding(code, f"<{name}> ends at {end_tag[4]!r}", end_tag[0]))
            end = end_tag[0]
        bodies[name] = text[start:end]
        spans.append((opens[0][0], end_tag[1] if end_tag and end_tag[2] and end_tag[3] == name else end))
    if [n for _, n in sorted(opens_order)] != [n for _, n in opens_order]:
        findings.append(Finding("TAG_ORDER", "sections are not in the order objects, relations, subgoals"))
    _prose_outside(text, spans, tags, findings)
    return bodies


def _prose_outside(text, spans, tags, findings):
    covered = sorted(spans + [(t[0], t[1]) for t in tags])
    pos, outside = 0, []
    for start, end in covered:
        if start > pos:
            outside.append((pos, text[pos:start]))
        pos = max(pos, end)
    outside.append((pos, text[pos:]))
    for where, chunk in outside:
        if chunk.strip():
            findings.append(Finding("PROSE_OUTSIDE", f"text outside the sections: {chunk.strip()[:40]!r}", where))
            return


def _items(body: str, section: str, pattern, kind, findings):
    tight = re.sub(r"\s*:\s*", ":", body.strip())
    if tight != " ".join(body.split()) and body.strip():
        findings.append(Finding("WHITESPACE", f"spaces around ':' in <{section}>"))
    for item in tight.split():
        low = item.lower().strip(",;.")
        if low != item:
            findings.append(Finding("ITEM_CASE", f"{section} item {item!r} read as {low!r}"))
        hit = pattern.match(low)
        if hit:
            yield kind(*hit.groups())
        else:
            findings.append(Finding("BAD_ITEM", f"{section} item {item!r} dropped: it does not match its signature"))


_STEP = re.compile(r"(?i)\bstep\s*(\d{1,6})\s*[:.)\-]?\s*")
_LINE_NUM = re.compile(r"(?m)^\s*(\d{1,6})\s*[.)\-]\s+")
_INLINE_NUM = re.compile(r"(?:(?<=\s)|^)(\d{1,6})[.)]\s+")


def _subgoals(body: str, findings: list[Finding]):
    text = body.strip()
    restyled = _INLINE_NUM.sub(r"\1:", _LINE_NUM.sub(r"\1:", _STEP.sub(r"\1:", text)))
    if restyled != text:
        findings.append(Finding("NUMBERING_STYLE", "numbering written as 'Step 1:', '1.' or '1)' was read as '1:'"))
    numbered = split_numbered(restyled)
    if not numbered:
        lines = [ln for ln in re.split(r"\n|;", restyled) if ln.strip()]
        if lines:
            findings.append(Finding("ONE_PER_LINE", "unnumbered subgoals were numbered in order"))
        numbered = [(i, ln.strip(), 0) for i, ln in enumerate(lines, 1)]
    if [n for n, _, _ in numbered] != list(range(1, len(numbered) + 1)):
        findings.append(Finding("RENUMBERED", "subgoal numbers were not 1, 2, 3, ...; renumbered in order"))
    for number, raw, _ in numbered:
        words = re.sub(r"[^a-z0-9_\- ]", " ", raw.lower()).split()
        clean = " ".join(w.strip("-") for w in words if w.strip("-"))
        if not clean:
            findings.append(Finding("EMPTY_SUBGOAL", f"subgoal {number} is empty"))
            continue
        if clean != " ".join(raw.split()):
            findings.append(Finding("SUBGOAL_NORMALISED", f"subgoal {number} {raw[:40]!r} read as {clean!r}"))
        if subgoal_verb(clean) is None:
            findings.append(Finding("UNKNOWN_VERB", f"subgoal {number} {clean!r} starts with no known action"))
        yield Subgoal(clean)
