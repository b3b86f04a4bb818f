"""The methods: one registry (`METHODS`) of everything in which the methods differ.

Each method is a schedule, the exact sequence of phases (kind, task, visit, steps) a config runs,
and a few declarations the rest of the code reads instead of the method's name: its sweep
variants, the network that keeps old tasks, the config keys its report label shows. The phase
kinds a schedule emits (each kind has one learner, `training.phases.PHASE_KINDS`):
- progress:        A2C of a fresh active column on the task (laterals on once the KB holds a
                   compress);
- progress_ewc:    A2C of the one network (the agent's `network`; results.csv's `kb`) under
                   online EWC (the Online EWC baseline);
- progress_column: A2C of the task's own column, reading the earlier ones (Progressive Nets);
- progress_l2:     A2C of the one network pulled toward its initial weights (L2-init);
- explore:         A2C of the active column on the intrinsic reward only (task-agnostic phase);
- compress:        distil the active column into the KB (KL + value regression + online EWC);
- fisher:          the KB acts for `steps` samples; per-sample Fisher, online update, anchor <- KB;
- evaluate:        the phase's `networks` on every task of the run, `steps` agent steps each.
Phases of the task-agnostic phase carry agnostic=True (their compress distils an exploratory
policy, their Fisher uses intrinsic advantages); their `visit` is the index of the draw. The first
phase after them carries after_agnostic=True.

A new method is a schedule function here, one `Method` in METHODS and its name in
`experiment.config.METHOD_NAMES` (the config validates a run's method before this module reads it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from tapd_jax.envs.meta import TaskSampler
from tapd_jax.experiment.config import AGNOSTIC_METHOD, METHOD_NAMES, Config


@dataclasses.dataclass(frozen=True)
class Phase:
    kind: str  # a key of phases.PHASE_KINDS
    task: str
    visit: int  # 0-based visit of the task
    # env steps (rounded up to whole rollouts); samples (fisher); agent steps per task (evaluate)
    steps: int
    agnostic: bool = False  # part of the task-agnostic phase
    networks: str = ""  # evaluate: "+"-separated networks: active (with its laterals), kb, column
    after_agnostic: bool = False  # the first phase after the task-agnostic phase

    def to_dict(self) -> dict:
        """The phase as a checkpoint records it (after_agnostic only where set, so that the phases
        of methods without a task-agnostic phase record what checkpoints without the key hold)."""
        out = dataclasses.asdict(self)
        if not self.after_agnostic:
            del out["after_agnostic"]
        return out

    @property
    def label(self) -> str:
        """The name logs use (train_<label>.csv): the kind, every progress kind as progress,
        prefixed agnostic_ inside the task-agnostic phase."""
        name = "progress" if self.kind.startswith("progress") else self.kind
        return f"agnostic_{name}" if self.agnostic else name


def learn_then_evaluate(cfg: Config, kind: str, networks: str) -> list[Phase]:
    """Each visit to each task: a `kind` phase of the task's budget, then the evaluation of
    `networks` on every task (the schedule of every method without a compress or a Fisher)."""
    return [
        p
        for visit in range(cfg.num_visits)
        for task in cfg.tasks
        for p in (
            Phase(kind, task, visit, progress_steps(cfg, task)),
            evaluation(cfg, task, visit, networks),
        )
    ]


def a2c_schedule(cfg: Config) -> list[Phase]:
    """Plain A2C: a fresh active column learns each task in turn, on every visit, and is evaluated
    on every task after it (the from-scratch score of a task at its budget); no KB, no
    laterals."""
    return learn_then_evaluate(cfg, "progress", "active")


def progress_steps(cfg: Config, task: str) -> int:
    """Env steps of each of `task`'s progress phases: its own budget where the config gives one
    (task_env_steps_progress), else num_env_steps_progress."""
    return int(dict(cfg.task_env_steps_progress).get(task, cfg.num_env_steps_progress))


def compress_steps(cfg: Config, task: str) -> int:
    """Env steps of each of `task`'s compress phases: num_env_steps_compress, or with
    compress_as_progress its progress phase's."""
    return progress_steps(cfg, task) if cfg.compress_as_progress else cfg.num_env_steps_compress


def fisher_samples(cfg: Config) -> int:
    return cfg.num_steps_fisher * cfg.batch_size_fisher


