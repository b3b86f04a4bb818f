"""Evaluation: raw game scores of the active column (with its laterals) or the KB.

Evaluation envs use neither episodic life nor FIRE at reset (SPEC "Evaluation"). Two budgets:
- `episodes=N`: every env contributes a fixed quota of episodes, so short episodes are not
  over-represented (bin/evaluate);
- `agent_steps=S`: S agent steps in all (S / num_envs per env), the mean over the episodes
  completed (the in-training evaluation after each task visit, eval-steps of the paper).
The active column reads `agent.lateral_kb`, the KB it was trained against, when `laterals`.

Where: host vector envs (`training.settings.make_env`) stepped from Python, the policy jitted per
step;
or, for a JAX-native game (`envs.gymnax`) with `minatar_source: auto` and an `agent_steps`
budget, the whole evaluation as one jitted `lax.scan` of the env and the policy. That program
takes the policy's parameters as arguments (a `Policy` is a pure `PolicyFn` plus its params), so
it compiles once per policy kind, game and shape (`evaluation_program`), not once per evaluation.
Both paths seed the envs with `derive_seed(seed, 0xE7A1)` and the policy's key with
`derive_seed(seed, 0xAC7)`; the two env sources draw different random numbers, so their scores
agree in distribution, not step for step.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from tapd_jax.core.state import AgentState
from tapd_jax.core.steps import A2CSteps, ProgressiveSteps
from tapd_jax.envs.games import derive_seed, is_jax_native
from tapd_jax.envs.gymnax import JaxMinAtar
from tapd_jax.experiment.config import Config
from tapd_jax.training.settings import make_env, make_jax_env


@dataclasses.dataclass(frozen=True)
class EvalResult:
    scores: list[float]  # raw scores of the completed episodes
    agent_steps: int  # agent steps taken (summed over envs)

    @property
    def mean(self) -> float:
        return float(np.mean(self.scores)) if self.scores else float("nan")


Act = Callable[[np.ndarray, jax.Array], tuple[jax.Array, jax.Array]]  # (obs, key) -> (actions, key)


@dataclasses.dataclass(frozen=True)
class PolicyFn:
    """A pure policy `(params, obs, key) -> (actions, key)`, hashable by its fields: equal for
    every evaluation of the same steps, kind and flags, so a program built on it is reused.

    `steps`: A2CSteps (params: (column params, KB params or None)) or ProgressiveSteps (params:
    the tuple of column params, whose length fixes the architecture)."""

    steps: A2CSteps | ProgressiveSteps
    laterals: bool  # the active column reads the KB (params[1])
    greedy: bool

    def __call__(self, params: Any, obs: jax.Array, key: jax.Array):
        if isinstance(self.steps, ProgressiveSteps):
            actions, _, key = self.steps.act(params, obs, key, greedy=self.greedy)
        else:
            net, kb = params
            actions, _, key = self.steps.act(
                net, kb, obs, key, laterals=self.laterals, greedy=self.greedy
            )
        return actions, key


@dataclasses.dataclass(frozen=True, eq=False)
class Policy:
    """A network's acting function: `fn` applied to `params`; callable as `act(obs, key)`."""

    fn: PolicyFn
    params: Any

    def __call__(self, obs, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        return self.fn(self.params, obs, key)


def make_act(
    a2c: A2CSteps,
    agent: AgentState,
    network: str,
    *,
    laterals: bool,
    greedy: bool = True,
    progressive: ProgressiveSteps | None = None,
    task_index: int | None = None,
) -> Policy | None:
    """The acting function of one network: active (with its laterals), kb, column (Progressive
    Nets: the task's own column, reading the earlier ones), or random (None)."""
    if network == "random":
        return None
    if network == "column":
        if progressive is None or task_index is None or task_index >= len(agent.columns):
            raise ValueError(f"no progressive column for task index {task_index}")
        params = tuple(c.params for c in agent.columns[: task_index + 1])
        return Policy(PolicyFn(progressive, False, greedy), params)
    if network not in ("active", "kb"):
        raise ValueError(f"network must be active, kb, column or random, got {network!r}")
    # "kb": the KB, or the one network of the single-network methods (results.csv's name for it)
    params = agent.active.params if network == "active" else agent.keeper.params
    use_laterals = laterals and network == "active"
    kb_params = agent.lateral_kb if use_laterals else None
    return Policy(PolicyFn(a2c, use_laterals, greedy), (params, kb_params))


def on_device(cfg: Config, act: Act | None, task: str, agent_steps: int | None) -> bool:
    """Whether `evaluate` runs as one jitted program: a `Policy` on a JAX-native game under
    `minatar_source: auto`, for an agent-step budget."""
    return (
        isinstance(act, Policy)
        and agent_steps is not None
        and is_jax_native(task)
        and cfg.minatar_source == "auto"
    )


def evaluate(
    cfg: Config,
    act: Act | None,
    task: str,
    *,
    episodes: int | None = None,
    agent_steps: int | None = None,
    num_envs: int | None = None,
    seed: int = 0,
) -> EvalResult:
    """Raw scores of `act` (None: the uniform random policy) on `task`, for a budget of episodes
    or agent steps; on the device where `on_device` says so, else on host envs."""
    if (episodes is None) == (agent_steps is None):
        raise ValueError("give exactly one of episodes and agent_steps")
    budget = episodes if episodes is not None else agent_steps
    if budget <= 0:
        raise ValueError(f"evaluation budget must be positive, got {budget}")
    num_envs = num_envs or cfg.num_processes
    if on_device(cfg, act, task, agent_steps):
        env = make_jax_env(cfg, task, num_envs)
        return evaluate_on_device(env, act, math.ceil(agent_steps / num_envs), seed)
    return _evaluate_on_host(cfg, act, task, episodes, agent_steps, num_envs, seed)


def _evaluate_on_host(
    cfg: Config, act: Act | None, task: str, episodes, agent_steps, num_envs: int, seed: int
) -> EvalResult:
    if episodes is not None:
        num_envs = min(num_envs, episodes)
        quota = [episodes // num_envs + (i < episodes % num_envs) for i in range(num_envs)]
        max_steps = None
    else:
        quota = [math.inf] * num_envs
        max_steps = math.ceil(agent_steps / num_envs)
    env = make_env(cfg, task, derive_seed(seed, 0xE7A1), training=False, num_envs=num_envs)
    key = jax.random.PRNGKey(derive_seed(seed, 0xAC7))
    rng = np.random.default_rng(derive_seed(seed, 0x4A4D))
    scores: list[list[float]] = [[] for _ in range(num_envs)]
    obs = env.reset()
    t = 0
    try:
        while any(len(s) < q for s, q in zip(scores, quota, strict=True)) and (
            max_steps is None or t < max_steps
        ):
            if act is None:  # the uniform random policy that normalised scores are measured against
                actions = rng.integers(0, env.spec.num_actions, num_envs)
            else:
                actions, key = act(obs, key)
            out = env.step(np.asarray(actions))
            for i, score in zip(out.episode_envs, out.episode_scores, strict=True):
                if len(scores[i]) < quota[i]:
                    scores[i].append(score)
            obs = out.obs
            t += 1
    finally:
        env.close()
    return EvalResult([s for env_scores in scores for s in env_scores], t * num_envs)


def evaluate_on_device(env: JaxMinAtar, policy: Policy, num_steps: int, seed: int) -> EvalResult:
    """`num_steps` steps of every env of `env` under `policy`, as one jitted program; the scores
    of the episodes completed, env by env in the order they ended (as on the host)."""
    program = evaluation_program(env, num_steps, policy.fn)
    key = jax.random.PRNGKey(derive_seed(seed, 0xAC7))
    ended, score = program(policy.params, derive_seed(seed, 0xE7A1), key)
    ended, score = np.asarray(ended).T, np.asarray(score).T  # [N, T]: env-major
    return EvalResult([float(s) for s in score[ended]], num_steps * env.num_envs)


def evaluation_scan(env: JaxMinAtar, num_steps: int, fn: PolicyFn, params, seed, key):
    """Reset `env` from `seed`, then `num_steps` steps of `fn(params, ·)` under `lax.scan`
    (un-jitted, to compose) -> (ended, score) [T, N]: where a real episode ended, its raw score."""
    state, obs = env.reset(seed)

    def step(carry, _):
        state, obs, key = carry
        actions, key = fn(params, obs, key)
        state, out = env.step(state, actions)
        return (state, out.obs, key), (out.ended, out.score)

    _, (ended, score) = jax.lax.scan(step, (state, obs, key), None, length=num_steps)
    return ended, score


_PROGRAMS_LOCK = threading.Lock()  # evaluations run in threads: one program object per key


def evaluation_program(env: JaxMinAtar, num_steps: int, fn: PolicyFn):
    """The jitted `(params, env seed, key) -> (ended, score)` of `evaluation_scan`, one per env,
    step count and policy function (the params' shapes key its own compilations)."""
    with _PROGRAMS_LOCK:
        return _program(env, num_steps, fn)


@functools.cache
def _program(env: JaxMinAtar, num_steps: int, fn: PolicyFn):
    return jax.jit(functools.partial(evaluation_scan, env, num_steps, fn))
