"""openpi-client's ``WebsocketClientPolicy`` with the timeouts it lacks.

Same framing (``openpi_client.msgpack_numpy``, decoded by ``codec``, which refuses object
arrays), same handshake (the server's metadata is the
first frame), same error convention (a text frame is the server's traceback): only the
connection gets an open timeout and every receive a timeout, so a dead or silent server ends
an episode instead of hanging the run.
"""

from __future__ import annotations

import websockets.sync.client
from openpi_client.websocket_client_policy import WebsocketClientPolicy

from bridgelang.policies.openpi import codec


class TimedWebsocketClientPolicy(WebsocketClientPolicy):
    def __init__(self, uri: str, api_key: str | None = None, timeout_s: float = 30.0):
        self._timeout_s = float(timeout_s)
        super().__init__(uri, None, api_key)

    def _wait_for_server(self):
        headers = {"Authorization": f"Api-Key {self._api_key}"} if self._api_key else None
        # legacy=True: a connection held across calls, not a context manager (websockets >= 17 asks)
        conn = websockets.sync.client.connect(self._uri, compression=None, max_size=None, additional_headers=headers,
                                              open_timeout=self._timeout_s, legacy=True)
        return conn, codec.unpackb(conn.recv(timeout=self._timeout_s))

    def infer(self, obs: dict) -> dict:
        self._ws.send(self._packer.pack(obs))
        response = self._ws.recv(timeout=self._timeout_s)
        if isinstance(response, str):
            raise RuntimeError(f"Error in inference server:\n{response}")
        return codec.unpackb(response)

    def close(self) -> None:
        self._ws.close()
