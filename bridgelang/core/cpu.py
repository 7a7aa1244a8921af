"""The CPU's instruction-set class: what decides whether an episode replays bit for bit.

MuJoCo, numpy and torch choose their floating-point kernels by what the CPU offers (AVX-512,
AVX2 with fused multiply-add, ...), and wider vectors and fused multiply-adds round otherwise,
so a trajectory hash is reproduced only on a CPU of the same class (measured:
docs/results/2026-12-17-cross-cpu-replay.md). The class is read from ``/proc/cpuinfo``:

- x86-64: the first ``flags`` line gives the level, ``avx512`` (avx512f), ``avx2`` (avx2 and
  fma), ``avx`` or ``sse``; ``vendor_id`` adds the vendor (``intel``, ``amd``, else its id in
  lower case), since math libraries (MKL, OpenBLAS) pick kernels by vendor too:
  ``x86-64-avx512-intel``, ``x86-64-avx2-amd``;
- aarch64: the first ``Features`` line: ``aarch64-sve`` (sve) or ``aarch64``;
- a machine without ``/proc/cpuinfo`` (macOS, Windows): its architecture's name alone, e.g.
  ``arm64``, and ``unknown`` when even that is empty.

Within a class numpy's OpenBLAS picks kernels by CPU model, or those ``OPENBLAS_CORETYPE``
names; ``envs.runtime`` names the class's own (``BLAS_KERNELS``) before numpy loads, so one class
runs one set. Where the environment already names another set, the class says so:
``x86-64-avx512-amd+openblas-haswell`` (measured: docs/results/2026-12-25-kept-reset-default.md).
"""

from __future__ import annotations

import functools
import os
import platform
from pathlib import Path

CPUINFO = Path("/proc/cpuinfo")
UNKNOWN = "CPU class unknown"  # how a run or baseline recorded before the class existed is shown
VENDORS = {"GenuineIntel": "intel", "AuthenticAMD": "amd"}
X86 = ("x86_64", "amd64", "x86-64", "i386", "i686")
ARM = ("aarch64", "arm64")
# OpenBLAS's names of the kernel sets an x86-64 level runs (the ones it picks itself on the CPUs
# the committed baselines were recorded on); a level not listed is left to OpenBLAS.
BLAS_KERNELS = {"avx512": "SkylakeX", "avx2": "Haswell"}
BLAS_KERNEL_VAR = "OPENBLAS_CORETYPE"


def cpu_class_of(cpuinfo: str | None, machine: str) -> str:
    """The class of a CPU from its ``/proc/cpuinfo`` text (None: not readable) and
    ``platform.machine()``."""
    machine = (machine or "").lower()
    if cpuinfo is None:
        return machine or "unknown"
    fields = _first_fields(cpuinfo)
    if machine in X86 or "flags" in fields:
        return _x86_class(set(fields.get("flags", "").split()), fields.get("vendor_id", ""))
    if machine in ARM or "Features" in fields:
        return "aarch64-sve" if "sve" in fields.get("Features", "").split() else "aarch64"
    return machine or "unknown"


def _first_fields(text: str) -> dict[str, str]:
    """Each ``key : value`` of the text, the first processor's value where it repeats."""
    out = {}
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if sep:
            out.setdefault(key.strip(), value.strip())
    return out


def _x86_class(flags: set[str], vendor_id: str) -> str:
    if "avx512f" in flags:
        level = "avx512"
    elif {"avx2", "fma"} <= flags:
        level = "avx2"
    elif "avx" in flags:
        level = "avx"
    else:
        level = "sse"
    vendor = VENDORS.get(vendor_id, vendor_id.lower())
    return f"x86-64-{level}" + (f"-{vendor}" if vendor else "")


def blas_kernel_for(cpu: str) -> str | None:
    """The OpenBLAS kernel set a machine class runs: ``x86-64-avx512-amd`` -> SkylakeX."""
    parts = cpu.split("-")
    return BLAS_KERNELS.get(parts[2]) if len(parts) >= 3 and parts[:2] == ["x86", "64"] else None


def with_blas_kernel(machine_class: str, chosen: str | None) -> str:
    """The class, marked when ``OPENBLAS_CORETYPE`` names kernels other than the class's own."""
    if not chosen or chosen.lower() == (blas_kernel_for(machine_class) or "").lower():
        return machine_class
    return f"{machine_class}+openblas-{chosen.lower()}"


@functools.cache
def machine_class() -> str:
    """This machine's instruction-set class (read once)."""
    try:
        text = CPUINFO.read_text(errors="replace")
    except OSError:
        text = None
    return cpu_class_of(text, platform.machine())


def cpu_class() -> str:
    """The class a record names: the machine's, and the BLAS kernels where they are not its own."""
    return with_blas_kernel(machine_class(), os.environ.get(BLAS_KERNEL_VAR))


def shown(value: str | None) -> str:
    """A recorded class as printed: a missing one is ``CPU class unknown``."""
    return value or UNKNOWN
