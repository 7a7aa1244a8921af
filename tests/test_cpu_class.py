"""The CPU's instruction-set class: read from /proc/cpuinfo, recorded in the versions without
entering the config hash, and what the gate and ``bridgelang compare`` say of a paired episode
on another trajectory (another CPU class, or an unknown one, against the same class: a real
change). Synthetic runs, no MuJoCo."""

import json
from pathlib import Path

import pytest

from bridgelang.analysis import baselines as bl
from bridgelang.analysis.gate import gate_run, save_gate
from bridgelang.analysis.retrace import retraced
from bridgelang.cli import main
from bridgelang.core import cpu
from bridgelang.core import record as record_module
from bridgelang.core.record import CPU_CLASS, EpisodeRecord, versions
from bridgelang.runner.config import RunConfig
from tests.factories import write_run

ROOT = Path(__file__).resolve().parents[1]
AVX512_INTEL = """processor\t: 0
vendor_id\t: GenuineIntel
model name\t: Intel(R) Xeon(R) Platinum 8480+
flags\t\t: fpu sse sse2 ssse3 fma sse4_1 sse4_2 avx avx2 avx512f avx512dq avx512bw avx512vl amx_tile

processor\t: 1
vendor_id\t: GenuineIntel
flags\t\t: fpu sse sse2
"""
AVX2_AMD = "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC\nflags\t\t: sse sse2 fma avx avx2\n"
ARM_SVE = "processor\t: 0\nFeatures\t: fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics sve\nCPU implementer\t: 0x41\n"


@pytest.mark.parametrize("text, machine, expected", [
    (AVX512_INTEL, "x86_64", "x86-64-avx512-intel"),  # the first processor's flags decide
    (AVX2_AMD, "x86_64", "x86-64-avx2-amd"),
    (AVX2_AMD.replace(" fma", ""), "x86_64", "x86-64-avx-amd"),  # avx2 without fma rounds like plain avx
    ("vendor_id : HygonGenuine\nflags : sse sse2 sse4_2\n", "x86_64", "x86-64-sse-hygongenuine"),
    ("flags : sse sse2 avx\n", "x86_64", "x86-64-avx"),  # no vendor_id line
    (ARM_SVE, "aarch64", "aarch64-sve"),
    (ARM_SVE.replace(" sve", ""), "aarch64", "aarch64"),
    (None, "arm64", "arm64"),  # no /proc/cpuinfo (macOS): the architecture alone
    (None, "", "unknown"),
])
def test_the_cpu_class_is_read_from_cpuinfo_flags_and_vendor(text, machine, expected):
    assert cpu.cpu_class_of(text, machine) == expected


def test_the_versions_name_the_cpu_class_and_the_config_hash_ignores_it(monkeypatch):
    assert versions()[CPU_CLASS] == cpu.cpu_class() != ""
    before = RunConfig().hash
    monkeypatch.setattr(record_module, "cpu_class", lambda: "x86-64-sse-test")
    record_module._versions.cache_clear()
    try:
        assert versions()[CPU_CLASS] == "x86-64-sse-test"
        assert RunConfig().hash == before and CPU_CLASS not in json.dumps(RunConfig().identity())
    finally:
        monkeypatch.undo()
        record_module._versions.cache_clear()
    assert versions()[CPU_CLASS] == cpu.cpu_class()


def usual(t, i, mode):
    return t != 3


