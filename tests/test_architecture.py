"""The package's shape, read from its imports (tests/architecture.py): the ground floor, the
layers, no cycles, no import hidden in a function to dodge one, and a light command line."""

import subprocess
import sys

from tests import architecture as arch

ABOVE_CORE = ("envs", "text", "planners", "policies", "runner", "analysis", "grounding", "demos", "cot", "serve", "cli",
              "registry", "options", "extras")


def test_core_imports_nothing_above_it_and_the_package_graph_has_no_cycle():
    found, _ = arch.imports()
    graph = arch.package_graph(found)
    print("package import graph (each package -> what it imports):\n" + arch.graph_text(graph))
    assert not graph["core"] & set(ABOVE_CORE), f"core imports {sorted(graph['core'] & set(ABOVE_CORE))}"
    assert arch.cycles(graph) == []
    assert arch.layer_violations(graph) == []


def test_no_module_level_cycle():
    found, _ = arch.imports()
    assert arch.cycles(arch.module_graph(found)) == []


def test_an_import_inside_a_function_is_there_only_to_keep_a_heavy_package_out():
    found, third = arch.imports()
    assert arch.needless_inner_imports(found, third) == []


def test_the_checks_see_what_they_look_for():
    """The graph code on a made-up graph: a cycle is found, a layer inversion is named."""
    assert arch.cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert arch.layer_violations({"core": {"runner"}, "runner": {"core"}}) == ["core -> runner"]
    found, third = arch.imports()
    weight = arch.heavy(found, third)
    assert "torch" in weight["bridgelang.policies.learned.model"] and "scipy" in weight["bridgelang.analysis.stats"]
    assert weight["bridgelang.core.record"] == set()


def test_the_command_line_imports_no_heavy_package():
    code = ("import sys, bridgelang.cli; heavy = ('torch', 'transformers', 'scipy', 'statsmodels', 'mujoco', 'robosuite', "
            "'fastapi', 'openai', 'matplotlib', 'pandas'); print([m for m in heavy if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stdout + out.stderr
