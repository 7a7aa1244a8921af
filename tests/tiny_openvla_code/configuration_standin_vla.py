"""Config of the stand-in OpenVLA checkpoint (tests only; not OpenVLA)."""

from transformers import PretrainedConfig


class StandinVLAConfig(PretrainedConfig):
    model_type = "standin_vla"

    def __init__(self, hidden_size=16, vocab_size=128, sees_image=True, **kwargs):
        self.hidden_size, self.vocab_size, self.sees_image = hidden_size, vocab_size, sees_image
        super().__init__(**kwargs)
