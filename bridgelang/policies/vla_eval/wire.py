"""The benchmark side of vla-eval's websocket protocol, synchronously, with vla-eval's own framing.

One msgpack binary frame per message, packed and unpacked by vla-eval's ``protocol.messages``
(``{"type", "payload", "seq", "timestamp"}``; arrays through its numpy codec, HxWx3 uint8 frames
as PNG, its default). As vla-eval's ``connection.Connection``: the client says ``hello`` first
and the server's ``hello`` answers; every message the client sends carries the next ``seq``; an
``action`` echoes the ``seq`` of its observation; no ping (a server may hold the GIL in a JIT
warm-up), no compression, no size limit. Unlike it, every receive has a timeout and an
``action`` with another ``seq`` is an error, not a warning: a request is answered before the
next is sent, so another ``seq`` is a stale answer.

``libero_observation`` is what vla-eval's ``LIBEROBenchmark.make_obs`` sends, from bridgelang's
upright observation: ``images`` (``agentview``, and ``wrist`` when asked for; 256x256 uint8,
upright as its ``preprocess_libero_image`` flips them), ``task_description`` and, when asked
for, the 8-D ``states`` (end-effector position, axis-angle by vla-eval's ``quat_to_axisangle``
or, with ``quat_no_antipodal``, robosuite's formula, the two finger joints). Its
``controller_states`` (robosuite's controller's own pose, read only by X-VLA, which falls back
to ``states``) is not sent: a bridgelang observation carries robosuite's observation, not the
controller's.
"""

from __future__ import annotations

import math

import numpy as np
import websockets.sync.client
from vla_eval.protocol.messages import Message, MessageType, make_hello_payload, pack_message, unpack_message
from vla_eval.rotation import quat_to_axisangle

from bridgelang.policies.vla_eval.hello import Terms

LIBERO_ENV_RESOLUTION = 256  # vla-eval's LIBERO cameras
CAMERAS = {"agentview": "agentview", "wrist": "robot0_eye_in_hand"}  # vla-eval's name -> bridgelang's
# the benchmark this client stands for, as vla-eval's hello names it (servers only log it)
BENCHMARK = "vla_eval.benchmarks.libero.benchmark:LIBEROBenchmark"


class ServerError(RuntimeError):
    """The server sent an ``error`` message; the text is its ``error``."""


class ProtocolError(RuntimeError):
    """The server sent something vla-eval's protocol does not allow here."""


class Connection:
    def __init__(self, uri: str, timeout_s: float):
        self.timeout_s, self._seq = timeout_s, 0
        self._ws = websockets.sync.client.connect(uri, compression=None, max_size=None, ping_interval=None,
                                                  open_timeout=timeout_s, close_timeout=1, legacy=True)
        self.hello = self._handshake()

    def _handshake(self) -> dict:
        self.send(MessageType.HELLO, make_hello_payload(benchmark=BENCHMARK))
        reply = self.receive()
        if reply.type is not MessageType.HELLO:
            raise ProtocolError(f"expected the server's hello, got {reply.type.value}")
        return dict(reply.payload)

    def send(self, kind: MessageType, payload: dict) -> int:
        self._seq += 1
        self._ws.send(pack_message(Message(type=kind, payload=payload, seq=self._seq)))
        return self._seq

    def receive(self) -> Message:
        return unpack_message(self._ws.recv(timeout=self.timeout_s))

    def act(self, observation: dict) -> dict:
        """One observation, one ``action`` payload; the server's ``error`` raises ``ServerError``
        (whatever its ``seq``: an ``episode_start`` that failed is answered at the next receive)."""
        seq = self.send(MessageType.OBSERVATION, observation)
        reply = self.receive()
        if reply.type is MessageType.ERROR:
            raise ServerError(str(reply.payload.get("error", reply.payload)) if isinstance(reply.payload, dict)
                              else str(reply.payload))
        if reply.type is not MessageType.ACTION:
            raise ProtocolError(f"answered an observation with {reply.type.value}")
        if reply.seq != seq:
            raise ProtocolError(f"answered observation seq {seq} with the action of seq {reply.seq}")
        return reply.payload

    def close(self) -> None:
        self._ws.close()


def libero_observation(obs, terms: Terms) -> dict:
    cameras = ("agentview", "wrist") if terms.send_wrist_image else ("agentview",)
    out: dict = {"images": {name: libero_frame(obs, name) for name in cameras},
                 "task_description": str(obs.instruction)}
    if terms.send_state:
        out["states"] = libero_state(obs, terms.quat_no_antipodal)
    return out


def libero_frame(obs, name: str) -> np.ndarray:
    camera = CAMERAS[name]
    if camera not in obs.images:
        raise RuntimeError(f"the vla-eval client sends the {camera} camera as {name!r}; the observation has "
                           f"{sorted(obs.images)}")
    frame = np.ascontiguousarray(obs.images[camera])
    if frame.shape != (LIBERO_ENV_RESOLUTION, LIBERO_ENV_RESOLUTION, 3) or frame.dtype != np.uint8:
        raise RuntimeError(f"vla-eval's LIBERO adapter sends {LIBERO_ENV_RESOLUTION}x{LIBERO_ENV_RESOLUTION}x3 uint8 "
                           f"frames; the {camera} frame is {frame.shape} {frame.dtype}")
    return frame


def libero_state(obs, quat_no_antipodal: bool) -> np.ndarray:
    quat = np.asarray(obs.eef_quat)
    axis_angle = robosuite_axis_angle(quat) if quat_no_antipodal else quat_to_axisangle(quat)
    return np.concatenate([obs.eef_pos, axis_angle, obs.gripper_qpos])


def robosuite_axis_angle(quat: np.ndarray) -> np.ndarray:
    """vla-eval's ``benchmarks.libero.benchmark._quat_to_axisangle_robosuite``, statement by
    statement (importing that module sets EGL variables for the whole process)."""
    q = quat.copy()
    if q[3] > 1.0:
        q[3] = 1.0
    elif q[3] < -1.0:
        q[3] = -1.0
    den = np.sqrt(1.0 - q[3] * q[3])
    if math.isclose(den, 0.0):
        return np.zeros(3, dtype=np.float32)
    return (q[:3] * 2.0 * math.acos(q[3]) / den).astype(np.float32)


def libero_gripper(action: np.ndarray) -> np.ndarray:
    """vla-eval's ``LIBEROBenchmark.step``: the gripper is -1 when negative, else 1 (open -1)."""
    out = np.array(action, dtype=np.float64)
    out[-1] = -1.0 if out[-1] < 0 else 1.0
    return out
