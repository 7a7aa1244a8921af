"""A stand-in OpenVLA checkpoint folder built offline: random weights and its own remote code
(``tests/tiny_openvla_code/``), laid out as OpenVLA's released checkpoints are (``config.json``
with an ``auto_map``, the processor's config, ``dataset_statistics.json`` with LIBERO's
``*_no_noops`` keys). Not OpenVLA: it exists so that ``openvla-local`` loads a folder through
transformers' remote-code path, un-normalises, and runs its image self-check, for real.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

CODE = Path(__file__).resolve().parent / "tiny_openvla_code"
KEYS = ("libero_spatial_no_noops", "libero_object_no_noops", "libero_goal_no_noops", "libero_10_no_noops")


def build_checkpoint(out: Path, *, sees_image: bool = True, seed: int = 0) -> Path:
    import importlib

    import torch

    out.mkdir(parents=True, exist_ok=True)
    for f in CODE.glob("*.py"):
        shutil.copy(f, out / f.name)
    pkg = f"standin_vla_build_{abs(hash(str(out)))}"
    spec = importlib.util.spec_from_file_location(pkg, out / "__init__.py", submodule_search_locations=[str(out)])
    (out / "__init__.py").write_text("")
    module = importlib.util.module_from_spec(spec)
    sys.modules[pkg] = module
    config_mod = importlib.import_module(f"{pkg}.configuration_standin_vla")
    model_mod = importlib.import_module(f"{pkg}.modeling_standin_vla")
    torch.manual_seed(seed)
    model = model_mod.StandinVLAForActionPrediction(config_mod.StandinVLAConfig(sees_image=sees_image))
    model.save_pretrained(out, safe_serialization=True)
    (out / "__init__.py").unlink()
    config = json.loads((out / "config.json").read_text())
    config["auto_map"] = {"AutoConfig": "configuration_standin_vla.StandinVLAConfig",
                          "AutoModelForVision2Seq": "modeling_standin_vla.StandinVLAForActionPrediction"}
    config.pop("architectures", None)
    (out / "config.json").write_text(json.dumps(config, indent=1))
    auto = {"auto_map": {"AutoProcessor": "processing_standin_vla.StandinVLAProcessor"},
            "processor_class": "StandinVLAProcessor"}
    (out / "processor_config.json").write_text(json.dumps(auto))
    (out / "preprocessor_config.json").write_text(json.dumps(auto))
    stats = {k: {"action": {"q01": [-0.5 - 0.1 * i] * 7, "q99": [0.5 + 0.1 * i] * 7, "mask": [True] * 6 + [False]}}
             for i, k in enumerate(KEYS)}
    (out / "dataset_statistics.json").write_text(json.dumps(stats))
    return out
