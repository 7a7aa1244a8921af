"""ScriptedPolicy: compiles the instruction into skills and runs them on privileged state.

A reference policy, not a VLA. When the instruction carries a plan after ``?`` it executes the
plan if every step compiles and grounds in the scene, otherwise the task part. A task it cannot
compile or ground ("no known verb 'stack'") is refused (``core.errors.Refusal``): a failed
episode, not a harness error. It never reads the BDDL goal, and it is deterministic (the seed
is accepted and unused).

``set_instruction`` gives it a new instruction mid-episode without a reset (a sequenced arm's
next subgoal): the skill in progress is finished (a placement's retreat, a drawer's back-off),
then the new instruction is compiled on that step's scene and run from where the hand is,
holding what it holds. A program that ends with something in the hand keeps holding it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridgelang.core.errors import Refusal
from bridgelang.grounding.phrases import GroundingError, candidates, ground_object, split_conjunction
from bridgelang.grounding.places import open_direction, resolve_place
from bridgelang.options import coerce, option
from bridgelang.policies import PolicyInfo
from bridgelang.policies.scripted import articulated as art
from bridgelang.policies.scripted import clearing, enclosed, push
from bridgelang.policies.scripted import motion as m
from bridgelang.policies.scripted import skills as sk
from bridgelang.text.grammar import LanguageError, Skill, compile_instruction, split_instruction

IDLE = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])


SKILL_VERBS = ("pick", "place", "open", "close", "turn_on", "turn_off", "push")  # Skill.verb values


@dataclass(frozen=True)
class ScriptedOptions:
    # exists to plant a known regression (the gate's tests), never for a reported result
    disabled_skills: tuple[str, ...] = option((), help="skills to refuse, e.g. push,place (plants a regression)")
    # only for an expert taking over mid-episode (recovery demonstrations); reported results never set it
    resume: bool = option(False, help="skip placing an object that already sits where its step puts it")

    def __post_init__(self):
        unknown = sorted(set(self.disabled_skills) - set(SKILL_VERBS))
        if unknown:
            raise ValueError(f"disabled_skills: unknown skill {', '.join(unknown)}; expected some of {', '.join(SKILL_VERBS)}")


class ScriptedPolicy:
    info = PolicyInfo(
        name="scripted",
        kind="reference",
        needs_cameras=False,
        privileged=True,
        deterministic=True,
        description="privileged-state scripted skill executor (reference policy, not a VLA)",
    )
    Options = ScriptedOptions

    def __init__(self, **options):
        self.options = coerce(ScriptedOptions, options, "policy 'scripted'")
        self.disabled_skills = self.options.disabled_skills
        self.resume = self.options.resume
        self._program = None
        self.followed = None  # "plan" or "task": which part of the instruction was executed
        self.skills: list[Skill] = []
        self.skill_index: int | None = None  # the skill in progress (len(skills) once all are done): demos' segments
        self.unsupported: list[str] = []
        self._hand, self._memory, self._grip = sk.Hand(), {"last": None, "target": None}, m.OPEN
        self._next: str | None = None  # an instruction given mid-episode, run once the skill in progress ends

    def health(self) -> None:  # in-process and stateless: always there
        pass

    def close(self) -> None:
        pass

    def reset(self, instruction: str, seed: int, *, suite: str = "") -> None:
        self.instruction = instruction
        self._program = None
        self.skill_index = None
        self.unsupported = []
        self._hand, self._memory, self._grip = sk.Hand(), {"last": None, "target": None}, m.OPEN
        self._next = None

    def take_over_holding(self) -> None:
        """Start, after ``reset``, from a hand another controller closed on an object: the first
        program takes the object the fingers touch as held (``_carry_over``), and, resuming, a
        pick of that object is skipped instead of letting it go to grasp it again."""
        self._grip = m.CLOSE

    def set_instruction(self, instruction: str) -> None:
        """A new instruction mid-episode: run once the skill in progress ends, from the hand's
        state (``_carry_over``); what the earlier one resolved "it" to is kept."""
        self._next = instruction
        if self._program is None:  # nothing running yet
            self._switch()

    def _switch(self) -> None:
        self.instruction, self._next, self._program = self._next, None, None

    def act(self, obs) -> np.ndarray:
        if obs.scene is None:
            raise ValueError("the scripted policy needs the privileged scene (privileged=True)")
        try:
            action = self._next_action(obs.scene)
        except (LanguageError, GroundingError) as exc:  # no such verb, no such object: not a harness error
            raise Refusal(f"the scripted reference policy cannot do {self.instruction!r}: {exc}") from None
        self._grip = float(action[6])
        return action

    def _next_action(self, scene) -> np.ndarray:
        for _ in range(2):  # the program in progress, or, once it ends on a new instruction, the new one
            if self._program is None:
                _carry_over(scene, self._hand, self._grip)
                self._program = self._run(scene)
            try:
                return next(self._program)
            except StopIteration:
                if self._next is None:
                    return IDLE.copy()
                self._switch()
        return IDLE.copy()

    # -- compile -----------------------------------------------------------------------------
    def choose_skills(self, scene) -> list[Skill]:
        task, plan = split_instruction(self.instruction)
        if plan is not None:
            try:
                skills = compile_instruction(plan)
                check_grounded(scene, skills)
                self.followed = "plan"
                return skills
            except (LanguageError, GroundingError, ValueError):
                pass
        self.followed = "task"
        return compile_instruction(task)

    # -- run ---------------------------------------------------------------------------------
    def _run(self, scene):
        self.skills = self.choose_skills(scene)
        hand, memory = self._hand, self._memory
        for i, skill in enumerate(self.skills):
            if self._next is not None:  # a new instruction: it starts at this skill boundary
                return
            if skill.verb in self.disabled_skills:
                continue
            memory["later"] = self.skills[i + 1:]
            self.skill_index = i
            yield from self._execute(scene, hand, memory, skill)
        self.skill_index = len(self.skills)
        while self._next is None:  # done: hold still, holding what is held (a "grasp" instruction's object stays in the hand)
            yield m.action(scene, scene.eef_pos(), m.down(hand.yaw), m.CLOSE if hand.held else m.OPEN)

    def _execute(self, scene, hand, memory, skill: Skill):
        if skill.verb == "pick":
            name = _object(scene, skill.obj, skill.qualifier, memory)
            memory["last"] = name
            if self.resume and _placed_by_next_step(scene, name, memory["later"]):
                return  # its place step will find it there too
            if self.resume and hand.held == name:
                return  # taken over holding it
            yield from sk.pick(scene, hand, name)
        elif skill.verb == "place":
            names = _objects(scene, skill, hand, memory)
            if self.resume:  # taken over holding one of them: that one first
                names = sorted(names, key=lambda n: n != hand.held)
            for name in names:
                target_phrase = memory["target"] if skill.target == "it" else skill.target
                target = resolve_place(scene, skill.relation, target_phrase or "")
                memory["target"], memory["last"] = target_phrase, name
                if self.resume and hand.held != name and already_placed(scene, name, skill.relation, target):
                    continue
                opening = enclosed.opening_of(scene, target) if skill.relation == "in" else None
                if opening is not None and hand.held != name:  # under a roof: slid in by the handle
                    yield from enclosed.insert_by_handle(scene, hand, name, target.fixture, target.site, opening)
                    continue
                if hand.held != name:
                    ok = yield from sk.pick(scene, hand, name)
                    if not ok:
                        continue
                yield from sk.place(scene, hand, target.xy, target.surface_z, inside=target.inside)
        elif skill.verb in ("open", "close"):
            phrase = memory.get("target") if skill.obj in (None, "it") else skill.obj
            fixture, level = _drawer(scene, phrase or "")
            memory["target"] = phrase
            if level is None:  # a hinged door (the microwave's)
                if skill.verb == "close" and enclosed.door_joint(scene, fixture):
                    yield from enclosed.close_door(scene, fixture)
                else:
                    self.unsupported.append(f"{skill.verb} {phrase}")
                return
            if skill.verb == "open":
                joint = art.drawer_joint(scene, fixture, level)
                needed = _named_objects(scene, memory["later"])
                yield from clearing.clear_drawer_path(scene, hand, joint, open_direction(scene, joint), needed)
                yield from art.open_drawer(scene, fixture, level)
            else:
                yield from art.close_drawer(scene, fixture, level)
        elif skill.verb in ("turn_on", "turn_off"):
            fixture = ground_object(scene, skill.obj or "stove")
            memory["target"] = skill.obj
            yield from art.turn_knob(scene, fixture, on=skill.verb == "turn_on")
        elif skill.verb == "push":
            name = _object(scene, skill.obj, skill.qualifier, memory)
            memory["last"] = name
            yield from push.push(scene, hand, name, skill.relation, skill.target or "")
        else:  # a skill this policy cannot do fails the episode; it is not a harness error
            self.unsupported.append(skill.verb)


def _carry_over(scene, hand, grip: float) -> None:
    """Before a program starts from the middle of an episode: what the hand holds is what the
    fingers were last told to close on and still touch (a pick cut short by a new instruction
    has not yet said so); with the fingers last told to open, nothing."""
    if grip != m.CLOSE:
        hand.held = None
        return
    touched = [n for n in scene.objects if scene.has_body(n) and scene.gripper_touches(n)]
    if hand.held not in touched:
        hand.held = touched[0] if len(touched) == 1 else None
        hand.yaw = m.hand_yaw(scene) if hand.held else hand.yaw


def _drawer(scene, phrase: str) -> tuple[str, str | None]:
    fixture = ground_object(scene, phrase)
    level = next((w for w in ("top", "middle", "bottom") if w in phrase.split()), None)
    if level is None and any(scene.has_joint(f"{fixture}_{lv}_level") for lv in ("top", "middle", "bottom")):
        raise GroundingError(f"{phrase!r}: which drawer? expected top, middle or bottom")
    return fixture, level


def _object(scene, phrase, qualifier, memory) -> str:
    if phrase in (None, "it"):
        if memory["last"] is None:
            raise LanguageError("'it' refers to nothing")
        return memory["last"]
    return ground_object(scene, phrase, qualifier)


def _objects(scene, skill: Skill, hand, memory) -> list[str]:
    if skill.obj and skill.obj.startswith("each "):
        return candidates(scene, skill.obj[5:])
    parts = split_conjunction(scene, skill.obj or "")
    if len(parts) > 1:  # "place alphabet soup and tomato sauce into basket": one after the other
        return [ground_object(scene, p) for p in parts]
    if skill.obj in (None, "it") and hand.held:
        return [hand.held]
    return [_object(scene, skill.obj, skill.qualifier, memory)]


def _named_objects(scene, skills: list[Skill]) -> set[str]:
    """The scene objects that these skills will pick up: what must stay within reach."""
    names = set()
    for s in skills:
        if s.verb in ("pick", "place", "push") and s.obj and s.obj != "it":
            for part in split_conjunction(scene, s.obj.removeprefix("each ")):
                try:
                    names.update(candidates(scene, part))
                except GroundingError:
                    pass
    return names


PLACED_XY = {"in": 0.07, "on": 0.05}  # m from the target point, by relation; sides: SIDE_XY
SIDE_XY = 0.04
PLACED_Z = 0.03  # m between the object's bottom and the surface (inside: below the rim allowance)


def already_placed(scene, name: str, relation: str | None, target) -> bool:
    """Whether ``name`` rests where a place step puts it: near the target point, down on its
    surface, and not in the hand. Loose on purpose: a wrong "yes" leaves the task undone, and
    a recovery episode is kept only if the task is done."""
    if scene.gripper_touches(name):
        return False
    box = scene.box(name)
    xy = float(np.linalg.norm(scene.pos(name)[:2] - np.asarray(target.xy[:2])))
    if xy > PLACED_XY.get(relation or "", SIDE_XY):
        return False
    if target.inside:
        return float(box.lo[2]) < target.surface_z + 2 * PLACED_Z
    return abs(float(box.lo[2]) - target.surface_z) < PLACED_Z


def _placed_by_next_step(scene, name: str, later: list[Skill]) -> bool:
    """A pick whose next step places "it": is the object already where that step puts it?"""
    nxt = later[0] if later else None
    if nxt is None or nxt.verb != "place" or nxt.obj not in (None, "it") or nxt.target in (None, "it"):
        return False
    return already_placed(scene, name, nxt.relation, resolve_place(scene, nxt.relation, nxt.target))


def check_grounded(scene, skills: list[Skill]) -> None:
    """Raise unless every named object of every skill is in the scene."""
    for s in skills:
        for phrase in (s.obj, s.target):
            if phrase and phrase != "it":
                candidates(scene, phrase.removeprefix("each "))
