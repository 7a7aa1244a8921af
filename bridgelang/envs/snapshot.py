"""Recorded scenes: a SceneView's answers at one moment, as JSON, and a scene that replays them.

``record_snapshot(scene_view)`` reads a live ``SceneView`` (one simulator moment) into a plain,
JSON-serialisable dict of values: per body its pose, boxes and per-geom boxes; every site of the
scene's objects, fixtures and regions; every joint of an object or fixture (q, world axis and
anchor, the boxes of the part it moves); the robot's hand, base, wrist and gripper; which
bodies touch each other and the gripper; the state hash. ``SnapshotScene(data)`` answers the
same read-only questions from that dict, with no simulator, so that the scene planner,
grounding, place targets and the scripted policy's planning (``choose_skills``,
``check_grounded``) can be tested on real LIBERO layouts (``fixtures/scenes/``).

A snapshot is one frame: it does not move. What it cannot answer (raw geom ids; the sites and
joints of the robot, beyond the wrist tuple, and of the table) raises ``SnapshotError`` naming
the method. Like the SceneView, it never holds the BDDL goal. ``geom_box`` answers for every
named solid geom of an object or fixture; no planning code calls it today.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bridgelang.envs.scene import Box

FORMAT = 1
DECIMALS = 6
FREE, BALL, SLIDE, HINGE = 0, 1, 2, 3  # MuJoCo's joint types


class SnapshotError(KeyError):
    """A question a recorded scene cannot answer; the message names the method."""

    def __str__(self):  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


# -- recording (reads a live SceneView; still no MuJoCo import here) --------------------------
def record_snapshot(scene, **meta) -> dict:
    """The values ``scene`` (a live SceneView) answers now, rounded to ``DECIMALS``.

    ``meta`` (suite, task_id, language, init_state, ...) is stored as is at the top."""
    model = scene._sim.model  # robosuite's named wrapper: names without importing mujoco
    m = scene._model
    owners: dict[int, list[tuple[str, int]]] = {}  # geom id -> (body, index in its geom list)
    bodies = {}
    for name in scene._body_id:
        geoms = [int(g) for g in scene._geoms[name]]
        for i, g in enumerate(geoms):
            owners.setdefault(g, []).append((name, i))
        has_geoms = len(geoms) > 0
        bodies[name] = {
            "pos": scene.pos(name), "quat": scene.quat(name), "rotation": scene.rotation(name),
            "box": _box(scene.box(name)) if has_geoms else None,
            "local_box": _box(scene.local_box(name)) if has_geoms else None,
            "geoms": [[model.geom_id2name(g), *_box(scene.geoms_box([g]))] for g in geoms],
        }
    subtree = _subtree_owner(m, {scene._body_id[n]: n for n in scene._body_id})

    sites, other_sites = {}, []
    for s, site in enumerate(model.site_names):
        if site in scene.regions or int(m.site_bodyid[s]) in subtree:
            sites[site] = {"pos": scene.site_pos(site), "size": scene.site_size(site)}
        else:
            other_sites.append(site)

    joints, other_joints = {}, []
    solid = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
    for j, joint in enumerate(model.joint_names):
        body = int(m.jnt_bodyid[j])
        if body not in subtree:
            other_joints.append(joint)
            continue
        kind = int(m.jnt_type[j])
        qpos = scene._sim.data.get_joint_qpos(joint)
        on_body = np.flatnonzero((m.geom_bodyid == body) & solid)
        owner = subtree[body]
        joints[joint] = {
            "type": {FREE: "free", BALL: "ball", SLIDE: "slide", HINGE: "hinge"}.get(kind, str(kind)),
            "qpos": float(qpos) if kind in (SLIDE, HINGE) else np.asarray(qpos),
            "axis": scene.joint_axis(joint), "anchor": scene.joint_anchor(joint),
            "owner": owner,  # the parts are geoms of this body's list, by index
            "parts": [i for g in on_body for (b, i) in owners.get(int(g), []) if b == owner],
        }

    contacts, touched = set(), set()
    robot = scene._robot_geoms()
    data = scene._data
    for k in range(data.ncon):
        g1, g2 = int(data.contact[k].geom1), int(data.contact[k].geom2)
        for a, _ in owners.get(g1, []):
            for b, _ in owners.get(g2, []):
                contacts.add(tuple(sorted((a, b))))
        if g1 in robot or g2 in robot:
            other = g2 if g1 in robot else g1
            touched.update(b for b, _ in owners.get(other, []))

    out = {
        "format": FORMAT, **meta,
        "objects": dict(scene.objects), "fixtures": dict(scene.fixtures), "regions": list(scene.regions),
        "state_hash": scene.state_hash(),
        "robot": {"eef_pos": scene.eef_pos(), "eef_rotation": scene.eef_rotation(),
                  "base_pos": scene.robot_base_pos(), "wrist_joint": list(scene.wrist_joint()),
                  "gripper_qpos": scene.gripper_qpos()},
        "bodies": bodies, "sites": sites, "joints": joints,
        "contacts": sorted(list(p) for p in contacts), "gripper_contacts": sorted(touched),
        "unrecorded": {"sites": other_sites, "joints": other_joints},
    }
    return _plain(out)


def _subtree_owner(m, roots: dict[int, str]) -> dict[int, str]:
    """body id -> the object or fixture whose subtree holds it (children follow their parent)."""
    owner = dict(roots)
    for b in range(m.nbody):
        parent = int(m.body_parentid[b])
        if b not in owner and parent in owner and parent != b:
            owner[b] = owner[parent]
    return owner


def _box(box: Box) -> list:
    return [box.lo, box.hi]


def _plain(x):
    """numpy -> lists of floats rounded to DECIMALS (no -0.0), recursively."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return round(float(x), DECIMALS) + 0.0
    return x


