"""Hypothesis strategies for plan text: valid plans, and adversarial texts around them."""

from __future__ import annotations

import html
import json

from hypothesis import strategies as st

from bridgelang.text.clean import normal_form
from bridgelang.text.plan import ACTIONS, INVISIBLE, Plan, PlanObject, Relation, Subgoal, render
from bridgelang.text.steps import NUMBER_WORDS, ORDINALS, ROMAN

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


# -- planner outputs as models write them (each with the clauses cleaning must recover) ----------
# Words that the step splitter reads as structure (sequence words, subjects, "and") are left out
# of generated arguments: a real plan's object names are not "then" or "first".
RESERVED = {"and", "then", "first", "firstly", "second", "next", "finally", "lastly", "last", "now", "after",
            "afterwards", "step", "i", "it", "we", "you", "robot", "will", "should", "please", "to", "begin",
            "start", "subsequently", "the", "a", "an", "on", "in", "of", "at", "into", "onto", "from", "with",
            "by", "near", "top", "front", "inside", "over", "under", "null", "yes", "no", "true", "false", "off"}
safe_word = word.filter(lambda w: w not in RESERVED and not w.startswith("step"))
safe_subgoals = st.lists(st.builds(lambda verb, args: " ".join([verb, *args]), st.sampled_from(ACTIONS),
                                   st.lists(safe_word, min_size=1, max_size=4)),
                         min_size=1, max_size=5, unique_by=lambda s: s.split()[0] + s.split()[-1])
cjk_word = st.text(alphabet=st.characters(min_codepoint=0x4E00, max_codepoint=0x9FFF), min_size=1, max_size=5)


def _tagged(objects: str, subgoals: str) -> str:
    return f"<objects> {objects} </objects> <relations> </relations> <subgoals> {subgoals} </subgoals>"


def _numbered(steps, mark="{}:", sep=" "):
    return sep.join(mark.format(i) + s for i, s in enumerate(steps, 1))


def _wrap_last(step: str) -> str:
    *head, last = step.split()
    return " ".join([*head, f"<objects>{last}</objects>"])


def _objects_of(steps, count=1) -> str:
    return " ".join(dict.fromkeys(f"{s.split()[-1]}:none:{count}" for s in steps))


WILD_FAMILIES = {
    "cjk_colon": lambda s: _tagged("", _numbered(s, "{}\uff1a", "\uff1b")),
    "cjk_enumeration": lambda s: _tagged("", "\u3001".join(s)),
    "cjk_numbers": lambda s: _tagged("", _numbered(s, "{}\u3001", " ")),
    "stray_tag": lambda s: _tagged("", _numbered([_wrap_last(s[0])] + s[1:])),
    "nested_subgoals": lambda s: _tagged("", f"1:{s[0]} <subgoals> " + " ".join(f"{i}:{x}" for i, x in enumerate(s[1:], 2))),
    "step_wrapped": lambda s: _tagged("", " ".join(f"<step>{x}</step>" for x in s)),
    "prose": lambda s: "<subgoals> " + " ".join(
        f"{['First', 'Then', 'Next', 'After that', 'Finally'][i]}, {x}." for i, x in enumerate(s)) + " </subgoals>",
    "numbered_list": lambda s: "Here is the plan:\n" + _numbered(s, "{}. ", "\n") + "\nHope this helps!",
    "bulleted_list": lambda s: "\n".join(f"- {x}" for x in s),
    "markdown": lambda s: "### Objects\n- things\n\n### Subgoals\n" + _numbered(s, "{}. ", "\n"),
    "json": lambda s: json.dumps({"objects": [], "relations": [], "subgoals": s}),
    "yaml": lambda s: "objects: []\nrelations: []\nsubgoals:\n" + "".join(f"  - {x}\n" for x in s),
    "fenced": lambda s: "```xml\n" + _tagged("", _numbered(s)) + "\n```",
    "long_preamble": lambda s: "I look at the scene and think about it carefully. " * 500 + _tagged("", _numbered(s)),
    "long_objects": lambda s: _tagged(" ".join(f"thing_{i}:none:1" for i in range(60)), _numbered(s)),
}


@st.composite
def wild_outputs(draw):
    """(family, text, expected clauses) for a plan written in one of WILD_FAMILIES' forms."""
    family = draw(st.sampled_from(sorted(WILD_FAMILIES)))
    steps = draw(safe_subgoals)
    return family, WILD_FAMILIES[family](steps), steps


