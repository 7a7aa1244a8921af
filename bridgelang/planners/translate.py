"""The scene planner as translator: an instruction worded as people word it, rewritten into the
grammar the reference policy executes, its noun phrases grounded in the scene the planner sees.

The reference policy compiles instructions with ``text.grammar`` and grounds their noun phrases
by the scene's category names. A request such as "Would you mind popping the charcoal ceramic
bowl onto the round white serving plate? The one by the ramekin, thanks." compiles to nothing
there. Here, in order:

1. **The request**: politeness, thanks and reasons around it are dropped; of the sentences, the
   one with a verb is the request, and a follow-up "The one by the ramekin" becomes a qualifier
   of its object ("next to the ramekin").
2. **Verbs by meaning**: gerunds become verbs ("popping" -> "pop"), and verb phrases the grammar
   does not know are read by what they do: placing ("pop X into", "stick X on", "bring X over to",
   "set X down on"), opening ("get X open", "pull open"), closing ("shut"), switching on ("fire
   up"), pushing ("slide", "nudge").
3. **Noun phrases by what they describe**: a phrase that names exactly one kind of thing in the
   scene stays as it is. Any other is scored against every kind of thing there: the frozen text
   encoder's similarity between the phrase and the thing's names (all-MiniLM-L6-v2, as the
   learned policy's), its head noun against a small table of everyday synonyms, and its colour
   words against the thing's ("charcoal" is black; "two-tone" has two colours). The best kind is
   taken when it is clearly best; when two stay close, the planner refuses and says which.

The result is the rewritten instruction in the grammar's words, every noun phrase replaced by
the name of what it was grounded to; the scene planner compiles it as it compiles a LIBERO
instruction. Nothing here reads the BDDL goal, and nothing here knows how a paraphrase was made
(the benchmark's generator, ``envs.paraphrase``, is not imported by any planner).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

import numpy as np

from bridgelang.grounding.phrases import EXTRA_NAMES, GroundingError, names_for, singular
from bridgelang.text.embeddings import minilm_embedder
from bridgelang.text.grammar import LanguageError

LEADING = re.compile(r"^(?:(?:hey|hi|ok|okay|so)[,!]?\s+)?(?:would you mind|could you(?: please)?|can you(?: please)?|"
                     r"will you|would you(?: please)?|please|kindly|i'?d like you to|i would like you to|i need you to|"
                     r"i want you to|when you get a chance,?|if you could|go ahead and|be a dear and)\s+")
TRAILING = re.compile(r"(?:[,;]?\s*(?:please|for me|would you|will you|if you can|thanks|thank you|cheers))+\s*$")
REASON = re.compile(r"\s*(?:[;\u2014]|\s-\s|,?\s+(?:because|so that|since|as)\s).*$")
JOINERS = re.compile(r",?\s+and then\s+|,\s*then\s+|\s+then\s+|,\s*and\s+")
# verb phrases the grammar does not know, read by what they do: (pattern, replacement)
VERB_PHRASES = [
    (r"\b(?:get|pull|slide|swing) (?P<o>.+?) open\b", r"open \g<o>"),
    (r"\b(?:pull|slide|swing|fling) open\b", "open"),
    (r"\bopen up\b", "open"),
    (r"\b(?:push|slide|swing|pull) (?P<o>.+?) (?:closed|shut)\b", r"close \g<o>"),
    (r"\b(?:shut|close up)\b", "close"),
    (r"\b(?:fire up|power on|switch on|light up|light)\b", "turn on"),
    (r"\b(?:switch|power) (?P<o>.+?) on\b", r"turn on \g<o>"),
    (r"\b(?:slide|nudge|shove|scoot|shift) (?P<o>.+?)(?: over)? (?:to the front of|in front of)\b", r"push \g<o> to the front of"),
    (r"\b(?:pop|drop|tuck|slip|stash|stick|place|put|set|lay|rest|leave|pack) (?P<o>.+?)(?: down| back| away)? "
     r"(?:into|inside|in)\b", r"put \g<o> in"),
    (r"\b(?:bring|carry|take|move|shift|transfer|get) (?P<o>.+?) (?:over |across )?(?:to|onto)\b", r"put \g<o> on"),
    (r"\b(?:stick|set|pop|lay|rest|leave|place|put|plonk|plop) (?P<o>.+?)(?: down| back)? (?:on top of|onto|on)\b",
     r"put \g<o> on"),
    (r"\b(?:set|put|place|leave) (?P<o>.+?) down (?P<rel>to the (?:right|left) of)\b", r"put \g<o> \g<rel>"),
    (r"\b(?:grab|take|snatch|get hold of|pick)\b(?! up)", "pick up"),
]
QUALIFIER_WORDS = [(r"^(?:sitting |that is |that's |which is )?(?:by|beside|next to|near|close to|alongside)\s", "next to "),
                   (r"^(?:sitting |that is |that's |which is )?between\s", "between "),
                   (r"^(?:sitting |that is |that's |which is |resting )?(?:on top of|on)\s", "on "),
                   (r"^(?:sitting |that is |that's |which is )?(?:inside|in)\s", "in "),
                   (r"^(?:at|in the middle of)\s", "from ")]
# everyday head nouns -> the category words they can name (a thing is its category's words too)
SYNONYMS = {"dish": ("bowl", "plate", "ramekin"), "cup": ("mug",), "mug": ("mug",), "cooktop": ("stove",),
            "stovetop": ("stove",), "hob": ("stove",), "burner": ("stove",), "cupboard": ("cabinet",),
            "dresser": ("cabinet",), "shelf": ("cabinet", "rack"), "unit": ("cabinet",), "chest": ("cabinet",),
            "organiser": ("caddy",), "organizer": ("caddy",), "paperback": ("book",), "novel": ("book",),
            "skillet": ("frypan", "pan"), "pan": ("frypan",), "carton": ("milk", "juice"), "tin": ("soup", "can"),
            "can": ("soup",), "tub": ("cheese", "butter"), "jar": ("sauce",), "oven": ("microwave",),
            "holder": ("rack",), "maker": ("pot",), "espresso": ("pot",)}
COLOURS = {"black": ("black", "dark", "charcoal", "ebony", "jet"), "white": ("white", "ivory", "pale", "porcelain"),
           "red": ("red", "crimson", "scarlet"), "yellow": ("yellow", "golden", "mustard"), "blue": ("blue", "navy"),
           "green": ("green",), "brown": ("brown", "wooden", "wood"), "orange": ("orange",)}
CONTAINERS = ("cup", "can", "tin", "jar", "bottle", "box", "carton", "tub", "pack", "packet", "bag", "cartons")
MULTI = ("two-tone", "two tone", "two-colour", "two-color", "striped", "and")
CLEAR = 0.06  # how much better the best kind of thing must score than the next one
ENOUGH = 0.35  # the least score a phrase's best kind of thing needs


class Ambiguous(GroundingError):
    """A description that fits two kinds of thing in the scene about equally; the message says which."""


@dataclass(frozen=True)
class Reading:
    """The request and what came with it."""

    request: str  # in the grammar's verbs, noun phrases as written
    qualifier: str | None  # from a follow-up sentence: "next to the ramekin"


def read_request(text: str) -> Reading:
    """Step 1 and 2: the request, in the grammar's verbs."""
    sentences = [s.strip() for s in re.split(r"(?<=[.?!])\s+", text.replace("\u2019", "'").strip()) if s.strip()]
    request, qualifier = None, None
    for s in sentences:
        s = s.lower().rstrip(".?!").strip()
        one = re.match(r"^(?:it's |i mean |i meant )?the one\s+(.+?)(?:[,;]?\s*(?:thanks|thank you|please))?$", s)
        if one and request is not None:
            qualifier = _qualifier(one.group(1))
            continue
        if request is None:
            request = _verbs(_core(s))
    if request is None:
        raise LanguageError(f"no request in {text!r}")
    return Reading(request, qualifier)


