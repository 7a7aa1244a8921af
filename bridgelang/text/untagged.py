"""Plans written without the three tags: JSON or YAML with ``objects`` / ``relations`` /
``subgoals`` keys, markdown headings over lists, or a bare numbered or bulleted list, each
possibly with explanations around it.

``read_untagged`` returns what the answer says its subgoals are, as text for the shared step
splitter, and its objects where they can be read (their counts justify repeated steps), or None
when the answer holds no plan at all. A prose answer with no list ("I think you should pick up
the bowl.") is not read as a plan: nothing marks where its steps are.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

from bridgelang.text.plan import OBJECT_RE, PlanObject

KEYS = {"objects": "objects", "object": "objects", "relations": "relations", "relation": "relations",
        "subgoals": "subgoals", "subgoal": "subgoals", "sub-goals": "subgoals", "steps": "subgoals",
        "plan": "subgoals", "actions": "subgoals"}
_KEY_LINE = re.compile(r"(?im)^\s*(objects|relations|subgoals|steps|plan)\s*:")
_HEADING = re.compile(
    r"(?i)^\s*(#{1,6}\s*)?(?:\*\*|__)?\s*(objects?|relations?|sub-?goals?|steps?|plan|actions?)\s*(?:\*\*|__)?"
    r"\s*(?::\s*(?:\*\*|__)?\s*(.*?)\s*)?$")
_MARKDOWN_HEADING = re.compile(r"^\s*#{1,6}\s+\S")
_BULLET = re.compile(r"^\s*[-*•+]\s+(.+)$")
_NUMBERED = re.compile(r"(?i)^\s*(?:\d{1,3}\s*[.):、]|\(\d{1,3}\)|step\s*\d{1,3}\s*[:.)])\s*\S")
_STEP_FIELDS = ("subgoal", "step_text", "description", "instruction", "text", "task")


@dataclass(frozen=True)
class Untagged:
    kind: str  # json, yaml, headings, list
    subgoals: str  # one step per line, as written
    objects: tuple[PlanObject, ...] = ()


def read_untagged(text: str) -> Untagged | None:
    for reader in (_from_json, _from_yaml, _from_outline):
        found = reader(text)
        if found is not None:
            return found
    return None


# -- JSON and YAML -------------------------------------------------------------------------------
def _from_json(text: str) -> Untagged | None:
    start, end = text.find("{"), text.rfind("}")
    if start < 0 or end <= start:
        return None
    try:
        data = json.loads(text[start:end + 1])
    except ValueError:
        return None
    return _from_mapping(data, "json")


def _from_yaml(text: str) -> Untagged | None:
    first = _KEY_LINE.search(text)
    if first is None:
        return None
    try:
        import yaml  # PyYAML, a pinned dependency; safe_load builds only plain data

        data = yaml.safe_load(text[first.start():])
    except Exception:  # noqa: BLE001 - any YAML error means "not YAML"; the outline reader tries next
        return None
    return _from_mapping(data, "yaml")


def _from_mapping(data, kind: str) -> Untagged | None:
    if not isinstance(data, dict):
        return None
    fields = {KEYS.get(str(k).strip().lower()): v for k, v in data.items()}
    fields.pop(None, None)
    if not fields:
        return None
    return Untagged(kind, "\n".join(_step_lines(fields.get("subgoals"))), tuple(_objects(fields.get("objects"))))


def _step_lines(value) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    if isinstance(value, dict):
        keys = sorted(value, key=lambda k: (not str(k).isdigit(), int(k) if str(k).isdigit() else 0, str(k)))
        return [line for k in keys for line in _step_lines(value[k])]
    if isinstance(value, list):
        return [_step_of(item) for item in value if _step_of(item)]
    return [str(value)]


def _step_of(item) -> str:
    if isinstance(item, dict):
        low = {str(k).lower(): v for k, v in item.items()}
        for key in _STEP_FIELDS:
            if isinstance(low.get(key), str):
                return low[key]
        parts = [low.get(k) for k in ("action", "verb", "object", "relation", "preposition", "target", "location")]
        return " ".join(str(p) for p in parts if isinstance(p, (str, int)) and str(p).strip())
    return str(item) if item is not None else ""


def _objects(value) -> list[PlanObject]:
    if isinstance(value, str):
        value = re.split(r"[\s,;]+", value)
    if isinstance(value, dict):  # {moka_pot: {color: silver, count: 2}}
        value = [dict(v, name=k) if isinstance(v, dict) else {"name": k} for k, v in value.items()]
    out = []
    for item in value if isinstance(value, list) else []:
        if isinstance(item, str) and OBJECT_RE.match(item.strip().lower()):
            out.append(PlanObject(*OBJECT_RE.match(item.strip().lower()).groups()))
        elif isinstance(item, dict) and item.get("name"):
            attribute = item.get("color") or item.get("attribute") or "none"
            out.append(PlanObject(_name(item["name"]), _name(attribute), str(item.get("count", 1))))
    return out


def _name(value) -> str:
    return "_".join(str(value).lower().split())


# -- markdown headings and lists ----------------------------------------------------------------
def _from_outline(text: str) -> Untagged | None:
    items: dict[str, list[str]] = {"objects": [], "relations": [], "subgoals": [], "other": []}
    headed, section = False, "other"
    for line in text.splitlines():
        if not line.strip() and section == "subgoals" and items["subgoals"]:
            section = "other"  # a blank line ends a heading's steps: what follows is talk
            continue
        heading = _HEADING.match(line)
        if heading and (heading.group(1) or heading.group(3) is not None or _bare(line)):
            section = KEYS[heading.group(2).lower()]
            headed = headed or section == "subgoals"
            if heading.group(3):
                items[section].append(heading.group(3))
            continue
        if _MARKDOWN_HEADING.match(line):
            section = "other"
            continue
        bullet = _BULLET.match(line)
        if bullet:
            items[section].append(bullet.group(1))
        elif _NUMBERED.match(line) or (section == "subgoals" and line.strip()):
            items[section].append(line.strip())
    steps = items["subgoals"] if headed else items["other"]
    if not steps:
        return None
    objects = [PlanObject(*m.groups()) for item in items["objects"] for word in re.split(r"[\s,;]+", item)
               if (m := OBJECT_RE.match(word.lower()))]
    return Untagged("headings" if headed else "list", "\n".join(steps), tuple(objects))


def _bare(line: str) -> bool:
    """A heading line with nothing else on it, ``Subgoals`` or ``**Steps**``."""
    return len(re.sub(r"[#*_:\s]", "", line)) <= len("sub-goals")
