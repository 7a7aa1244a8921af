"""The data sets ``bridgelang dataset build`` reads, by name (``--source``)."""

from __future__ import annotations

from bridgelang.cot.lerobot import LeRobotReader
from bridgelang.cot.readers import BridgeRawReader, LiberoSceneReader
from bridgelang.cot.rlds import RldsReader

SOURCES = ("bridge_raw", "rlds", "lerobot", "libero_scenes")


def reader_for(source: str, *, root: str | None = None, camera: str | None = None, split: str = "train",
               image_key: str = "", instruction_key: str = "", suites: str = "", scenes: int = 10, seed: int = 0):
    """The reader of ``source``: LIBERO's own sampled scenes, or a data set at ``root``."""
    if source not in SOURCES:
        raise ValueError(f"unknown source {source!r}; expected one of {', '.join(SOURCES)}")
    if source == "libero_scenes":
        return LiberoSceneReader([x for x in suites.split(",") if x], scenes=scenes, seed=seed)
    if not root:
        raise ValueError(f"--source {source} needs --root, the data set's directory")
    if source == "bridge_raw":
        return BridgeRawReader(root, camera=camera or "images0")
    if source == "rlds":
        return RldsReader(root, split=split, image_key=image_key or (f"steps/observation/{camera}" if camera else ""),
                          instruction_key=instruction_key)
    return LeRobotReader(root, camera=camera or "")
