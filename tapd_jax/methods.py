"""Methods as schedules: the exact sequence of phases (kind, task, visit, env steps) a config runs.

A new method is a new function here returning its list of phases, and a branch in `schedule`.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Phase:
    kind: str  # "progress"
    task: str
    visit: int  # 0-based visit of the task
    steps: int  # env steps (rounded up to whole rollouts when run)


def a2c_schedule(cfg) -> list[Phase]:
    """Plain A2C: a fresh active column learns each task in turn, on every visit; no KB, no laterals."""
    return [
        Phase("progress", task, visit, cfg.num_env_steps_progress)
        for visit in range(cfg.num_visits)
        for task in cfg.tasks
    ]


SCHEDULES = {"a2c": a2c_schedule}


def schedule(cfg) -> list[Phase]:
    return SCHEDULES[cfg.method](cfg)
