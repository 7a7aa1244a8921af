"""The scripted policy's instruction compiler: pure text."""

import pytest

from bridgelang.text.grammar import LanguageError, Skill, clauses, compile_instruction, split_instruction


def test_pick_with_spatial_qualifier_then_place():
    assert compile_instruction("pick up the black bowl between the plate and the ramekin and place it on the plate") == [
        Skill("pick", "black bowl", qualifier=("between", "plate and ramekin")),
        Skill("place", "it", "on", "plate"),
    ]


@pytest.mark.parametrize("text, expected", [
    ("put the bowl on top of the cabinet", [Skill("place", "bowl", "on", "cabinet")]),
    ("open the top drawer and put the bowl inside", [Skill("open", "top drawer"), Skill("place", "bowl", "in", "it")]),
    ("turn on the stove and put the moka pot on it", [Skill("turn_on", "stove"), Skill("place", "moka pot", "on", "it")]),
    ("put both moka pots on the stove", [Skill("place", "each moka pots", "on", "stove")]),
    ("put both the alphabet soup and the tomato sauce in the basket",
     [Skill("place", "alphabet soup", "in", "basket"), Skill("place", "tomato sauce", "in", "basket")]),
    ("put the white mug on the plate and put the chocolate pudding to the right of the plate",
     [Skill("place", "white mug", "on", "plate"), Skill("place", "chocolate pudding", "right_of", "plate")]),
    ("put the black bowl in the bottom drawer of the cabinet and close it",
     [Skill("place", "black bowl", "in", "bottom drawer of cabinet"), Skill("close", "it")]),
    ("push the plate to the front of the stove", [Skill("push", "plate", "front_of", "stove")]),
])
def test_libero_instructions(text, expected):
    assert compile_instruction(text) == expected


def test_plans_use_the_same_grammar():
    assert compile_instruction("grasp black_bowl; place black_bowl on plate") == [
        Skill("pick", "black bowl"), Skill("place", "black bowl", "on", "plate")]


def test_split_task_and_plan():
    assert split_instruction("put the bowl on the plate? grasp bowl; place bowl on plate.") == (
        "put the bowl on the plate", "grasp bowl; place bowl on plate")
    assert split_instruction("put the bowl on the plate") == ("put the bowl on the plate", None)


def test_and_splits_only_before_a_verb():
    assert clauses("pick up the bowl between the plate and the ramekin and place it on the plate") == [
        "pick up the bowl between the plate and the ramekin", "place it on the plate"]


@pytest.mark.parametrize("bad", ["", "dance with the bowl", "turn the stove", "put the bowl"])
def test_nonsense_raises_language_error_naming_it(bad):
    with pytest.raises(LanguageError):
        compile_instruction(bad)


# -- paraphrases: what they mean, from the grammar alone (no BDDL goal, no sentence table) --------
@pytest.mark.parametrize("text, expected", [
    ("open the cabinet\u2019s middle drawer", [Skill("open", "middle drawer of cabinet")]),
    ("move the plate to the stove's front", [Skill("push", "plate", "front_of", "stove")]),
    ("switch on the stove", [Skill("turn_on", "stove")]),
    ("switch stove on and put moka pot on it", [Skill("turn_on", "stove"), Skill("place", "moka pot", "on", "it")]),
    ("slide open the top drawer and place the bowl in it", [Skill("open", "top drawer"), Skill("place", "bowl", "in", "it")]),
    ("grab black bowl on ramekin and set it on plate",
     [Skill("pick", "black bowl", qualifier=("on", "ramekin")), Skill("place", "it", "on", "plate")]),
    ("grab the black bowl beside the cookie box and set it on plate",
     [Skill("pick", "black bowl", qualifier=("next to", "cookie box")), Skill("place", "it", "on", "plate")]),
    ("grab milk and put into basket", [Skill("pick", "milk"), Skill("place", "it", "in", "basket")]),
    ("drop the ketchup into the basket", [Skill("place", "ketchup", "in", "basket")]),
    ("place white mug on left plate and yellow-white mug on right plate",
     [Skill("place", "white mug", "on", "left plate"), Skill("place", "yellow white mug", "on", "right plate")]),
    ("place white mug on plate and chocolate pudding to right",
     [Skill("place", "white mug", "on", "plate"), Skill("place", "chocolate pudding", "right_of", "it")]),
    ("place alphabet soup and tomato sauce into basket", [Skill("place", "alphabet soup and tomato sauce", "in", "basket")]),
    ("close the microwave after putting the mug in it",
     [Skill("place", "mug", "in", "it"), Skill("close", "microwave")]),
    ("put the bowl on the plate before opening the drawer",
     [Skill("place", "bowl", "on", "plate"), Skill("open", "drawer")]),
])
def test_paraphrases_mean_what_they_say(text, expected):
    assert compile_instruction(text) == expected


def test_a_paraphrased_suite_grounds_to_what_its_original_does():
    """Every LIBERO-PRO ``*_lan`` instruction of the four suites, on its task's recorded first
    frame, grounds to the objects and places its original instruction grounds to."""
    from pathlib import Path

    from bridgelang.envs import suites
    from bridgelang.envs.snapshot import load_snapshot

    scenes = Path(__file__).resolve().parents[1] / "fixtures" / "scenes"
    differ = []
    for suite in ("libero_spatial", "libero_object", "libero_goal", "libero_10"):
        for original, paraphrase in zip(suites.tasks(suite), suites.tasks(suite + "_lan")):
            scene = load_snapshot(scenes / f"{suite}-t{original.task_id:02d}.json")
            if _grounded(scene, original.language) != _grounded(scene, paraphrase.language):
                differ.append((suite, original.task_id, paraphrase.language))
    assert differ == []


def _grounded(scene, text):
    """(verb, object, relation, place) per object acted on, with the scripted policy's own
    grounding: what an executor would act on."""
    from bridgelang.grounding.phrases import candidates, ground_object, split_conjunction
    from bridgelang.grounding.places import resolve_place

    out, last, target = [], None, None
    for s in compile_instruction(text):
        if s.verb in ("pick", "place", "push"):
            if s.obj in (None, "it"):
                names = [last]
            elif s.obj.startswith("each "):
                names = candidates(scene, s.obj[5:])
            else:
                names = [ground_object(scene, p, s.qualifier) for p in split_conjunction(scene, s.obj)]
            last = names[-1]
        else:
            names = [ground_object(scene, s.obj if s.obj not in (None, "it") else target)]
        place = None
        if s.target:
            target = target if s.target == "it" else s.target
            found = resolve_place(scene, s.relation, target) if s.verb == "place" else None
            place = (found.name, found.site) if found else ground_object(scene, target)
        elif s.verb in ("open", "close", "turn_on", "turn_off"):
            target = s.obj if s.obj not in (None, "it") else target
        out.extend((s.verb, n, s.relation, place) for n in names)
    return out
