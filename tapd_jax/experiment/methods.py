"""Methods as schedules: the exact sequence of phases (kind, task, visit, steps) a config runs.

Every difference between methods lives here, as the phase kinds a schedule emits (each kind has
one learner, `phases.PHASE_KINDS`):
- progress:        A2C of a fresh active column on the task (laterals on once the KB holds a compress);
- progress_ewc:    A2C of the one network (held as the KB) under online EWC (the Online EWC baseline);
- progress_column: A2C of the task's own column, reading the earlier ones (Progressive Nets);
- explore:         A2C of the active column on the intrinsic reward only (task-agnostic phase);
- compress:        distil the active column into the KB (KL + value regression + online EWC);
- fisher:          the KB acts for `steps` samples; per-sample Fisher, online update, anchor <- KB;
- evaluate:        the phase's `networks` on every task of the run, `steps` agent steps each.
Phases of the task-agnostic phase carry agnostic=True (their compress distils an exploratory
policy, their Fisher uses intrinsic advantages); their `visit` is the index of the draw.

A new method is a function here returning its list of phases, registered in SCHEDULES (and its
name in config.METHODS).
"""

from __future__ import annotations

import dataclasses

from tapd_jax.envs.meta import TaskSampler


@dataclasses.dataclass(frozen=True)
class Phase:
    kind: str  # a key of phases.PHASE_KINDS
    task: str
    visit: int  # 0-based visit of the task
    steps: int  # env steps (rounded up to whole rollouts); samples (fisher); agent steps per task (evaluate)
    agnostic: bool = False  # part of the task-agnostic phase
    networks: str = (
        ""  # evaluate: which networks, "+"-separated: active (with its laterals), kb, column
    )

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @property
    def label(self) -> str:
        """The name logs use (train_<label>.csv): the kind, every progress kind as progress, prefixed
        agnostic_ inside the task-agnostic phase."""
        name = "progress" if self.kind.startswith("progress") else self.kind
        return f"agnostic_{name}" if self.agnostic else name


def a2c_schedule(cfg) -> list[Phase]:
    """Plain A2C: a fresh active column learns each task in turn, on every visit; no KB, no laterals."""
    return [
        Phase("progress", task, visit, cfg.num_env_steps_progress)
        for visit in range(cfg.num_visits)
        for task in cfg.tasks
    ]


def fisher_samples(cfg) -> int:
    return cfg.num_steps_fisher * cfg.batch_size_fisher


def evaluation(cfg, task: str, visit: int, networks: str) -> Phase:
    return Phase("evaluate", task, visit, cfg.eval_steps, networks=networks)


def task_visit(cfg, task: str, visit: int) -> list[Phase]:
    """One task visit of Progress & Compress (paper Algorithm 2), then the end-of-visit evaluation."""
    return [
        Phase("progress", task, visit, cfg.num_env_steps_progress),
        Phase("compress", task, visit, cfg.num_env_steps_compress),
        Phase("fisher", task, visit, fisher_samples(cfg)),
        evaluation(cfg, task, visit, "active+kb"),
    ]


def progress_compress_schedule(cfg) -> list[Phase]:
    """Progress & Compress (Schwarz et al. 2018): every task in order, num_visits times."""
    return [
        p
        for visit in range(cfg.num_visits)
        for task in cfg.tasks
        for p in task_visit(cfg, task, visit)
    ]


def agnostic_draws(cfg) -> list[str]:
    """The games of the task-agnostic phase (paper Section 4.2), reproducible from the seed.

    1: num_samples_drawn uniform draws from agnostic_tasks; 2: num_samples_drawn times the first
    agnostic task; 3: the first agnostic task once.
    """
    if cfg.variation == 1:
        return TaskSampler(tuple(cfg.agnostic_tasks), uniform=True, seed=cfg.seed).draw(
            cfg.num_samples_drawn
        )
    if cfg.variation == 2:
        return [cfg.agnostic_tasks[0]] * cfg.num_samples_drawn
    return [cfg.agnostic_tasks[0]]


