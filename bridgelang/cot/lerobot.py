"""LeRobot data sets (codebase v2.0/v2.1 and v3.0) as sources of (image, task) pairs.

``meta/info.json`` names the version, the path templates and the features; a camera is a
feature of dtype ``image`` (PNG/JPEG bytes in the parquet files, HF ``datasets``' Image struct)
or ``video`` (an MP4 per camera). v2.x keeps an episode per parquet file and per video, and its
episodes in ``meta/episodes.jsonl``; v3.0 packs many episodes into each file, and
``meta/episodes/*/*.parquet`` says where each one lies (rows ``dataset_from_index`` to
``dataset_to_index``, seconds ``from_timestamp`` to ``to_timestamp`` of its video). The task is
the episode's first entry of ``tasks``. Only the chosen camera's column is read, and only the
sampled frame is decoded (video frames by ffmpeg, from the ``video`` extra's imageio-ffmpeg).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

import numpy as np

from bridgelang.cot.readers import EncodedFrames, SourceEpisode

VISUAL = ("image", "video")


class VideoFrames:
    """Frames of an MP4 at given timestamps; ``[i]`` decodes the one at ``timestamps[i]``."""

    def __init__(self, path: Path, timestamps: list[float], fps: float, where: str):
        self.path, self.timestamps, self.fps, self.where = path, timestamps, fps, where

    def __len__(self) -> int:
        return len(self.timestamps)

    def __getitem__(self, i: int) -> np.ndarray:
        try:
            import imageio_ffmpeg
        except ImportError as exc:
            raise ImportError("decoding a LeRobot video needs imageio-ffmpeg: pip install -e '.[video]'") from exc
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.where}: no video {str(self.path)!r}")
        # a quarter frame early: ffmpeg returns the first frame at or after the time asked for
        start = max(0.0, self.timestamps[i] - 0.25 / self.fps)
        reader = imageio_ffmpeg.read_frames(str(self.path), input_params=["-ss", f"{start:.6f}"],
                                            output_params=["-frames:v", "1"])
        try:
            width, height = next(reader)["size"]
            frame = next(reader, None)
        finally:
            reader.close()
        if frame is None:
            raise ValueError(f"{self.where}: no frame at {self.timestamps[i]:.3f} s of {str(self.path)!r}")
        return np.frombuffer(frame, np.uint8).reshape(height, width, 3).copy()


class LeRobotReader:
    name = "lerobot"

    def __init__(self, root: str | Path, camera: str = ""):
        self.root = Path(root)
        path = self.root / "meta" / "info.json"
        if not path.is_file():
            raise FileNotFoundError(f"lerobot: no {str(path)!r} (the root of a LeRobot data set holds meta/info.json)")
        self.info = json.loads(path.read_text(encoding="utf-8"))
        self.version = str(self.info.get("codebase_version", ""))
        if not self.version.startswith(("v2.", "v3.")):
            raise ValueError(f"lerobot: codebase_version {self.version!r} is not read (v2.0, v2.1 and v3.0 are)")
        features = self.info.get("features", {})
        cameras = [k for k, f in features.items() if f.get("dtype") in VISUAL]
        if not cameras:
            raise ValueError(f"lerobot: {str(self.root)!r} has no image or video feature (its features: "
                             f"{', '.join(features) or 'none'}); a source for a teacher needs images")
        self.camera = camera or cameras[0]
        if self.camera not in cameras:
            raise ValueError(f"lerobot: camera must be one of {', '.join(cameras)}, got {self.camera!r}")
        self.video = features[self.camera]["dtype"] == "video"
        self.fps = float(self.info.get("fps") or 0) or 1.0
        self._table = (None, None)

    def episodes(self) -> Iterator[SourceEpisode]:
        rows = self._v3_episodes() if self.version.startswith("v3.") else self._v2_episodes()
        for row in rows:
            index = int(row["episode_index"])
            tasks = list(row.get("tasks") if row.get("tasks") is not None else [])
            task = str(tasks[0]).strip() if tasks else ""
            where = f"episode {index}"
            yield SourceEpisode(f"episode_{index:06d}", task, stored=self._frames(row, index, where))

    def _v2_episodes(self) -> list[dict]:
        path = self.root / "meta" / "episodes.jsonl"
        if not path.is_file():
            raise FileNotFoundError(f"lerobot {self.version}: no {str(path)!r}")
        rows = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
        return sorted(rows, key=lambda r: int(r["episode_index"]))

    def _v3_episodes(self) -> list[dict]:
        import pyarrow.parquet as pq

        files = sorted((self.root / "meta" / "episodes").rglob("*.parquet"))
        if not files:
            raise FileNotFoundError(f"lerobot {self.version}: no episode metadata under {str(self.root / 'meta' / 'episodes')!r}")
        wanted = ["episode_index", "tasks", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
                  "dataset_to_index"] + [f"videos/{self.camera}/{c}" for c in ("chunk_index", "file_index", "from_timestamp")]
        rows = []
        for f in files:
            names = pq.read_schema(f).names
            rows += pq.read_table(f, columns=[c for c in wanted if c in names]).to_pylist()
        return sorted(rows, key=lambda r: int(r["episode_index"]))

    def _frames(self, row: dict, index: int, where: str):
        if self.version.startswith("v3."):
            loc = {"chunk_index": row["data/chunk_index"], "file_index": row["data/file_index"]}
        else:
            loc = {"episode_chunk": index // int(self.info.get("chunks_size", 1000)), "episode_index": index}
        if self.video:
            return self._video(row, index, loc, where)
        table, episode_of_row = self._data(self.root / self.info["data_path"].format(**loc))
        cells = table.take(np.flatnonzero(episode_of_row == index)).column(self.camera).to_pylist()
        blobs = [c["bytes"] if isinstance(c, dict) else c for c in cells]
        if any(b is None for b in blobs):
            raise ValueError(f"{where}: {self.camera!r} holds image paths, not bytes; only embedded images are read")
        return EncodedFrames(blobs, where)

    def _video(self, row: dict, index: int, loc: dict, where: str) -> VideoFrames:
        if self.version.startswith("v3."):
            loc = {"chunk_index": row[f"videos/{self.camera}/chunk_index"], "file_index": row[f"videos/{self.camera}/file_index"]}
            start = float(row[f"videos/{self.camera}/from_timestamp"])
        else:
            start = 0.0
        path = self.root / self.info["video_path"].format(video_key=self.camera, **loc)
        return VideoFrames(path, [start + k / self.fps for k in range(int(row["length"]))], self.fps, where)

    def _data(self, path: Path):
        """(the camera's column and episode_index of one data file, each row's episode index):
        the last file read is kept, since v3.0 files hold many consecutive episodes, and only an
        episode's own rows are ever turned into Python objects."""
        import pyarrow.parquet as pq

        if self._table[0] != path:
            if not path.is_file():
                raise FileNotFoundError(f"lerobot: no data file {str(path)!r}")
            table = pq.read_table(path, columns=[self.camera, "episode_index"])
            self._table = (path, (table, table.column("episode_index").to_numpy()))
        return self._table[1]
