"""Methods as schedules: the exact sequence of phases (kind, task, visit, steps) a config runs.

Phase kinds (run by `phases.Trainer`):
- progress: A2C of a fresh active column on the task (laterals on once the KB holds a compress);
- compress: distil the active column into the KB (KL + value regression + online EWC);
- fisher:   the KB acts for `steps` samples; per-sample Fisher, online update, anchor <- KB;
- evaluate: the active column and the KB on every task of the run, `steps` agent steps each.

A new method is a function here returning its list of phases, registered in SCHEDULES.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Phase:
    kind: str  # progress | compress | fisher | evaluate
    task: str
    visit: int  # 0-based visit of the task
    steps: int  # env steps (progress and compress round up to whole rollouts); samples (fisher); agent steps per task (evaluate)


def a2c_schedule(cfg) -> list[Phase]:
    """Plain A2C: a fresh active column learns each task in turn, on every visit; no KB, no laterals."""
    return [Phase("progress", task, visit, cfg.num_env_steps_progress) for visit in range(cfg.num_visits) for task in cfg.tasks]


def task_visit(cfg, task: str, visit: int) -> list[Phase]:
    """One task visit of Progress & Compress (paper Algorithm 2), then the end-of-visit evaluation."""
    return [
        Phase("progress", task, visit, cfg.num_env_steps_progress),
        Phase("compress", task, visit, cfg.num_env_steps_compress),
        Phase("fisher", task, visit, cfg.num_steps_fisher * cfg.batch_size_fisher),
        Phase("evaluate", task, visit, cfg.eval_steps),
    ]


def progress_compress_schedule(cfg) -> list[Phase]:
    """Progress & Compress (Schwarz et al. 2018): every task in order, num_visits times."""
    return [p for visit in range(cfg.num_visits) for task in cfg.tasks for p in task_visit(cfg, task, visit)]


SCHEDULES = {"a2c": a2c_schedule, "progress-compress": progress_compress_schedule}


def schedule(cfg) -> list[Phase]:
    return SCHEDULES[cfg.method](cfg)
