"""Videos of episodes: frames collected as an episode is played, written as MP4, indexed.

A replay films a recorded case again with the camera on (``runner.replay``); a camera-on
policy's episode is filmed as it is played (``BenchSession``), since its frames are rendered
anyway and replaying a model behind a server is not guaranteed to retrace the episode. Both
land in ``videos/<case id>.mp4`` of the run, indexed in ``videos.jsonl``, which links them from
the records and the report.
"""

from __future__ import annotations

import json
from pathlib import Path

from bridgelang.core.record import EpisodeRecord
from bridgelang.core.store import VIDEOS, append_line, read_lines

VIDEO_CAMERA = "agentview"
FPS = 20  # the control rate


class VideoRecorder:
    """Collects the video camera's frame after the settle and after every step."""

    def __init__(self):
        self.frames = []

    def __call__(self, env) -> None:
        image = env.observation("", privileged=False).images.get(VIDEO_CAMERA)
        if image is not None:
            self.frames.append(image)

    def write(self, path: Path) -> Path:
        try:
            import imageio_ffmpeg
        except ImportError:
            raise RuntimeError("videos need imageio-ffmpeg: install it with: pip install 'bridgelang[video]'") from None
        if not self.frames:
            raise RuntimeError("no frames were rendered: the env has no camera")
        path.parent.mkdir(parents=True, exist_ok=True)
        h, w = self.frames[0].shape[:2]
        writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=FPS, quality=7, macro_block_size=16)
        writer.send(None)
        for frame in self.frames:
            writer.send(frame.tobytes())
        writer.close()
        return path


def write_live_video(run_dir: Path, record: EpisodeRecord, recorder: VideoRecorder) -> Path:
    """The MP4 of an episode filmed while it was played, indexed in ``videos.jsonl`` like a replay's."""
    rel = Path("videos") / f"{record.case_id}.mp4"
    recorder.write(Path(run_dir) / rel)
    append_line(Path(run_dir) / VIDEOS, json.dumps({"case_id": record.case_id, "video": str(rel), "live": True,
                                                    "frames": len(recorder.frames)}))
    return Path(run_dir) / rel


def live_video_lines(run_dir: Path) -> list[str]:
    path = Path(run_dir) / VIDEOS
    live = [d for d in read_lines(path) if d.get("live")] if path.exists() else []
    if not live:
        return ["videos: none written (no episode matched --video)"]
    return [f"video {d['case_id']}: filmed while played, {d['frames']} frames -> {Path(run_dir) / d['video']}" for d in live]
