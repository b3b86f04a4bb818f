"""The two scale experiments, on the real networks and update steps (random MinAtar frames).

- offset: a non-episodic A2C (the explore update's setting) on rewards offset + N(0, noise^2),
  through the intrinsic reward normalisation; the policy's entropy after each update. An offset
  left in the reward makes the value chase offset / (1 - gamma) and the advantages huge, and the
  policy collapses to one action (ln 6 = 1.79 is uniform over MinAtar's six actions).
- kb_value: a fresh active column reading, through its laterals, a KB whose value is `kb_value`
  everywhere: |V| of the fresh column at init, then a zero-reward progress phase reading that KB
  (the entropy after each update).

`python -m studies.scale_leak.scale_checks` prints both for the paper-literal and the default
settings (config.PAPER_LITERAL); test_scale_checks.py asserts them.
"""

from __future__ import annotations

import argparse
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from tapd_jax.core import reward_norm
from tapd_jax.core.batch import Rollout
from tapd_jax.core.state import networks, new_column_state
from tapd_jax.core.steps import make_a2c_steps
from tapd_jax.envs.games import MINATAR_SPEC
from tapd_jax.experiment.config import PAPER_LITERAL, Config
from tapd_jax.training.phases import fresh_agent
from tapd_jax.training.settings import hyperparams

STEPS, ENVS = 5, 16  # a rollout of the experiments: 80 samples


