"""``standin-image``: a deterministic image-and-text-to-action function, labelled stand-in.

It is not a VLA and is never reported as one (``PolicyInfo.kind = "stand-in"``). It exists so
that every real client (``openvla`` over ``/act``, ``openpi`` and ``vla-eval`` over websocket) is tested against
a real loopback server that computes something from exactly what it was sent: every number it
answers depends on the image's orientation (top against bottom, left against right), on its
colours, on the instruction as the OpenVLA server prompts it (lower-cased), on the ``unnorm_key``
and, for openpi, on the wrist image and the 8-D state. A client that forgets a flip, resizes
differently, permutes the state or maps the gripper wrongly sends the env other numbers than
the test computes from the raw simulator frame.

Its "checkpoint" knows only the ``{suite}_no_noops`` un-normalisation keys of the four LIBERO
suites, as OpenVLA's released LIBERO checkpoints do, so the client's fallback from the suite's
name to ``{suite}_no_noops`` is exercised for real. ``latency_ms`` adds a fixed cost per model
call (per batch, not per request), standing for a GPU forward pass, for the batching benchmark.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass

import numpy as np

from bridgelang.core.case import MAIN_SUITES
from bridgelang.envs.protocol import base_suite
from bridgelang.options import coerce, option
from bridgelang.policies import PolicyInfo
from bridgelang.policies.actions import openvla_gripper_to_env
from bridgelang.policies.openvla.preprocess import openvla_image

UNNORM_KEYS = {f"{s}_no_noops": 0.5 + 0.1 * i
               for i, s in enumerate(MAIN_SUITES)}
CHUNK = 10  # actions per openpi answer (pi0's LIBERO action horizon)


def _text_value(text: str) -> float:
    """A stable number in [-1, 1) from text (Python's hash() is salted per process)."""
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "big") / 2**31 - 1.0


