"""Every seed the harness derives: one sha256 rule, a namespace per use.

A seed is a function of what it is for (its namespace) and of the values that name the thing
seeded, never of what ran before it or of the worker that plays it. Namespaces keep the seeds
of different uses apart: a demonstration scene never shares a seed with an evaluation case.

| namespace             | seeds                                               | parts                          |
|-----------------------|-----------------------------------------------------|--------------------------------|
| `bridgelang-case`     | a case's scene, policy sampling and controls        | suite, task, init state, seed  |
| `bridgelang-demo`     | a demonstration's freshly sampled scene             | suite, task, scene k, seed     |
| `bridgelang-recovery` | a recovery demonstration's sampled scene            | suite, task, scene k, seed     |
| `bridgelang-donor`    | which other task's plan mode `other_plan` appends   | suite                          |

The text controls (``text.fuse.control_rng``) key on ``task|init state|seed|mode`` with no
namespace: that key predates namespaces, and changing it would change every control text and
so every recorded control episode.
"""

from __future__ import annotations

import hashlib

CASE = "bridgelang-case"
DEMO = "bridgelang-demo"
RECOVERY = "bridgelang-recovery"
DONOR = "bridgelang-donor"


def derive_seed(namespace: str, *parts, nbytes: int = 4, sep: str = "/") -> int:
    """The first ``nbytes`` of sha256(``namespace/part/part...``), big-endian (``sep`` joins)."""
    key = sep.join(str(p) for p in (namespace, *parts))
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:nbytes], "big")
