"""openpi's own ``WebsocketPolicyServer`` (its unmodified serving code, read from the folder given
as the first argument) wrapping a stand-in policy object, on 127.0.0.1.

    python tests/openpi_own_server.py THIRD_PARTY_DIR PORT [FAULT AFTER]

The stand-in (named as such in the metadata, as ``serve-policy`` names its stand-ins) answers
``bridgelang.policies.standin.openpi_model_chunk``: a chunk computed from both images, the 8-D
state and the prompt. FAULT, after AFTER good answers: ``raise`` (the server sends its traceback
as a text frame and closes that connection) or ``die`` (the process exits: a dropped connection).
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path


def load_server_class(third_party: Path):
    path = third_party / "openpi" / "websocket_policy_server.py"
    if not path.is_file():
        raise SystemExit(f"openpi's websocket_policy_server.py is not at {path}")
    spec = importlib.util.spec_from_file_location("openpi_websocket_policy_server", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.WebsocketPolicyServer


class StandinPi0:
    """A stand-in for an openpi policy (``BasePolicy.infer(obs) -> dict``), not a model."""

    def __init__(self, fault: str = "", after: int = 0):
        self.fault, self.after, self.answered = fault, after, 0

    def infer(self, obs: dict) -> dict:
        from bridgelang.policies.standin import openpi_model_chunk

        if self.fault and self.answered >= self.after:
            if self.fault == "die":
                os._exit(3)
            raise ValueError("stand-in pi0 failed on purpose")
        self.answered += 1
        return openpi_model_chunk(obs)


def main(argv: list[str]) -> None:
    third_party, port = Path(argv[0]), int(argv[1])
    fault, after = (argv[2], int(argv[3])) if len(argv) > 2 else ("", 0)
    server_class = load_server_class(third_party)
    metadata = {"policy": "standin-pi0", "kind": "stand-in"}
    server_class(StandinPi0(fault, after), host="127.0.0.1", port=port, metadata=metadata).serve_forever()


if __name__ == "__main__":
    main(sys.argv[1:])