@st.composite
def non_latin_outputs(draw):
    steps = draw(st.lists(st.builds(" ".join, st.lists(cjk_word, min_size=1, max_size=3)), min_size=1, max_size=4,
                          unique=True))
    return _tagged("", _numbered(steps, "{}\uff1a", "\uff1b")), steps


@st.composite
def justified_repeats(draw):
    """Steps repeated once per object the plan counts (``moka_pot:silver:2``): all of them stay."""
    steps = draw(safe_subgoals.filter(lambda s: len({normal_form(x) for x in s}) == len(s) >= 2))
    times = draw(st.integers(2, 3))
    return _tagged(_objects_of(steps, times), _numbered(steps * times)), steps * times


# -- what chat models write that the wild families above do not (issue 34) -----------------------
# Each strategy draws (text, expected): expected is the steps the text must give, or
# ("truncation", the steps before the cut) for an answer cut inside its last step.
def _canonical(objects: str, steps, subgoal_tag=("subgoals", "subgoals"), objects_tag=("objects", "objects")) -> str:
    (s_open, s_close), (o_open, o_close) = subgoal_tag, objects_tag
    return (f"<{o_open}> {objects} </{o_close}> <relations> </relations> "
            f"<{s_open}> {_numbered(steps)} </{s_close}>")


SUBGOAL_TAGS = [("subgoal", "subgoal"), ("sub_goals", "sub_goals"), ("sub-goals", "sub-goals"), ("Sub-Goals", "Sub-Goals"),
                ("SubGoals", "SubGoals"), ("sub goals", "sub goals"), ('subgoals type="list"', "subgoals"),
                ("SUBGOALS", "SUBGOALS"), ('Sub_Goal id="plan"', "Sub_Goal")]
OBJECTS_TAGS = [("objects", "objects"), ("Objects", "Objects"), ("object", "object"), ('objects format="name:attr:count"', "objects")]


@st.composite
def renamed_tags(draw):
    steps = draw(safe_subgoals)
    text = _canonical(_objects_of(steps), steps, draw(st.sampled_from(SUBGOAL_TAGS)), draw(st.sampled_from(OBJECTS_TAGS)))
    return text, steps


@st.composite
def html_escaped(draw):
    steps = draw(safe_subgoals)
    text = _canonical(_objects_of(steps), steps)
    for _ in range(draw(st.integers(1, 2))):  # escaped once, or twice (&amp;lt;)
        text = html.escape(text, quote=draw(st.booleans()))
    return text, steps


SECTION_LABELS = ["Subgoals:", "**Steps**", "**Steps:**", "### Plan", "Plan:", "Steps", "__Action plan__", "Here are the subgoals:",
                  "## Sub-goals", "*Subgoals*:"]


@st.composite
def labelled_sections(draw):
    steps = draw(safe_subgoals)
    label = draw(st.sampled_from(SECTION_LABELS))
    if draw(st.booleans()):  # a markdown table, one row a step
        header = draw(st.sampled_from(["| # | action |", "| Step | Subgoal |", "|No.|Action|"]))
        separator = draw(st.sampled_from(["|---|---|", "| :-: | :--- |", "|-|-|"]))
        rows = [f"| {i} | {s} |" for i, s in enumerate(steps, 1)]
        body = "\n".join([label, header, separator, *rows])
    else:
        body = label + draw(st.sampled_from(["\n", " "]) if label.endswith(":") else st.just("\n")) + _numbered(steps, "{}. ", "\n")
    return f"<objects> {_objects_of(steps)} </objects> <relations> </relations> <subgoals>\n{body}\n</subgoals>", steps


@st.composite
def cut_answers(draw):
    """An answer stopped at max tokens with no closing tag: inside the last step's object name
    (a truncation that keeps the steps before), or right after it (complete, kept)."""
    steps = draw(safe_subgoals)
    objects = _objects_of(steps)
    names = {s.split()[-1] for s in steps}
    text = f"<objects> {objects} </objects> <relations> </relations> <subgoals> {_numbered(steps)}"
    last = steps[-1].split()[-1]
    if len(last) < 2 or not draw(st.booleans()):
        return text, steps
    cut = draw(st.integers(1, len(last) - 1))
    if last[:cut] in names:
        return text, steps
    return text[:len(text) - len(last) + cut], ("truncation", steps[:-1])


@st.composite
def invisible_characters(draw):
    steps = draw(safe_subgoals)
    text = _canonical(_objects_of(steps), steps)
    for _ in range(draw(st.integers(1, 8))):
        i = draw(st.integers(0, len(text)))
        text = text[:i] + draw(st.sampled_from(INVISIBLE)) + text[i:]
    return text, steps