def _frames(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.random((n, *MINATAR_SPEC.obs_shape)) < 0.1  # sparse bool frames, as MinAtar's


def _rollout(rng: np.random.Generator, rewards: np.ndarray) -> Rollout:
    none = np.zeros((STEPS, ENVS), bool)
    return Rollout(
        obs=_frames(rng, (STEPS + 1) * ENVS).reshape(STEPS + 1, ENVS, *MINATAR_SPEC.obs_shape),
        actions=rng.integers(0, MINATAR_SPEC.num_actions, (STEPS, ENVS)).astype(np.int32),
        rewards=rewards.astype(np.float32),
        terminals=none,
        truncations=none,
        truncation_values=np.zeros((STEPS, ENVS), np.float32),
        resets=none,
    )


def _acting_rollout(a2c, params, kb_params, laterals: bool, rng, key, rewards):
    """A rollout of random frames whose actions the column samples (so the policy gradient is
    on-policy)."""
    batch = _rollout(rng, rewards)
    obs = batch.obs[:-1].reshape(STEPS * ENVS, *MINATAR_SPEC.obs_shape)
    actions, _, key = a2c.act(params, kb_params, obs, key, laterals=laterals)
    return batch.replace(actions=np.asarray(actions).reshape(STEPS, ENVS)), key


def offset_experiment(
    cfg: Config, *, offset: float = -5.0, noise: float = 0.5, updates: int = 25, seed: int = 0
) -> dict[str, list[float]]:
    """Entropy, value mean and the learned reward's mean per update of a non-episodic A2C on
    rewards offset + noise, normalised as cfg.intrinsic_reward_norm says."""
    cfg = dataclasses.replace(cfg, num_processes=ENVS, seed=seed)
    column, _ = networks(hyperparams(cfg).network, MINATAR_SPEC)
    a2c = make_a2c_steps(column.clone(lateral_columns=0), hyperparams(cfg))
    state = new_column_state(
        hyperparams(cfg), MINATAR_SPEC, jax.random.PRNGKey(seed), adaptors=False
    )
    stats, key, rng = (
        reward_norm.init_stats(ENVS),
        jax.random.PRNGKey(seed + 1),
        np.random.default_rng(seed),
    )
    out: dict[str, list[float]] = {"entropy": [], "value_mean": [], "reward_learned": []}
    for _ in range(updates):
        raw = offset + noise * rng.normal(size=(STEPS, ENVS))
        batch, key = _acting_rollout(a2c, state.params, None, False, rng, key, raw)
        stats = reward_norm.update(
            stats,
            jnp.asarray(raw, jnp.float32),
            jnp.zeros((STEPS, ENVS), bool),
            norm=cfg.intrinsic_reward_norm,
            gamma=cfg.gamma,
        )
        learned = reward_norm.normalise(
            stats, jnp.asarray(raw, jnp.float32), norm=cfg.intrinsic_reward_norm
        )
        state, m = a2c.update(
            state, None, batch.replace(rewards=np.asarray(learned)), laterals=False
        )
        out["entropy"].append(float(m["entropy"]))
        out["value_mean"].append(float(m["value_mean"]))
        out["reward_learned"].append(float(jnp.mean(learned)))
    return out


def kb_with_value(cfg: Config, value: float, seed: int = 0):
    """KB parameters whose value head gives `value` plus its (small) init output: the critic's bias
    set."""
    kb = fresh_agent(dataclasses.replace(cfg, seed=seed), MINATAR_SPEC).kb.params
    critic = {
        **kb["params"]["critic"],
        "bias": jnp.full_like(kb["params"]["critic"]["bias"], value),
    }
    return {**kb, "params": {**kb["params"], "critic": critic}}


def kb_value_experiment(
    cfg: Config, *, kb_value: float = -300.0, updates: int = 10, seed: int = 0
) -> dict:
    """|V| of fresh active columns (seeds seed..seed+5) reading a KB of value kb_value, and the
    entropy per update of a zero-reward progress phase of the first one, laterals on."""
    cfg = dataclasses.replace(cfg, num_processes=ENVS, seed=seed)
    column, _ = networks(hyperparams(cfg).network, MINATAR_SPEC)
    a2c = make_a2c_steps(column, hyperparams(cfg))
    kb = kb_with_value(cfg, kb_value, seed)
    rng = np.random.default_rng(seed)
    obs = _frames(rng, 256)
    starts = []
    for s in range(seed, seed + 6):
        active = new_column_state(hyperparams(cfg), MINATAR_SPEC, jax.random.PRNGKey(1000 + s))
        starts.append(float(jnp.max(jnp.abs(a2c.value(active.params, kb, obs, laterals=True)))))
    state, key = (
        new_column_state(hyperparams(cfg), MINATAR_SPEC, jax.random.PRNGKey(1000 + seed)),
        jax.random.PRNGKey(seed + 1),
    )
    entropy, values = [], []
    for _ in range(updates):
        batch, key = _acting_rollout(a2c, state.params, kb, True, rng, key, np.zeros((STEPS, ENVS)))
        state, m = a2c.update(state, kb, batch, laterals=True)
        entropy.append(float(m["entropy"]))
        values.append(float(m["value_mean"]))
    return {"start_abs_value_max": starts, "entropy": entropy, "value_mean": values}


SETTINGS = {
    "paper-literal": PAPER_LITERAL,
    "defaults": {},
    **{
        f"intrinsic_reward_norm={v}": {"intrinsic_reward_norm": v}
        for v in ("return_std", "standardise", "batch_centre", "centred_return_std")
    },
    "value_adaptor_init=zeros": {"value_adaptor_init": "zeros"},
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m studies.scale_leak.scale_checks", description=__doc__.splitlines()[0]
    )
    p.add_argument("--seeds", type=int, default=3, help="seeds of each experiment (default 3)")
    args = p.parse_args(argv)
    print(
        "offset experiment: non-episodic A2C, reward -5 + N(0, 0.5^2), "
        "25 updates of 16 envs x 5 steps"
    )
    print(
        f"{'setting':38s} {'entropy at update 5 / 10 / 25 (min of 25), per seed':60s} "
        "value mean at 25"
    )
    for name, over in SETTINGS.items():
        if name.startswith("value_adaptor"):
            continue
        cfg = Config(**{**PAPER_LITERAL, **over}) if name != "defaults" else Config()
        runs = [offset_experiment(cfg, seed=s) for s in range(args.seeds)]
        ent = "  ".join(
            f"{r['entropy'][4]:.2f}/{r['entropy'][9]:.2f}/{r['entropy'][24]:.2f} "
            f"({min(r['entropy']):.2f})"
            for r in runs
        )
        values = " ".join(f"{r['value_mean'][-1]:.1f}" for r in runs)
        print(f"{name:38s} {ent:60s} {values}")
    print(
        "\nKB-value experiment: fresh active columns reading a KB of value -300; "
        "zero-reward progress, 10 updates"
    )
    print(
        f"{'setting':38s} {'max |V| at init (6 columns)':40s} "
        "entropy at update 1 / 3 / 10 (per seed)"
    )
    for name, over in SETTINGS.items():
        if name.startswith("intrinsic"):
            continue
        cfg = Config(**{**PAPER_LITERAL, **over}) if name != "defaults" else Config()
        runs = [kb_value_experiment(cfg, seed=s) for s in range(args.seeds)]
        starts = " ".join(f"{v:.1f}" for v in runs[0]["start_abs_value_max"])
        ent = "  ".join(
            f"{r['entropy'][0]:.2f}/{r['entropy'][2]:.2f}/{r['entropy'][9]:.2f}" for r in runs
        )
        print(f"{name:38s} {starts:40s} {ent}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
