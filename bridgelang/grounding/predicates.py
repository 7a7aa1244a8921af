"""Whether a plan's subgoal holds in the scene now: the oracle subgoal detector's predicates.

A cleaned clause is compiled by the grammar the scene planner and the reference policy share
(``text.grammar``) and grounded in the scene as plan executability grounds it (``it`` is the
object or place of the clause before), then read as a predicate on the privileged scene:

| skill            | holds when                                                                  |
|------------------|-----------------------------------------------------------------------------|
| pick X           | the gripper touches X, closed on it, and X is lifted 2 cm above its lowest point since the subgoal began |
| place X on/in Y  | X is out of the hand and where Y's place is (below)                         |
| push X to Y      | X's centre is in the target region (or within 5 cm of the point beside Y)   |
| open / close     | a drawer's slide joint past LIBERO's thresholds (open q < -0.14, closed q > 0); a door's hinge (open q < -1.3, closed q > -0.005) |
| turn on / off    | the knob's joint: on q >= 0.5, off q < 0 (LIBERO's)                         |

Places follow LIBERO's own predicates, read from the scene view: in a fixture's region or an
object's contain region, the centre inside the site's box (``In``: its half-sizes turned by the
owner's rotation, 1 cm of slack below); on a fixture's surface region, the centre over the
site and 0-10 cm above its top (``On`` of a site); on an object, the centre within 3 cm of the
other's, not below it, the bottom no more than 2 cm above its top (``On``'s contact, read from
the boxes); beside an object, within 5 cm of the point the place names. Thresholds are LIBERO's
for the fixtures of its four suites. The predicates read the scene only, never a BDDL goal.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bridgelang.grounding.phrases import GroundingError, candidates, ground_object, region_site, split_conjunction
from bridgelang.grounding.places import SIDE_DIRECTIONS, resolve_place
from bridgelang.text.grammar import LanguageError, Skill, compile_clause, normalise

# the grasp test the reference policy's skills use too (policies.scripted.skills)
MIN_HELD_GAP = 0.0022  # finger gap: fully closed on nothing reads ~0.0014
MIN_LIFT = 0.02  # m an object must rise for a grasp to count
DRAWER_OPEN_Q, DRAWER_CLOSED_Q = -0.14, 0.0  # LIBERO's cabinets: Open is q < -0.14, Close q > 0
DOOR_OPEN_Q, DOOR_CLOSED_Q = -1.3, -0.005  # LIBERO's microwave door
KNOB_ON_Q, KNOB_OFF_Q = 0.5, 0.0  # LIBERO's stove: TurnOn q >= 0.5, TurnOff q < 0
ON_XY = 0.03  # m between centres: LIBERO's On of two objects
ON_ABOVE = 0.02  # m an object's bottom may sit above the top of what it is on (a contact, from boxes)
SITE_ABOVE = (-0.005, 0.10)  # m of the centre above a surface site's top: LIBERO's On of a site
SITE_SLACK_BELOW = 0.01  # LIBERO's in_box lowers the box's floor by 1 cm
BESIDE_TOLERANCE = 0.05  # m from the point "to the right of the plate" names
REGION_MARGIN = 0.01  # m of slack around a region's or an object's footprint
LEVELS = ("top", "middle", "bottom")
PUSH_WORDS = {"front_of": "front", "behind": "back", "right_of": "right", "left_of": "left"}


class PredicateError(ValueError):
    """A clause the oracle cannot read as a predicate of this scene; the message says why."""


@dataclass(frozen=True)
class Predicate:
    """One skill of a clause, grounded: the scene names it acts on."""

    verb: str  # text.grammar.Skill.verb
    objects: tuple[str, ...] = ()  # what is picked, placed or pushed
    relation: str | None = None
    target: str | None = None  # the place's phrase, resolved at every check (a drawer moves)
    joint: str | None = None  # open/close/turn: the joint that says it
    kind: str | None = None  # "drawer", "door" or "knob"


@dataclass
class Watch:
    """What a pick's check remembers between steps: each object's lowest bottom seen since its
    subgoal became the current one."""

    lowest: dict = field(default_factory=dict)


def clause_predicates(scene, clauses: list[str]) -> list[tuple[Predicate, ...] | PredicateError]:
    """Each clause's predicates, ``it`` resolved as plan executability resolves it; a clause
    that does not ground is its error (that subgoal never holds for the oracle)."""
    memory: dict = {"object": None, "place": None}
    out: list = []
    for clause in clauses:
        try:
            skills = compile_clause(normalise(clause))
            out.append(tuple(_predicate(scene, s, memory) for s in skills))
        except (LanguageError, GroundingError, ValueError) as exc:
            out.append(PredicateError(f"{clause!r}: {exc}"))
    return out


def holds(scene, predicates: tuple[Predicate, ...], watch: Watch | None = None) -> bool:
    """Whether every predicate of one clause holds in ``scene`` now."""
    watch = watch if watch is not None else Watch()
    return all(_holds(scene, p, watch) for p in predicates)


def _predicate(scene, skill: Skill, memory: dict) -> Predicate:
    if skill.verb in ("pick", "place", "push"):
        phrase = _phrase(skill.obj, memory["object"], "object")
        memory["object"] = phrase
        objects = tuple(_objects(scene, phrase, skill.qualifier))
        if skill.verb == "pick":
            return Predicate("pick", objects)
        target = _phrase(skill.target, memory["place"], "place")
        memory["place"] = target
        if skill.verb == "place":
            resolve_place(scene, skill.relation, target)  # it must ground now; it is re-resolved at each check
        else:
            ground_object(scene, target)
        return Predicate(skill.verb, objects, skill.relation, target)
    if skill.verb in ("open", "close"):
        phrase = _phrase(skill.obj, memory["place"], "place")
        memory["place"] = phrase
        joint, kind = _articulation(scene, phrase)
        return Predicate(skill.verb, joint=joint, kind=kind)
    if skill.verb in ("turn_on", "turn_off"):
        phrase = _phrase(skill.obj or "stove", memory["place"], "place")
        memory["place"] = phrase
        joint = f"{ground_object(scene, phrase)}_button"
        if not scene.has_joint(joint):
            raise PredicateError(f"{phrase!r} has no knob (no joint {joint!r})")
        return Predicate(skill.verb, joint=joint, kind="knob")
    raise PredicateError(f"no predicate for skill {skill.verb!r}")


def _phrase(phrase: str | None, previous: str | None, kind: str) -> str:
    if phrase in (None, "", "it"):
        if previous is None:
            raise LanguageError(f"'it' refers to no earlier {kind}")
        return previous
    return phrase


def _objects(scene, phrase: str, qualifier) -> list[str]:
    if phrase.startswith("each "):
        return candidates(scene, phrase[5:])
    parts = split_conjunction(scene, phrase)
    if len(parts) > 1:
        return [ground_object(scene, p) for p in parts]
    return [ground_object(scene, phrase, qualifier)]


def _articulation(scene, phrase: str) -> tuple[str, str]:
    fixture = ground_object(scene, phrase)
    level = next((w for w in LEVELS if w in phrase.split()), None)
    if level is not None and scene.has_joint(f"{fixture}_{level}_level"):
        return f"{fixture}_{level}_level", "drawer"
    if scene.has_joint(f"{fixture}_microjoint"):
        return f"{fixture}_microjoint", "door"
    raise PredicateError(f"{phrase!r}: no drawer level or door joint of {fixture} to read")


def _holds(scene, p: Predicate, watch: Watch) -> bool:
    if p.verb == "pick":
        return all(held(scene, name, watch) for name in p.objects)
    if p.verb == "place":
        return all(placed(scene, name, p.relation, p.target) for name in p.objects)
    if p.verb == "push":
        return all(pushed(scene, name, p.relation, p.target) for name in p.objects)
    q = scene.joint(p.joint)
    if p.kind == "knob":
        return q >= KNOB_ON_Q if p.verb == "turn_on" else q < KNOB_OFF_Q
    opened, closed = (DRAWER_OPEN_Q, DRAWER_CLOSED_Q) if p.kind == "drawer" else (DOOR_OPEN_Q, DOOR_CLOSED_Q)
    return q < opened if p.verb == "open" else q > closed


def held(scene, name: str, watch: Watch) -> bool:
    """In the hand: touched, the fingers closed on it (not on nothing), and lifted off the lowest
    point it had since the check began."""
    bottom = float(scene.box(name).lo[2])
    lowest = watch.lowest[name] = min(watch.lowest.get(name, bottom), bottom)
    return scene.gripper_touches(name) and scene.gripper_gap() > MIN_HELD_GAP and bottom > lowest + MIN_LIFT


def placed(scene, name: str, relation: str, target: str) -> bool:
    if scene.gripper_touches(name):
        return False
    place = resolve_place(scene, relation, target)
    if relation in SIDE_DIRECTIONS:
        return _near(scene.pos(name)[:2], place.xy, BESIDE_TOLERANCE)
    if place.site is None and relation == "in" and scene.has_site(f"{place.name}_contain_region"):
        return in_site(scene, name, f"{place.name}_contain_region", place.name)
    if place.site is not None:
        if relation == "in":
            return in_site(scene, name, place.site, place.fixture or place.name)
        return on_site(scene, name, place.site, place.fixture or place.name)
    return in_object(scene, name, place.name) if relation == "in" else on_object(scene, name, place.name)


def pushed(scene, name: str, relation: str, target: str) -> bool:
    if scene.gripper_touches(name):
        return False
    site = region_site(scene, f"{PUSH_WORDS.get(relation, '')} {target}".strip())
    if site is not None:
        lo, hi = site_box(scene, site, None)
        return _inside_xy(scene.pos(name), lo, hi, REGION_MARGIN)
    return _near(scene.pos(name)[:2], resolve_place(scene, relation, target).xy, BESIDE_TOLERANCE)


def site_box(scene, site: str, owner: str | None) -> tuple[np.ndarray, np.ndarray]:
    """A region site's box as LIBERO's ``in_box`` reads it: its half-sizes turned by its
    owner's rotation (the site's own frame is not in the scene view)."""
    size = np.asarray(scene.site_size(site), dtype=float)
    if owner is not None and scene.has_body(owner):
        size = np.abs(np.asarray(scene.rotation(owner)) @ size)
    centre = np.asarray(scene.site_pos(site), dtype=float)
    return centre - size, centre + size


def in_site(scene, name: str, site: str, owner: str | None) -> bool:
    lo, hi = site_box(scene, site, owner)
    lo = lo - np.array([0.0, 0.0, SITE_SLACK_BELOW])
    p = scene.pos(name)
    return bool(np.all(p > lo) and np.all(p < hi))


def on_site(scene, name: str, site: str, owner: str | None) -> bool:
    lo, hi = site_box(scene, site, owner)
    above = float(scene.pos(name)[2]) - float(hi[2])
    return _inside_xy(scene.pos(name), lo, hi, 0.0) and SITE_ABOVE[0] < above < SITE_ABOVE[1]


def on_object(scene, name: str, other: str) -> bool:
    box, under = scene.box(name), scene.box(other)
    return (_near(scene.pos(name), scene.pos(other), ON_XY) and scene.pos(name)[2] >= scene.pos(other)[2]
            and float(box.lo[2]) <= float(under.hi[2]) + ON_ABOVE)


def in_object(scene, name: str, other: str) -> bool:
    box, container = scene.box(name), scene.box(other)
    return (_inside_xy(box.center, container.lo, container.hi, 0.0)
            and float(container.lo[2]) - REGION_MARGIN <= float(box.lo[2]) < float(container.hi[2]))


def _inside_xy(point, lo, hi, margin: float) -> bool:
    p = np.asarray(point, dtype=float)
    return bool(np.all(p[:2] >= np.asarray(lo)[:2] - margin) and np.all(p[:2] <= np.asarray(hi)[:2] + margin))


def _near(a, b, tolerance: float) -> bool:
    return float(np.linalg.norm(np.asarray(a, dtype=float)[:2] - np.asarray(b, dtype=float)[:2])) <= tolerance
