"""Instructions worded the way people write them: the benchmark's seeded paraphrase generator.

``<suite>_para`` (``envs.suites``) plays every task of a main suite, its scene, init states and
goal unchanged, with its instruction rewritten here: a conversational request or a polite one,
the objects described instead of named ("the charcoal ceramic bowl", "the thing you cook on"),
other verbs ("pop ... into", "bring ... over to", "stick it on"), and a reason or a thank-you
around it; a qualifier that tells look-alikes apart may come in a sentence of its own ("The one
by the ramekin."). What each description says stays true of the object (a black bowl is dark,
a stove is what you cook on), so the sentence names one object of the scene; the generator
never reads a scene or a goal, only the task's own instruction.

How the set is made: the instruction is compiled into skills by the shared grammar
(``text.grammar``); each skill is rendered with a verb phrase, each noun phrase with a
description, the clauses are joined and wrapped, every choice drawn from ``random.Random`` seeded
by ``derive_seed("bridgelang-paraphrase", suite, task, seed)`` (seed 0 for the ``_para``
suites). No planner or policy imports this module (``tests/test_architecture.py``): the
planner has to resolve what the generator wrote without knowing how it wrote it.
"""

from __future__ import annotations

import random
import re

from bridgelang.core.seeds import derive_seed
from bridgelang.text.grammar import Skill, compile_instruction

PARAPHRASE = "bridgelang-paraphrase"

# head noun (the last word of a phrase, or two) -> descriptions; "{c}" is the phrase's colour,
# described (see COLOURS); a description without "{c}" drops the colour
NOUNS = {
    "black bowl": ["the {c} ceramic bowl", "the {c} bowl", "the {c} dish"],
    "bowl": ["the bowl", "the ceramic bowl", "the mixing bowl"],
    "plate": ["the round white serving plate", "the dinner plate", "the plate"],
    "left plate": ["the plate on the left", "the left-hand plate"],
    "right plate": ["the plate on the right", "the right-hand plate"],
    "ramekin": ["the little ramekin", "the small ramekin"],
    "cookie box": ["the box of cookies", "the cookie tin"],
    "stove": ["the thing you cook on", "the cooktop", "the stovetop"],
    "cabinet": ["the wooden shelf unit", "the wooden cupboard", "the chest of drawers"],
    "wooden cabinet": ["the wooden shelf unit", "the wooden cupboard"],
    "wine bottle": ["the bottle of wine", "the wine"],
    "rack": ["the wine rack", "the bottle rack"],
    "cream cheese": ["the tub of cream cheese", "the cream cheese"],
    "cream cheese box": ["the box of cream cheese", "the cream cheese pack"],
    "alphabet soup": ["the can of alphabet soup", "the alphabet soup tin"],
    "tomato sauce": ["the jar of tomato sauce", "the tomato sauce"],
    "salad dressing": ["the bottle of salad dressing", "the dressing"],
    "bbq sauce": ["the barbecue sauce", "the bottle of bbq sauce"],
    "ketchup": ["the ketchup bottle", "the ketchup"],
    "butter": ["the pack of butter", "the butter"],
    "milk": ["the carton of milk", "the milk carton"],
    "chocolate pudding": ["the chocolate pudding cup", "the pudding"],
    "orange juice": ["the carton of orange juice", "the juice carton"],
    "basket": ["the woven basket", "the basket"],
    "moka pot": ["the stovetop coffee maker", "the moka pot"],
    "moka pots": ["both stovetop coffee makers", "both moka pots"],
    "white mug": ["the plain white cup", "the white mug"],
    "yellow and white mug": ["the yellow-and-white cup", "the two-tone mug"],
    "microwave": ["the microwave oven", "the microwave"],
    "book": ["the book", "the paperback"],
    "caddy": ["the desk caddy", "the desk organiser"],
    "frying pan": ["the frying pan", "the skillet"],
}
COLOURS = {"black": ["charcoal", "dark", "black"]}
LEVELS = {"top": ["top", "upper"], "middle": ["middle"], "bottom": ["bottom", "lowest"]}
QUALIFIER_WORDS = {"between": ["sitting between", "between"], "next to": ["by", "next to", "beside"],
                   "on": ["sitting on", "on top of"], "in": ["inside", "in"], "from": ["in", "at"],
                   "on top of": ["on top of"], "near": ["near", "close to"]}
