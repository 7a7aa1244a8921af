"""Repository-wide pytest set-up.

Runs before numpy or MuJoCo are imported: one BLAS/OpenMP/llvmpipe thread per process (two
unpinned workers on two cores run slower than one) and headless EGL rendering.
"""

from bridgelang.envs import runtime

runtime.pin_threads()
runtime.headless()

OPT_IN = {"weights": "needs real model weights", "gpu": "needs a GPU",
          "slow": "plays every LIBERO-PRO perturbation suite (minutes)"}


def pytest_addoption(parser):
    for marker, why in OPT_IN.items():
        parser.addoption(f"--run-{marker}", action="store_true", help=f"run tests marked {marker} ({why})")


def pytest_collection_modifyitems(config, items):
    import pytest

    for item in items:
        for marker, why in OPT_IN.items():
            if marker in item.keywords and not config.getoption(f"--run-{marker}"):
                item.add_marker(pytest.mark.skip(reason=f"{why}: opt in with --run-{marker}"))
