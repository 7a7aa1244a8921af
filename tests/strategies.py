"""Hypothesis strategies for plan text: valid plans, and adversarial texts around them."""

from __future__ import annotations

from hypothesis import strategies as st

from bridgelang.text.plan import ACTIONS, Plan, PlanObject, Relation, Subgoal, render

word = st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True)
count = st.one_of(st.integers(0, 99).map(str), st.sampled_from(["many", "some", "several", "few"]))
objects = st.builds(PlanObject, word, word, count)
relations = st.builds(Relation, word, st.sampled_from(["on", "in", "near", "left_of", "right_of", "behind"]) | word, word)
subgoal_texts = st.builds(lambda verb, args: " ".join([verb, *args]), st.sampled_from(ACTIONS), st.lists(word, max_size=5))
plans = st.builds(
    Plan,
    st.lists(objects, max_size=5).map(tuple),
    st.lists(relations, max_size=5).map(tuple),
    st.lists(subgoal_texts.map(Subgoal), min_size=1, max_size=6).map(tuple),
)
tasks = st.builds(lambda ws, end: " ".join(ws) + end, st.lists(word, min_size=1, max_size=12), st.sampled_from(["", ".", "?", "!", " "]))


def _mutate(draw, text: str) -> str:
    kind = draw(st.sampled_from(["delete", "insert", "upper", "dup_tag", "drop_close", "nest", "fence", "prose",
                                 "fullwidth", "step_numbers", "per_line", "swap"]))
    if kind == "delete" and text:
        i = draw(st.integers(0, len(text) - 1))
        return text[:i] + text[i + 1:]
    if kind == "insert":
        i = draw(st.integers(0, len(text)))
        return text[:i] + draw(st.text(min_size=1, max_size=3)) + text[i:]
    if kind == "upper":
        return text.replace("<objects>", "<OBJECTS>").replace("</subgoals>", "</Subgoals>")
    if kind == "dup_tag":
        return text + " <subgoals> 1:grasp x </subgoals>"
    if kind == "drop_close":
        return text.replace("</subgoals>", "")
    if kind == "nest":
        return text.replace("<relations>", "<relations> <objects>")
    if kind == "fence":
        return "```xml\n" + text + "\n```"
    if kind == "prose":
        return "Sure, here is the plan: " + text + " Hope this helps!"
    if kind == "fullwidth":
        return text.replace(":", "\uff1a").replace(" ", "\u3000")
    if kind == "step_numbers":
        return text.replace("1:", "Step 1: ").replace("2:", "2) ").replace("3:", "3. ")
    if kind == "per_line":
        return text.replace(" 2:", "\n2:").replace(" 3:", "\n")
    return text.replace("<objects>", "<tmp>").replace("<subgoals>", "<objects>").replace("<tmp>", "<subgoals>")


@st.composite
def mutated_plans(draw) -> str:
    text = render(draw(plans))
    for _ in range(draw(st.integers(1, 3))):
        text = _mutate(draw, text)
    return text


loops = st.builds(lambda item, n: "<objects> " + (item + " ") * n, st.sampled_from(["bean : black : 1", "bowl:black:1", "grasp"]),
                  st.integers(5, 400))
huge = st.builds(lambda t, n: t * n, st.text(min_size=1, max_size=20), st.integers(1000, 3000))
adversarial = st.one_of(mutated_plans(), st.text(), st.text(alphabet=st.characters(), min_size=0, max_size=300),
                        loops, huge, plans.map(render))
