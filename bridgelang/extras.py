"""Optional packages, imported where a backend needs them, with the install that brings them.

The core of the harness runs on numpy, scipy and the simulator; a planner through
transformers, the OpenAI client, LoRA training and the VLA clients each need an extra
(``pip install -e '.[hf]'``). ``require`` imports one and, when it is missing, says which
extra to install instead of a bare ``ModuleNotFoundError``.
"""

from __future__ import annotations

import importlib


class MissingExtraError(ImportError):
    """A backend's packages are not installed; the message says which pip install fixes it."""


def require(module: str, extra: str = "hf"):
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(
            f"the {extra} backend needs {module!r} ({exc}); install it with: pip install -e '.[{extra}]'"
        ) from exc
