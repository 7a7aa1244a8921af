"""The stand-in OpenVLA model (tests only): random weights, OpenVLA's ``predict_action``
signature and un-normalisation rule. ``sees_image=False`` drops the image, as OpenVLA's code
does on transformers >= 4.50 (openvla/openvla issue 346)."""

import numpy as np
import torch
from torch import nn
from transformers import PreTrainedModel

from .configuration_standin_vla import StandinVLAConfig


class StandinVLAForActionPrediction(PreTrainedModel):
    config_class = StandinVLAConfig

    def __init__(self, config):
        super().__init__(config)
        self.vision = nn.Linear(3 * 8 * 8, config.hidden_size)
        self.text = nn.Embedding(config.vocab_size, config.hidden_size)
        self.head = nn.Linear(config.hidden_size, 7)
        self.norm_stats = {}
        self.post_init()

    def _init_weights(self, module):
        if isinstance(module, (nn.Linear, nn.Embedding)):
            nn.init.normal_(module.weight, std=0.2)
        if isinstance(module, nn.Linear) and module.bias is not None:
            nn.init.zeros_(module.bias)

    def predict_action(self, input_ids=None, pixel_values=None, attention_mask=None, unnorm_key=None, do_sample=False):
        assert not do_sample, "the stand-in decodes greedily only"
        if unnorm_key is None:
            assert len(self.norm_stats) == 1, f"pass unnorm_key, one of {sorted(self.norm_stats)}"
            unnorm_key = next(iter(self.norm_stats))
        assert unnorm_key in self.norm_stats, f"unnorm_key {unnorm_key!r} not in {sorted(self.norm_stats)}"
        pooled = nn.functional.adaptive_avg_pool2d(pixel_values.float(), 8).flatten(1)
        seen = self.vision.weight.new_zeros(1, self.config.hidden_size) if not self.config.sees_image else self.vision(pooled.to(self.vision.weight.dtype))
        feats = seen + self.text(input_ids).mean(1)
        normalized = torch.tanh(self.head(feats))[0].float().numpy()
        stats = self.norm_stats[unnorm_key]["action"]
        mask = np.array(stats.get("mask", [True] * 7))
        high, low = np.array(stats["q99"]), np.array(stats["q01"])
        actions = np.where(mask, 0.5 * (normalized + 1) * (high - low) + low, normalized)
        actions[-1] = 0.5 * (normalized[-1] + 1)  # the gripper comes out in [0, 1], as OpenVLA's LIBERO fine-tunes
        return actions