def evaluation(cfg: Config, task: str, visit: int, networks: str) -> Phase:
    return Phase("evaluate", task, visit, cfg.eval_steps, networks=networks)


def task_visit(cfg: Config, task: str, visit: int) -> list[Phase]:
    """One task visit of Progress & Compress (paper Algorithm 2), then the end-of-visit
    evaluation."""
    return [
        Phase("progress", task, visit, progress_steps(cfg, task)),
        Phase("compress", task, visit, compress_steps(cfg, task)),
        Phase("fisher", task, visit, fisher_samples(cfg)),
        evaluation(cfg, task, visit, "active+kb"),
    ]


def progress_compress_schedule(cfg: Config) -> list[Phase]:
    """Progress & Compress (Schwarz et al. 2018): every task in order, num_visits times."""
    return [
        p
        for visit in range(cfg.num_visits)
        for task in cfg.tasks
        for p in task_visit(cfg, task, visit)
    ]


def agnostic_draws(cfg: Config) -> list[str]:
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


def tapd_schedule(cfg: Config) -> list[Phase]:
    """TAPD: explore / compress (/ Fisher) per draw (paper eq. alterning), then Progress &
    Compress."""
    agnostic = []
    for draw, game in enumerate(agnostic_draws(cfg)):
        agnostic += [
            Phase("explore", game, draw, cfg.num_env_steps_agnostic, agnostic=True),
            Phase("compress", game, draw, cfg.num_env_steps_agnostic_compress, agnostic=True),
            Phase("fisher", game, draw, fisher_samples(cfg), agnostic=True),
        ]
    first, *rest = progress_compress_schedule(cfg)
    return [*agnostic, dataclasses.replace(first, after_agnostic=True), *rest]


def online_ewc_schedule(cfg: Config) -> list[Phase]:
    """Online EWC (Kirkpatrick et al. 2017, online Fisher of Schwarz et al. 2018): one network,
    never re-initialised, that keeps every task under EWC (evaluated as results.csv's `kb`);
    progress on each task (EWC penalty from the second task on), a Fisher of that network after
    it, then the end-of-visit evaluation."""
    return [
        p
        for visit in range(cfg.num_visits)
        for task in cfg.tasks
        for p in (
            Phase("progress_ewc", task, visit, progress_steps(cfg, task)),
            Phase("fisher", task, visit, fisher_samples(cfg)),
            evaluation(cfg, task, visit, "kb"),
        )
    ]


def finetune_schedule(cfg: Config) -> list[Phase]:
    """Fine-tuning, the lower bound of forgetting: one network (as Online EWC's),
    never re-initialised, trained on each task in turn with no KB, no laterals and no EWC (its
    progress_ewc phases never see a Fisher, so their penalty is never on), evaluated after each
    visit."""
    return learn_then_evaluate(cfg, "progress_ewc", "kb")


def l2_init_schedule(cfg: Config) -> list[Phase]:
    """L2-init (Kumar et al. 2023): finetune's schedule, its one network pulled toward its initial
    weights in every progress phase (progress_l2)."""
    return learn_then_evaluate(cfg, "progress_l2", "kb")


def progressive_nets_schedule(cfg: Config) -> list[Phase]:
    """Progressive Nets (Rusu et al. 2016): a new column on the first visit to each task, the
    task's own column trained again on later visits; no compress, no Fisher."""
    return learn_then_evaluate(cfg, "progress_column", "column")


@dataclasses.dataclass(frozen=True)
class Method:
    """One method of the comparison, as the rest of the code sees it."""

    name: str  # the config's `method`
    schedule: Callable[[Any], list[Phase]]
    # the network that keeps every task, as results.csv names it: "kb" (the KB; Online EWC's and
    # finetune's one network), "active" (Progressive Nets: each task scored by its own column), or
    # "" (none: plain A2C relearns every visit)
    keeper: str
    # the network that learned the task just visited, as results.csv names it
    learner: str = "active"
    # sweep names -> the config keys each sets (default: the method's name, {"method": name})
    variants: dict[str, dict[str, Any]] | None = None
    # config keys the method's runs depend on, shown in a report label where off their defaults
    label_keys: tuple[str, ...] = ()
    agnostic_phase: bool = False  # it runs the task-agnostic phase (the config's agnostic_phase)
    transfer_reference: bool = False  # from scratch: the reference of forward transfer

    def sweep_variants(self) -> dict[str, dict[str, Any]]:
        return self.variants or {self.name: {"method": self.name}}

    def variant_of(self, config: dict[str, Any]) -> str:
        """The sweep name of a run's full config (every key): the variant whose keys it has."""
        for name, keys in self.sweep_variants().items():
            if all(config.get(k) == v for k, v in keys.items()):
                return name
        return self.name


