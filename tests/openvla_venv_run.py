"""What the tests of OpenVLA's own code run in the OpenVLA venv (``make openvla-venv``: transformers
4.40.1), as a subprocess of the main venv's pytest. Each command prints one JSON line last.

    episode CKPT RUN_DIR STEPS     openvla-local (in this process) plays libero_goal-t00-i00-s7-none, camera on
    eager CKPT                     predict_action under eager attention: OpenVLA's call, then openvla-local's
    prompts THIRD_PARTY            deploy.py's get_openvla_prompt against openvla-local's, for two paths
    deploy THIRD_PARTY CKPT PORT   OpenVLA's own deploy.py, unmodified, on 127.0.0.1:PORT with sdpa attention

``deploy``: deploy.py takes no attention option (``OpenVLAServer`` defaults to flash-attention 2,
which needs a GPU and the flash-attn package); this launcher changes that default to ``sdpa`` and
nothing else, then runs deploy.py's own ``deploy()`` with its own CLI flags (draccus).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import sys
from pathlib import Path

OPTIONS = {"trust_remote_code": "true", "dtype": "float32", "device": "cpu"}


def episode(ckpt: str, run_dir: str, steps: str) -> dict:
    from bridgelang.core.case import Case
    from bridgelang.runner.config import RunConfig
    from bridgelang.runner.session import BenchSession

    config = RunConfig(policy="openvla-local", planner="none", policy_options={"path": ckpt, **OPTIONS})
    session = BenchSession(config, "openvla-own-code", Path(run_dir), video="all")
    max_steps = {k: int(steps) for k in session.protocol.max_steps}
    session.protocol = dataclasses.replace(session.protocol, max_steps=max_steps)
    try:
        record = session.run(Case.parse("libero_goal-t00-i00-s7-none"))
        info = session.policy.info
    finally:
        session.close()
    return {"record": dataclasses.asdict(record), "description": info.description, "kind": info.kind}


def images():
    """A dark frame and a bright colour gradient (the tiny random model tells those apart)."""
    import numpy as np

    ramp = np.linspace(0, 255, 224, dtype=np.float64)
    bright = np.stack([np.tile(ramp, (224, 1)), np.tile(ramp[:, None], (1, 224)), np.full((224, 224), 200.0)], -1)
    return [np.full((224, 224, 3), 20, dtype=np.uint8), bright.astype(np.uint8)]


def eager(ckpt: str) -> dict:
    import torch
    from PIL import Image
    from transformers import AutoModelForVision2Seq, AutoProcessor

    from bridgelang.policies.openvla.local import OpenVLALocal, openvla_prompt

    processor = AutoProcessor.from_pretrained(ckpt, trust_remote_code=True)
    out = {}
    for attn in ("eager", "sdpa"):  # OpenVLA's own call, as deploy.py makes it
        model = AutoModelForVision2Seq.from_pretrained(ckpt, trust_remote_code=True, torch_dtype=torch.float32,
                                                       attn_implementation=attn)
        model.norm_stats = json.loads((Path(ckpt) / "dataset_statistics.json").read_text())
        actions = []
        try:
            for im in images():
                inputs = processor(openvla_prompt("open the top drawer"), Image.fromarray(im))
                actions.append(model.predict_action(**inputs, unnorm_key="libero_goal_no_noops", do_sample=False))
        except RuntimeError as exc:
            out[f"openvla_{attn}_error"] = str(exc)
        else:
            out[f"openvla_{attn}"] = [a.tolist() for a in actions]
    for attn in ("eager", "sdpa"):
        policy = OpenVLALocal(path=ckpt, attn_implementation=attn, **OPTIONS)
        policy.load()
        out[attn] = [policy.predict(im, "open the top drawer", "libero_goal_no_noops").tolist() for im in images()]
    return out


def load_deploy(third_party: str):
    path = Path(third_party) / "openvla" / "vla-scripts" / "deploy.py"
    spec = importlib.util.spec_from_file_location("openvla_deploy", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def prompts(third_party: str) -> dict:
    from bridgelang.policies.openvla.local import openvla_prompt

    deploy = load_deploy(third_party)
    out = {}
    for path in ("/ckpts/openvla-7b-finetuned-libero-goal", "/ckpts/openvla-v01-7b"):
        out[path] = {"deploy": deploy.get_openvla_prompt("Open the Top Drawer", path),
                     "ours": openvla_prompt("Open the Top Drawer", path)}
    return out


def serve_deploy(third_party: str, ckpt: str, port: str) -> None:
    deploy = load_deploy(third_party)
    deploy.OpenVLAServer.__init__.__defaults__ = ("sdpa",)  # the one change: flash_attention_2 -> sdpa
    sys.argv = ["deploy.py", "--openvla_path", ckpt, "--host", "127.0.0.1", "--port", port]
    deploy.deploy()


if __name__ == "__main__":
    command, *args = sys.argv[1:]
    if command == "deploy":
        serve_deploy(*args)
    else:
        print(json.dumps({"episode": episode, "eager": eager, "prompts": prompts}[command](*args), default=str))