def hashed_run(root: Path, run_id: str, cpu_class: str | None, changed=frozenset(), outcome=usual) -> Path:
    """A recorded run whose every episode has a trajectory hash (another for the case ids in
    ``changed``) and ``cpu_class`` in run.json's and every record's versions (None: recorded
    before the class existed)."""
    run = write_run(root, run_id, outcome)
    recorded = {CPU_CLASS: cpu_class} if cpu_class else {}
    meta = json.loads((run / "run.json").read_text())
    (run / "run.json").write_text(json.dumps({**meta, "versions": recorded}))
    records = [EpisodeRecord.from_dict(json.loads(line)) for line in (run / "episodes.jsonl").read_text().splitlines()]
    lines = []
    for r in records:
        r.trajectory_hash = ("other-" if r.case_id in changed else "") + f"hash-{r.case_id}"
        r.versions = recorded
        lines.append(r.to_json())
    (run / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    return run


CHANGED = frozenset({"libero_goal-t00-i01-s7-none", "libero_goal-t05-i02-s7-cleaned"})


def test_the_gate_says_other_cpu_class_for_a_baseline_of_another_class(tmp_path):
    baselines = tmp_path / "baselines"
    gate_run(hashed_run(tmp_path, "base", "x86-64-avx512-intel"), baselines)  # writes the baseline
    result = gate_run(hashed_run(tmp_path, "here", "x86-64-avx2-amd", CHANGED), baselines)
    lines = result.lines()
    assert not result.failed and lines[-1] == "gate: passed"
    (note,) = [line for line in lines if "another trajectory" in line]
    assert note == ("note: another trajectory, other CPU class (baseline x86-64-avx512-intel, run x86-64-avx2-amd): "
                    "2 paired episodes kept their outcome on another trajectory, as expected across CPU classes: "
                    "libero_goal-t00-i01-s7-none, libero_goal-t05-i02-s7-cleaned")
    doc = json.loads(save_gate(result, tmp_path / "here").read_text())
    assert doc["retraced"] == sorted(CHANGED)
    assert doc["retraced_by_cpu_class"] == [{"reference_cpu_class": "x86-64-avx512-intel",
                                             "other_cpu_class": "x86-64-avx2-amd", "same_cpu_class": False,
                                             "cases": sorted(CHANGED)}]


def test_the_gate_says_same_cpu_class_for_a_real_change_and_unknown_for_an_old_baseline(tmp_path):
    baselines = tmp_path / "baselines"
    gate_run(hashed_run(tmp_path, "base", "x86-64-avx2-amd"), baselines)
    same = gate_run(hashed_run(tmp_path, "same", "x86-64-avx2-amd", CHANGED), baselines).lines()
    (line,) = [x for x in same if "another trajectory" in x]
    assert line.startswith("another trajectory, same CPU class (x86-64-avx2-amd): 2 paired episodes kept their "
                           "outcome on another trajectory, a real change in what was played: ")
    assert line.endswith("(not gated)") and "other CPU class" not in "\n".join(same)
    # a flip is a flip, not "another trajectory": it is listed once, as flipped
    flip = gate_run(hashed_run(tmp_path, "flip", "x86-64-avx2-amd", {"libero_goal-t00-i01-s7-none"},
                               outcome=lambda t, i, m: usual(t, i, m) and (t, i, m) != (0, 1, "none")), baselines)
    assert flip.flipped == ["libero_goal t00 i01 s7 [none] success->failure"] and not flip.retraced

    old = tmp_path / "old-baselines"
    gate_run(hashed_run(tmp_path, "old", None), old)  # written before runs recorded their CPU class
    assert CPU_CLASS not in json.loads(next((old / "recorded").glob("*.json")).read_text())["source"]["versions"]
    lines = gate_run(hashed_run(tmp_path, "new", "x86-64-avx2-amd", CHANGED), old).lines()
    (line,) = [x for x in lines if "another trajectory" in x]
    assert line.startswith("note: another trajectory, other CPU class (baseline CPU class unknown, run x86-64-avx2-amd)")


def test_a_committed_baseline_has_no_cpu_class_and_reads_as_unknown():
    # recorded before the class was (2026-12-15); the scripted none baselines were written again since
    path = ROOT / "baselines" / "recorded" / "scripted__scene__none+cleaned__libero_goal__bdb541f7d602.json"
    base = bl.baseline_records(bl.read_baseline(path))
    assert all(CPU_CLASS not in r.versions for r in base) and base[0].versions.get("mujoco")
    run = [EpisodeRecord.from_dict({**r.to_dict(), "trajectory_hash": "another", "versions": {CPU_CLASS: "x86-64-avx2-amd"}})
           for r in base[:3]]
    (group,) = retraced(base, run)
    assert group.reference_class is None and not group.same_cpu_class and len(group.case_ids) == 3
    assert "(baseline CPU class unknown, run x86-64-avx2-amd)" in group.text()


def test_compare_says_which_pairs_are_on_another_trajectory_and_of_which_cpu_classes(tmp_path, capsys):
    hashed_run(tmp_path, "ref", "x86-64-avx512-intel")
    hashed_run(tmp_path, "mixed", "x86-64-avx2-amd", CHANGED)
    assert main(["compare", str(tmp_path / "ref"), str(tmp_path / "mixed")]) == 0
    out = capsys.readouterr().out
    assert "identical trajectories 198/200" in out
    assert ("another trajectory, other CPU class (reference x86-64-avx512-intel, other x86-64-avx2-amd): 2 paired "
            "episodes kept their outcome on another trajectory, as expected across CPU classes") in out
    hashed_run(tmp_path, "same", "x86-64-avx512-intel", CHANGED)
    assert main(["compare", str(tmp_path / "ref"), str(tmp_path / "same")]) == 0
    out = capsys.readouterr().out
    assert ("another trajectory, same CPU class (x86-64-avx512-intel): 2 paired episodes kept their outcome on "
            "another trajectory, a real change in what was played") in out and "other CPU class" not in out


# -- the BLAS kernels follow the class, not the CPU model (envs.runtime.pin_blas_kernel) --------

def test_each_x86_level_names_an_openblas_kernel_set_and_other_classes_none():
    from bridgelang.core.cpu import blas_kernel_for

    assert blas_kernel_for("x86-64-avx512-amd") == blas_kernel_for("x86-64-avx512-intel") == "SkylakeX"
    assert blas_kernel_for("x86-64-avx2-amd") == "Haswell"
    assert [blas_kernel_for(c) for c in ("x86-64-sse", "aarch64-sve", "arm64", cpu.UNKNOWN)] == [None] * 4


def test_the_class_names_blas_kernels_the_environment_chose_other_than_its_own(monkeypatch):
    assert cpu.with_blas_kernel("x86-64-avx512-amd", None) == "x86-64-avx512-amd"
    assert cpu.with_blas_kernel("x86-64-avx512-amd", "skylakex") == "x86-64-avx512-amd"
    assert cpu.with_blas_kernel("x86-64-avx512-amd", "Haswell") == "x86-64-avx512-amd+openblas-haswell"
    assert cpu.with_blas_kernel("aarch64", "NEOVERSEN1") == "aarch64+openblas-neoversen1"
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Prescott")
    assert cpu.cpu_class() == cpu.machine_class() + "+openblas-prescott"
    monkeypatch.delenv("OPENBLAS_CORETYPE")
    assert cpu.cpu_class() == cpu.machine_class()


def _loaded_kernel(env: dict, code: str) -> str:
    import os
    import subprocess
    import sys

    inherited = {k: v for k, v in os.environ.items() if k != cpu.BLAS_KERNEL_VAR}  # this machine's sets one
    env = {**inherited, **env}
    probe = code + "\nimport numpy, threadpoolctl\n" \
        "print([i['architecture'] for i in threadpoolctl.threadpool_info() if i['internal_api'] == 'openblas'][0])"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout.strip()


def test_numpy_loaded_after_the_pin_runs_the_class_s_kernels_and_a_user_s_choice_is_kept():
    """A fresh process, as a bench worker or the CLI starts: numpy's OpenBLAS, loaded after
    ``pin_threads``, reports the class's kernel set (left to itself OpenBLAS picks by CPU model)."""
    from bridgelang.core.cpu import blas_kernel_for

    expected = blas_kernel_for(cpu.machine_class())
    pinned = _loaded_kernel({}, "from bridgelang.envs import runtime; runtime.pin_threads()")
    via_cli = _loaded_kernel({}, "import bridgelang.cli")
    if expected is None:  # a class left to OpenBLAS: the pin must not have named a kernel
        assert pinned == _loaded_kernel({}, "") and via_cli == pinned
    else:
        assert pinned == via_cli == expected
    assert _loaded_kernel({"OPENBLAS_CORETYPE": "Haswell"}, "from bridgelang.envs import runtime; runtime.pin_threads()") \
        == "Haswell"
