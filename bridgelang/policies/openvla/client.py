"""``openvla``: the client of OpenVLA's REST server (openvla/openvla ``vla-scripts/deploy.py``),
or of ``bridgelang serve-policy`` hosting any servable policy the same way.

One request per step: ``POST {url}/act`` with ``{"image", "instruction", "unnorm_key"}``,
numpy arrays encoded with json-numpy (``encoded=true``: the ``{"encoded": "<json>"}`` form
OpenVLA's server accepts for clients without json-numpy's patching). The answer is the model's
7-D action, or the string ``"error"`` when the server's model raised.

What the server does not do, this client does, as OpenVLA's LIBERO evaluation does
(``experiments/robot/libero/run_libero_eval.py``):
- the image: the upright 256x256 agentview frame through ``preprocess.openvla_image`` (JPEG
  round trip, TensorFlow's lanczos3 to 224, the centre crop for ``image_aug`` checkpoints);
- the un-normalisation key: the suite's name (a LIBERO-PRO suite: the suite it perturbs), or
  ``{suite}_no_noops`` when the server's model answers ``"error"`` for the suite's name
  (OpenVLA checks ``norm_stats`` in-process; over REST the refusal is how the key shows). The
  key that worked is kept for the rest of the run; ``unnorm_key=`` pins one;
- the gripper: [0, 1] -> [-1, 1], its sign, inverted (``actions.openvla_gripper_to_env``).
The prompt (``In: What action should the robot take to {instruction.lower()}?\\nOut:``) is
added by the server's model code (``deploy.py``'s ``get_openvla_prompt``; ``serve-policy``
likewise), so the instruction goes as the bench gives it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from bridgelang.core.transport import HttpTransport, check_reachable
from bridgelang.envs.protocol import base_suite
from bridgelang.options import coerce, option
from bridgelang.policies import PolicyInfo, served_info, served_model
from bridgelang.policies.actions import BadAction, check_action, openvla_gripper_to_env
from bridgelang.policies.openvla.preprocess import DECODERS, openvla_image

CAMERA = "agentview"


def encode_payload(image: np.ndarray, instruction: str, unnorm_key: str | None, *, encoded: bool) -> bytes:
    import json_numpy

    payload = {"image": image, "instruction": instruction, "unnorm_key": unnorm_key}
    text = json_numpy.dumps(payload)
    return json.dumps({"encoded": text}).encode() if encoded else text.encode()


def decode_answer(raw: bytes):
    """The server's JSON answer: an array, or the string ``"error"``; with the encoded form the
    array arrives as a JSON string holding json-numpy."""
    import json_numpy

    value = json_numpy.loads(raw)
    if isinstance(value, str) and value != "error":
        try:
            value = json_numpy.loads(value)
        except ValueError:
            pass
    return value


@dataclass(frozen=True)
class OpenVLAOptions:
    url: str = option("http://127.0.0.1:8000", transport=True, help="the server's address")
    model: str = option("", help="what the server hosts, where it does not say (OpenVLA's deploy.py does not): "
                                 "the config hash then names it instead of the url")
    unnorm_key: str = option("", help="pin the un-normalisation key (default: the suite's, then {suite}_no_noops)")
    center_crop: bool = option(True, help="centre crop of area 0.9, for image_aug checkpoints")
    encoded: bool = option(False, transport=True, help="send deploy.py's {'encoded': ...} form")
    timeout_s: float = option(30.0, transport=True)
    retries: int = option(2, transport=True)
    backoff_s: float = option(0.5, transport=True)
    decoder: str = option("auto", help="the JPEG decoder of the round trip (auto, simplejpeg, pil)")
    ADDRESS = ("url",)  # names the model in the config hash when neither the server nor `model` does

    def __post_init__(self):
        if self.decoder not in DECODERS:
            raise ValueError(f"decoder must be one of {', '.join(DECODERS)}, got {self.decoder!r}")


class OpenVLAClient:
    info = PolicyInfo("openvla", "vla", needs_cameras=True, privileged=False, deterministic=True,
                      description="OpenVLA over its REST /act server, with OpenVLA's LIBERO preprocessing")

    Options = OpenVLAOptions

    def __init__(self, **options):
        self.options = o = coerce(OpenVLAOptions, options, "policy 'openvla'")
        self.transport = HttpTransport(o.url, timeout_s=o.timeout_s, retries=o.retries, backoff_s=o.backoff_s)
        self.url = self.transport.base_url
        self.center_crop, self.encoded, self.decoder = o.center_crop, o.encoded, o.decoder
        self.pinned_key = o.unnorm_key or None
        self._keys: dict[str, str] = {}  # suite -> the key the server accepted
        self._instruction, self._suite = "", ""
        self.served: dict = {}

    def health(self) -> None:
        served = check_reachable(self.url, "/health", timeout_s=min(self.transport.timeout_s, 10.0),
                                 hint="; start OpenVLA's vla-scripts/deploy.py or `bridgelang serve-policy NAME` there, "
                                      "or pass --policy-option url=http://HOST:PORT")
        self.info = served_info(type(self).info, served)
        self.served = served_model(served)

    def reset(self, instruction: str, seed: int, *, suite: str = "") -> None:
        self._instruction, self._suite = instruction, base_suite(suite) if suite else ""

    def set_instruction(self, instruction: str) -> None:
        """A new instruction mid-episode: the instruction field of the next request."""
        self._instruction = instruction

    def act(self, obs) -> np.ndarray:
        if CAMERA not in obs.images:
            raise RuntimeError(f"the openvla client needs the {CAMERA!r} camera; the observation has {sorted(obs.images)}")
        image = openvla_image(obs.images[CAMERA], center_crop=self.center_crop, decoder=self.decoder)
        return openvla_gripper_to_env(self.model_action(image, self._instruction))

    def model_action(self, image: np.ndarray, instruction: str) -> np.ndarray:
        """The server's 7-D action for a preprocessed image, in the model's space."""
        if self.pinned_key or self._suite in self._keys:
            key = self.pinned_key or self._keys[self._suite]
            return check_action(self._post(image, instruction, key), f"{self.url}/act (unnorm_key {key!r})")
        if not self._suite:
            return check_action(self._post(image, instruction, None), f"{self.url}/act (no unnorm_key)")
        tried = []
        for key in (self._suite, f"{self._suite}_no_noops"):
            answer = self._post(image, instruction, key)
            tried.append(key)
            if not (isinstance(answer, str) and answer == "error"):
                self._keys[self._suite] = key
                return check_action(answer, f"{self.url}/act (unnorm_key {key!r})")
        raise BadAction(f"{self.url}/act answered 'error' for unnorm_key {tried[0]!r} and {tried[1]!r}: the "
                        f"checkpoint has neither (pass --policy-option unnorm_key=KEY), or see the server's log")

    def _post(self, image, instruction, key):
        body = encode_payload(image, instruction, key, encoded=self.encoded)
        return decode_answer(self.transport.request("POST", "/act", body))

    def close(self) -> None:
        pass
