"""``bridgelang serve-planner`` with a stand-in planner, for ``server_load.py``.

    python benchmarks/standin_planner_server.py [serve-planner options, e.g. --port 8000 --max-queue 64]

The real command (its parser, ``serve/planner.py``, uvicorn), with ``--planner standin-plan``
registered in this process: a planner that is not a model. It writes the same three-part plan
for every request, with the task in its subgoal, after sleeping ``latency_ms`` (standing for a
model's generation), so a load test measures the server, not a model on a 2-core machine.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bridgelang.options import coerce, option  # noqa: E402
from bridgelang.planners import PLANNERS, PlannerInfo  # noqa: E402
from bridgelang.planners.result import result_from_text  # noqa: E402

NAME = "standin-plan"


@dataclass(frozen=True)
class StandinPlanOptions:
    latency_ms: float = option(0.0, help="sleep per plan, standing for a model's generation")

    def __post_init__(self):
        if self.latency_ms < 0:
            raise ValueError(f"latency_ms must be >= 0, got {self.latency_ms}")


class StandinPlanPlanner:
    info = PlannerInfo(NAME, "stand-in", needs_image=True,
                       description="a fixed plan with the task as its subgoal; a stand-in for load tests, not a model")
    config_hash = NAME
    Options = StandinPlanOptions

    def __init__(self, **options):
        self.options = coerce(StandinPlanOptions, options, f"planner {NAME!r}")

    def plan(self, image, task: str, scene=None):
        start = time.perf_counter()
        time.sleep(self.options.latency_ms / 1000.0)
        text = (f"<objects> black_bowl:black:1 plate:gray:1 </objects> <relations> black_bowl:near:plate </relations> "
                f"<subgoals> 1:{task} </subgoals>")
        return result_from_text(text, planner_id=NAME, config_hash=NAME, latency_s=time.perf_counter() - start)


def main(argv: list[str]) -> int:
    from bridgelang.cli import main as bridgelang

    PLANNERS.register(NAME, StandinPlanPlanner)
    return bridgelang(["serve-planner", "--planner", NAME, "--model-name", NAME, *argv])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
