"""Lenient parsing of real VLM output into a ``Plan``; never raises.

Every deviation from the canonical text is reported as a ``Finding`` with a stable code:

    TOO_LONG THINK_REMOVED UNICODE_NORMALISED CODE_FENCE UNTAGGED TAG_CASE PROSE_OUTSIDE
    MISSING_SECTION DUPLICATE_SECTION NESTED_TAG STRAY_TAG TAG_ORDER MISSING_CLOSE WHITESPACE
    ITEM_CASE BAD_ITEM NUMBERING_STYLE ONE_PER_LINE PROSE_STEPS STEP_TIDIED RENUMBERED
    SUBGOAL_NORMALISED EMPTY_SUBGOAL UNKNOWN_VERB LOOP_RECOVERED HTML_UNESCAPED INVISIBLE_REMOVED
    TAG_NAME SECTION_LABEL TABLE_ROWS REMARK_DROPPED

Degenerate output is classified, not passed on as a plan: ``repetition`` (a token loop such as
the paper's ``bean : black : 1`` repeated until max tokens, or the same steps over and over),
``truncation`` (the text stops before its subgoals, or inside them, mid-step: on a preposition,
a bare verb, or a word that begins an object name of the objects section and is none, as in
``3:place black_bowl on pl``; the complete steps before the cut are kept as ``partial``),
``empty_subgoals`` and ``no_plan`` (no tags, and no list, JSON or YAML plan either).

A plan written without tags is read by ``bridgelang.text.untagged``; escaped markup, invisible
characters and section tags named otherwise by ``bridgelang.text.markup``; labels, tables and
remarks inside the subgoals section by ``bridgelang.text.layout``; the subgoals section is split
into steps by ``bridgelang.text.steps`` (numbering styles, CJK separators, prose).
"""

from __future__ import annotations

import dataclasses
import re
import unicodedata

from bridgelang.text.layout import drop_labels, drop_remarks, unroll_tables
from bridgelang.text.markup import ATTRIBUTES, canonical_tags, remove_invisible, unescape_html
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
    plain_words,
    subgoal_verb,
)
from bridgelang.text.steps import ends_inside_a_name, looks_cut_off, split_steps
from bridgelang.text.untagged import read_untagged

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
_THINK = re.compile(r"(?is)<think>.*?</think>")
_CIRCLED = re.compile("[\u2460-\u2473]")  # ① .. ⑳: NFKC would make them bare digits
_ANY_TAG = re.compile(rf"</?\s*[a-zA-Z][\w-]*{ATTRIBUTES}\s*/?\s*>")
# tags a model wraps steps in become step breaks; others (<b>, <object>) just vanish
_STEP_TAG = re.compile(rf"(?i)</?\s*(?:sub[_-]?goals?|steps?|items?|li|objects|relations){ATTRIBUTES}\s*/?\s*>")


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
    if loop is not None and not _recovered(text, loop[0]):
        findings.append(Finding("REPETITION", f"{loop[1]!r} repeated {loop[2]} times", loop[0]))
        return ParseResult(None, tuple(findings), "repetition")
    if loop is not None:
        findings.append(Finding("LOOP_RECOVERED", f"{loop[1]!r} repeated {loop[2]} times, then a complete "
                                "<subgoals> section", loop[0]))
    if not _TAG.search(text):
        return _untagged(text, findings)
    bodies, closed = _sections(text, findings)
    if bodies["subgoals"] is None:
        ends_closed = text.rstrip().endswith(">")
        return ParseResult(None, tuple(findings), "empty_subgoals" if ends_closed else "truncation")
    objects = tuple(_items(bodies["objects"] or "", "objects", OBJECT_RE, PlanObject, findings))
    relations = tuple(_items(bodies["relations"] or "", "relations", RELATION_RE, Relation, findings))
    return _with_subgoals(bodies["subgoals"], objects, relations, "subgoals" in closed, findings)


def _untagged(text: str, findings: list[Finding]) -> ParseResult:
    found = read_untagged(text)
    if found is None:
        findings.append(Finding("NO_TAGS", "no <objects>, <relations> or <subgoals> tag, and no list, JSON or YAML plan"))
        return ParseResult(None, tuple(findings), "no_plan")
    findings.append(Finding("UNTAGGED", f"no tags: the subgoals were read from a {found.kind} answer"))
    return _with_subgoals(found.subgoals, found.objects, (), True, findings)


def _with_subgoals(body: str, objects, relations, closed: bool, findings: list[Finding]) -> ParseResult:
    steps = _without_remarks(split_steps(_laid_out(_ANY_TAG.sub(" ", _STEP_TAG.sub("\n", body)), findings)), findings)
    subgoals = tuple(_subgoals(steps, findings))
    if _step_loop([normal_words(p) for p in steps.pieces], closed):
        findings.append(Finding("REPETITION", "the same steps repeated over and over"))
        return ParseResult(None, tuple(findings), "repetition")
    if not closed:
        cut = _cut_step(steps.pieces, objects, relations)
        if cut is not None:
            findings.append(Finding("TRUNCATED", f"the subgoals section stops mid-step{cut}"))
            complete = tuple(Subgoal(w) for w in map(normal_words, steps.pieces[:-1]) if w)
            return ParseResult(None, tuple(findings), "truncation", Plan(objects, relations, complete) if complete else None)
    if not subgoals:
        return ParseResult(None, tuple(findings), "empty_subgoals")
    return ParseResult(Plan(objects, relations, subgoals), tuple(findings), None)


