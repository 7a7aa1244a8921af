"""First frames kept on disk, so planning the same cases with another image planner renders nothing.

``bridgelang plan --frames DIR``: each settled first frame is saved under a name derived from
everything that decides its pixels (suite, task, init state, seed, protocol, simulator path,
camera size), and read back instead of rendering when the same case is planned again. Only
image planners use it; a privileged planner (``scene``) reads the live scene, which a kept
image cannot stand for.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np


def frame_key(suite: str, task_id: int, init_state: int, seed: int, protocol: str, sim: str, camera_size: int) -> str:
    return f"{suite}|{task_id}|{init_state}|{seed}|{protocol}|{sim}|{camera_size}"


class FrameCache:
    def __init__(self, where: Path):
        self.where = Path(where)

    def path(self, key: str) -> Path:
        return self.where / (hashlib.sha256(key.encode()).hexdigest()[:24] + ".npy")

    def get(self, key: str) -> np.ndarray | None:
        path = self.path(key)
        return np.load(path) if path.exists() else None

    def put(self, key: str, image) -> None:
        self.where.mkdir(parents=True, exist_ok=True)
        np.save(self.path(key), np.asarray(image))
