"""``scene``: the embedded default planner, an oracle-perception planner.

It reads the privileged scene of the first frame, never the BDDL goal:
- objects: every object and fixture but the table, ``name:colour:count``, the colour taken
  from the category's own words (``akita_black_bowl`` -> black) or ``plain``;
- relations from geometry: on, in, near, left_of, right_of, in_front_of, behind (the two
  nearest neighbours of each object, so the text stays short);
- subgoals from the instruction, compiled by the same grammar the scripted policy reads, in the
  paper's numbered format (``1:grasp black_bowl 2:place black_bowl on plate``), so cleaning has
  real work to do. A qualifier that tells look-alikes apart is kept ("between plate and
  ramekin").

Every result is labelled oracle-perception: it knows where things are, which a VLM planner
has to see.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridgelang.grounding.executable import plan_executability
from bridgelang.grounding.phrases import GroundingError, candidates, split_conjunction
from bridgelang.grounding.places import owned_region
from bridgelang.options import coerce, option
from bridgelang.planners import PlannerInfo
from bridgelang.planners.result import PlanResult, config_hash, error_result, timed_plan
from bridgelang.planners.translate import ground_phrase, read_request, split_qualifier, well_formed
from bridgelang.text.clean import SEPARATOR
from bridgelang.text.grammar import LanguageError, Skill, compile_instruction, noun_phrase

COLOURS = ("black", "white", "red", "yellow", "green", "blue", "orange", "brown", "grey", "gray",
           "pink", "purple", "silver", "wooden", "chocolate")
NEAR = 0.15  # m between centres for "near"
ON_GAP = 0.02  # m between a bottom and a top for "on"
NEIGHBOURS = 2  # relations kept per object
SUBGOAL_VERBS = {"pick": "grasp", "place": "place", "open": "open", "close": "close", "turn_on": "turn on",
                 "turn_off": "turn off", "push": "push"}
RELATION_WORDS = {"on": "on", "in": "in", "right_of": "to the right of", "left_of": "to the left of",
                  "front_of": "in front of",
                  "behind": "behind", "to": "to"}


@dataclass(frozen=True)
class SceneOptions:
    neighbours: int = option(NEIGHBOURS, help="relations kept per object")

    def __post_init__(self):
        if self.neighbours < 0:
            raise ValueError(f"neighbours must be >= 0, got {self.neighbours}")


class ScenePlanner:
    info = PlannerInfo("scene", "oracle-perception", needs_image=False, privileged=True,
                       description="scene-grounded planner: privileged object poses, never the BDDL goal "
                                   "(oracle perception, not a VLM)")

    Options = SceneOptions

    def __init__(self, **options):
        self.options = coerce(SceneOptions, options, "planner 'scene'")
        self.neighbours = self.options.neighbours
        self.config_hash = config_hash({"planner": "scene", "version": 2, "neighbours": self.neighbours})  # 2: translates

    def plan(self, image, task: str, scene=None) -> PlanResult:
        ids = dict(planner_id=self.info.name, config_hash=self.config_hash)
        if scene is None:
            return error_result("the scene planner needs the privileged scene", latency_s=0.0, **ids)
        # an instruction it cannot compile is an error, recorded; anything else is a bug and raises
        return timed_plan(lambda: plan_text(scene, task, self.neighbours), errors=(ValueError,), **ids)


def plan_text(scene, task: str, neighbours: int = NEIGHBOURS) -> str:
    objects = " ".join(object_items(scene))
    relations = " ".join(relation_items(scene, neighbours))
    subgoals = " ".join(f"{i}:{s}" for i, s in enumerate(subgoals_for(task, scene), 1))
    return f"<objects> {objects} </objects> <relations> {relations} </relations> <subgoals> {subgoals} </subgoals>"


def _things(scene) -> dict[str, str]:
    pool = {**scene.fixtures, **scene.objects}
    return {n: c for n, c in pool.items() if "table" not in c and scene.has_body(n)}


def colour_of(category: str) -> str:
    return next((w for w in category.split("_") if w in COLOURS), "plain")


def object_items(scene) -> list[str]:
    counts: dict[str, int] = {}
    for category in _things(scene).values():
        counts[category] = counts.get(category, 0) + 1
    return [f"{c}:{colour_of(c)}:{n}" for c, n in counts.items()]


def relation(scene, a: str, b: str) -> str | None:
    """The one relation of ``a`` to ``b`` that geometry supports best, or None if far apart."""
    ba, bb = scene.box(a), scene.box(b)
    over = np.all(ba.center[:2] >= bb.lo[:2]) and np.all(ba.center[:2] <= bb.hi[:2])
    if over and abs(ba.lo[2] - bb.hi[2]) < ON_GAP:
        return "on"
    if over and ba.lo[2] >= bb.lo[2] - 0.005 and ba.center[2] < bb.hi[2]:
        return "in"
    d = ba.center[:2] - bb.center[:2]
    if np.linalg.norm(d) > NEAR:
        return None
    if abs(d[1]) >= abs(d[0]):  # LIBERO's front camera: +y is right, +x is further away
        return "right_of" if d[1] > 0 else "left_of"
    return "behind" if d[0] > 0 else "in_front_of"


def relation_items(scene, neighbours: int = NEIGHBOURS) -> list[str]:
    things = _things(scene)
    items = []
    for a, cat_a in things.items():
        others = sorted((b for b in things if b != a),
                        key=lambda b: float(np.linalg.norm(scene.box(a).center - scene.box(b).center)))
        for b in others[:neighbours]:
            rel = relation(scene, a, b)
            if rel is not None:
                items.append(f"{cat_a}:{rel}:{things[b]}")
    return items


def subgoals_for(task: str, scene=None) -> list[str]:
    """The instruction as numbered subgoal texts, "it" resolved to what it stands for. With the
    scene, "place soup and sauce in basket" becomes one placement per object there, and a place
    named without its owner ("back compartment") gets it. An instruction the grammar cannot
    compile, or whose plan would not ground in the scene, is translated first
    (``planners.translate``): its request read, its noun phrases grounded here."""
    try:
        skills = compile_instruction(task)
        out = _subgoals(skills, scene, task)
        if scene is None or (well_formed(skills) and _grounds(out, scene)):
            return out
    except (LanguageError, ValueError):
        if scene is None:
            raise
    return _subgoals(translated_skills(task, scene), scene, task)


def _grounds(subgoals: list[str], scene) -> bool:
    """Whether every subgoal grounds in the scene; a scene that cannot say where things are (a
    stand-in with boxes only) leaves the plan as compiled."""
    try:
        return plan_executability(SEPARATOR.join(subgoals), scene).fraction == 1.0
    except (AttributeError, KeyError):
        return True


def translated_skills(task: str, scene) -> list[Skill]:
    """``task``'s skills with every noun phrase grounded in ``scene`` (``planners.translate``)."""
    reading = read_request(task)
    skills = compile_instruction(reading.request)
    qualifier = split_qualifier(reading.qualifier) if reading.qualifier else None
    out = []
    for s in skills:
        q = s.qualifier
        if qualifier and q is None and s.obj not in (None, "it"):
            q, qualifier = qualifier, None
        out.append(Skill(s.verb, obj=ground_phrase(s.obj, scene), relation=s.relation,
                         target=ground_phrase(s.target, scene),
                         qualifier=(q[0], ground_phrase(q[1], scene)) if q else None))
    return out