def _laid_out(body: str, findings: list[Finding]) -> str:
    body, labelled = drop_labels(body)
    if labelled:
        findings.append(Finding("SECTION_LABEL", "a label such as 'Subgoals:' or '**Steps**' inside the section was dropped"))
    body, tabled = unroll_tables(body)
    if tabled:
        findings.append(Finding("TABLE_ROWS", "a markdown table was read one step a row, its header and separator dropped"))
    return body


def _without_remarks(steps, findings: list[Finding]):
    pieces, dropped = drop_remarks(steps.pieces)
    if not dropped:
        return steps
    findings.append(Finding("REMARK_DROPPED", "sentences of prose among the steps ('These steps complete the task.', "
                            "'Note: ...') were dropped"))
    return dataclasses.replace(steps, pieces=tuple(pieces))


def _cut_step(pieces, objects, relations) -> str | None:
    """Why the last step of an unclosed section is cut off (a phrase for the finding), or None
    when it is complete."""
    if not pieces:
        return ""
    if looks_cut_off(pieces[-1]):
        return f": {pieces[-1].strip()[:40]!r}"
    names = {o.name for o in objects} | {r.subject for r in relations} | {r.target for r in relations}
    fragment = ends_inside_a_name(pieces[-1], names)
    if fragment:
        return f": {pieces[-1].strip()[:40]!r} ends in {fragment!r}, which begins an object's name and is none"
    return None


def _normalise(text: str, findings: list[Finding]) -> str:
    text, unescaped = unescape_html(text)
    if unescaped:
        findings.append(Finding("HTML_UNESCAPED", "HTML entities such as '&lt;subgoals&gt;' were decoded"))
    text, invisible = remove_invisible(text)
    if invisible:
        findings.append(Finding("INVISIBLE_REMOVED", "zero-width or soft-hyphen characters were removed"))
    if _THINK.search(text):
        findings.append(Finding("THINK_REMOVED", "a <think> ... </think> block was removed", _THINK.search(text).start()))
        text = _THINK.sub(" ", text)
    if len(text) > MAX_TEXT:
        text = _window(text, findings)
    text = _CIRCLED.sub(lambda m: f" {ord(m.group()) - 0x245F}:", text)
    normal = unicodedata.normalize("NFKC", text)
    if normal != text:
        findings.append(Finding("UNICODE_NORMALISED", "full-width or compatibility characters were normalised"))
    if _FENCE.search(normal):
        findings.append(Finding("CODE_FENCE", "markdown code fences removed", _FENCE.search(normal).start()))
        normal = _FENCE.sub("\n", normal)
    normal, renamed = canonical_tags(normal)
    if renamed:
        findings.append(Finding("TAG_NAME", f"section tags named otherwise were read as <objects>, <relations>, "
                                f"<subgoals>: {', '.join(renamed[:4])}"))
    return normal


