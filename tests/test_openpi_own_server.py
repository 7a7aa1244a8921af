"""``--policy openpi`` against openpi's own ``WebsocketPolicyServer`` (openpi's unmodified serving
code, from ``--third-party`` / ``$BRIDGELANG_THIRD_PARTY``), wrapping a stand-in policy object
(``tests/openpi_own_server.py``; no model anywhere): the metadata handshake, chunks replanned every
five steps, a traceback frame, a dropped connection, an episode in LIBERO; and the element the
client sends against the one openpi's LIBERO example (``examples/libero/main.py``) builds.
"""

from __future__ import annotations

import ast
import re
import sys
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from bridgelang.policies.openpi.client import openpi_observation
from bridgelang.policies.standin import openpi_model_chunk
from tests.factories import play
from tests.fakes import FakeCameraEnv
from tests.standin_servers import answering_process, free_port
from tests.test_vla_clients import client, observations

pytestmark = pytest.mark.third_party
SERVER = Path(__file__).with_name("openpi_own_server.py")
ROOT = SERVER.parents[1]


@contextmanager
def openpi_server(third_party: Path, *fault: str):
    port = free_port()
    with answering_process([sys.executable, str(SERVER), str(third_party), str(port), *fault],
                           f"http://127.0.0.1:{port}/healthz", what="openpi's server",
                           env={"PYTHONPATH": str(ROOT)}) as proc:
        yield port, proc


FAST = dict(timeout_s="2", retries="1", backoff_s="0.05")


def test_the_handshake_and_the_chunks_of_openpis_own_server(third_party):
    with openpi_server(third_party) as (port, _):
        remote = client("openpi", host="127.0.0.1", port=port)
        remote.health()  # openpi's /healthz, then the websocket handshake
        assert remote.metadata == {"policy": "standin-pi0", "kind": "stand-in"}
        assert remote.info.kind == "stand-in" and remote.served == {"policy": "standin-pi0"}
        remote.reset("put the bowl on the plate", 7, suite="libero_goal")
        obs = observations(10, "put the bowl on the plate")
        got = [remote.act(o) for o in obs]
        remote.close()
    first, second = (openpi_model_chunk(openpi_observation(obs[t]))["actions"] for t in (0, 5))
    assert np.array_equal(np.stack(got[:5]), first[:5]) and np.array_equal(np.stack(got[5:]), second[:5])


def test_a_traceback_frame_ends_the_episode_with_it_and_the_next_episode_is_played(third_party):
    with openpi_server(third_party, "raise", "1") as (port, proc):
        policy = client("openpi", host="127.0.0.1", port=port, **FAST)
        first = play(FakeCameraEnv(), policy, max_steps=12)
        second = play(FakeCameraEnv(), policy, max_steps=12)
        policy.close()
        assert proc.poll() is None  # openpi's server closed that connection, not itself
    assert first.status == "error" and first.steps == 5  # one good chunk was played
    assert "ValueError: stand-in pi0 failed on purpose" in first.error and "Traceback" in first.error
    assert second.status == "error" and "stand-in pi0 failed on purpose" in second.error


def test_a_dropped_connection_is_retried_then_an_episode_error(third_party):
    with openpi_server(third_party, "die", "1") as (port, proc):
        policy = client("openpi", host="127.0.0.1", port=port, **FAST)
        episode = play(FakeCameraEnv(), policy, max_steps=12)
        policy.close()
        assert proc.wait(timeout=10) == 3
    assert episode.status == "error" and episode.steps == 5
    dropped = r"failed after 2 attempts: .*(ConnectionClosed|Connection refused|Errno)"
    assert re.search(dropped, episode.error), episode.error


# ---- with the simulator ------------------------------------------------------------------------

def _libero_example_element(example: Path, raw: dict, prompt: str) -> dict:
    """Run the statements of openpi's ``examples/libero/main.py`` that build the element it sends
    (the two frames' preprocessing, ``_quat2axisangle``, the dict), on robosuite's raw observation."""
    from openpi_client import image_tools

    tree = ast.parse(example.read_text())
    quat = next(n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name == "_quat2axisangle")
    wanted = {"img", "wrist_img", "element"}
    body = [n for n in ast.walk(tree) if isinstance(n, ast.Assign) and len(n.targets) == 1
            and isinstance(n.targets[0], ast.Name) and n.targets[0].id in wanted]
    assert [n.targets[0].id for n in body] == ["img", "wrist_img", "img", "wrist_img", "element"], "the example changed"
    import math

    space = {"np": np, "math": math, "image_tools": image_tools, "obs": dict(raw), "task_description": prompt,
             "args": SimpleNamespace(resize_size=224)}
    module = ast.Module(body=[quat, *body], type_ignores=[])
    exec(compile(module, str(example), "exec"), space)  # noqa: S102 - openpi's own statements, read from its file
    return space["element"]


@pytest.mark.sim
def test_the_element_sent_is_the_one_openpis_libero_example_builds_key_by_key(third_party):
    from tests.test_vla_clients import _camera_env

    env = _camera_env()
    try:
        for _ in range(3):
            raw = {k: np.array(v, copy=True) for k, v in env._raw.items()}
            ours = openpi_observation(env.observation(env.task.language, privileged=False))
            theirs = _libero_example_element(third_party / "openpi" / "libero_main.py", raw, env.task.language)
            assert list(ours) == list(theirs)
            for key in theirs:
                if key == "prompt":
                    assert ours[key] == theirs[key]
                else:
                    assert ours[key].dtype == theirs[key].dtype and ours[key].shape == theirs[key].shape, key
                    assert np.allclose(ours[key], theirs[key], atol=1e-12, rtol=0), key
            env.step(np.array([0.2, 0.0, -0.1, 0.0, 0.0, 0.0, 1.0]))
    finally:
        env.close()


@pytest.mark.sim
def test_a_libero_episode_through_openpis_own_server_is_recorded_as_a_stand_ins(third_party, tmp_path):
    import dataclasses

    from bridgelang.core.case import Case
    from bridgelang.runner.config import RunConfig
    from bridgelang.runner.session import BenchSession

    with openpi_server(third_party) as (port, _):
        config = RunConfig(policy="openpi", planner="none", policy_options={"host": "127.0.0.1", "port": str(port)})
        session = BenchSession(config, "openpi-own", tmp_path)
        session.protocol = dataclasses.replace(session.protocol, max_steps={k: 12 for k in session.protocol.max_steps})
        try:
            record = session.run(Case.parse("libero_goal-t00-i00-s7-none"))
        finally:
            session.close()
    assert record.status == "ok" and record.steps == 12 and record.policy == "openpi"
    assert record.policy_kind == "stand-in" and record.error is None
