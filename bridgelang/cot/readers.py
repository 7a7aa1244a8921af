"""Where the (image, task) pairs come from: one interface, several layouts.

``BridgeRawReader`` reads BridgeData V2's raw layout — trajectory folders holding
``images0..images3/im_<k>.jpg`` and ``lang.txt`` — and only what it needs: the file names of one
camera's frames and the instruction. It never opens the ``.pkl`` files (unpickling runs code).
``LiberoSceneReader`` renders first frames of freshly sampled LIBERO scenes (LIBERO's own
placement sampler, seeds of their own namespace: never the evaluation init states), with the
privileged scene for an oracle teacher such as ``scene``. ``RldsReader`` (``rlds.py``) reads
TFDS/RLDS TFRecords, BridgeData V2's published form, and ``LeRobotReader`` (``lerobot.py``)
LeRobot data sets (v2.1 and v3.0, images in parquet or in video): their frames stay inside the
source's files until one is picked.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Protocol, Sequence

import numpy as np

from bridgelang.demos.collect import demo_seed
from bridgelang.envs.libero_env import LiberoEnv
from bridgelang.envs.protocol import get_protocol
from bridgelang.envs.snapshot import SnapshotScene, record_snapshot
from bridgelang.envs.suites import check_suite, tasks
from bridgelang.runner.instruct import FIRST_FRAME_CAMERA
from bridgelang.runner.rollout import SETTLE_ACTION

CAMERAS = ("images0", "images1", "images2", "images3")
_FRAME = re.compile(r"im_(\d+)\.jpg$")


@dataclass(frozen=True)
class SourceEpisode:
    id: str  # stable across runs: the build resumes by it
    task: str  # the instruction as the source gives it ("" when it has none)
    frames: tuple[Path, ...] = ()  # candidate images on disk, in time order
    image: np.ndarray | None = field(default=None, compare=False)  # an image already in memory (rendered)
    scene: object = field(default=None, compare=False)  # the privileged scene, for an oracle teacher only
    # frames inside the source's own files (JPEG bytes in a TFRecord, a video): indexing decodes one
    stored: Sequence | None = field(default=None, compare=False)

    @property
    def n_frames(self) -> int:
        if self.stored is not None:
            return len(self.stored)
        return len(self.frames) if self.frames else int(self.image is not None)


class EncodedFrames:
    """Encoded images (JPEG, PNG) held in memory; ``[i]`` decodes the i-th to RGB."""

    def __init__(self, blobs: Sequence[bytes], where: str):
        self.blobs, self.where = blobs, where

    def __len__(self) -> int:
        return len(self.blobs)

    def __getitem__(self, i: int) -> np.ndarray:
        import io

        from PIL import Image, UnidentifiedImageError

        try:
            return np.asarray(Image.open(io.BytesIO(self.blobs[i])).convert("RGB"))
        except (UnidentifiedImageError, OSError) as exc:
            raise ValueError(f"{self.where}: frame {i} does not decode as an image ({exc})") from exc


class EpisodeReader(Protocol):
    name: str

    def episodes(self) -> Iterator[SourceEpisode]: ...


def read_instruction(lang_txt: Path) -> str:
    """BridgeData's ``lang.txt``: instructions one a line, then ``confidence: ...`` lines; the
    first instruction is the episode's."""
    for line in lang_txt.read_text(encoding="utf-8", errors="replace").splitlines():
        text = line.strip()
        if text and not text.lower().startswith("confidence"):
            return text
    return ""


class BridgeRawReader:
    name = "bridge_raw"

    def __init__(self, root: str | Path, camera: str = "images0"):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"bridge_raw: no directory {str(self.root)!r}")
        if camera not in CAMERAS:
            raise ValueError(f"camera must be one of {', '.join(CAMERAS)}, got {camera!r}")
        self.camera = camera

    def episodes(self) -> Iterator[SourceEpisode]:
        for lang in sorted(self.root.rglob("lang.txt")):
            traj = lang.parent
            frames = sorted((p for p in (traj / self.camera).glob("im_*.jpg") if _FRAME.search(p.name)),
                            key=lambda p: int(_FRAME.search(p.name).group(1)))
            yield SourceEpisode(traj.relative_to(self.root).as_posix(), read_instruction(lang), tuple(frames))


class LiberoSceneReader:
    """First frames of sampled scenes of every task of ``suites``: ``scenes`` per task."""

    name = "libero_scenes"

    def __init__(self, suites: list[str], scenes: int = 10, seed: int = 0, camera_size: int = 256):
        self.suites, self.scenes, self.seed, self.camera_size = suites, scenes, seed, camera_size

    def episodes(self) -> Iterator[SourceEpisode]:
        settle = get_protocol("openvla")
        for suite in self.suites:
            for task in tasks(check_suite(suite)):
                with LiberoEnv(task, cameras=True, camera_size=self.camera_size) as env:
                    for k in range(self.scenes):
                        env.reset_sampled(demo_seed(suite, task.task_id, k, self.seed))
                        env.set_cameras(False)  # only the settled frame is wanted
                        for _ in range(settle.settle_steps):  # let the objects land, as an episode does
                            env.step(SETTLE_ACTION)
                        env.render_now()
                        image = env.observation(task.language, privileged=False).images[FIRST_FRAME_CAMERA]
                        # a snapshot, not the live view: the episode is planned after the env has moved on
                        scene = SnapshotScene(record_snapshot(env.scene))
                        yield SourceEpisode(f"{suite}/t{task.task_id:02d}/scene{k:03d}", task.language,
                                            image=np.asarray(image), scene=scene)
