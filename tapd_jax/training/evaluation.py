"""Evaluation: raw game scores of the active column (with its laterals) or the KB.

Evaluation envs use neither episodic life nor FIRE at reset (SPEC "Evaluation"). Two budgets:
- `episodes=N`: every env contributes a fixed quota of episodes, so short episodes are not
  over-represented (bin/evaluate);
- `agent_steps=S`: S agent steps in all (S / num_envs per env), the mean over the episodes
  completed (the in-training evaluation after each task visit, eval-steps of the paper).
The active column reads `agent.lateral_kb`, the KB it was trained against, when `laterals`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax
import numpy as np

from tapd_jax.core.state import AgentState
from tapd_jax.core.steps import A2CSteps, ProgressiveSteps
from tapd_jax.envs.games import derive_seed
from tapd_jax.envs.meta import make_env


@dataclasses.dataclass(frozen=True)
class EvalResult:
    scores: list[float]  # raw scores of the completed episodes
    agent_steps: int  # agent steps taken (summed over envs)

    @property
    def mean(self) -> float:
        return float(np.mean(self.scores)) if self.scores else float("nan")


Act = Callable[[np.ndarray, jax.Array], tuple[jax.Array, jax.Array]]  # (obs, key) -> (actions, key)


def make_act(
    a2c: A2CSteps,
    agent: AgentState,
    network: str,
    *,
    laterals: bool,
    greedy: bool = True,
    progressive: ProgressiveSteps | None = None,
    task_index: int | None = None,
) -> Act | None:
    """The acting function of one network: active (with its laterals), kb, column (Progressive
    Nets: the task's own column, reading the earlier ones), or random (None)."""
    if network == "random":
        return None
    if network == "column":
        if progressive is None or task_index is None or task_index >= len(agent.columns):
            raise ValueError(f"no progressive column for task index {task_index}")
        params = tuple(c.params for c in agent.columns[: task_index + 1])

        def act_column(obs, key):
            actions, _, key = progressive.act(params, obs, key, greedy=greedy)
            return actions, key

        return act_column
    if network not in ("active", "kb"):
        raise ValueError(f"network must be active, kb, column or random, got {network!r}")
    params = agent.active.params if network == "active" else agent.kb.params
    use_laterals = laterals and network == "active"
    kb_params = agent.lateral_kb if use_laterals else None

    def act(obs, key):
        actions, _, key = a2c.act(params, kb_params, obs, key, laterals=use_laterals, greedy=greedy)
        return actions, key

    return act


def evaluate(
    cfg,
    act: Act | None,
    task: str,
    *,
    episodes: int | None = None,
    agent_steps: int | None = None,
    num_envs: int | None = None,
    seed: int = 0,
) -> EvalResult:
    """Raw scores of `act` (None: the uniform random policy) on `task`, for a budget of episodes
    or agent steps."""
    if (episodes is None) == (agent_steps is None):
        raise ValueError("give exactly one of episodes and agent_steps")
    budget = episodes if episodes is not None else agent_steps
    if budget <= 0:
        raise ValueError(f"evaluation budget must be positive, got {budget}")
    num_envs = num_envs or cfg.num_processes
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
