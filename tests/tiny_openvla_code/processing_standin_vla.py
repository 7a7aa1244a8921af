"""The stand-in checkpoint's processor (tests only): bytes as tokens, the image as a float
tensor; returns a ``BatchFeature`` so ``.to(device, dtype=...)`` behaves as OpenVLA's."""

import numpy as np
import torch
from transformers import BatchFeature


class StandinVLAProcessor:
    def __init__(self, vocab_size=128):
        self.vocab_size = vocab_size

    @classmethod
    def from_pretrained(cls, path, **kwargs):
        return cls()

    @classmethod
    def register_for_auto_class(cls, auto_class="AutoProcessor"):  # transformers calls it on remote code
        pass

    def __call__(self, text, images):
        ids = torch.tensor([[b % self.vocab_size for b in text.encode()]], dtype=torch.long)
        pixels = torch.from_numpy(np.asarray(images.convert("RGB").resize((224, 224)), dtype=np.float32) / 255.0)
        return BatchFeature({"input_ids": ids, "attention_mask": torch.ones_like(ids),
                             "pixel_values": pixels.permute(2, 0, 1)[None]})