SCALE_OPTIONS = ("intrinsic_reward_norm", "agnostic_kb_value", "value_adaptor_init")
METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method(
            "tapd",
            tapd_schedule,
            keeper="kb",
            variants={f"tapd-v{v}": {"method": "tapd", "variation": v} for v in (1, 2, 3)},
            label_keys=(*SCALE_OPTIONS, "fisher_advantage_norm", "ewc_penalty_gamma"),
            agnostic_phase=True,
        ),
        Method(
            "progress-compress",
            progress_compress_schedule,
            keeper="kb",
            label_keys=("value_adaptor_init", "fisher_advantage_norm", "ewc_penalty_gamma"),
        ),
        Method(
            "online-ewc",
            online_ewc_schedule,
            keeper="kb",
            learner="kb",
            label_keys=("fisher_advantage_norm", "ewc_penalty_gamma"),
        ),
        Method(
            "progressive-nets",
            progressive_nets_schedule,
            keeper="active",
            label_keys=("value_adaptor_init",),
        ),
        Method("finetune", finetune_schedule, keeper="kb", learner="kb"),
        Method(
            "l2-init", l2_init_schedule, keeper="kb", learner="kb", label_keys=("l2_init_coef",)
        ),
        Method("a2c", a2c_schedule, keeper="", transfer_reference=True),
    )
}
# sweep name -> config keys, over every method (TAPD's variations count as methods of a sweep)
SWEEP_METHODS: dict[str, dict[str, Any]] = {
    name: keys for m in METHODS.values() for name, keys in m.sweep_variants().items()
}
if tuple(METHODS) != METHOD_NAMES or [m.name for m in METHODS.values() if m.agnostic_phase] != [
    AGNOSTIC_METHOD
]:
    raise ImportError(
        "experiment.methods implements other methods than experiment.config names "
        f"({tuple(METHODS)} against {METHOD_NAMES}, the agnostic one {AGNOSTIC_METHOD})"
    )


def method_of(cfg: Config) -> Method:
    return METHODS[cfg.method]


def run_tasks(cfg: Config) -> tuple[str, ...]:
    """Every game a run's networks meet: the tasks, and the agnostic games where the method
    runs the task-agnostic phase."""
    agnostic = method_of(cfg).agnostic_phase
    extra = tuple(g for g in cfg.agnostic_tasks if g not in cfg.tasks) if agnostic else ()
    return tuple(cfg.tasks) + extra


def schedule(cfg: Config) -> list[Phase]:
    return method_of(cfg).schedule(cfg)


def schedule_matches(saved: list[dict[str, Any]], phases: list[Phase]) -> bool:
    """A checkpoint's recorded schedule is this code's `phases` (a field it lacks: its default)."""
    current = [p.to_dict() for p in phases]
    return len(saved) == len(current) and all(
        s == {k: c.get(k, False) for k in s} and set(c) <= set(s) | {"after_agnostic"}
        for s, c in zip(saved, current, strict=True)
    )


def phase_env_steps(cfg: Config) -> list[int]:
    """The env steps each phase of the schedule takes: rollout phases (Fisher samples too) rounded
    up to whole rollouts of num_steps x num_processes, evaluations none (their envs are their
    own)."""
    per_update = cfg.num_steps * cfg.num_processes
    return [
        0 if p.kind == "evaluate" else -(-p.steps // per_update) * per_update for p in schedule(cfg)
    ]


def evaluated_networks(cfg: Config) -> tuple[str, ...]:
    """The networks a run's evaluations score (a run without evaluations: its active column)."""
    names = [n for p in schedule(cfg) if p.kind == "evaluate" for n in p.networks.split("+")]
    return tuple(dict.fromkeys(names)) or ("active",)