# -- replaying ---------------------------------------------------------------------------------
def _arr(values) -> np.ndarray:
    return np.array(values, dtype=np.float64)


def _as_box(pair) -> Box:
    return Box(_arr(pair[0]), _arr(pair[1]))


class SnapshotScene:
    """A recorded SceneView: the same read-only answers, from ``record_snapshot``'s dict."""

    def __init__(self, data: dict):
        if data.get("format") != FORMAT:
            raise ValueError(f"snapshot format {data.get('format')!r}, expected {FORMAT}")
        self.data = data
        self.objects: dict[str, str] = dict(data["objects"])
        self.fixtures: dict[str, str] = dict(data["fixtures"])
        self.regions: tuple[str, ...] = tuple(data["regions"])
        self._bodies = data["bodies"]
        self._sites = data["sites"]
        self._joints = data["joints"]
        self._robot = data["robot"]
        self._contacts = {frozenset(p) for p in data["contacts"]}
        self._touched = set(data["gripper_contacts"])
        self._geom_boxes = {g[0]: _as_box(g[1:]) for b in self._bodies.values() for g in b["geoms"] if g[0]}
        self._other_sites = set(data["unrecorded"]["sites"])
        self._other_joints = set(data["unrecorded"]["joints"])

    def __repr__(self) -> str:
        where = f"{self.data.get('suite')}-t{self.data.get('task_id', 0):02d}" if "suite" in self.data else "?"
        return f"SnapshotScene({where}, {len(self._bodies)} bodies)"

    def state_hash(self) -> str:
        return self.data["state_hash"]

    # -- names -------------------------------------------------------------------------------
    def category(self, name: str) -> str:
        return {**self.fixtures, **self.objects}[name]

    def _body(self, name: str, method: str) -> dict:
        if name not in self._bodies:
            raise SnapshotError(f"{method}: no simulated body named {name!r}; bodies: {', '.join(sorted(self._bodies))}")
        return self._bodies[name]

    def has_body(self, name: str) -> bool:
        return name in self._bodies

    # -- poses -------------------------------------------------------------------------------
    def pos(self, name: str) -> np.ndarray:
        return _arr(self._body(name, "pos")["pos"])

    def quat(self, name: str) -> np.ndarray:
        """(w, x, y, z)."""
        return _arr(self._body(name, "quat")["quat"])

    def rotation(self, name: str) -> np.ndarray:
        return _arr(self._body(name, "rotation")["rotation"])

    def _boxed(self, name: str, key: str) -> Box:
        box = self._body(name, key)[key]
        if box is None:
            raise SnapshotError(f"{key}: {name!r} has no solid geometry")
        return _as_box(box)

    def box(self, name: str) -> Box:
        return self._boxed(name, "box")

    def local_box(self, name: str) -> Box:
        """The body's solid geometry in its own frame."""
        return self._boxed(name, "local_box")

    def obstacle_boxes(self, exclude: tuple[str, ...] = ()) -> list[tuple[str, Box]]:
        """World boxes of every solid geom of every object and fixture not excluded."""
        return [(name, _as_box(g[1:])) for name, b in self._bodies.items() if name not in exclude for g in b["geoms"]]

    def geoms_box(self, geom_ids):
        raise SnapshotError("geoms_box: a snapshot has no geom ids; use box, geom_box or obstacle_boxes")

    def geom_box(self, geom_name: str) -> Box:
        if geom_name not in self._geom_boxes:
            raise SnapshotError(f"geom_box: geom {geom_name!r} is not recorded (only the named solid geoms of "
                                f"objects and fixtures are)")
        box = self._geom_boxes[geom_name]
        return Box(box.lo.copy(), box.hi.copy())

    # -- sites -------------------------------------------------------------------------------
    def _site(self, site: str, method: str) -> dict:
        if site not in self._sites:
            why = "not on an object or fixture, not recorded" if site in self._other_sites else "no such site"
            raise SnapshotError(f"{method}: {site!r}: {why}")
        return self._sites[site]

    def site_pos(self, site: str) -> np.ndarray:
        return _arr(self._site(site, "site_pos")["pos"])

    def site_size(self, site: str) -> np.ndarray:
        return _arr(self._site(site, "site_size")["size"])

    def has_site(self, site: str) -> bool:
        return site in self._sites or site in self._other_sites

    # -- joints ------------------------------------------------------------------------------
    def _joint(self, joint: str, method: str) -> dict:
        if joint not in self._joints:
            why = "not of an object or fixture, not recorded" if joint in self._other_joints else "no such joint"
            raise SnapshotError(f"{method}: {joint!r}: {why}")
        return self._joints[joint]

    def joint(self, joint: str) -> float:
        j = self._joint(joint, "joint")
        if not isinstance(j["qpos"], (int, float)):
            raise SnapshotError(f"joint: {joint!r} is a {j['type']} joint, its position is not one number")
        return float(j["qpos"])

    def has_joint(self, joint: str) -> bool:
        return joint in self._joints or joint in self._other_joints

    def joint_axis(self, joint: str) -> np.ndarray:
        """The joint's axis in world coordinates."""
        return _arr(self._joint(joint, "joint_axis")["axis"])

    def joint_anchor(self, joint: str) -> np.ndarray:
        """Where the joint's axis passes, in world coordinates (a hinge's pivot)."""
        return _arr(self._joint(joint, "joint_anchor")["anchor"])

    def articulated_joints(self) -> list[str]:
        return [j for j, d in self._joints.items() if d["type"] in ("slide", "hinge")]

    def joint_part_boxes(self, joint: str) -> list[Box]:
        """World boxes of the solid geoms on the body a joint moves (a drawer, a knob)."""
        j = self._joint(joint, "joint_part_boxes")
        geoms = self._bodies[j["owner"]]["geoms"]
        return [_as_box(geoms[i][1:]) for i in j["parts"]]

    # -- robot -------------------------------------------------------------------------------
    def eef_pos(self) -> np.ndarray:
        return _arr(self._robot["eef_pos"])

    def robot_base_pos(self) -> np.ndarray:
        return _arr(self._robot["base_pos"])

    def eef_rotation(self) -> np.ndarray:
        return _arr(self._robot["eef_rotation"])

    def wrist_joint(self) -> tuple[float, float, float]:
        """(angle, lower limit, upper limit) of the arm's last joint."""
        angle, lo, hi = self._robot["wrist_joint"]
        return float(angle), float(lo), float(hi)

    def gripper_qpos(self) -> np.ndarray:
        return _arr(self._robot["gripper_qpos"])

    def gripper_gap(self) -> float:
        q = self.gripper_qpos()
        return float(q[0] - q[1])

    def in_contact(self, name_a: str, name_b: str) -> bool:
        self._body(name_a, "in_contact")
        self._body(name_b, "in_contact")
        return frozenset((name_a, name_b)) in self._contacts

    def gripper_touches(self, name: str) -> bool:
        self._body(name, "gripper_touches")
        return name in self._touched


def load_snapshot(path) -> SnapshotScene:
    """A ``SnapshotScene`` from a JSON file written by ``fixtures/make_scenes.py``."""
    return SnapshotScene(json.loads(Path(path).read_text()))
