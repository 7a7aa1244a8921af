"""A read-only view of the privileged simulator state, for reference and oracle components.

It exposes poses, bounding boxes, joints and region sites, and the BDDL's object and fixture
lists. It deliberately does not expose the BDDL goal (``goal_state``, ``obj_of_interest``):
components that read the scene still decide what to do from language alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Box:
    """An axis-aligned world-frame box."""

    lo: np.ndarray
    hi: np.ndarray

    @property
    def center(self) -> np.ndarray:
        return (self.lo + self.hi) / 2

    @property
    def size(self) -> np.ndarray:
        return self.hi - self.lo


class SceneView:
    """Privileged state of one LIBERO env. Rebuild after every reset (hard resets reload the model)."""

    def __init__(self, libero_env):
        inner = libero_env.env
        # only the simulator and the robot are kept: the env itself holds the parsed BDDL goal
        self._sim, self._robot = inner.sim, inner.robots[0]
        self._model = inner.sim.model._model
        self._data = inner.sim.data._data
        problem = inner.parsed_problem
        self.objects: dict[str, str] = _instances(problem["objects"])
        self.fixtures: dict[str, str] = _instances(problem["fixtures"])
        self.regions: tuple[str, ...] = tuple(problem["regions"])
        self._body_id = dict(inner.obj_body_id)
        self._geoms = {name: self._subtree_geoms(bid) for name, bid in self._body_id.items()}

    def state_hash(self) -> str:
        """Identifies this moment of the simulation: what a frame hash is for image planners.
        Rounded so that float noise far below a millimetre does not split the cache."""
        import hashlib

        qpos = np.round(np.asarray(self._data.qpos, dtype=np.float64), 5) + 0.0  # no -0.0
        return hashlib.sha256(qpos.tobytes()).hexdigest()[:24]

    # -- names -------------------------------------------------------------------------------
    def category(self, name: str) -> str:
        return {**self.fixtures, **self.objects}[name]

    def _subtree_geoms(self, root: int) -> np.ndarray:
        m = self._model
        bodies = {root}
        for b in range(root + 1, m.nbody):  # children always follow their parent
            if m.body_parentid[b] in bodies:
                bodies.add(b)
        solid = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        return np.flatnonzero(np.isin(m.geom_bodyid, list(bodies)) & solid)

    # -- poses -------------------------------------------------------------------------------
    def pos(self, name: str) -> np.ndarray:
        return self._data.xpos[self._body_id[name]].copy()

    def quat(self, name: str) -> np.ndarray:
        """(w, x, y, z)."""
        return self._data.xquat[self._body_id[name]].copy()

    def rotation(self, name: str) -> np.ndarray:
        return self._data.xmat[self._body_id[name]].reshape(3, 3).copy()

    def has_body(self, name: str) -> bool:
        return name in self._body_id

    def box(self, name: str) -> Box:
        if name not in self._geoms:
            raise KeyError(f"no simulated body named {name!r}; bodies: {', '.join(sorted(self._geoms))}")
        return self.geoms_box(self._geoms[name])

    def local_box(self, name: str) -> Box:
        """The body's solid geometry in its own frame: sizes that do not change as it tilts."""
        world = self._corners(self._geoms[name])
        local = (world - self.pos(name)) @ self.rotation(name)
        return Box(local.min(0), local.max(0))

    def obstacle_boxes(self, exclude: tuple[str, ...] = ()) -> list[tuple[str, Box]]:
        """World boxes of every solid geom of every object and fixture not excluded."""
        out = []
        for name, geoms in self._geoms.items():
            if name in exclude:
                continue
            out.extend((name, self.geoms_box([g])) for g in geoms)
        return out

    def _corners(self, geom_ids) -> np.ndarray:
        m, d = self._model, self._data
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        corners = []
        for g in geom_ids:
            local = m.geom_aabb[g, :3] + signs * m.geom_aabb[g, 3:]
            corners.append(d.geom_xpos[g] + local @ d.geom_xmat[g].reshape(3, 3).T)
        return np.concatenate(corners)

    def geoms_box(self, geom_ids) -> Box:
        pts = self._corners(geom_ids)
        return Box(pts.min(0), pts.max(0))

    def geom_box(self, geom_name: str) -> Box:
        import mujoco

        gid = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_GEOM, geom_name)
        if gid < 0:
            raise KeyError(f"unknown geom {geom_name!r}")
        return self.geoms_box([gid])

    def site_pos(self, site: str) -> np.ndarray:
        return self._sim.data.get_site_xpos(site).copy()

    def site_size(self, site: str) -> np.ndarray:
        return self._sim.model.site_size[self._sim.model.site_name2id(site)].copy()

    def has_site(self, site: str) -> bool:
        return site in self._sim.model.site_names

    def joint(self, joint: str) -> float:
        return float(self._sim.data.get_joint_qpos(joint))

    def has_joint(self, joint: str) -> bool:
        return joint in self._sim.model.joint_names

    def articulated_joints(self) -> list[str]:
        """The slide and hinge joints of the objects and fixtures (drawers, doors, knobs), in
        model order: what moves besides free bodies and the robot."""
        m, names = self._model, self._sim.model.joint_names
        roots = {int(b): n for n, b in self._body_id.items()}
        owner = dict(roots)
        for b in range(m.nbody):  # children follow their parent (bodies are in tree order)
            parent = int(m.body_parentid[b])
            if b not in owner and parent in owner:
                owner[b] = owner[parent]
        return [names[j] for j in range(m.njnt) if int(m.jnt_type[j]) in (2, 3) and int(m.jnt_bodyid[j]) in owner]

    def joint_axis(self, joint: str) -> np.ndarray:
        """The joint's axis in world coordinates."""
        import mujoco

        m = self._model
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)
        if jid < 0:
            raise KeyError(f"no joint named {joint!r}")
        return self._data.xmat[m.jnt_bodyid[jid]].reshape(3, 3) @ m.jnt_axis[jid]

    def joint_anchor(self, joint: str) -> np.ndarray:
        """Where the joint's axis passes, in world coordinates (a hinge's pivot)."""
        import mujoco

        jid = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        if jid < 0:
            raise KeyError(f"no joint named {joint!r}")
        return self._data.xanchor[jid].copy()

    def joint_part_boxes(self, joint: str) -> list[Box]:
        """World boxes of the solid geoms on the body a joint moves (a drawer, a knob)."""
        import mujoco

        m = self._model
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)
        if jid < 0:
            raise KeyError(f"no joint named {joint!r}")
        body = m.jnt_bodyid[jid]
        solid = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        return [self.geoms_box([g]) for g in np.flatnonzero((m.geom_bodyid == body) & solid)]

    # -- robot -------------------------------------------------------------------------------
    def eef_pos(self) -> np.ndarray:
        return self._sim.data.site_xpos[self._robot.eef_site_id].copy()

    def robot_base_pos(self) -> np.ndarray:
        return self._sim.data.get_body_xpos(self._robot.robot_model.root_body).copy()

    def eef_rotation(self) -> np.ndarray:
        return self._sim.data.site_xmat[self._robot.eef_site_id].reshape(3, 3).copy()

    def wrist_joint(self) -> tuple[float, float, float]:
        """(angle, lower limit, upper limit) of the arm's last joint, the one that turns the hand
        about its pointing axis: a turn asked for past its limit stalls the whole arm."""
        robot = self._robot
        name = robot.robot_joints[-1]
        jid = self._sim.model.joint_name2id(name)
        lo, hi = self._sim.model.jnt_range[jid]
        return float(self._sim.data.qpos[robot._ref_joint_pos_indexes[-1]]), float(lo), float(hi)

    def gripper_qpos(self) -> np.ndarray:
        robot = self._robot
        return np.array([self._sim.data.qpos[i] for i in robot._ref_gripper_joint_pos_indexes])

    def gripper_gap(self) -> float:
        q = self.gripper_qpos()
        return float(q[0] - q[1])

    def in_contact(self, name_a: str, name_b: str) -> bool:
        a, b = set(self._geoms[name_a].tolist()), set(self._geoms[name_b].tolist())
        d = self._data
        for i in range(d.ncon):
            g1, g2 = d.contact[i].geom1, d.contact[i].geom2
            if (g1 in a and g2 in b) or (g1 in b and g2 in a):
                return True
        return False

    def gripper_touches(self, name: str) -> bool:
        own = set(self._geoms[name].tolist())
        robot_geoms = self._robot_geoms()
        d = self._data
        for i in range(d.ncon):
            g1, g2 = d.contact[i].geom1, d.contact[i].geom2
            if (g1 in own and g2 in robot_geoms) or (g2 in own and g1 in robot_geoms):
                return True
        return False

    def _robot_geoms(self) -> set[int]:
        if not hasattr(self, "_robot_geom_cache"):
            gripper = self._robot.gripper
            names = list(gripper.contact_geoms) if hasattr(gripper, "contact_geoms") else []
            ids = {self._sim.model.geom_name2id(n) for n in names}
            self._robot_geom_cache = ids
        return self._robot_geom_cache


def _instances(by_category: dict[str, list[str]]) -> dict[str, str]:
    return {inst: cat for cat, insts in by_category.items() for inst in insts}