def _core(sentence: str) -> str:
    s = REASON.sub("", sentence)
    for _ in range(3):  # "please, could you ..."
        s = LEADING.sub("", s).strip(" ,")
    return TRAILING.sub("", s).strip(" ,")


def _qualifier(text: str) -> str | None:
    for pattern, word in QUALIFIER_WORDS:
        if re.match(pattern, text):
            return re.sub(pattern, word, text, count=1)
    return None


INLINE = [(r"\b(?:sitting|resting|that is|that's|which is) (?=on|in|next to|between|by|beside|near)", ""),
          (r"\b(?:by|close to|alongside)\b", "next to"),
          (r"\b(?P<side>left|right)-hand\b", r"\g<side>"),
          (r"\b(?P<n>[a-z]+) (?:on|at) the (?P<side>left|right)(?: hand side| side)?(?= and\b|,|$)", r"\g<side> \g<n>")]


def _verbs(request: str) -> str:
    words = [_base(w) for w in request.split()]
    text = JOINERS.sub(" and ", " ".join(words))
    for pattern, replacement in INLINE:
        text = re.sub(pattern, replacement, text)
    for pattern, replacement in VERB_PHRASES:
        text = re.sub(pattern, replacement, text)
    return " ".join(text.split())


GERUND_BASES = {"putting": "put", "setting": "set", "getting": "get", "popping": "pop", "dropping": "drop",
                "shutting": "shut", "sticking": "stick", "slipping": "slip", "plopping": "plop"}


