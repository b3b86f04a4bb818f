"""The run configuration: one frozen dataclass, filled from configs/*.yaml and the command line.

Every row of the paper's Table "Hyperparameter values" is a field named after it
(num-env-steps-progress -> num_env_steps_progress). The remaining fields are the
choices the paper leaves open (see SPEC.md and docs/fidelity.md).
Validation errors raise `ConfigError` with a one-line message naming the key.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any

import gymnasium
import yaml

from tapd_jax.core import reward_norm
from tapd_jax.core.fisher import FISHER_NORMS, FISHER_TARGETS
from tapd_jax.core.networks import VALUE_ADAPTOR_INITS
from tapd_jax.core.steps.explore import FORWARD_TARGETS
from tapd_jax.envs import games as games_lib
from tapd_jax.experiment import config_values

# the methods' names, in the registry's order: the registry (experiment.methods, which reads this
# config and so sits above it) checks at import that it implements exactly these
METHOD_NAMES = (
    "tapd",
    "progress-compress",
    "online-ewc",
    "progressive-nets",
    "finetune",
    "l2-init",
    "a2c",
)
AGNOSTIC_METHOD = "tapd"  # the method with the task-agnostic phase (agnostic_phase true)
AGNOSTIC_KB_VALUES = ("regress", "none", "reset")
# keys whose value is one of a few names -> those names (validate's one check of them)
CHOICES = {
    "compress_actor": ("kb", "active"),
    "fisher_target": FISHER_TARGETS,
    "fisher_norm": FISHER_NORMS,
    "forward_target": FORWARD_TARGETS,
    "intrinsic_reward_norm": reward_norm.NORMS,
    "agnostic_kb_value": AGNOSTIC_KB_VALUES,
    "value_adaptor_init": VALUE_ADAPTOR_INITS,
    "minatar_source": ("auto", "host"),
}
# keys that run configs had before a report's design got its own file (analysis.design): a saved
# config's are dropped (the reports read them there), a config given with them is refused
MOVED_TO_DESIGN = ("reference_scores", "questions")
# The options that keep the intrinsic reward's scale out of the task-agnostic phase's products,
# at the paper's settings: `--paper-literal` (also what a run config without these keys means).
# Their defaults are measured choices (docs/notebook.md, "The task-agnostic phase without scale
# leaks").
PAPER_LITERAL = {
    "intrinsic_reward_norm": "none",
    "agnostic_kb_value": "regress",
    "value_adaptor_init": "orthogonal",
    "fisher_advantage_norm": False,
}


class ConfigError(ValueError):
    """A user error in a config file or a command-line override (one line, names the key)."""


def _field(default: Any, doc: str, **kw: Any) -> Any:
    return dataclasses.field(default=default, metadata={"doc": doc, **kw})


@dataclasses.dataclass(frozen=True)
class Config:
    # ---- the paper's hyperparameter table ----
    agnostic_phase: bool = _field(
        False,
        "Run the task-agnostic phase before the tasks: true means method tapd "
        "(and method tapd sets it).",
    )
    batch_size_fisher: int = _field(32, "Samples per batch of the Fisher estimate.", positive=True)
    eval_steps: int = _field(100_000, "Agent steps per task of an evaluation.", positive=True)
    ewc_lambda: float = _field(2.0, "Importance lambda of the online-EWC penalty.")
    ewc_gamma: float = _field(
        0.3, "Forgetting factor of the online Fisher: F <- gamma F_old + F_new."
    )
    gamma: float = _field(0.99, "Discount factor for rewards.")
    ewc_start: int = _field(150_000, "Env steps of a compress phase before the EWC penalty is on.")
    l2_init_coef: float = _field(
        0.01,
        "L2-init's coefficient c of (c/2) sum (theta - theta_0)^2 (method l2-init only).",
        nonnegative=True,
    )
    entropy_coef: float = _field(0.01, "Entropy term coefficient of the A2C loss.")
    lr: float = _field(7e-4, "RMSprop learning rate.", positive=True)
    eps: float = _field(
        1e-5, "RMSprop epsilon (outside the square root, as PyTorch).", positive=True
    )
    alpha: float = _field(0.99, "RMSprop smoothing constant (PyTorch's alpha, optax's decay).")
    num_env_steps_agnostic: int = _field(
        300_000, "Env steps of each task-agnostic explore phase.", positive=True
    )
    num_env_steps_compress: int = _field(
        300_000, "Env steps of each compress phase (T_kb).", positive=True
    )
    compress_as_progress: bool = _field(
        False,
        "Each compress phase of a task as long as its progress phase (its task_env_steps_progress "
        "or num_env_steps_progress), in place of num_env_steps_compress.",
    )
    num_env_steps_agnostic_compress: int = _field(
        300_000, "Env steps of each compress phase of the task-agnostic phase.", positive=True
    )
    num_env_steps_progress: int = _field(
        2_500_000,
        "Env steps of each progress phase (T_active) of a task without its own in "
        "task_env_steps_progress.",
        positive=True,
    )
    task_env_steps_progress: config_values.Pairs = _field(
        (),
        "Game -> env steps of each of its progress phases, for the games whose budget is not "
        "num_env_steps_progress (a mapping: game -> steps).",
    )
    num_processes: int = _field(10, "Parallel environments.", positive=True)
    num_visits: int = _field(3, "Visits to every task.", positive=True)
    value_loss_coef: float = _field(0.5, "Value loss coefficient of the A2C loss.")
    max_grad_norm: float = _field(0.5, "Global-norm gradient clip.", positive=True)
    num_steps_fisher: int = _field(100, "Batches of the Fisher estimate (T_Fisher).", positive=True)
    num_steps: int = _field(
        20, "Rollout length per environment (n of the n-step return).", positive=True
    )
    num_samples_drawn: int = _field(25, "Games drawn in the task-agnostic phase.", positive=True)
    agnostic_tasks: tuple[str, ...] = _field(
        ("SpaceInvaders", "BeamRider"), "Games of the task-agnostic phase."
    )
    tasks: tuple[str, ...] = _field(
        games_lib.PAPER_TASKS, "Tasks of the progress and compress phases, in order."
    )
    # ---- choices the paper leaves open ----
    distill_temperature: float = _field(
        1.0, "Temperature of both policies in the distillation KL.", positive=True
    )
    distill_value_coef: float = _field(
        0.5, "Weight of regressing the KB value onto the active column's (paper silent)."
    )
    compress_actor: str = _field(
        "kb", "Who acts in a compress phase: kb (paper Algorithm 2) or active (reference code)."
    )
    fisher_target: str = _field(
        "log_pi_advantage", "Per-sample Fisher of log pi * A (paper) or log_pi (classical EWC)."
    )
    fisher_norm: str = _field(
        "none",
        "Normalise each new Fisher before the online update: none; minmax, per tensor (F - min) / "
        "(max - min + 1e-20) + 1e-5 (the authors' code); l2, F / ||F||_2 over every parameter, "
        "each task's Fisher of norm 1 (Schwarz et al. 2018).",
    )
    fisher_advantage_norm: bool = _field(
        True,
        "Divide each Fisher rollout's advantages by their root mean square, so the Fisher is "
        "free of the reward scale (false: the paper's log pi * A).",
    )
    ewc_penalty_gamma: bool = _field(
        False,
        "EWC penalty (lambda/2) ewc_gamma F ||theta - theta*||^2 as the paper's eq. 10 writes "
        "it (false: without ewc_gamma, as its Algorithm 1).",
    )
    variation: int = _field(
        1, "TAPD variation (paper Section 4.2): 1 draws games, 2 one game, 3 one explore."
    )
    intrinsic_eps: float = _field(
        1e-6, "eps of the intrinsic reward log(L_forward + eps).", positive=True
    )
    forward_target: str = _field(
        "stop_gradient",
        "Forward-model target features: stop_gradient, gradient (reference code) "
        "or frozen (random encoder).",
    )
    intrinsic_reward_norm: str = _field(
        "return_std",
        "Intrinsic reward normalisation: none (the paper), return_std (divide by a running std of "
        "the discounted intrinsic return, Burda et al. 2018), standardise (running mean and std of "
        "the reward), batch_centre (minus the rollout's mean, over a running std of the centred "
        "rewards) or centred_return_std (minus the rollout's mean, over a running std of the "
        "centred rewards' discounted return); tapd_jax/core/reward_norm.py.",
    )
    agnostic_kb_value: str = _field(
        "none",
        "The KB's value in task-agnostic compresses: regress (onto the explorer's intrinsic value, "
        "as every compress), none (no value regression there) or reset (regress, then "
        "re-initialise the KB's value head when the task-agnostic phase ends).",
    )
    value_adaptor_init: str = _field(
        "zeros",
        "Initial weight of the value lateral adaptor (a fresh column reading the KB's value): "
        "zeros, or orthogonal (+-1, the other adaptors' init).",
    )
    intrinsic_episodic: bool = _field(
        False, "Cut intrinsic returns at terminals (default: non-episodic, Burda et al.)."
    )
    agnostic_new_column: bool = _field(
        True, "Each task-agnostic draw starts a new active column (paper); false keeps it."
    )
    method: str = _field("progress-compress", f"Training method, one of {', '.join(METHOD_NAMES)}.")
    seed: int = _field(0, "Seed of parameters, action sampling, environments and task draws.")
    clip_rewards: bool = _field(
        True, "Give the learner sign(reward); raw scores are logged regardless."
    )
    sticky_action_prob: float = _field(
        0.0,
        "Sticky actions: ALE repeat_action_probability (v5 registers 0.25); "
        "MinAtar's (0.1 in its paper).",
    )
    minatar_source: str = _field(
        "auto",
        "MinAtar games: auto (gymnax under lax.scan for the games whose record in envs/games.py "
        "names a gymnax port, faster in the training loop here; the reference on the host for "
        "the others) or host (the reference minatar for every game).",
    )
    fused: bool = _field(
        True,
        "On JAX-native envs, run log_every rollouts and updates in one jitted call (false: one "
        "call each, the reference the fused loop is tested against; host envs always do).",
    )
    noop_max: int = _field(30, "Up to this many no-ops at an ALE reset.")
    max_episode_frames: int = _field(
        108_000, "ALE frames (MinAtar: agent steps) before an episode is truncated.", positive=True
    )
    mlp_hidden: tuple[int, ...] = _field(
        (64, 64), "Hidden sizes of the MLP torso for vector observations."
    )
    checkpoint_every: int = _field(
        250_000, "Env steps between checkpoints inside a phase.", positive=True
    )
    keep_checkpoints: int = _field(
        3,
        "Rotating checkpoints kept (the end of every task visit or draw is always kept).",
        positive=True,
    )
    log_every: int = _field(10, "Updates between rows of the training log.", positive=True)
    eval_envs: int = _field(
        10, "Parallel envs of an evaluation (eval_steps are shared among them).", positive=True
    )
    eval_episodes: int = _field(
        10, "Episodes of bin/evaluate when no count is given.", positive=True
    )

    def to_dict(self) -> dict[str, Any]:
        return {k: config_values.plain(_TYPES[k], getattr(self, k)) for k in FIELDS}


FIELDS = {f.name: f for f in dataclasses.fields(Config)}
_TYPES = typing.get_type_hints(Config)


def _is_gym_id(name: str) -> bool:
    return name in gymnasium.registry


def _check_value(key: str, value: Any) -> Any:
    """Type-check one value (as YAML or the command-line parser gives it); returns it normalised."""
    empty_ok = FIELDS[key].default in ((), "")
    try:
        value = config_values.check(key, _TYPES[key], value, may_be_empty=empty_ok)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    if FIELDS[key].metadata.get("positive") and value <= 0:
        raise ConfigError(f"config key '{key}': must be positive, got {value!r}")
    if FIELDS[key].metadata.get("nonnegative") and value < 0:
        raise ConfigError(f"config key '{key}': must be >= 0, got {value!r}")
    return value


def _is_game(name: str) -> bool:
    return name in games_lib.GAMES or _is_gym_id(name)


def check_game(game: str, where: str) -> None:
    """Raises ConfigError, naming `where` (a config key, a flag), for a name that is no game."""
    if not _is_game(game):
        raise ConfigError(
            f"{where}: unknown game {game!r} (Atari games: "
            f"{', '.join(games_lib.games(games_lib.ALE))}; MinAtar: "
            f"{', '.join(games_lib.games(games_lib.MINATAR))}; or a registered gymnasium id)"
        )


def validate(cfg: Config) -> Config:
    """Cross-field checks; raises ConfigError."""
    for key in ("tasks", "agnostic_tasks"):
        for game in getattr(cfg, key):
            check_game(game, f"config key '{key}'")
    if len(set(cfg.tasks)) < len(cfg.tasks):
        raise ConfigError(f"config key 'tasks': a task named twice, {list(cfg.tasks)}")
    unknown = [g for g, _ in cfg.task_env_steps_progress if not _is_game(g)]
    if unknown:  # a game the run does not play is fine (tasks changed on the command line)
        raise ConfigError(f"config key 'task_env_steps_progress': unknown game {unknown[0]!r}")
    for game, steps in cfg.task_env_steps_progress:
        if steps <= 0 or steps != int(steps):
            raise ConfigError(
                f"config key 'task_env_steps_progress': {game}'s budget must be a positive "
                f"number of env steps, got {steps:g}"
            )
    if cfg.variation not in (1, 2, 3):
        raise ConfigError(f"config key 'variation': must be 1, 2 or 3, got {cfg.variation}")
    for key, allowed in CHOICES.items():
        if getattr(cfg, key) not in allowed:
            raise ConfigError(
                f"config key '{key}': must be {', '.join(allowed[:-1])} or {allowed[-1]}, "
                f"got {getattr(cfg, key)!r}"
            )
    if not 0.0 <= cfg.sticky_action_prob <= 1.0:
        raise ConfigError(
            f"config key 'sticky_action_prob': must be in [0, 1], got {cfg.sticky_action_prob}"
        )
    if cfg.noop_max < 0:
        raise ConfigError(f"config key 'noop_max': must be >= 0, got {cfg.noop_max}")
    if not 0.0 <= cfg.gamma <= 1.0:
        raise ConfigError(f"config key 'gamma': must be in [0, 1], got {cfg.gamma}")
    return cfg


def from_dict(values: dict[str, Any], base: Config | None = None) -> Config:
    """Config from a mapping of field names to values, every key and type checked."""
    if not isinstance(values, dict):
        raise ConfigError(
            f"config: expected a mapping of keys to values, got {type(values).__name__}"
        )
    checked = {}
    for key, value in values.items():
        if key in MOVED_TO_DESIGN:
            raise ConfigError(
                f"config key '{key}': a report's, not a run's: it moved to a design file "
                "(configs/designs/), given as bin/sweep --design or bin/report --design"
            )
        if key not in FIELDS:
            raise ConfigError(f"config key '{key}': unknown key")
        checked[key] = _check_value(key, value)
    cfg = dataclasses.replace(base or Config(), **checked)
    _check_method(cfg.method)
    # agnostic_phase (the paper's row) and the method with the task-agnostic phase say the same
    # thing: keep them in step (agnostic_phase alone turns the default method into that one)
    default_method = FIELDS["method"].default
    implied = cfg.agnostic_phase and cfg.method == default_method and "method" not in checked
    if cfg.method == AGNOSTIC_METHOD or implied:
        cfg = dataclasses.replace(cfg, method=AGNOSTIC_METHOD, agnostic_phase=True)
    elif cfg.agnostic_phase:
        raise ConfigError(
            f"config key 'agnostic_phase': true needs method {AGNOSTIC_METHOD}, not {cfg.method!r}"
        )
    return validate(cfg)


def _check_method(name: str) -> None:
    if name not in METHOD_NAMES:
        raise ConfigError(
            f"config key 'method': unknown method {name!r} (one of {', '.join(METHOD_NAMES)})"
        )


def from_saved(values: dict[str, Any], *, known_keys_only: bool = False) -> Config:
    """The config a run saved (its config.yaml, a checkpoint's meta): keys it lacks take the values
    the code had when it was written, not the code's defaults (a config without PAPER_LITERAL's
    keys ran at their paper settings).
    `known_keys_only` drops keys this code no longer has (reports) instead of raising (resuming)."""
    if not isinstance(values, dict):
        raise ConfigError(
            f"config: expected a mapping of keys to values, got {type(values).__name__}"
        )
    # a run written before design files records its report's keys; they do not make its Config
    values = {k: v for k, v in values.items() if k not in MOVED_TO_DESIGN}
    if known_keys_only:
        values = {k: v for k, v in values.items() if k in FIELDS}
    if "fisher_minmax" in values:  # the key before fisher_norm (no committed run set it true)
        minmax = values["fisher_minmax"]
        values = {k: v for k, v in values.items() if k != "fisher_minmax"}
        values["fisher_norm"] = "minmax" if minmax else "none"
    return from_dict({**PAPER_LITERAL, **values})


def load(path: str | Path | None, overrides: dict[str, Any] | None = None) -> Config:
    """Config from a YAML file (None: the defaults, which are the paper's table), then overrides."""
    values: dict[str, Any] = {}
    if path is not None:
        try:
            text = Path(path).read_text()
        except OSError as e:
            raise ConfigError(f"config file '{path}': {e.strerror}") from None
        try:
            values = yaml.safe_load(text) or {}
        except yaml.YAMLError as e:
            raise ConfigError(
                f"config file '{path}': not valid YAML ({str(e).splitlines()[0]})"
            ) from None
        if not isinstance(values, dict):
            raise ConfigError(f"config file '{path}': expected a mapping of keys to values")
        values = {str(k).replace("-", "_"): v for k, v in values.items()}
    cfg = from_dict(values)
    if overrides:
        cfg = from_dict(overrides, base=cfg)
    return cfg


def parse_cli_value(key: str, text: str) -> Any:
    """A command-line string parsed as the field's type (lists are comma-separated, mappings
    name=number,...)."""
    try:
        return config_values.parse(key, _TYPES[key], text)
    except ValueError as e:
        raise ConfigError(str(e)) from None


def field_doc(key: str) -> str:
    return FIELDS[key].metadata["doc"]
