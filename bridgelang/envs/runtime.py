"""Process set-up that must happen before MuJoCo, robosuite or numpy's BLAS are loaded.

- headless rendering by default (``MUJOCO_GL=egl`` works on Mesa's llvmpipe);
- one thread per worker: two unpinned processes on two cores run slower than one;
- numpy's OpenBLAS kernels chosen by the CPU class (``pin_blas_kernel``), not by the CPU model;
- robosuite's "No private macro file found!" noise: we write the private macro file it asks
  for (a copy of its defaults), which is exactly what its own setup script does.
"""

from __future__ import annotations

import importlib.util
import os
import shutil

from bridgelang.core.cpu import BLAS_KERNEL_VAR, blas_kernel_for, machine_class

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "LP_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def pin_blas_kernel() -> None:
    """Before numpy loads (OpenBLAS reads the variable once): the class's kernel set, so that two
    machines of one class round alike. Left to itself OpenBLAS picks by CPU model; a set the
    environment already names is kept, and the records' CPU class names it
    (``core.cpu.cpu_class``): on this project's machine the environment named Haswell's AVX2
    kernels on an AVX-512 CPU, and every trajectory differed from the baselines'."""
    kernel = blas_kernel_for(machine_class())
    if kernel is not None:
        os.environ.setdefault(BLAS_KERNEL_VAR, kernel)


def pin_threads() -> None:
    """One thread per process, and the BLAS kernels of the CPU class: what numpy's BLAS must be
    told before it loads."""
    for var in THREAD_VARS:
        os.environ.setdefault(var, "1")
    pin_blas_kernel()


def headless() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])


def ensure_robosuite_macros() -> None:
    spec = importlib.util.find_spec("robosuite")
    if spec is None or not spec.submodule_search_locations:
        return
    root = list(spec.submodule_search_locations)[0]
    private = os.path.join(root, "macros_private.py")
    if not os.path.exists(private):
        try:
            shutil.copyfile(os.path.join(root, "macros.py"), private)
        except OSError:  # read-only site-packages: the warning stays, nothing breaks
            pass


def prepare() -> None:
    pin_threads()
    headless()
    ensure_robosuite_macros()


def pin_to_core(index: int) -> None:
    """Pin this process to the ``index``-th (modulo) of the cores it may use: two unpinned
    simulator processes on two cores run slower than one (the scheduler moves them and they
    share caches). Used by the bench's xdist workers and the collectors' process pools."""
    if not hasattr(os, "sched_setaffinity"):
        return
    cores = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cores[index % len(cores)]})


def xdist_worker_index(worker: str) -> int | None:
    """``gw3`` -> 3; None outside an xdist worker."""
    return int(worker[2:]) if worker.startswith("gw") and worker[2:].isdigit() else None
