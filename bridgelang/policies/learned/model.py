"""The ``learned-state`` network: a small transformer over [instruction, state, scene tokens]
that predicts a chunk of actions.

Inputs are the frozen encoder's 384-d vectors (the instruction; each token's name) and the
numeric features of ``features.py``, standardised with the training data's statistics (kept in
the checkpoint); with ``prev_action`` the action sent at the previous step is part of the state.
The instruction token, the state token and the scene tokens are projected to
``d_model``, given a learned type embedding, and mixed by ``layers`` of self-attention; the state
token's output predicts ``chunk`` future actions (6 deltas and the gripper).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from bridgelang.policies.learned.features import STATE_DIM, TEXT_READERS, TOKEN_DIM, TextEncoder


@dataclass(frozen=True)
class ModelConfig:
    d_model: int = 128  # the shipped checkpoint's; 64 x 2 layers trains 5x faster and plays far worse
    layers: int = 3
    heads: int = 4
    ff: int = 256
    dropout: float = 0.1
    chunk: int = 8
    # the action sent last step joins the state (it says which phase a skill is in); off by default:
    # it lowered the validation loss (0.102 -> 0.086) and broke the closed loop (copying itself)
    prev_action: bool = False
    # how the instruction is read: "pooled" (one mean-pooled sentence vector, the shipped
    # checkpoints') or "tokens" (the encoder's token states, read by ``text_queries`` learned
    # queries through attention: appended words need not dilute one vector)
    text_reader: str = "pooled"
    text_queries: int = 4
    text_dim: int = TextEncoder.DIM
    token_dim: int = TOKEN_DIM
    state_dim: int = STATE_DIM

    def __post_init__(self):
        if self.text_reader not in TEXT_READERS:
            raise ValueError(f"text_reader must be one of {', '.join(TEXT_READERS)}, got {self.text_reader!r}")

    @property
    def text_slots(self) -> int:
        """How many sequence positions the instruction takes before the state token."""
        return self.text_queries if self.text_reader == "tokens" else 1

    @property
    def input_state_dim(self) -> int:
        return self.state_dim + (7 if self.prev_action else 0)

    def as_dict(self) -> dict:
        return asdict(self)


class StatePolicyNet(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.text = nn.Linear(cfg.text_dim, d)
        if cfg.text_reader == "tokens":
            self.queries = nn.Parameter(torch.randn(cfg.text_queries, d) * 0.02)
            self.read = nn.MultiheadAttention(d, cfg.heads, batch_first=True)
        self.name = nn.Linear(cfg.text_dim, d)
        self.numeric = nn.Sequential(nn.Linear(cfg.token_dim, d), nn.GELU(), nn.Linear(d, d))
        self.state = nn.Sequential(nn.Linear(cfg.input_state_dim, d), nn.GELU(), nn.Linear(d, d))
        self.role = nn.Embedding(3, d)  # instruction, state, scene token
        layer = nn.TransformerEncoderLayer(d, cfg.heads, cfg.ff, cfg.dropout, batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.head = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, cfg.ff), nn.GELU(), nn.Linear(cfg.ff, cfg.chunk * 7))

    def forward(self, text, state, names, tokens, mask, text_mask=None):
        """text (B, 384) pooled, or (B, L, 384) token states with text_mask (B, L) True = padding;
        state (B, S), names (B, T, 384), tokens (B, T, F), mask (B, T) True = padding -> (B, chunk, 7)."""
        b = text.shape[0]
        types = self.role.weight
        seq = torch.cat([self.instruction(text, text_mask) + types[0], (self.state(state) + types[1])[:, None],
                         self.name(names) + self.numeric(tokens) + types[2]], dim=1)
        slots = self.cfg.text_slots
        pad = torch.cat([torch.zeros(b, slots + 1, dtype=torch.bool, device=mask.device), mask], dim=1)
        out = self.encoder(seq, src_key_padding_mask=pad)
        return self.head(out[:, slots]).view(b, self.cfg.chunk, 7)

    def instruction(self, text, text_mask=None):
        """(B, text_slots, d): the pooled vector projected, or the queries' reading of the tokens."""
        if self.cfg.text_reader == "pooled":
            return self.text(text)[:, None]
        keys = self.text(text)
        queries = self.queries.expand(text.shape[0], -1, -1)
        read, _ = self.read(queries, keys, keys, key_padding_mask=text_mask, need_weights=False)
        return read
