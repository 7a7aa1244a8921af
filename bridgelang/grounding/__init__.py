"""Grounding: what the words of an instruction or a plan name in a scene.

``phrases``: noun phrases to the scene's objects, fixtures and region sites ("the black bowl",
"the top drawer of the cabinet"). ``places``: where a place or push target is (an object's
top, a container's inside, a fixture's region, an open drawer). Shared by the scene planner,
the reference policy and plan executability, so it belongs to none of them; it reads a scene
through ``envs.scene.SceneView``'s read-only methods only.
"""
