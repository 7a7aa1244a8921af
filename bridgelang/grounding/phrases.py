"""Ground noun phrases to simulator objects, fixtures and region sites.

Names come from the scene's BDDL categories (``akita_black_bowl`` answers to "black bowl" and
"bowl"), plus a few everyday names LIBERO's instructions use ("white mug" is the porcelain mug).
Directions follow LIBERO's instructions as seen from the front camera: "right" is world +y.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

RIGHT = np.array([0.0, 1.0, 0.0])  # LIBERO's "left plate" is at -y, "right of the plate" at +y
BESIDE_OFFSET = 0.10  # m: "to the right of the plate" is this far from the plate's centre

EXTRA_NAMES = {
    "porcelain_mug": ("white mug", "porcelain mug"),
    "white_yellow_mug": ("yellow and white mug", "white and yellow mug", "yellow white mug"),
    "red_coffee_mug": ("red mug", "red coffee mug"),
    "cookies": ("cookie box", "cookies box", "cookies"),
    "chefmate_8_frypan": ("frying pan", "frypan", "pan"),
    "flat_stove": ("stove", "stovetop", "burner"),
    "glazed_rim_porcelain_ramekin": ("ramekin",),
    "desk_caddy": ("caddy",),
    "cream_cheese": ("cream cheese box", "cream cheese"),
    "microwave": ("microwave", "microwave door", "door"),
    "wooden_cabinet": ("cabinet", "drawer"),
    "white_cabinet": ("cabinet", "drawer"),
}


PART_WORDS = ("top", "middle", "bottom", "back", "front", "left", "right", "center")


class GroundingError(ValueError):
    """A phrase that names nothing in the scene; the message lists what is there."""


@dataclass(frozen=True)
class Place:
    """Where a held object should go: a point and the surface height under it."""

    xy: np.ndarray
    surface_z: float
    inside: bool  # lower into a container rather than onto a surface
    name: str  # the object, fixture or site it was grounded to
    site: str | None = None
    fixture: str | None = None


def singular(word: str) -> str:
    if word.endswith("ies"):
        return word[:-3] + "y"
    if word.endswith("s") and not word.endswith("ss") and len(word) > 3:
        return word[:-1]
    return word


def _words(text: str) -> str:
    return " ".join(singular(w) for w in text.replace("_", " ").split())


def names_for(category: str) -> tuple[str, ...]:
    parts = category.split("_")
    suffixes = tuple(" ".join(parts[i:]) for i in range(len(parts)) if not parts[i].isdigit())
    return suffixes + EXTRA_NAMES.get(category, ())


def match_score(phrase: str, category: str) -> int:
    """Length of the longest name of ``category`` found as whole words in ``phrase`` (0: none)."""
    text = f" {_words(phrase)} "
    return max((len(n) for n in names_for(category) if f" {_words(n)} " in text), default=0)


def candidates(scene, phrase: str, *, include_fixtures: bool = True) -> list[str]:
    pool = {**scene.objects, **(scene.fixtures if include_fixtures else {})}
    scores = {name: match_score(phrase, cat) for name, cat in pool.items() if scene.has_body(name)}
    best = max(scores.values(), default=0)
    if best == 0:
        raise GroundingError(
            f"{phrase!r} names nothing in the scene; objects: {', '.join(sorted(set(pool.values())))}"
        )
    return sorted(n for n, s in scores.items() if s == best)


def split_conjunction(scene, phrase: str) -> list[str]:
    """``"alphabet soup and tomato sauce"`` -> both phrases, when each names something here;
    ``"yellow and white mug"`` stays whole, since a name in the scene holds its ``and``."""
    parts = [p.strip() for p in re.split(r"\s+and\s+", phrase) if p.strip()]
    if len(parts) < 2:
        return [phrase]
    pool = {**scene.objects, **scene.fixtures}
    text = f" {_words(phrase)} "
    if any(" and " in n and f" {_words(n)} " in text for c in set(pool.values()) for n in names_for(c)):
        return [phrase]
    return parts if all(_names_body(scene, p) for p in parts) else [phrase]


def ground_object(scene, phrase: str, qualifier=None) -> str:
    found = candidates(scene, phrase)
    if len(found) > 1 and re.search(r"\b(left|right)\b", phrase):
        side = 1.0 if "right" in phrase.split() else -1.0
        found = [max(found, key=lambda n: side * float(scene.pos(n) @ RIGHT))]
    if len(found) > 1 and qualifier is not None:
        found = [select_by_qualifier(scene, found, qualifier)]
    if len(found) > 1:  # nothing tells them apart: take the nearest to the hand
        eef = scene.eef_pos()
        found = [min(found, key=lambda n: float(np.linalg.norm(scene.pos(n)[:2] - eef[:2])))]
    return found[0]


def select_by_qualifier(scene, names: list[str], qualifier: tuple[str, str]) -> str:
    relation, ref_phrase = qualifier
    if relation == "from" and "drawer" in ref_phrase.split():  # "from the top drawer": the one in it
        relation = "in"
    if relation == "between":
        refs = [reference_point(scene, p) for p in re.split(r"\s+and\s+", ref_phrase)]
        ref = np.mean(refs, axis=0)
    else:
        ref = reference_point(scene, ref_phrase)

    def cost(name: str) -> float:
        if relation == "in":  # in a drawer: the drawer's region, in 3-D (the cabinet top is not in it)
            return float(np.linalg.norm(scene.pos(name) - ref))
        d = float(np.linalg.norm(scene.pos(name)[:2] - ref[:2]))
        if relation == "on":  # on X: also above X's top
            return d - 0.5 * float(scene.box(name).lo[2])
        return d

    return min(names, key=cost)


def reference_point(scene, phrase: str) -> np.ndarray:
    """A point for a phrase: an object or fixture, or a region site ("table center")."""
    site = region_site(scene, phrase)
    parts = set(_words(phrase).split()) & set(PART_WORDS)
    if site is not None and (parts or not _names_body(scene, phrase)):
        return scene.site_pos(site)
    name = ground_object(scene, phrase)
    return scene.box(name).center


def _names_body(scene, phrase: str) -> bool:
    try:
        candidates(scene, phrase)
        return True
    except GroundingError:
        return False


def region_site(scene, phrase: str, owner: str | None = None) -> str | None:
    """The region site whose name holds every content word of ``phrase`` (and ``owner``)."""
    words = [w for w in _words(phrase).split() if w not in ("of", "the", "compartment", "drawer", "table")]
    if not words:
        return None
    best = None
    drawer = "drawer" in _words(phrase).split()
    for region in scene.regions:
        tokens = set(region.split("_"))
        if owner and not region.startswith(owner + "_"):
            continue
        if drawer and region.endswith("_side"):  # "top drawer" is inside, "top side" the lid
            continue
        if all(w in tokens for w in words) and scene.has_site(region):
            if best is None or len(region) < len(best):
                best = region
    return best
