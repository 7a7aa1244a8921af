"""What ``serve-policy`` can serve, and what it says it hosts.

A servable policy has ``act_batch(list of payloads) -> list of actions`` (OpenVLA's ``/act``)
or ``infer_batch(list of observations) -> list of dicts`` (openpi's websocket):
``standin-image`` and ``openvla-local``. The policies that act on the simulator's own state
(``scripted``) are not. Both protocols answer ``hosted(policy)`` first (``/health``, the
websocket's metadata): the client labels its records by ``kind`` and puts ``model`` in the run's
config hash instead of the server's address.
"""

from __future__ import annotations

from bridgelang.policies import model_identity


def servable(policy, protocol: str):
    method = "act_batch" if protocol == "http" else "infer_batch"
    fn = getattr(policy, method, None)
    if fn is None:
        raise ValueError(f"policy {policy.info.name!r} cannot be served over {protocol}: it has no {method} "
                         "(it acts on the simulator's observations, not on requests); servable: standin-image, "
                         "openvla-local (http only)")
    return fn


def hosted(policy) -> dict:
    """The policy's name and kind, and what identifies its model."""
    return {"policy": policy.info.name, "kind": policy.info.kind, "model": model_identity(policy)}
