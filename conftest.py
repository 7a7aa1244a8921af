"""Repository-wide pytest set-up.

Runs before numpy or MuJoCo are imported: one BLAS/OpenMP/llvmpipe thread per process (two
unpinned workers on two cores run slower than one) and headless EGL rendering.
"""

import os
from pathlib import Path

import pytest

from bridgelang.envs import runtime

runtime.pin_threads()
runtime.headless()

OPT_IN = {"weights": "needs real model weights", "gpu": "needs a GPU",
          "slow": "plays every LIBERO-PRO perturbation suite (minutes)",
          "browser": "renders reports in headless Chromium (`make test-browser`, which CI runs)"}


THIRD_PARTY_ENV = "BRIDGELANG_THIRD_PARTY"


def pytest_addoption(parser):
    for marker, why in OPT_IN.items():
        parser.addoption(f"--run-{marker}", action="store_true", help=f"run tests marked {marker} ({why})")
    parser.addoption("--third-party", default=None, metavar="DIR",
                     help=f"other projects' own code (openpi/, openvla/) for the tests marked third_party "
                          f"(default: ${THIRD_PARTY_ENV}; .ci/run sets it)")


def third_party_dir(config):
    return config.getoption("--third-party") or os.environ.get(THIRD_PARTY_ENV) or None


SELECTED_BY_M = {"browser"}  # `-m browser` opts in too (`make test-browser`): then a missing Chromium fails the test


def opted_in(config, marker: str) -> bool:
    expr = config.getoption("-m") or ""
    chosen = marker in SELECTED_BY_M and marker in expr.split() and f"not {marker}" not in expr
    return bool(config.getoption(f"--run-{marker}") or chosen)


def pytest_collection_modifyitems(config, items):
    for item in items:
        for marker, why in OPT_IN.items():
            if marker in item.keywords and not opted_in(config, marker):
                item.add_marker(pytest.mark.skip(reason=f"{why}: opt in with --run-{marker}"))
        if "third_party" in item.keywords and not third_party_dir(config):
            why = f"needs other projects' own code: --third-party DIR or ${THIRD_PARTY_ENV}"
            item.add_marker(pytest.mark.skip(reason=why))


def pytest_configure(config):
    where = third_party_dir(config)
    if where and not Path(where).is_dir():
        raise SystemExit(f"--third-party / ${THIRD_PARTY_ENV} is {where!r}, which is not a folder")



@pytest.fixture(scope="session")
def third_party(request) -> Path:
    """The folder of other projects' unmodified code (``openpi/``, ``openvla/``)."""
    return Path(third_party_dir(request.config)).resolve()