def _base(word: str) -> str:
    """A gerund's verb ("tucking" -> "tuck", "placing" -> "place"); other words as they are."""
    if word in GERUND_BASES:
        return GERUND_BASES[word]
    if not word.endswith("ing") or len(word) < 5:
        return word
    stem = word[:-3]
    if stem in KNOWN_VERBS:
        return stem
    if stem + "e" in KNOWN_VERBS:
        return stem + "e"
    if len(stem) > 2 and stem[-1] == stem[-2] and stem[:-1] in KNOWN_VERBS:
        return stem[:-1]
    return word


KNOWN_VERBS = {"pick", "grab", "take", "lift", "place", "put", "move", "set", "drop", "open", "close", "turn", "switch",
               "push", "slide", "pop", "tuck", "stick", "bring", "carry", "pull", "shut", "fire", "nudge", "shove",
               "lay", "rest", "leave", "stash", "slip", "get", "snatch", "transfer", "shift", "swing", "power",
               "light", "pack", "scoot", "plonk", "plop"}


def well_formed(skills) -> bool:
    """Whether the grammar's reading holds together: no noun phrase swallowed a verb or an "it"
    ("grab the bowl and stick it on the plate" read as one pick of "bowl and stick it")."""
    for s in skills:
        for phrase in (s.obj, s.target, s.qualifier[1] if s.qualifier else None):
            words = (phrase or "").split()
            if len(words) > 1 and ("it" in words or any(w in KNOWN_VERBS for w in words)):
                return False
    return True


# -- noun phrases ------------------------------------------------------------------------------
@functools.cache
def _encoder():
    return minilm_embedder()


@functools.cache
def _vector(text: str) -> np.ndarray:
    return np.asarray(_encoder()([text])[0], dtype=np.float32)


def _kinds(scene) -> dict[str, str]:
    """category -> one body of it, for every kind of thing a phrase may name here."""
    out = {}
    for name, category in {**scene.fixtures, **scene.objects}.items():
        if "table" not in category and scene.has_body(name):
            out.setdefault(category, name)
    return out


def _words(phrase: str) -> list[str]:
    return [w for w in re.sub(r"[^a-z0-9 -]", " ", phrase.lower()).split() if w not in ("the", "a", "an", "of", "one")]


def _colours(words) -> set[str]:
    text = " ".join(words)
    return {c for c, ws in COLOURS.items() if any(re.search(rf"\b{w}\b", text) for w in ws)}


def kind_colours(category: str) -> set[str]:
    return _colours([w for n in (category.replace("_", " "), *EXTRA_NAMES.get(category, ())) for w in n.split()])


def score(phrase: str, category: str) -> float:
    """How well ``phrase`` describes a thing of ``category`` (see the module's docstring)."""
    words = _words(phrase)
    names = [n.replace("_", " ") for n in names_for(category)]
    sim = max(float(_vector(" ".join(words)) @ _vector(n)) for n in names)
    cat_words = {w for n in names for w in n.split()}
    head = words[-1] if words else ""
    lexical = 0.3 if head in cat_words or any(s in cat_words for s in SYNONYMS.get(head, ())) else 0.0
    inner = [n for n in names if f" {n} " in f" {' '.join(words[:-1])} "]  # a name of it before the head noun
    if inner and head in CONTAINERS:  # "the pudding cup", "the can of soup": the content is the thing
        lexical = max(lexical, 0.35)
    elif inner and not lexical:  # "the stovetop coffee maker" is a maker, not a stovetop
        lexical = -0.25
    said, has = _colours(words), kind_colours(category)
    colour = 0.0
    if said:
        colour = 0.2 if said <= has else -0.4
    if any(m in " ".join(words) for m in MULTI[:-1]):
        colour += 0.2 if len(has) >= 2 else -0.3
    if "plain" in words:
        colour += 0.1 if len(has) == 1 else -0.2
    return sim + lexical + colour


