"""BridgeData V2 (and any RLDS data set) as TFDS publishes it: TFRecord files of episodes.

TFDS writes an RLDS episode as one ``tf.train.Example`` whose step features are flattened into
lists across the steps: ``steps/observation/image_0`` holds every step's JPEG,
``steps/language_instruction`` every step's instruction; per-episode features sit under
``episode_metadata/``. Files are named ``<name>-<split>.tfrecord-<shard>-of-<shards>`` in the
data set's version folder. This reader decodes only the chosen camera and the instruction, and
only the sampled frame's JPEG: no TensorFlow.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Iterator

from bridgelang.cot.readers import EncodedFrames, SourceEpisode
from bridgelang.cot.tfrecord import TFRecordError, example_features, records

# the names the RLDS conversions of BridgeData V2 use (rail-berkeley's bridge_dataset; OXE's bridge)
IMAGE_KEYS = ("steps/observation/image_0", "steps/observation/image")
INSTRUCTION_KEYS = ("steps/language_instruction", "steps/observation/natural_language_instruction")
_SHARD = re.compile(r"-(?P<split>[A-Za-z0-9_]+)\.tfrecord(-\d+-of-\d+)?$")


class RldsReader:
    name = "rlds"

    def __init__(self, root: str | Path, split: str = "train", image_key: str = "", instruction_key: str = ""):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"rlds: no directory {str(self.root)!r}")
        self.split, self.image_key, self.instruction_key = split, image_key, instruction_key
        shards = sorted(p for p in self.root.rglob("*.tfrecord*") if p.is_file())
        self.files = [p for p in shards if (m := _SHARD.search(p.name)) and m["split"] == split]
        if not self.files:
            found = sorted({m["split"] for p in shards if (m := _SHARD.search(p.name))})
            raise FileNotFoundError(f"rlds: no {split!r} TFRecord shards under {str(self.root)!r} "
                                    f"(splits found: {', '.join(found) or 'none'})")

    def episodes(self) -> Iterator[SourceEpisode]:
        keys = None
        for path in self.files:
            rel = path.relative_to(self.root).as_posix()
            for i, payload in enumerate(records(path)):
                where = f"{rel} record {i}"
                if keys is None:
                    keys = self._keys(example_features(payload, wanted=()), where)
                try:
                    feats = example_features(payload, wanted=set(keys))
                except (TFRecordError, IndexError, UnicodeDecodeError) as exc:
                    raise TFRecordError(f"{where}: not a readable tf.train.Example ({exc})") from exc
                images, texts = feats.get(keys[0]), feats.get(keys[1]) or []
                if images is None:
                    raise KeyError(f"{where}: no {keys[0]!r} feature (the first episode had it)")
                task = next((t for t in (b.decode("utf-8", "replace").strip() for b in texts) if t), "")
                yield SourceEpisode(f"{rel}#{i}", task, stored=EncodedFrames(images, where))

    def _keys(self, present: dict, where: str) -> tuple[str, str]:
        image = self.image_key or next((k for k in IMAGE_KEYS if k in present), "")
        text = self.instruction_key or next((k for k in INSTRUCTION_KEYS if k in present), "")
        for key, what, defaults in ((image, "image", IMAGE_KEYS), (text, "instruction", INSTRUCTION_KEYS)):
            if key not in present:
                raise KeyError(f"{where}: no {what} feature {key or ' or '.join(defaults)!r}; the episodes hold "
                               f"{', '.join(sorted(present))} (choose one with --{what}-key)")
        return image, text