def _window(text: str, findings: list[Finding]) -> str:
    """The first MAX_TEXT characters, or, when the subgoals open beyond them (a long preamble),
    MAX_TEXT characters that end with the subgoals section."""
    opening = re.search(r"(?i)<\s*sub[\s_-]?goals?\b[^<>]*>", text)
    if opening is None or opening.start() < MAX_TEXT // 2:
        findings.append(Finding("TOO_LONG", f"{len(text)} characters, parsed the first {MAX_TEXT}"))
        return text[:MAX_TEXT]
    start = max(0, opening.start() - MAX_TEXT // 2)
    findings.append(Finding("TOO_LONG", f"{len(text)} characters, parsed {MAX_TEXT} from character {start}"))
    return text[start:start + MAX_TEXT]


def _recovered(text: str, position: int) -> bool:
    """A loop that a complete subgoals section follows: the model went on and finished its plan."""
    return re.search(r"(?is)<\s*subgoals\s*>.*?</\s*subgoals\s*>", text[position:]) is not None and \
        find_repetition(text[position:].split("<subgoals>", 1)[-1]) is None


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


def _sections(text: str, findings: list[Finding]) -> tuple[dict[str, str | None], set[str]]:
    tags = [(m.start(), m.end(), m.group(1) == "/", m.group(2).lower(), m.group()) for m in _TAG.finditer(text)]
    for start, _, closing, name, raw in tags:
        if raw != (f"</{name}>" if closing else f"<{name}>"):
            findings.append(Finding("TAG_CASE", f"tag {raw!r} read as <{'/' if closing else ''}{name}>", start))
    bodies: dict[str, str | None] = {}
    closed: set[str] = set()
    spans = []
    opens_order = []
    for name in SECTIONS:
        opens = [t for t in tags if t[3] == name and not t[2]]
        if not opens:
            bodies[name] = None
            findings.append(Finding("MISSING_SECTION", f"no <{name}> section"))
            continue
        start = opens[0][1]
        opens_order.append((opens[0][0], name))
        close = _closing_tag(tags, name, start)
        if close is None:
            following = [t for t in tags if t[0] >= start]
            end_tag = following[0] if following else None
            end = end_tag[0] if end_tag else len(text)
            findings.append(Finding("MISSING_CLOSE", f"<{name}> is never closed" if end_tag is None
                                    else f"<{name}> ends at {end_tag[4]!r}", end if end_tag else start))
            span_end = end
        else:
            closed.add(name)
            end, span_end = close[0], close[1]
        later = [t for t in opens[1:] if t[0] >= span_end]
        if later:
            findings.append(Finding("DUPLICATE_SECTION", f"<{name}> opened again after it closed; the first is used",
                                    later[0][0]))
        body = text[start:end]
        if _ANY_TAG.search(body):
            findings.append(Finding("STRAY_TAG", f"tags inside <{name}> were dropped, their text kept",
                                    start + _ANY_TAG.search(body).start()))
        bodies[name] = body
        spans.append((opens[0][0], span_end))
    if [n for _, n in sorted(opens_order)] != [n for _, n in opens_order]:
        findings.append(Finding("TAG_ORDER", "sections are not in the order objects, relations, subgoals"))
    _prose_outside(text, spans, tags, findings)
    return bodies, closed


def _closing_tag(tags, name: str, start: int):
    """The tag that closes a section opened just before ``start``: nested opens of the same name
    need their own closes, and a close followed by another close (the model closed early and went
    on) extends the section to the later one. None when it is never closed."""
    same = [t for t in tags if t[3] == name and t[0] >= start]
    depth, close = 1, None
    for i, t in enumerate(same):
        depth += -1 if t[2] else 1
        if depth == 0 or (close is not None and t[2]):
            close = t
            rest = same[i + 1:]
            if not rest or not rest[0][2]:
                return close
    return close or next((t for t in reversed(same) if t[2]), None)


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
    body = _ANY_TAG.sub(" ", body)
    tight = re.sub(r"\s*:\s*", ":", body.strip())
    if tight != " ".join(body.split()) and body.strip():
        findings.append(Finding("WHITESPACE", f"spaces around ':' in <{section}>"))
    for item in re.split(r"[\s,;、]+", tight):
        if not item:
            continue
        low = item.lower().strip(",;.")
        if low != item:
            findings.append(Finding("ITEM_CASE", f"{section} item {item!r} read as {low!r}"))
        hit = pattern.match(low)
        if hit:
            yield kind(*hit.groups())
        else:
            findings.append(Finding("BAD_ITEM", f"{section} item {item!r} dropped: it does not match its signature"))


def _subgoals(steps, findings: list[Finding]):
    if steps.restyled:
        findings.append(Finding("NUMBERING_STYLE", "numbering written as 'Step 1:', '1.', '1)' or '1、' was read as '1:'"))
    if not steps.numbered and steps.pieces:
        findings.append(Finding("ONE_PER_LINE", "unnumbered subgoals were numbered in order"))
    if steps.numbers and list(steps.numbers) != list(range(1, len(steps.numbers) + 1)):
        findings.append(Finding("RENUMBERED", "subgoal numbers were not 1, 2, 3, ...; renumbered in order"))
    if steps.prose:
        findings.append(Finding("PROSE_STEPS", "sentences and sequence words were split into steps"))
    if steps.tidied:
        findings.append(Finding("STEP_TIDIED", "sequence words, 'the robot should' or remarks were removed from steps"))
    for number, raw in enumerate(steps.pieces, 1):
        clean = normal_words(raw)
        if not clean:
            findings.append(Finding("EMPTY_SUBGOAL", f"subgoal {number} is empty"))
            continue
        if clean != " ".join(raw.split()):
            findings.append(Finding("SUBGOAL_NORMALISED", f"subgoal {number} {raw[:40]!r} read as {clean!r}"))
        if subgoal_verb(clean) is None:
            findings.append(Finding("UNKNOWN_VERB", f"subgoal {number} {clean!r} starts with no known action"))
        yield Subgoal(clean)


def normal_words(piece: str) -> str:
    """A step as a subgoal's text: lower-case words, leftover numbering dropped."""
    words = plain_words(piece).split()
    while words and words[0].isdigit():
        words = words[1:]
    return " ".join(words)


def _step_loop(forms: list[str], closed: bool) -> bool:
    """The same block of steps repeated REPEAT_MIN times up to a cut-off end (allowing a partial
    last step), or LONG_LOOP times in a closed section."""
    need = LONG_LOOP if closed else REPEAT_MIN
    for tail in (forms, forms[:-1]) if not closed else (forms,):
        for k in range(1, 5):
            block, times = tail[-k:], 0
            while len(block) == k and (times + 1) * k <= len(tail) and \
                    tail[len(tail) - (times + 1) * k: len(tail) - times * k] == block:
                times += 1
            if times >= need:
                return True
    return False
