"""Evaluation: raw game scores of the active column (with its laterals) or the KB, over N episodes.

Evaluation envs use neither episodic life nor FIRE at reset (SPEC "Evaluation"); every env
contributes a fixed quota of episodes, so short episodes are not over-represented.
"""

from __future__ import annotations

import jax
import numpy as np

from tapd_jax.envs import derive_seed, make_env
from tapd_jax.state import AgentState
from tapd_jax.steps import A2CSteps


def evaluate(
    cfg,
    steps: A2CSteps,
    agent: AgentState,
    task: str,
    *,
    episodes: int,
    network: str = "active",
    laterals: bool = False,
    greedy: bool = True,
    seed: int = 0,
    max_agent_steps: int | None = None,
) -> list[float]:
    """Raw scores of `episodes` real episodes of `task` (fewer only if max_agent_steps runs out)."""
    if network not in ("active", "kb"):
        raise ValueError(f"network must be 'active' or 'kb', got {network!r}")
    if episodes <= 0:
        raise ValueError(f"episodes must be positive, got {episodes}")
    num_envs = min(episodes, cfg.num_processes)
    quota = np.array([episodes // num_envs + (i < episodes % num_envs) for i in range(num_envs)])
    env = make_env(cfg, task, derive_seed(seed, 0xE7A1), training=False, num_envs=num_envs)
    params = agent.active.params if network == "active" else agent.kb.params
    use_laterals = laterals and network == "active"
    key = jax.random.PRNGKey(derive_seed(seed, 0xAC7))
    scores: list[list[float]] = [[] for _ in range(num_envs)]
    obs = env.reset()
    t = 0
    try:
        while any(len(s) < q for s, q in zip(scores, quota, strict=True)):
            if max_agent_steps is not None and t >= max_agent_steps:
                break
            actions, _, key = steps.act(params, agent.kb.params, obs, key, laterals=use_laterals, greedy=greedy)
            out = env.step(np.asarray(actions))
            for i, score in zip(out.episode_envs, out.episode_scores, strict=True):
                if len(scores[i]) < quota[i]:
                    scores[i].append(score)
            obs = out.obs
            t += 1
    finally:
        env.close()
    return [s for env_scores in scores for s in env_scores]