def _image_features(image: np.ndarray) -> np.ndarray:
    """Orientation- and colour-sensitive numbers in [-1, 1]: top-bottom, left-right, and the
    three colour contrasts. Integer sums, so the answer is bit-identical wherever it is computed
    (a float mean's rounding depends on the buffer's alignment)."""
    img = np.asarray(image).astype(np.int64)
    h, w = img.shape[:2]

    def mean(a) -> float:
        return int(a.sum()) / (a.size * 255.0)

    r, g, b = (mean(img[..., c]) for c in range(3))
    return np.array([mean(img[: h // 2]) - mean(img[h // 2:]), mean(img[:, : w // 2]) - mean(img[:, w // 2:]),
                     r - g, g - b, b - r])


def openvla_model_action(image: np.ndarray, instruction: str, unnorm_key: str | None) -> np.ndarray:
    """What the stand-in "OpenVLA" answers on ``/act``: 6 deltas and a gripper in [0, 1] (1 =
    open), in the model's space, as OpenVLA's ``predict_action`` does."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"expected an HxWx3 uint8 image, got shape {image.shape} dtype {image.dtype}")
    if unnorm_key is None:
        raise ValueError(f"this model has several un-normalisation keys; pass unnorm_key, one of {sorted(UNNORM_KEYS)}")
    if unnorm_key not in UNNORM_KEYS:
        raise KeyError(f"unnorm_key {unnorm_key!r} not in the model's norm_stats {sorted(UNNORM_KEYS)}")
    prompt = f"In: What action should the robot take to {instruction.lower()}?\nOut:"
    f, scale = _image_features(image), UNNORM_KEYS[unnorm_key]
    text = _text_value(prompt)
    deltas = scale * np.array([f[0], f[1], 0.2 * text, f[2], f[3], f[4]])
    gripper = 1.0 if (f[0] + 0.1 * text) > 0 else 0.0
    return np.append(np.clip(deltas, -0.3, 0.3), gripper)


def openpi_model_chunk(obs: dict) -> dict:
    """What the stand-in "pi0" answers over websocket: ``{"actions": (CHUNK, 7)}`` in the env's
    action space, from both images, the 8-D state and the prompt."""
    image, wrist, state = obs["observation/image"], obs["observation/wrist_image"], np.asarray(obs["observation/state"])
    if state.shape != (8,):
        raise ValueError(f"expected the 8-D LIBERO state, got shape {state.shape}")
    f, fw, text = _image_features(image), _image_features(wrist), _text_value(str(obs["prompt"]))
    base = np.array([f[0] + fw[2], f[1] + fw[0], 0.2 * text - 0.5 * (state[2] - 1.0), f[2] + state[3] * 0.01,
                     f[3] - state[4] * 0.01, f[4] + state[5] * 0.01])
    gripper = 1.0 if (state[6] - state[7]) > 0.04 or fw[1] > 0 else -1.0
    steps = np.arange(CHUNK)[:, None] * 0.01
    chunk = np.clip(base[None, :] * 0.5 + steps, -0.3, 0.3)
    return {"actions": np.concatenate([chunk, np.full((CHUNK, 1), gripper)], axis=1)}


def vla_eval_model_chunk(obs: dict) -> np.ndarray:
    """What the stand-in behind a vla-eval model server answers: a ``(CHUNK, 7)`` chunk in the
    env's action space from what vla-eval's LIBERO adapter sends (``images`` with ``agentview``
    and, when asked for, ``wrist``; ``states`` when asked for; ``task_description``). Its gripper
    is a number in (-1, 1), not a sign, so the benchmark side's binarisation is seen."""
    images = obs["images"]
    f, text = _image_features(images["agentview"]), _text_value(str(obs["task_description"]))
    fw = _image_features(images["wrist"]) if "wrist" in images else np.zeros(5)
    state = np.asarray(obs["states"], dtype=np.float64) if "states" in obs else np.zeros(8)
    if state.shape != (8,):
        raise ValueError(f"expected the 8-D LIBERO state, got shape {state.shape}")
    base = np.array([f[0] + fw[2], f[1] + fw[0], 0.2 * text - 0.5 * (state[2] - 1.0), f[2] + state[3] * 0.1,
                     f[3] - state[4] * 0.1, f[4] + state[5] * 0.1])
    gripper = np.tanh(1000.0 * (f[0] + fw[1]) + 0.3 * text + 5.0 * (state[6] - state[7]))
    steps = np.arange(CHUNK)[:, None] * 0.01
    chunk = np.clip(base[None, :] * 0.5 + steps, -0.3, 0.3)
    return np.concatenate([chunk, gripper - steps * 20.0], axis=1)


@dataclass(frozen=True)
class StandinOptions:
    latency_ms: float = option(0.0, help="a model call's simulated latency (the batching benchmark)")
    center_crop: bool = option(True, help="centre-crop the image as image_aug checkpoints are given it")

    def __post_init__(self):
        if self.latency_ms < 0:
            raise ValueError(f"latency_ms must be >= 0, got {self.latency_ms}")


class StandinImagePolicy:
    """The stand-in as a policy in-process (no server) and as the model ``serve-policy`` hosts.

    In-process it runs the same client-side steps as the ``openvla`` client (OpenVLA's
    preprocessing, the un-normalisation key of the suite, the gripper map), so a bench run
    with it and one through ``/act`` must play the same episode."""

    info = PolicyInfo("standin-image", "stand-in", needs_cameras=True, privileged=False, deterministic=True,
                      description="deterministic image+text -> action function; a stand-in for tests, not a VLA")

    Options = StandinOptions

    def __init__(self, **options):
        self.options = coerce(StandinOptions, options, "policy 'standin-image'")
        self.latency_s = self.options.latency_ms / 1000.0
        self.center_crop = self.options.center_crop
        self.calls = 0  # model calls (batches), for the batching benchmark
        self._instruction, self._key = "", None

    # -- as a bench policy, in-process ------------------------------------------------------
    def health(self) -> None:
        pass

    def reset(self, instruction: str, seed: int, *, suite: str = "") -> None:
        self._instruction, self._key = instruction, f"{base_suite(suite)}_no_noops" if suite else None

    def set_instruction(self, instruction: str) -> None:
        self._instruction = instruction

    def act(self, obs) -> np.ndarray:
        image = openvla_image(obs.images["agentview"], center_crop=self.center_crop)
        return openvla_gripper_to_env(self.act_batch([{"image": image, "instruction": self._instruction,
                                                       "unnorm_key": self._key}])[0])

    def close(self) -> None:
        pass

    # -- as a served model: one call per batch --------------------------------------------------
    def act_batch(self, requests: list[dict]) -> list:
        """OpenVLA ``/act`` payloads -> model-space actions; a bad request's item is its exception."""
        self._model_call()
        return [_or_error(lambda r=r: openvla_model_action(r["image"], r["instruction"], r.get("unnorm_key")))
                for r in requests]

    def infer_batch(self, observations: list[dict]) -> list:
        """openpi observation dicts -> ``{"actions": chunk}``; a bad item's entry is its exception."""
        self._model_call()
        return [_or_error(lambda o=o: openpi_model_chunk(o)) for o in observations]

    def _model_call(self) -> None:
        self.calls += 1
        if self.latency_s:
            time.sleep(self.latency_s)


def _or_error(fn):
    try:
        return fn()
    except Exception as exc:  # noqa: BLE001 - one bad request must not fail the others in its batch
        return exc
