"""robosuite's ``check_contact`` over the contact arrays at once, for the fast stepper.

LIBERO's goal predicates (``On``, ``In``, a drawer's contents) ask robosuite's
``env.check_contact(a, b)`` whether any geom of one model touches any of the other: robosuite
walks the contacts in Python, looks up each geom's name four times and tests it against a list
of names built again on every call (a model's ``contact_geoms``). In a scene of ~70 contacts that
is ~0.6 ms a call, one or more calls a step, ~9% of a libero_spatial episode on the fast path.

``contact_check(env)`` returns the same function as a lookup: each name list becomes a mask
over geom ids (a model's once per binding: its contact geoms are fixed when it is built), and the
contacts are tested together. The answer is the same boolean for every input robosuite takes (a
name, a list of names, a model; ``None`` for "any other geom"): a geom id is in the mask exactly
when its name is in the list, and robosuite's test, pair by pair and in either order, is the
``or`` of the masks over all pairs. ``tests/test_sim_paths.py`` compares the two on the states
of whole episodes. The stock path keeps robosuite's own.
"""

from __future__ import annotations

import numpy as np


def contact_check(env):
    """``env.check_contact``'s answers, from ``env``'s current model and data (bind again after
    a hard reset: the model, and with it every geom id, is rebuilt)."""
    from robosuite.models.base import MujocoModel

    sim = env.sim
    model, data = sim.model, sim.data
    name_to_id, n_geoms = model._geom_name2id, model.ngeom
    by_model: dict[int, tuple[object, np.ndarray]] = {}

    def mask(names) -> np.ndarray:
        out = np.zeros(n_geoms, dtype=bool)
        ids = [name_to_id[name] for name in names if name in name_to_id]
        out[ids] = True
        return out

    def members(geoms):
        if geoms is None:
            return None
        if type(geoms) is str:
            return mask([geoms])
        if isinstance(geoms, MujocoModel):
            kept = by_model.get(id(geoms))
            if kept is None or kept[0] is not geoms:  # held, so its id is not reused while kept
                kept = by_model[id(geoms)] = (geoms, mask(geoms.contact_geoms))
            return kept[1]
        return mask(geoms)

    def check_contact(geoms_1, geoms_2=None) -> bool:
        if env.sim is not sim:  # rebuilt by a hard reset since binding: robosuite's own, until bound again
            return type(env).check_contact(env, geoms_1, geoms_2)
        in_1, in_2 = members(geoms_1), members(geoms_2)
        n = data.ncon
        if n == 0:
            return False
        contacts = data._data.contact
        first, second = contacts.geom1[:n], contacts.geom2[:n]
        if in_2 is None:  # any other geom
            return bool(in_1[first].any() or in_1[second].any())
        return bool(((in_1[first] & in_2[second]) | (in_2[first] & in_1[second])).any())

    return check_contact
