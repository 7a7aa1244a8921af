"""A tiny Qwen2.5-VL made here: random weights and a byte-level BPE tokenizer trained on a corpus.

Not pretrained, and never presented as the paper's planner: it is what ``bridgelang train
--model tiny`` starts from when no real checkpoint can be downloaded, so the whole path (chat
template, image processor, image tokens, weighted fine-tuning, generation through the ``hf``
planner) runs for real on a laptop. The tokenizer is trained on the data the model will learn
(tasks, the teacher's texts, the shared prompt), so names such as ``black_bowl`` are a token or
two and a plan fits in ~100 tokens. Pitfalls encoded: ``mrope_section`` must sum to head_dim/2,
the vision ``out_hidden_size`` must equal the text hidden size, the image token ids come from the
tokenizer.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from bridgelang.planners.hf import image_only_processor_class
from bridgelang.text.prompt import DEFAULT_PROMPT

SPECIAL = ["<|endoftext|>", "<|im_start|>", "<|im_end|>", "<|vision_start|>", "<|vision_end|>",
           "<|image_pad|>", "<|video_pad|>"]
CHAT_TEMPLATE = (
    "{% for message in messages %}<|im_start|>{{ message['role'] }}\n"
    "{% if message['content'] is string %}{{ message['content'] }}{% else %}"
    "{% for item in message['content'] %}{% if item['type'] == 'image' %}<|vision_start|><|image_pad|><|vision_end|>"
    "{% elif item['type'] == 'text' %}{{ item['text'] }}{% endif %}{% endfor %}{% endif %}<|im_end|>\n{% endfor %}"
    "{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)


@dataclass(frozen=True)
class TinySize:
    hidden: int = 64
    layers: int = 2
    heads: int = 4
    vocab: int = 600

    def __post_init__(self):
        if self.hidden % self.heads or (self.hidden // self.heads) % 8:
            raise ValueError(f"hidden ({self.hidden}) / heads ({self.heads}) must be a multiple of 8 (the rotary "
                             f"sections split head_dim/2 three ways)")
        if self.layers < 1 or self.vocab < 300:
            raise ValueError(f"need layers >= 1 and vocab >= 300 (bytes + specials), got {self.layers}, {self.vocab}")


def mrope_section(head_dim: int) -> list[int]:
    """Temporal, height, width shares of head_dim/2, in Qwen2.5-VL's 16:24:24 proportions."""
    half = head_dim // 2
    t = half // 4
    h = (half - t) // 2
    return [t, h, half - t - h]


def build_tokenizer(corpus: list[str], vocab_size: int = 600):
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE(unk_token=None))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=vocab_size, special_tokens=SPECIAL,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet())
    tok.train_from_iterator(corpus, trainer)
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, eos_token="<|im_end|>", pad_token="<|endoftext|>",
                                   additional_special_tokens=SPECIAL[1:])
    fast.chat_template = CHAT_TEMPLATE
    return fast


def data_corpus(records: list[dict]) -> list[str]:
    """What a tokenizer for a Bridge-CoT build should know: the shared prompt, every task and text."""
    if not records:
        raise ValueError("no records to train a tokenizer on")
    prompt = [part["text"] for m in DEFAULT_PROMPT.messages(records[0]["task"], with_image=True) for part in m["content"]
              if part.get("type") == "text"]
    return prompt * 10 + [r["task"] for r in records] + [r["text"] for r in records]


def build(path: str | Path, corpus: list[str], size: TinySize = TinySize(), seed: int = 0) -> Path:
    """Write a random-weight Qwen2.5-VL (model, tokenizer, image processor, chat template) to ``path``."""
    import torch
    from transformers import Qwen2_5_VLConfig, Qwen2_5_VLForConditionalGeneration, Qwen2VLImageProcessorPil

    path = Path(path)
    tok = build_tokenizer(corpus, size.vocab)
    ids = {t: tok.convert_tokens_to_ids(t) for t in SPECIAL}
    config = Qwen2_5_VLConfig(
        text_config=dict(vocab_size=len(tok), hidden_size=size.hidden, intermediate_size=2 * size.hidden,
                         num_hidden_layers=size.layers, num_attention_heads=size.heads,
                         num_key_value_heads=max(1, size.heads // 2), max_position_embeddings=2048,
                         rope_parameters={"rope_type": "default", "rope_theta": 10000.0,
                                          "mrope_section": mrope_section(size.hidden // size.heads)},
                         eos_token_id=ids["<|im_end|>"], pad_token_id=ids["<|endoftext|>"], bos_token_id=None),
        vision_config=dict(depth=2, hidden_size=32, intermediate_size=64, num_heads=2, out_hidden_size=size.hidden,
                           patch_size=14, spatial_merge_size=2, temporal_patch_size=2, window_size=56,
                           fullatt_block_indexes=[1]),
        image_token_id=ids["<|image_pad|>"], video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"], vision_end_token_id=ids["<|vision_end|>"],
        eos_token_id=ids["<|im_end|>"], pad_token_id=ids["<|endoftext|>"], bos_token_id=None,
    )
    torch.manual_seed(seed)
    model = Qwen2_5_VLForConditionalGeneration(config).eval()
    model.generation_config.eos_token_id = ids["<|im_end|>"]
    model.generation_config.pad_token_id = ids["<|endoftext|>"]
    image_processor = Qwen2VLImageProcessorPil(min_pixels=56 * 56, max_pixels=112 * 112)
    processor = image_only_processor_class()(image_processor=image_processor, tokenizer=tok, chat_template=CHAT_TEMPLATE)
    model.save_pretrained(path)
    processor.save_pretrained(path)
    (path / "TINY.json").write_text(json.dumps({"kind": "tiny random-init Qwen2.5-VL, not pretrained",
                                                "size": size.__dict__, "seed": seed}) + "\n")
    return path
