"""``learned-state``: a policy that learned its language conditioning from demonstrations.

Not a VLA and not vision: it reads the privileged scene (object poses, joint positions) as
object-centric tokens, and every record and table labels it ``learned (privileged state, not
vision)``. What it shares with a frozen VLA is the part this benchmark measures: it hears the
instruction *exactly as given* (the plan fused in, or not) through a frozen pretrained text
encoder, and was trained on bare task instructions only. So how its success moves with the
appended text is a measurement, not a construction (the scripted reference policy follows a
plan only when it compiles into its skills).

It predicts a chunk of 8 actions and plays the first ``replan`` (6) of them before it predicts
again. On libero_spatial + libero_goal init states 2-4 (60 episodes) closed loop (``replan=1``)
succeeded 22 times, ``replan`` 4 / 6 / 8 33 / 37 / 35 times: playing part of a chunk open loop
damps the step-to-step errors a behaviour-cloned policy compounds (ACT's finding).
The gripper is the sign of its prediction. Deterministic: no sampling, the seed is unused.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridgelang.core.errors import BackendUnavailable
from bridgelang.options import coerce, option
from bridgelang.policies import PolicyInfo
from bridgelang.policies.learned.checkpoint import DEFAULT, NAMED, CheckpointError, load_checkpoint
from bridgelang.policies.learned.dataset import MAX_TOKENS
from bridgelang.policies.learned.features import (
    Layout,
    TextEncoder,
    state_features,
    token_features,
)

KIND = "learned (privileged state, not vision)"


@dataclass(frozen=True)
class LearnedStateOptions:
    checkpoint: str = option("", help="a checkpoint folder, or a shipped name (recovery); default the shipped one")
    threads: int = option(1, help="torch threads")
    # temporal ensembling (ACT): the step's action averaged over the chunks that predicted it,
    # weight exp(-ensemble * age); 0 plays each new chunk's first action alone
    ensemble: float = option(0.0, help="temporal ensembling rate (0: off)")
    # how many actions of a chunk are played before the next prediction (1: closed loop)
    replan: int = option(6, help="actions of a chunk played before predicting again")

    def __post_init__(self):
        if self.checkpoint == "shipped":  # a name for the default: one configuration, one hash
            object.__setattr__(self, "checkpoint", "")
        if self.ensemble < 0:
            raise ValueError(f"ensemble must be >= 0, got {self.ensemble}")
        if self.replan < 1:
            raise ValueError(f"replan must be >= 1, got {self.replan}")


class LearnedStatePolicy:
    info = PolicyInfo("learned-state", KIND, needs_cameras=False, privileged=True, deterministic=True,
                      description="object-centric transformer trained on scripted demonstrations; frozen MiniLM text encoder")
    Options = LearnedStateOptions

    def __init__(self, **options):
        self.options = o = coerce(LearnedStateOptions, options, "policy 'learned-state'")
        self.path = NAMED.get(o.checkpoint) or (Path(o.checkpoint) if o.checkpoint else DEFAULT)
        self.threads, self.ensemble, self.replan = o.threads, o.ensemble, o.replan
        self._past: list = []
        self._queue: list = []
        self._net = self._meta = None
        self._encoder = None
        self._text = self._text_mask = self._layout = self._names = None
        self._instruction = ""

    def health(self) -> None:
        # a missing or altered checkpoint is the run's usage error, said before any episode plays
        try:
            self._load()
        except CheckpointError as exc:
            names = ", ".join(sorted(NAMED))
            raise BackendUnavailable(f"{exc} (checkpoint= takes a folder or one of: {names})") from None

    def _load(self) -> None:
        if self._net is not None:
            return
        import torch

        torch.set_num_threads(self.threads)
        self._net, self._meta = load_checkpoint(self.path)
        s = self._meta["stats"]
        self._stats = {k: np.asarray(v, dtype=np.float32) for k, v in s.items()}
        self._encoder = TextEncoder()

    @property
    def meta(self) -> dict:
        self._load()
        return self._meta

    def reset(self, instruction: str, seed: int, *, suite: str = "") -> None:
        self._load()
        self._encode(instruction)
        self._layout, self._past, self._queue = None, [], []
        self._prev = np.array([0, 0, 0, 0, 0, 0, -1.0], dtype=np.float32)  # the settle action came last

    def set_instruction(self, instruction: str) -> None:
        """A new instruction mid-episode: encoded now and read from the next step; the state
        history is kept, the actions queued under the old one are dropped."""
        self._load()
        self._encode(instruction)
        self._queue = []

    def _encode(self, instruction: str) -> None:
        self._instruction = instruction
        # exactly as given: the plan fused in, or not; pooled, or as token states for the "tokens" reader
        if self._net.cfg.text_reader == "tokens":
            self._text, self._text_mask = self._encoder.tokens([instruction])
        else:
            self._text, self._text_mask = self._encoder([instruction]), None

    def act(self, obs) -> np.ndarray:
        if not self._queue:
            chunk = self._predict(obs)
            if self.ensemble > 0:
                self._queue = [self._blend(chunk.astype(np.float64))]
            else:
                self._queue = list(chunk[: self.replan].astype(np.float64))
        action = np.clip(self._queue.pop(0), -1.0, 1.0)
        action[6] = 1.0 if action[6] > 0 else -1.0
        self._prev = action.astype(np.float32)
        return action

    def _predict(self, obs) -> np.ndarray:
        import torch

        scene = obs.scene
        if scene is None:
            raise ValueError("the learned-state policy needs the privileged scene (privileged=True)")
        if self._layout is None:
            self._layout = Layout.of(scene)
            if len(self._layout.tokens) > MAX_TOKENS:
                raise ValueError(f"the scene has {len(self._layout.tokens)} tokens; the policy takes at most {MAX_TOKENS}")
            self._names = self._encoder(self._layout.names)
        st = self._stats
        n = len(self._layout.tokens)
        tokens = np.zeros((1, MAX_TOKENS, st["token_mean"].shape[0]), dtype=np.float32)
        tokens[0, :n] = (token_features(scene, self._layout) - st["token_mean"]) / st["token_std"]
        names = np.zeros((1, MAX_TOKENS, self._names.shape[1]), dtype=np.float32)
        names[0, :n] = self._names
        mask = np.ones((1, MAX_TOKENS), dtype=bool)
        mask[0, :n] = False
        raw_state = state_features(scene)
        if self._net.cfg.prev_action:
            raw_state = np.concatenate([raw_state, self._prev])
        state = ((raw_state - st["state_mean"]) / st["state_std"])[None]
        with torch.no_grad():
            text_mask = torch.from_numpy(self._text_mask) if self._text_mask is not None else None
            return self._net(torch.from_numpy(self._text), torch.from_numpy(state.astype(np.float32)),
                             torch.from_numpy(names), torch.from_numpy(tokens), torch.from_numpy(mask), text_mask)[0].numpy()

    def _blend(self, chunk: np.ndarray) -> np.ndarray:
        self._past = [c[1:] for c in self._past if len(c) > 1] + [chunk]  # each past chunk, advanced a step
        ages = np.arange(len(self._past))[::-1]  # the newest chunk has age 0
        w = np.exp(-self.ensemble * ages)
        return np.sum([wi * c[0] for wi, c in zip(w, self._past)], axis=0) / w.sum()

    def close(self) -> None:
        pass
