"""The scene planner as translator, on the recorded first frames (no simulator): instructions
worded as people word them resolve to what the original instruction names, or are refused with
why; LIBERO's and LIBERO-PRO's own sentences are planned exactly as before; and the benchmark's
paraphrase generator is its own."""

import json
from pathlib import Path

import pytest

from bridgelang.core.case import MAIN_SUITES
from bridgelang.envs.paraphrase import paraphrase
from bridgelang.envs.snapshot import load_snapshot
from bridgelang.envs.suites import tasks
from bridgelang.grounding.phrases import candidates, ground_object
from bridgelang.grounding.places import resolve_place
from bridgelang.planners.scene import ScenePlanner, subgoals_for
from bridgelang.planners.translate import Ambiguous, read_request
from bridgelang.text.clean import clean_plan
from bridgelang.text.grammar import compile_clause, normalise, split_instruction
from tests import architecture as arch

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "fixtures" / "scenes"


def scene(key: str):
    return load_snapshot(SCENES / f"{key}.json")


def grounded(subgoals: list[str], at) -> list:
    """Each clause as (verb, the bodies its objects ground to, the place its target grounds to)."""
    out, last = [], None
    for clause in subgoals:
        for skill in compile_clause(normalise(clause)):
            obj = skill.obj if skill.obj not in (None, "it") else last
            bodies = None
            if obj:
                many = obj.startswith(("each ", "both "))
                bodies = tuple(sorted(candidates(at, obj[5:]))) if many else ground_object(at, obj, skill.qualifier)
                last = obj
            place = resolve_place(at, skill.relation, skill.target).name if skill.target else None
            out.append((skill.verb, bodies, place))
    return out


@pytest.mark.parametrize("suite", MAIN_SUITES)
def test_every_paraphrase_resolves_to_what_its_original_names(suite):
    """Each described reference grounds, on the task's recorded first frame, to the object and the
    place the original instruction grounds to; the planner reads no goal."""
    for task, worded in zip(tasks(suite), tasks(f"{suite}_para")):
        at = scene(f"{suite}-t{task.task_id:02d}")
        assert worded.language != task.language and worded.bddl_path == task.bddl_path
        want = grounded(subgoals_for(task.language, at), at)
        assert grounded(subgoals_for(worded.language, at), at) == want, worded.language


def test_libero_and_libero_pro_sentences_are_planned_exactly_as_recorded():
    recorded = json.loads((ROOT / "fixtures" / "scene_plans.json").read_text())
    assert len(recorded) == 80
    for key, want in recorded.items():
        suite, task_id = key.rsplit("-t", 1)
        base = suite.removesuffix("_lan")
        result = ScenePlanner().plan(None, want["instruction"], scene(f"{base}-t{task_id}"))
        assert (result.status, result.raw) == (want["status"], want["raw"]), key


@pytest.mark.parametrize("key, text, plan", [
    ("libero_spatial-t01", "Would you mind moving the bowl onto the plate? The one by the ramekin, thanks",
     "place akita_black_bowl next to glazed_rim_porcelain_ramekin on plate"),
    ("libero_goal-t07", "could you fire up the thing you cook on", "turn on flat_stove"),
    ("libero_goal-t02", "stick the wine on the wooden shelf unit, because we need the table",
     "place wine_bottle on wooden_cabinet"),
    ("libero_object-t00", "pop the soup into the basket please", "place alphabet_soup in basket"),
    ("libero_goal-t09", "bring the bottle over to the rack", "place wine_bottle on wine_rack"),
    ("libero_goal-t08", "grab the bowl and stick it on the plate", "grasp akita_black_bowl; place akita_black_bowl on plate"),
    ("libero_10-t04", "I'd like you to stick the plain white cup on the left-hand plate.", "place porcelain_mug on left_plate"),
    ("libero_10-t02", "Can you pop the stovetop coffee maker onto the hob for me?", "place moka_pot on flat_stove"),
])
def test_requests_as_people_write_them(key, text, plan):
    result = ScenePlanner().plan(None, text, scene(key))
    assert result.plan is not None and clean_plan(result.plan) == plan, result.error


def test_a_reference_that_stays_ambiguous_is_refused_with_why():
    result = ScenePlanner().plan(None, "Please put the dish on the stove.", scene("libero_goal-t08"))
    assert result.status == "error" and "Ambiguous" in result.error
    assert "'dish' is ambiguous here: " in result.error and "plate" in result.error and "bowl" in result.error
    with pytest.raises(Ambiguous):
        subgoals_for("put the thing on the plate", scene("libero_goal-t08"))


def test_the_request_is_read_out_of_what_surrounds_it():
    reading = read_request("Would you mind tucking the mug inside the microwave? Thanks. The one by the plate, thanks.")
    assert reading.request == "put the mug in the microwave" and reading.qualifier == "next to the plate"
    assert read_request("Hey, could you please shut the drawer; we're leaving.").request == "close the drawer"
    assert read_request("Grab the bowl, then set it down on the plate, would you?").request == \
        "pick up the bowl and put it on the plate"


def test_a_plan_follows_the_last_question_mark():
    assert split_instruction("Would you mind X? Thanks? place bowl on plate.") == ("Would you mind X? Thanks",
                                                                                 "place bowl on plate")
    assert split_instruction("put the bowl on the plate") == ("put the bowl on the plate", None)


def test_the_paraphrase_generator_is_seeded_and_out_of_every_planners_and_policys_path():
    task = tasks("libero_goal")[3]
    assert paraphrase(task.language, "libero_goal", 3) == paraphrase(task.language, "libero_goal", 3)
    assert len({paraphrase(task.language, "libero_goal", 3, seed) for seed in range(6)}) > 1
    found, _ = arch.imports()
    users = {i.source for i in found if i.target == "bridgelang.envs.paraphrase"}
    assert users == {"bridgelang.envs.suites"}  # the benchmark's suites; no planner, policy or text module
