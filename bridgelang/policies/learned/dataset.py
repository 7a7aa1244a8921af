"""The demonstration data set on disk: LeRobot's layout and column names, parquet files pandas reads.

    DIR/meta/info.json          format, fps, features (dtype, shape, what each number is)
    DIR/meta/tasks.jsonl        {"task_index", "task"}: the instruction as given
    DIR/meta/episodes.jsonl     one line per kept episode: index, task, suite, task id, length,
                                scene seed, noise, token names, the sampled initial MuJoCo state;
                                a recovery episode adds source, switch_step and switch_reason
    DIR/meta/episodes_stats.jsonl   per episode, each column's min, max, mean, std and count
    DIR/meta/collection.json    what was played and kept, per task, and the seconds it took
    DIR/data/chunk-000/episode_000000.parquet   one row per frame

Columns (LeRobot's names where they fit): ``observation.state`` (11: eef position, eef rotation
columns 1-2, finger joints), ``observation.environment_state`` (``MAX_TOKENS`` x ``TOKEN_DIM``
object-centric tokens, zero-padded; the episode's ``token_names`` say which is which),
``action`` (7: what the expert asked for, the training label), ``action.executed`` (what was
sent to the env: the expert's action plus the collection noise), ``timestamp``, ``frame_index``,
``episode_index``, ``index``, ``task_index``, ``next.done``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridgelang.policies.learned.features import STATE_DIM, TOKEN_DIM

FORMAT = "bridgelang-demos/1 (LeRobot v2.1 layout)"
MAX_TOKENS = 16
FPS = 20
CHUNK_SIZE = 1000


@dataclass
class Episode:
    suite: str
    task_id: int
    task: str
    scene_seed: int
    noise: float
    token_names: list[str]
    initial_state: np.ndarray  # the sampled MuJoCo state, before the settle
    states: list = field(default_factory=list)
    tokens: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    executed: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)  # written into the episode's meta line (a recovery's switch)

    def add(self, state, tokens, action, executed) -> None:
        padded = np.zeros((MAX_TOKENS, TOKEN_DIM), dtype=np.float32)
        padded[: len(tokens)] = tokens
        self.states.append(np.asarray(state, np.float32))
        self.tokens.append(padded.reshape(-1))
        self.actions.append(np.asarray(action, np.float32))
        self.executed.append(np.asarray(executed, np.float32))

    def __len__(self) -> int:
        return len(self.actions)


def info(n_episodes: int, n_frames: int, n_tasks: int) -> dict:
    return {
        "format": FORMAT, "codebase_version": "v2.1", "fps": FPS, "robot_type": "panda (LIBERO, OSC_POSE)",
        "total_episodes": n_episodes, "total_frames": n_frames, "total_tasks": n_tasks, "total_videos": 0,
        "total_chunks": -(-n_episodes // CHUNK_SIZE), "chunks_size": CHUNK_SIZE, "splits": {"train": f"0:{n_episodes}"},
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet", "video_path": None,
        "features": {
            "observation.state": {"dtype": "float32", "shape": [STATE_DIM],
                                  "names": ["eef_x", "eef_y", "eef_z", "r00", "r10", "r20", "r01", "r11", "r21",
                                            "finger_l", "finger_r"]},
            "observation.environment_state": {
                "dtype": "float32", "shape": [MAX_TOKENS * TOKEN_DIM],
                "names": f"{MAX_TOKENS} tokens x [pos(3), pos-eef(3), rotation cols 1-2 (6), size(3), joint q, "
                         "kind one-hot (object, fixture, joint)], zero-padded; names per episode in token_names"},
            "action": {"dtype": "float32", "shape": [7], "names": ["dx", "dy", "dz", "drx", "dry", "drz", "gripper"]},
            "action.executed": {"dtype": "float32", "shape": [7], "names": "action plus the collection noise"},
            "timestamp": {"dtype": "float32", "shape": [1]}, "frame_index": {"dtype": "int64", "shape": [1]},
            "episode_index": {"dtype": "int64", "shape": [1]}, "index": {"dtype": "int64", "shape": [1]},
            "task_index": {"dtype": "int64", "shape": [1]}, "next.done": {"dtype": "bool", "shape": [1]},
        },
    }


def episode_stats(frame) -> dict:
    """LeRobot v2.1's per-episode statistics of every column: min, max, mean, std per dimension,
    and the frame count (what its v2.1 -> v3.0 converter and its normalisation read)."""
    out = {}
    for column in frame.columns:
        x = np.stack(frame[column].to_numpy()).astype(np.float64).reshape(len(frame), -1)
        out[column] = {"min": x.min(0).tolist(), "max": x.max(0).tolist(), "mean": x.mean(0).tolist(),
                       "std": x.std(0).tolist(), "count": [len(frame)]}
    return out


class DatasetWriter:
    def __init__(self, root: Path):
        self.root = Path(root)
        if (self.root / "meta" / "info.json").exists():
            raise FileExistsError(f"{self.root} already holds a data set; choose another --data folder or remove it")
        (self.root / "meta").mkdir(parents=True, exist_ok=True)
        self.tasks: dict[str, int] = {}
        self.n_episodes = self.n_frames = 0

    def write(self, ep: Episode) -> None:
        import pandas as pd

        index = self.n_episodes
        task_index = self.tasks.setdefault(ep.task, len(self.tasks))
        n = len(ep)
        frame = pd.DataFrame({
            "observation.state": list(np.stack(ep.states)),
            "observation.environment_state": list(np.stack(ep.tokens)),
            "action": list(np.stack(ep.actions)), "action.executed": list(np.stack(ep.executed)),
            "timestamp": np.arange(n, dtype=np.float32) / FPS, "frame_index": np.arange(n, dtype=np.int64),
            "episode_index": np.full(n, index, np.int64), "index": np.arange(self.n_frames, self.n_frames + n, dtype=np.int64),
            "task_index": np.full(n, task_index, np.int64), "next.done": np.arange(n) == n - 1,
        })
        path = self.root / "data" / f"chunk-{index // CHUNK_SIZE:03d}" / f"episode_{index:06d}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        frame.to_parquet(path, index=False)
        meta = {"episode_index": index, "tasks": [ep.task], "length": n, "suite": ep.suite, "task_id": ep.task_id,
                "scene_seed": ep.scene_seed, "noise": ep.noise, "token_names": ep.token_names,
                "initial_state": [float(x) for x in ep.initial_state], **ep.extra}
        with open(self.root / "meta" / "episodes.jsonl", "a") as fh:
            fh.write(json.dumps(meta) + "\n")
        with open(self.root / "meta" / "episodes_stats.jsonl", "a") as fh:
            fh.write(json.dumps({"episode_index": index, "stats": episode_stats(frame)}) + "\n")
        self.n_episodes, self.n_frames = index + 1, self.n_frames + n

    def close(self, collection: dict) -> None:
        (self.root / "meta" / "tasks.jsonl").write_text(
            "".join(json.dumps({"task_index": i, "task": t}) + "\n" for t, i in self.tasks.items()))
        (self.root / "meta" / "collection.json").write_text(json.dumps(collection, indent=1))
        (self.root / "meta" / "info.json").write_text(json.dumps(info(self.n_episodes, self.n_frames, len(self.tasks)), indent=1))


def read_episodes(root: Path) -> list[dict]:
    path = Path(root) / "meta" / "episodes.jsonl"
    if not path.exists():
        raise FileNotFoundError(f"{root} holds no demonstrations (no meta/episodes.jsonl); make them with "
                                "`bridgelang collect-demos --out {root}`")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def read_frames(root: Path):
    """Every frame as one pandas DataFrame (the parquet files in order)."""
    import pandas as pd

    files = sorted((Path(root) / "data").glob("chunk-*/episode_*.parquet"))
    if not files:
        raise FileNotFoundError(f"{root}/data holds no parquet files")
    return pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)
