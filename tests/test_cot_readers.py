"""The ``dataset build`` sources beyond BridgeData's raw folders: RLDS/TFDS TFRecords and LeRobot
data sets, read from fixtures that TensorFlow Datasets and ``lerobot`` themselves wrote
(``fixtures/rlds/``, ``fixtures/lerobot/``), and checked against what TensorFlow reads back."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from bridgelang.cli import build_parser
from bridgelang.cli.datasets import reader_of
from bridgelang.cot.build import BuildConfig, Builder, frame_index
from bridgelang.cot.tfrecord import TFRecordError, crc32c, example_features, records
from bridgelang.planners import PlannerInfo
from bridgelang.planners.result import config_hash, result_from_text

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
RLDS = FIXTURES / "rlds" / "bridge_tiny"
TF_READ = json.loads((FIXTURES / "rlds" / "bridge_tiny.expected.json").read_text())
LEROBOT = FIXTURES / "lerobot" / "tiny_v30"
LEROBOT_VIDEO = FIXTURES / "lerobot" / "tiny_v30_video"
LEROBOT_TASKS = ["put the spoon in the pot", "open the drawer", "", "open the drawer"]  # make_lerobot_tiny.py
LEROBOT_FRAMES = [3, 5, 4, 2]
PLAN = ("<objects> spoon:silver:1 pot:black:1 </objects> <relations> spoon:near:pot </relations> "
        "<subgoals> 1:grasp spoon 2:place spoon in pot </subgoals>")


def lerobot_colour(episode: int, frame: int) -> list[int]:
    return [40 * episode + 20, 40 * frame + 20, 120]


def mean_rgb(image) -> np.ndarray:
    return np.asarray(image, dtype=np.float64).reshape(-1, 3).mean(0)


class StandinTeacher:
    """A stand-in teacher (not a model): the same valid plan for every task."""

    info = PlannerInfo("standin-teacher", "standin", needs_image=True, description="stand-in teacher for tests")
    config_hash = config_hash({"planner": "standin-teacher"})

    def plan(self, image, task, scene=None):
        assert image is not None and image.shape == (32, 32, 3)
        return result_from_text(PLAN, planner_id=self.info.name, config_hash=self.config_hash, latency_s=0.0)


def reader(*argv):
    return reader_of(build_parser().parse_args(["dataset", "build", "--out", "unused", *argv]))


# --- TFRecord and tf.train.Example, without TensorFlow --------------------------------------------

def test_crc32c_is_castagnoli():
    assert crc32c(b"123456789") == 0xE3069283  # the standard check value of CRC-32C


def test_the_rlds_reader_reads_what_tensorflow_reads():
    episodes = list(reader("--source", "rlds", "--root", str(RLDS)).episodes())
    assert len(episodes) == len(TF_READ) == 4
    for ep, tf in zip(episodes, TF_READ):
        assert ep.id == f"{tf['file']}#{tf['index']}"
        assert ep.task == next((t for t in tf["instructions"] if t), "")
        assert ep.n_frames == len(tf["image_0_mean_rgb"])
        for k, want in enumerate(tf["image_0_mean_rgb"]):  # libjpeg versions may differ by a level
            assert np.abs(mean_rgb(ep.stored[k]) - want).max() <= 1.5


def test_another_rlds_camera_is_chosen_by_name():
    first = next(reader("--source", "rlds", "--root", str(RLDS), "--camera", "image_1").episodes())
    assert np.abs(mean_rgb(first.stored[0]) - mean_rgb(next(reader("--source", "rlds", "--root", str(RLDS))
                                                              .episodes()).stored[0])).max() > 50  # image_1's blue


def test_only_the_features_asked_for_are_decoded():
    payload = next(records(next(RLDS.rglob("*.tfrecord*"))))
    feats = example_features(payload, wanted={"steps/action", "steps/is_first"})
    tf = TF_READ[0]
    assert feats["steps/observation/image_0"] is None and feats["steps/language_instruction"] is None
    assert np.allclose(feats["steps/action"], tf["action"], atol=1e-6) and feats["steps/is_first"] == tf["is_first"]


def test_rlds_errors_name_the_bad_value(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"no 'test' TFRecord shards .*splits found: train"):
        reader("--source", "rlds", "--root", str(RLDS), "--split", "test")
    with pytest.raises(KeyError, match=r"no image feature 'steps/observation/wrist'.*steps/observation/image_1"):
        list(reader("--source", "rlds", "--root", str(RLDS), "--image-key", "steps/observation/wrist").episodes())
    shard = next(RLDS.rglob("*.tfrecord*"))
    cut = tmp_path / "cut" / shard.name
    cut.parent.mkdir()
    cut.write_bytes(shard.read_bytes()[:-100])
    with pytest.raises(TFRecordError, match=r"record 3 is cut off"):
        list(records(cut))
    bad = tmp_path / "bad" / shard.name
    bad.parent.mkdir()
    bad.write_bytes(b"\x01" + shard.read_bytes()[1:])
    with pytest.raises(TFRecordError, match="length's CRC does not match"):
        list(records(bad))


def test_a_build_from_rlds_keeps_the_sampled_frame_and_drops_the_empty_instruction(tmp_path):
    from bridgelang.planners.cache import PlanCache

    out = tmp_path / "cot"
    teacher = PlanCache(StandinTeacher(), out / "teacher_cache.sqlite")
    summary = Builder(reader("--source", "rlds", "--root", str(RLDS)), teacher, out, BuildConfig(seed=0)).run()
    assert (summary["episodes"], summary["kept"], summary["reasons"]) == (4, 3, {"empty_instruction": 1})
    by_id = {f"{tf['file']}#{tf['index']}": tf for tf in TF_READ}
    from PIL import Image

    for row in map(json.loads, (out / "records.jsonl").read_text().splitlines()):
        tf = by_id[row["id"]]
        assert row["frame_index"] == frame_index(row["id"], len(tf["image_0_mean_rgb"]), 0)
        kept = np.asarray(Image.open(row["image"]))  # the sampled frame, written beside the records
        assert np.abs(mean_rgb(kept) - tf["image_0_mean_rgb"][row["frame_index"]]).max() <= 1.5


# --- LeRobot ------------------------------------------------------------------------------------

@pytest.mark.parametrize("root", [LEROBOT, LEROBOT_VIDEO], ids=["v3.0-images", "v3.0-video"])
def test_the_lerobot_reader_reads_what_lerobot_wrote(root):
    r = reader("--source", "lerobot", "--root", str(root))
    assert (r.version, r.camera, r.video) == ("v3.0", "observation.images.image", root == LEROBOT_VIDEO)
    episodes = list(r.episodes())
    assert [e.task for e in episodes] == LEROBOT_TASKS and [e.n_frames for e in episodes] == LEROBOT_FRAMES
    tolerance = 4 if r.video else 1  # H.264 in yuv420p moves a solid colour by a few levels
    for e, ep in enumerate(episodes):
        for f in range(ep.n_frames):  # in a v3.0 video each episode starts at its from_timestamp
            assert np.abs(mean_rgb(ep.stored[f]) - lerobot_colour(e, f)).max() <= tolerance, (e, f)


def test_a_v2_layout_is_read_by_its_own_templates(tmp_path):
    """A stand-in v2.1 data set, written here by LeRobot v2.1's templates from the v3.0 fixture's
    rows: one parquet file per episode, meta/episodes.jsonl."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = tmp_path / "v21"
    info = json.loads((LEROBOT / "meta" / "info.json").read_text())
    info.update(codebase_version="v2.1", data_path="data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
                video_path="videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4")
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps(info))
    table = pq.read_table(next((LEROBOT / "data").rglob("*.parquet")))
    episodes = []
    for e, (task, n) in enumerate(zip(LEROBOT_TASKS, LEROBOT_FRAMES)):
        rows = table.filter(pa.compute.equal(table["episode_index"], e))
        path = root / info["data_path"].format(episode_chunk=0, episode_index=e)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(rows, path)
        episodes.append({"episode_index": e, "tasks": [task], "length": n})
    (root / "meta" / "episodes.jsonl").write_text("".join(json.dumps(x) + "\n" for x in episodes))
    got = list(reader("--source", "lerobot", "--root", str(root)).episodes())
    assert [g.task for g in got] == LEROBOT_TASKS
    assert np.abs(mean_rgb(got[1].stored[4]) - lerobot_colour(1, 4)).max() <= 1


def test_lerobot_errors_name_the_bad_value(tmp_path):
    with pytest.raises(ValueError, match=r"camera must be one of observation.images.image, got 'wrist'"):
        reader("--source", "lerobot", "--root", str(LEROBOT), "--camera", "wrist")
    with pytest.raises(FileNotFoundError, match=r"meta/info.json"):
        reader("--source", "lerobot", "--root", str(tmp_path))
    blind = tmp_path / "blind"
    shutil.copytree(LEROBOT, blind)
    info = json.loads((blind / "meta" / "info.json").read_text())
    del info["features"]["observation.images.image"]  # as the learned-state demonstrations are: no camera
    (blind / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(ValueError, match=r"no image or video feature .*observation.state"):
        reader("--source", "lerobot", "--root", str(blind))
    info["codebase_version"] = "v1.6"
    (blind / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(ValueError, match=r"codebase_version 'v1.6' is not read"):
        reader("--source", "lerobot", "--root", str(blind))
    with pytest.raises(ValueError, match=r"--source rlds needs --root"):
        reader("--source", "rlds")
