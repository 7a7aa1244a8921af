"""The planner's strict templated prompt, shared by every planner backend, the dataset
builder and the trainer: one object, so all of them ask for exactly the same thing.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

SYSTEM = (
    "You are a robot task planner. Look at the image and the task. Answer with exactly three "
    "fields and nothing else: <objects> ... </objects> <relations> ... </relations> "
    "<subgoals> ... </subgoals>. Objects are name:attribute:count, relations are "
    "object:relation:object, subgoals are numbered 1:verb arguments. Use lower-case words and "
    "underscores inside names. Do not write any free-form prose, explanation or markdown."
)
EXAMPLE = (
    "<objects> black_bowl:black:1 plate:gray:1 ramekin:gray:1 </objects> "
    "<relations> black_bowl:near:plate black_bowl:near:ramekin </relations> "
    "<subgoals> 1:grasp black_bowl 2:place black_bowl on plate </subgoals>"
)
USER = "Task: {task}\nFormat example:\n{example}\nAnswer:"


@dataclass(frozen=True)
class PlannerPrompt:
    system: str = SYSTEM
    example: str = EXAMPLE
    user: str = USER

    def __post_init__(self):
        if "{task}" not in self.user:
            raise ValueError("the user template must contain {task}")

    def user_text(self, task: str) -> str:
        if not task.strip():
            raise ValueError("the task is empty")
        return self.user.format(task=task.strip(), example=self.example)

    def messages(self, task: str, with_image: bool = True) -> list[dict]:
        """Chat messages in the transformers / OpenAI content-list form."""
        content = ([{"type": "image"}] if with_image else []) + [{"type": "text", "text": self.user_text(task)}]
        return [{"role": "system", "content": [{"type": "text", "text": self.system}]},
                {"role": "user", "content": content}]

    @property
    def digest(self) -> str:
        """Part of a planner's config hash: change the prompt, and cached plans are stale."""
        return hashlib.sha256("\x00".join((self.system, self.example, self.user)).encode()).hexdigest()[:16]


DEFAULT_PROMPT = PlannerPrompt()