def resolve(phrase: str, scene) -> str:
    """The name of the kind of thing ``phrase`` describes here (``Ambiguous`` when two fit about
    as well, ``GroundingError`` when nothing fits)."""
    kinds = _kinds(scene)
    if not kinds:
        raise GroundingError(f"{phrase!r}: the scene has nothing to name")
    ranked = sorted(((score(phrase, c), c) for c in kinds), reverse=True)
    (best, kind), rest = ranked[0], ranked[1:]
    if best < ENOUGH:
        raise GroundingError(f"{phrase!r} describes nothing here (best: {kind.replace('_', ' ')}, {best:.2f})")
    if rest and best - rest[0][0] < CLEAR:
        raise Ambiguous(f"{phrase!r} is ambiguous here: {kind.replace('_', ' ')} ({best:.2f}) or "
                        f"{rest[0][1].replace('_', ' ')} ({rest[0][0]:.2f})")
    return kind.replace("_", " ")


REGION_WORDS = {"middle of the table": "table center", "middle of table": "table center",
                "centre of the table": "table center", "center of the table": "table center"}
PART_WORDS = ("drawer", "compartment", "door", "side", "region", "handle", "shelf", "top", "bottom", "middle", "back",
              "front", "lid")
SIDE_WORDS = ("left", "right")
LEVEL_WORDS = ("top", "middle", "bottom", "upper", "lower", "lowest", "uppermost")
LEVELS = {"upper": "top", "uppermost": "top", "lower": "bottom", "lowest": "bottom"}


def split_qualifier(text: str) -> tuple[str, str]:
    """``"next to the ramekin"`` -> ("next to", "ramekin")."""
    for word in ("next to", "between", "on top of", "from", "on", "in"):
        if text.startswith(word + " "):
            return word, re.sub(r"^the\s+", "", text[len(word) + 1:])
    raise LanguageError(f"not a qualifier: {text!r}")


def ground_phrase(phrase: str | None, scene) -> str | None:
    """``phrase`` as the name of what it describes in ``scene``: the kind of thing's own words,
    with its side ("left") kept; a part keeps its own words and grounds its owner ("the lowest
    drawer of the chest of drawers" -> "bottom drawer of wooden cabinet"); "A and B" grounds
    each, where each names a thing."""
    if phrase in (None, "", "it"):
        return phrase
    text = " ".join(re.sub(r"\b(the|a|an)\b", " ", phrase.replace("-", " ")).split())
    for said, region in REGION_WORDS.items():
        text = text.replace(said, region)
    if text == "table center":
        return text
    if text.startswith(("both ", "each ")):
        head, rest = text.split(" ", 1)
        return f"{head} {kind_name(rest, scene, plural=True)}"
    if " of " in text:
        part, owner = text.split(" of ", 1)
        if any(w in PART_WORDS for w in part.split()):
            part = " ".join(LEVELS.get(w, w) for w in part.split())
            return f"{part} of {kind_name(owner, scene)}"
    if " and " in text:
        parts = [p.strip() for p in text.split(" and ") if p.strip()]
        if len(parts) > 1 and all(_names_a_thing(p, scene) for p in parts):
            return " and ".join(kind_name(p, scene) for p in parts)
    return kind_name(text, scene)


def kind_name(text: str, scene, plural: bool = False) -> str:
    """The words of the kind of thing ``text`` names here, its side words kept; a part ("the
    top drawer") keeps its own words, for the grammar grounds parts by them."""
    words = text.split()
    if words and words[-1] in PART_WORDS:
        return " ".join(LEVELS.get(w, w) for w in words)
    kind = head_kind(text, scene) or resolve(text, scene)
    sides = [w for w in words if w in SIDE_WORDS]
    out = [*sides, *[w for w in kind.split() if not w.isdigit()]]
    if plural and words and singular(words[-1]) != words[-1]:  # "both moka pots"
        out[-1] = out[-1] + "s"
    return " ".join(out)


def head_kind(text: str, scene) -> str | None:
    """The one kind of thing whose name is the phrase's head noun ("dark ceramic bowl" -> the
    bowl; "stovetop coffee maker" is not a stove), or None."""
    words = [singular(w) for w in text.split()]
    found = set()
    for category in _kinds(scene):
        for name in names_for(category):
            n = [singular(w) for w in name.split()]
            if len(n) <= len(words) and words[-len(n):] == n:
                found.add(category)
    return next(iter(found)).replace("_", " ") if len(found) == 1 else None


def _names_a_thing(text: str, scene) -> bool:
    head = text.split()[-1] if text.split() else ""
    return head_kind(text, scene) is not None or head in SYNONYMS