# verb -> (imperative, gerund) templates; {o} object, {t} target
VERBS = {
    "pick": [("grab {o}", "grabbing {o}"), ("pick up {o}", "picking up {o}"), ("take {o}", "taking {o}")],
    "place on": [("stick {o} on {t}", "sticking {o} on {t}"), ("set {o} down on {t}", "setting {o} down on {t}"),
                 ("move {o} onto {t}", "moving {o} onto {t}"), ("bring {o} over to {t}", "bringing {o} over to {t}")],
    "place in": [("pop {o} into {t}", "popping {o} into {t}"), ("drop {o} into {t}", "dropping {o} into {t}"),
                 ("tuck {o} inside {t}", "tucking {o} inside {t}")],
    "place right_of": [("set {o} down to the right of {t}", "setting {o} down to the right of {t}")],
    "open": [("pull open {o}", "pulling open {o}"), ("get {o} open", "getting {o} open")],
    "close": [("shut {o}", "shutting {o}"), ("push {o} closed", "pushing {o} closed")],
    "turn_on": [("switch on {o}", "switching on {o}"), ("fire up {o}", "firing up {o}")],
    "push front_of": [("slide {o} to the front of {t}", "sliding {o} to the front of {t}"),
                      ("nudge {o} over in front of {t}", "nudging {o} over in front of {t}")],
}
WRAPPERS = [("Would you mind {g}? Thanks.", "gerund"), ("Could you {i}, please?", "imperative"),
            ("Please {i}.", "imperative"), ("I'd like you to {i}.", "imperative"),
            ("Can you {i} for me?", "imperative"), ("When you get a chance, {i}.", "imperative"),
            ("{I}, would you? Thanks.", "imperative"), ("{I} please; we're tidying up the kitchen.", "imperative")]


def paraphrase(instruction: str, suite: str, task_id: int, seed: int = 0) -> str:
    """The instruction, reworded; the same for the same (suite, task, seed)."""
    rng = random.Random(derive_seed(PARAPHRASE, suite, task_id, seed))
    skills = compile_instruction(instruction)
    clauses, extra = [], None
    for i, skill in enumerate(skills):
        clause, said = _clause(skill, skills[i - 1] if i else None, rng)
        clauses.append(clause)
        extra = extra or said
    template, form = rng.choice(WRAPPERS)
    parts = [c[form] for c in clauses]
    body = parts[0] if len(parts) == 1 else ", then ".join(parts[:-1]) + " and then " + parts[-1]
    text = template.format(g=body, i=body, I=body[0].upper() + body[1:])
    return f"{text} {extra}" if extra else text


def _clause(skill: Skill, previous: Skill | None, rng: random.Random) -> tuple[dict, str | None]:
    """(the clause in both forms, a sentence of its own that carries the qualifier, or None)."""
    obj = "it" if skill.obj in (None, "it") else _describe(skill.obj, rng)
    extra = None
    if skill.qualifier:
        word, phrase = skill.qualifier
        said = f"{rng.choice(QUALIFIER_WORDS.get(word, [word]))} {_describe(phrase, rng, plain=True)}"
        if rng.random() < 0.5 and obj != "it":
            extra = f"The one {said}, thanks."
        else:
            obj = f"{obj} {said}"
    key = skill.verb if skill.verb in VERBS else f"{skill.verb} {skill.relation}"
    if key not in VERBS:  # a verb the generator has no rewording for: keep the grammar's own
        key = skill.verb
        templates = [(f"{skill.verb.replace('_', ' ')} {{o}}" + (" {t}" if skill.target else ""),) * 2]
    else:
        templates = VERBS[key]
    imperative, gerund = rng.choice(templates)
    target = _describe(skill.target, rng) if skill.target and skill.target != "it" else "it"
    return {"imperative": imperative.format(o=obj, t=target), "gerund": gerund.format(o=obj, t=target)}, extra


def _describe(phrase: str, rng: random.Random, plain: bool = False) -> str:
    """A description of the noun phrase, true of what it names (a part of a thing keeps its own
    words and describes its owner: "the back compartment of the desk organiser")."""
    words = re.sub(r"\b(the|a|an)\b", " ", phrase).split()
    if "of" in words:
        cut = words.index("of")
        part = [rng.choice(LEVELS[w]) if w in LEVELS else w for w in words[:cut]]
        return f"the {' '.join(part)} of {_describe(' '.join(words[cut + 1:]), rng, plain)}"
    if "drawer" in words:
        level = next((w for w in words if w in LEVELS), None)
        return f"the {rng.choice(LEVELS[level])} drawer" if level else "the drawer"
    text = " ".join(words)
    if text == "it":
        return text
    if text == "table center":
        return "the middle of the table"
    if plain:
        return f"the {text}"
    colour = next((w for w in words if w in COLOURS), None)
    for size in (4, 3, 2, 1):
        head = " ".join(words[-size:])
        if len(words) >= size and head in NOUNS:
            choice = rng.choice(NOUNS[head]).format(c=rng.choice(COLOURS[colour]) if colour else "")
            return " ".join(choice.split())
    return f"the {text}"
