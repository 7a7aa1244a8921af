"""``openpi``: pi0, pi0-FAST and pi0.5 servers (openpi's ``scripts/serve_policy.py``) through
PyPI ``openpi-client``, as openpi's ``examples/libero/main.py`` drives them.

Each query sends ``openpi_client.image_tools.resize_with_pad`` of the upright agentview and
wrist frames to 224 (uint8), the 8-D state (end-effector position, axis-angle orientation,
the two gripper finger joints: ``Observation.state``) and the prompt as given; the answer's
``actions`` is a chunk of which the first ``replan_steps`` (5, openpi's LIBERO default) are
played before asking again. openpi's actions are already the env's (gripper -1 open): no map.

openpi-client's ``WebsocketClientPolicy`` waits forever for a server and for an answer; here
the connection has an open timeout and every answer a receive timeout, a dropped connection is
retried with backoff, and whatever is left is an episode error with its reason. The framing is
openpi-client's own (``msgpack_numpy``); a server's text frame is its traceback.
"""

from __future__ import annotations

import collections
import time
import urllib.error
import urllib.request
from dataclasses import dataclass

import numpy as np

from bridgelang.core.errors import BackendUnavailable
from bridgelang.core.transport import TransportError, describe
from bridgelang.options import coerce, option
from bridgelang.policies import PolicyInfo, served_info, served_model
from bridgelang.policies.actions import BadAction, check_chunk

CAMERAS = ("agentview", "robot0_eye_in_hand")


def openpi_observation(obs, resize: int = 224) -> dict:
    """The element openpi's LIBERO example sends, from an upright observation."""
    from openpi_client import image_tools

    missing = [c for c in CAMERAS if c not in obs.images]
    if missing:
        raise RuntimeError(f"the openpi client needs the cameras {CAMERAS}; the observation lacks {missing}")
    image, wrist = (image_tools.convert_to_uint8(image_tools.resize_with_pad(np.ascontiguousarray(obs.images[c]),
                                                                             resize, resize)) for c in CAMERAS)
    return {"observation/image": image, "observation/wrist_image": wrist, "observation/state": obs.state(),
            "prompt": str(obs.instruction)}


@dataclass(frozen=True)
class OpenPIOptions:
    host: str = option("127.0.0.1", transport=True, help="the server's host, or a ws:// URI")
    port: int = option(8000, transport=True)
    model: str = option("", help="what the server hosts, where its metadata does not say: the config hash then "
                                 "names it instead of host and port")
    replan_steps: int = option(5, help="actions of a chunk played before asking again (openpi's LIBERO default 5)")
    resize: int = option(224, help="both frames are resized with padding to this square")
    timeout_s: float = option(30.0, transport=True)
    retries: int = option(2, transport=True)
    backoff_s: float = option(0.5, transport=True)
    api_key: str = option("", transport=True)
    ADDRESS = ("host", "port")  # names the model in the config hash when neither the server nor `model` does

    def __post_init__(self):
        if self.replan_steps < 1 or self.timeout_s <= 0 or self.retries < 0:
            raise ValueError(f"need replan_steps >= 1, timeout_s > 0, retries >= 0; got {self.replan_steps}, "
                             f"{self.timeout_s}, {self.retries}")


class OpenPIClient:
    info = PolicyInfo("openpi", "vla", needs_cameras=True, privileged=False, deterministic=True,
                      description="an openpi policy server (pi0 / pi0-FAST / pi0.5) over websocket")

    Options = OpenPIOptions

    def __init__(self, **options):
        self.options = o = coerce(OpenPIOptions, options, "policy 'openpi'")
        self.host, self.port = o.host, o.port
        self.replan_steps, self.resize = o.replan_steps, o.resize
        self.timeout_s, self.retries, self.backoff_s = o.timeout_s, o.retries, o.backoff_s
        self.api_key = o.api_key or None
        self.uri = o.host if o.host.startswith("ws") else f"ws://{o.host}:{o.port}"
        self._client = None
        self._plan: collections.deque = collections.deque()
        self.metadata: dict = {}
        self.served: dict = {}

    @property
    def source(self) -> str:
        return f"openpi server {self.uri}"

    def health(self) -> None:
        """openpi's server answers ``GET /healthz``; then the websocket handshake, whose metadata
        says what the server hosts."""
        try:
            with urllib.request.urlopen(f"http://{self.uri.split('://', 1)[1]}/healthz", timeout=min(self.timeout_s, 10)):
                pass
        except urllib.error.HTTPError:
            pass  # something answers HTTP there: try the handshake
        except OSError as exc:
            raise BackendUnavailable(f"no openpi server answers at {self.uri} ({describe(exc, self.timeout_s)}); start "
                                     "openpi's scripts/serve_policy.py or `bridgelang serve-policy NAME --protocol "
                                     "websocket`, or pass --policy-option host=HOST --policy-option port=PORT") from None
        try:
            self._connect()
        except Exception as exc:  # noqa: BLE001
            raise BackendUnavailable(f"{self.source}: the websocket handshake failed: {exc}") from None
        self.info = served_info(type(self).info, self.metadata)
        self.served = served_model(self.metadata)

    def _connect(self):
        from bridgelang.policies.openpi.websocket import TimedWebsocketClientPolicy

        if self._client is None:
            self._client = TimedWebsocketClientPolicy(self.uri, api_key=self.api_key, timeout_s=self.timeout_s)
            self.metadata = self._client.get_server_metadata()
        return self._client

    def reset(self, instruction: str, seed: int, *, suite: str = "") -> None:
        self._plan.clear()

    def set_instruction(self, instruction: str) -> None:
        """A new instruction mid-episode: the prompt of the next request, which is made at the
        next step (the rest of the chunk asked for under the old prompt is dropped)."""
        self._plan.clear()

    def act(self, obs) -> np.ndarray:
        if not self._plan:
            chunk = check_chunk(self._infer(openpi_observation(obs, self.resize)), self.source, self.replan_steps)
            self._plan.extend(chunk[: self.replan_steps])
        return self._plan.popleft()

    def _infer(self, element: dict):
        last = None
        for attempt in range(self.retries + 1):
            try:
                answer = self._connect().infer(element)
            except TimeoutError:
                last = f"no answer within {self.timeout_s:g} s (timeout)"
            except (OSError, EOFError, ConnectionError) as exc:
                last = f"{type(exc).__name__}: {exc}"
            except RuntimeError as exc:  # the server sent its traceback as a text frame
                self._drop()
                raise BadAction(f"{self.source} failed: {str(exc)[-800:]}") from None
            except Exception as exc:  # noqa: BLE001 - websockets' ConnectionClosed and friends
                last = f"{type(exc).__name__}: {exc}"
            else:
                if not isinstance(answer, dict) or "actions" not in answer:
                    raise BadAction(f"{self.source} answered {type(answer).__name__} without 'actions'")
                return answer["actions"]
            self._drop()
            if attempt < self.retries:
                time.sleep(self.backoff_s * 2 ** attempt)
        raise TransportError(f"{self.source} failed after {self.retries + 1} attempts: {last}")

    def _drop(self) -> None:
        client, self._client = self._client, None
        if client is not None:
            client.close()

    def close(self) -> None:
        self._drop()
