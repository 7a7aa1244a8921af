"""Where a place or push target is: an object's top, a container's inside, a fixture's region,
an open drawer's pulled-out part."""

from __future__ import annotations

import numpy as np

from bridgelang.grounding.phrases import (
    BESIDE_OFFSET,
    PART_WORDS,
    RIGHT,
    GroundingError,
    Place,
    ground_object,
    region_site,
    singular,
)

# Sites on a fixture that "on the <fixture>" means, best first.
ON_SITES = ("_top_side", "_cook_region", "_top_region")
SIDE_DIRECTIONS = {"right_of": RIGHT, "left_of": -RIGHT, "front_of": np.array([1.0, 0.0, 0.0]),
                   "behind": np.array([-1.0, 0.0, 0.0])}


def resolve_place(scene, relation: str, phrase: str) -> Place:
    try:
        name = ground_object(scene, phrase)
    except GroundingError:
        owned = owned_region(scene, phrase)
        if owned is None:
            raise
        return resolve_place(scene, relation, owned)
    return _resolve(scene, relation, phrase, name)


def owned_region(scene, phrase: str) -> str | None:
    """``"back compartment"`` with no owner named: ``"back compartment of the desk caddy"``, when
    exactly one region in the scene fits the words and one body owns it."""
    site = region_site(scene, phrase)
    if site is None:
        return None
    owners = [n for n in {**scene.objects, **scene.fixtures} if site.startswith(n + "_") and scene.has_body(n)]
    if len(owners) != 1:
        return None
    category = {**scene.objects, **scene.fixtures}[owners[0]]
    return f"{phrase} of the {category.replace('_', ' ')}"


def _resolve(scene, relation: str, phrase: str, name: str) -> Place:
    if relation in SIDE_DIRECTIONS:
        centre = scene.pos(name)
        xy = centre[:2] + SIDE_DIRECTIONS[relation][:2] * BESIDE_OFFSET
        return Place(xy, float(scene.box(name).lo[2]), inside=False, name=name)
    if name in scene.fixtures:
        return _fixture_place(scene, relation, phrase, name)
    box = scene.box(name)
    if relation == "in":
        site = f"{name}_contain_region"
        xy = scene.site_pos(site)[:2] if scene.has_site(site) else box.center[:2]
        return Place(np.asarray(xy), float(box.lo[2]) + 0.01, inside=True, name=name)
    return Place(scene.pos(name)[:2], float(box.hi[2]), inside=False, name=name)


def _fixture_place(scene, relation: str, phrase: str, fixture: str) -> Place:
    sites = [r for r in scene.regions if r.startswith(fixture + "_") and scene.has_site(r)]
    words = {singular(w) for w in phrase.split()}
    site = None
    if relation == "on":
        site = next((s for suffix in ON_SITES for s in sites if s.endswith(suffix)), None)
    else:
        parts = [w for w in PART_WORDS if w in words]
        inner = [s for s in sites if not s.endswith("_side")]
        site = next((s for s in inner if all(p in s.split("_") for p in parts)), None)
    if site is None:
        raise GroundingError(f"no region of {fixture} fits {relation!r} {phrase!r}; regions: {', '.join(sites)}")
    pos = scene.site_pos(site)
    level = next((p for p in ("top", "middle", "bottom") if p in site.split("_")), None)
    if relation == "in" and level and scene.has_joint(f"{fixture}_{level}_level"):
        return _into_drawer(scene, fixture, level, site, pos)
    return Place(pos[:2], float(pos[2]), inside=relation == "in", name=fixture, site=site, fixture=fixture)


DRAWER_FRONT_MARGIN = 0.065  # m from the front panel's inner face to the placed object's centre


def _into_drawer(scene, fixture: str, level: str, site: str, pos) -> Place:
    """An open drawer is mostly still inside the cabinet: aim at the part that is pulled out."""
    joint = f"{fixture}_{level}_level"
    out = open_direction(scene, joint)
    floor = min(b.lo[2] for b in scene.joint_part_boxes(joint)) + 0.008
    xy = np.asarray(pos[:2], dtype=float)
    xy = xy + out[:2] * ((front_inner(scene, joint) - DRAWER_FRONT_MARGIN) - float(xy @ out[:2]))
    return Place(xy, float(floor), inside=True, name=fixture, site=site, fixture=fixture)


def open_direction(scene, joint: str) -> np.ndarray:
    """The horizontal world direction a drawer slides out (its q decreases as it opens)."""
    d = -np.asarray(scene.joint_axis(joint), dtype=float)
    d[2] = 0.0
    return d / max(np.linalg.norm(d), 1e-9)


def front_inner(scene, joint: str) -> float:
    """How far along the open direction the front panel's inner face is."""
    out = open_direction(scene, joint)
    side = np.array([-out[1], out[0], 0.0])
    panels = [b for b in scene.joint_part_boxes(joint) if abs(float(b.size @ side)) > 0.1]
    front = max(panels, key=lambda b: float(b.center @ out))
    return min(float(c @ out) for c in (front.lo, front.hi))