def _subgoals(skills, scene, task: str) -> list[str]:
    out, last, target = [], None, None
    for s in _in_scene(skills, scene):
        obj = s.obj if s.obj not in (None, "it") else (last if s.verb in ("pick", "place", "push") else target)
        if obj is None:
            raise ValueError(f"'it' refers to nothing in {task!r}")
        name = f"both {_name(obj[5:])}" if obj.startswith("each ") else _name(obj)
        words = [SUBGOAL_VERBS[s.verb], name]
        if s.qualifier and s.verb in ("pick", "place", "push"):
            words.append(f"{s.qualifier[0]} {_name(s.qualifier[1], spaces=True)}")
        if s.target:
            words += [RELATION_WORDS.get(s.relation or "", s.relation or ""), _name(s.target if s.target != "it" else target or "")]
            target = s.target if s.target != "it" else target
        elif s.verb in ("open", "close", "turn_on", "turn_off"):
            target = obj
        out.append(" ".join(w for w in words if w))
        if s.verb in ("pick", "place", "push"):
            last = obj
    return out


def _in_scene(skills, scene):
    if scene is None:
        yield from skills
        return

    for s in skills:
        target = s.target
        if target and target != "it":
            try:
                candidates(scene, target)
            except GroundingError:
                target = noun_phrase(owned_region(scene, target) or target)
        parts = split_conjunction(scene, s.obj) if s.verb == "place" and s.obj and " and " in s.obj else [s.obj]
        for obj in parts:
            yield Skill(s.verb, obj=obj, relation=s.relation, target=target, qualifier=s.qualifier)


def _name(phrase: str, spaces: bool = False) -> str:
    """"black bowl" -> "black_bowl"; with ``spaces``, "plate and ramekin" keeps its "and"."""
    if spaces:
        return " and ".join("_".join(p.split()) for p in phrase.split(" and "))
    return "_".join(phrase.split())