_ORDINAL_STYLES = {
    "step_word": lambda i: f"Step {NUMBER_WORDS[i - 1]}: ",
    "Step_word_dash": lambda i: f"Step {NUMBER_WORDS[i - 1].capitalize()} - ",
    "ordinal_colon": lambda i: f"{ORDINALS[i - 1].capitalize()}: ",
    "ordinal_step": lambda i: f"{ORDINALS[i - 1].capitalize()} step: ",
    "digit_ordinal": lambda i: f"{i}{({1: 'st', 2: 'nd', 3: 'rd'}).get(i, 'th')}: ",
    "letter": lambda i: f"({'abcdefghij'[i - 1]}) ",
    "letter_line": lambda i: f"{'abcdefghij'[i - 1]}) ",
    "roman": lambda i: f"({ROMAN[i - 1]}) ",
}


@st.composite
def word_numbered(draw):
    steps = draw(safe_subgoals)
    style = draw(st.sampled_from([*_ORDINAL_STYLES, "ordinal_comma"]))
    if style == "ordinal_comma":  # prose: "First, x. Second, y."
        body = " ".join(f"{ORDINALS[i].capitalize()}, {s}." for i, s in enumerate(steps))
    else:
        sep = "\n" if style == "letter_line" else draw(st.sampled_from([" ", "\n"]))
        body = sep.join(_ORDINAL_STYLES[style](i) + s for i, s in enumerate(steps, 1))
    return f"<objects> {_objects_of(steps)} </objects> <relations> </relations> <subgoals> {body} </subgoals>", steps


REMARKS = ["These steps complete the task.", "Note: be careful with the bowl.", "This completes the task.",
           "That's it!", "Hope this helps!", "Remember: the gripper must be open.", "By following these steps, the task is done.",
           "Overall, the plan is short.", "Make sure nothing falls.", "The task is now complete.", "Done."]


@st.composite
def trailing_prose(draw):
    steps = draw(safe_subgoals)
    remarks = draw(st.lists(st.sampled_from(REMARKS), min_size=1, max_size=2))
    glue = draw(st.sampled_from([" ", "\n", ". ", ".\n\n"]))
    body = _numbered(steps, draw(st.sampled_from(["{}:", "{}. "])), draw(st.sampled_from([" ", "\n"])))
    return f"<objects> {_objects_of(steps)} </objects> <relations> </relations> <subgoals> {body}{glue}{' '.join(remarks)} </subgoals>", steps


CHAT_FAMILIES = {"tag_names": renamed_tags(), "html_escaped": html_escaped(), "section_labels": labelled_sections(),
                 "cut_last_clause": cut_answers(), "invisible_chars": invisible_characters(), "word_numbering": word_numbered(),
                 "trailing_prose": trailing_prose()}


@st.composite
def chat_degenerate(draw):
    """Loops, refusals and empty sections written the chat families' ways: (text, class)."""
    kind = draw(st.sampled_from(["loop", "steps_loop", "empty", "label_only", "refusal"]))
    dress = draw(st.sampled_from(["tag_names", "html_escaped", "invisible_chars", "plain"]))
    open_tag, close_tag = draw(st.sampled_from(SUBGOAL_TAGS)) if dress == "tag_names" else ("subgoals", "subgoals")
    if kind == "loop":
        text, want = "<objects> " + "bean : black : 1 " * draw(st.integers(20, 200)), "repetition"
    elif kind == "steps_loop":
        step = draw(safe_subgoals)[0]
        text = f"<objects> x:none:1 </objects> <relations> </relations> <{open_tag}> " + f"1:{step} " * draw(st.integers(12, 40))
        want = "repetition"
    elif kind == "empty":
        text, want = f"<objects> x:none:1 </objects> <relations> </relations> <{open_tag}> </{close_tag}>", "empty_subgoals"
    elif kind == "label_only":
        label = draw(st.sampled_from(SECTION_LABELS + REMARKS))
        text, want = f"<objects> x:none:1 </objects> <relations> </relations> <{open_tag}>\n{label}\n</{close_tag}>", "empty_subgoals"
    else:
        text = draw(st.sampled_from(["I'm sorry, but I can't help with that.", "I cannot see the image clearly.",
                                     "As an AI, I can't control a robot.", "Sure!"]))
        want = "no_plan"
    if dress == "html_escaped":
        text = html.escape(text)
    if dress == "invisible_chars":
        text = INVISIBLE[draw(st.integers(0, len(INVISIBLE) - 1))].join(text.split(" ", 3))
    return text, want