def tapd_schedule(cfg) -> list[Phase]:
    """TAPD: explore / compress (/ Fisher) per draw (paper eq. alterning), then Progress & Compress."""
    agnostic = []
    for draw, game in enumerate(agnostic_draws(cfg)):
        agnostic += [
            Phase("explore", game, draw, cfg.num_env_steps_agnostic, agnostic=True),
            Phase("compress", game, draw, cfg.num_env_steps_agnostic_compress, agnostic=True),
            Phase("fisher", game, draw, fisher_samples(cfg), agnostic=True),
        ]
    return agnostic + progress_compress_schedule(cfg)


def online_ewc_schedule(cfg) -> list[Phase]:
    """Online EWC (Kirkpatrick et al. 2017, online Fisher of Schwarz et al. 2018): one network,
    never re-initialised, held where the KB is (the network that keeps every task under EWC);
    progress on each task (EWC penalty from the second task on), a Fisher of that network after
    it, then the end-of-visit evaluation."""
    return [
        p
        for visit in range(cfg.num_visits)
        for task in cfg.tasks
        for p in (
            Phase("progress_ewc", task, visit, cfg.num_env_steps_progress),
            Phase("fisher", task, visit, fisher_samples(cfg)),
            evaluation(cfg, task, visit, "kb"),
        )
    ]


def finetune_schedule(cfg) -> list[Phase]:
    """Fine-tuning, the lower bound of forgetting: one network (held as the KB, as Online EWC's),
    never re-initialised, trained on each task in turn with no KB, no laterals and no EWC (its
    progress_ewc phases never see a Fisher, so their penalty is never on), evaluated after each visit."""
    return [
        p
        for visit in range(cfg.num_visits)
        for task in cfg.tasks
        for p in (
            Phase("progress_ewc", task, visit, cfg.num_env_steps_progress),
            evaluation(cfg, task, visit, "kb"),
        )
    ]


def progressive_nets_schedule(cfg) -> list[Phase]:
    """Progressive Nets (Rusu et al. 2016): a new column on the first visit to each task, the
    task's own column trained again on later visits; no compress, no Fisher."""
    return [
        p
        for visit in range(cfg.num_visits)
        for task in cfg.tasks
        for p in (
            Phase("progress_column", task, visit, cfg.num_env_steps_progress),
            evaluation(cfg, task, visit, "column"),
        )
    ]


SCHEDULES = {
    "a2c": a2c_schedule,
    "progress-compress": progress_compress_schedule,
    "tapd": tapd_schedule,
    "online-ewc": online_ewc_schedule,
    "progressive-nets": progressive_nets_schedule,
    "finetune": finetune_schedule,
}


def run_tasks(cfg) -> tuple[str, ...]:
    """Every game a run's networks meet: the tasks, and the agnostic games for TAPD."""
    extra = (
        tuple(g for g in cfg.agnostic_tasks if g not in cfg.tasks) if cfg.method == "tapd" else ()
    )
    return tuple(cfg.tasks) + extra


def schedule(cfg) -> list[Phase]:
    return SCHEDULES[cfg.method](cfg)


def phase_env_steps(cfg) -> list[int]:
    """The env steps each phase of the schedule takes: rollout phases (Fisher samples too) rounded
    up to whole rollouts of num_steps x num_processes, evaluations none (their envs are their own)."""
    per_update = cfg.num_steps * cfg.num_processes
    return [
        0 if p.kind == "evaluate" else -(-p.steps // per_update) * per_update for p in schedule(cfg)
    ]


def evaluated_networks(cfg) -> tuple[str, ...]:
    """The networks a run's evaluations score (a run without evaluations: its active column)."""
    names = [n for p in schedule(cfg) if p.kind == "evaluate" for n in p.networks.split("+")]
    return tuple(dict.fromkeys(names)) or ("active",)
