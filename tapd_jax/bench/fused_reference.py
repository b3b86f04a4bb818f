"""A reference for bin/bench's MinAtar progress speed: the same A2C, fused the fastest way we know.

What it is: the MinAtar column without laterals (conv 16 3x3 -> conv 32 3x3 -> dense 128 -> actor
and critic, the convolutions conv.py's matmul formulation), written as plain functions of the
column's own parameter tree; the learner's own JAX-native env (`envs.gymnax.JaxMinAtar`:
gymnax, sticky actions, episode scores) stepped under `lax.scan` at the rollout shape of bench's
config (configs/minatar.yaml's 16 envs x 20 steps by default); the learner's n-step returns and
A2C loss (`losses.py`) and `state.make_optimizer`'s clipped RMSprop; and K whole cycles (rollout
+ update) in one jitted `lax.scan`, so nothing returns to Python between updates (PureJaxRL's
shape). None of the learner's structure: no laterals, logs, NaN checks, checkpoints or schedule.

Why: it bounds what restructuring the learner could gain on this machine. If bench's `progress`
is near it, the remaining gap to a speed target is XLA:CPU's arithmetic on these small matmuls,
not this code (docs/benchmarks.md, "The fused reference"). `tests/test_bench.py` checks it is the
same network as `networks.Column` (same outputs from the same parameters).

    python -m tapd_jax.bench.fused_reference [--config FILE] [--game GAME] [--repeats 3]
    bin/bench --config configs/minatar.yaml --torch --reference --repeats 3   (beside the learner)
"""

from __future__ import annotations

import argparse
import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from tapd_jax.bench.bench_setup import MINATAR_CONFIG, bench_config
from tapd_jax.core import xla_cache
from tapd_jax.core.conv import conv2d_matmul
from tapd_jax.core.losses import a2c_loss, nstep_returns
from tapd_jax.core.state import make_optimizer, new_column_state
from tapd_jax.envs.games import GAMES, MINATAR_SPEC, is_jax_native
from tapd_jax.envs.gymnax import JaxMinAtar
from tapd_jax.experiment.config import Config, load
from tapd_jax.training.settings import hyperparams


def _conv(x: jax.Array, layer: dict) -> jax.Array:
    """The column's VALID stride-1 convolution, NHWC: conv.py's matmul formulation (im2col at
    these sizes)."""
    return conv2d_matmul(x, layer["kernel"], 1, "VALID") + layer["bias"]


def forward(params: Any, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The MinAtar column without laterals on the Meta-Environment's frames [N, 10, 10, 10]
    (channels first) -> (logits, values)."""
    p = params["params"]
    x = jnp.transpose(obs, (0, 2, 3, 1)).astype(jnp.float32)
    x = jax.nn.relu(_conv(x, p["conv1"]))
    x = jax.nn.relu(_conv(x, p["conv2"]))
    x = jax.nn.relu(x.reshape(x.shape[0], -1) @ p["hidden"]["kernel"] + p["hidden"]["bias"])
    logits = x @ p["actor"]["kernel"] + p["actor"]["bias"]
    return logits, (x @ p["critic"]["kernel"] + p["critic"]["bias"])[:, 0]


@functools.cache
def make_cycles(cfg: Config, game: str, cycles: int):
    """-> (init(seed) -> carry, run(carry) -> carry, env steps a cycle): `run` is `cycles`
    rollouts and updates of `cfg`'s shape and learner on `game`, in one jit."""
    envs, steps = cfg.num_processes, cfg.num_steps
    env = JaxMinAtar(
        game,
        envs,
        sticky_action_prob=cfg.sticky_action_prob,
        max_episode_steps=cfg.max_episode_frames,
    )
    tx = make_optimizer(hyperparams(cfg).optimiser)
    cycle = functools.partial(_cycle, cfg, env, tx)

    def init(seed: int):
        column = new_column_state(
            hyperparams(cfg), MINATAR_SPEC, jax.random.PRNGKey(seed), adaptors=False
        )
        env_state, obs = env.reset(seed)
        return column.params, tx.init(column.params), env_state, obs, jax.random.PRNGKey(seed + 1)

    @jax.jit
    def run(carry):
        return jax.lax.scan(cycle, carry, None, cycles)[0]

    return init, run, envs * steps


def _cycle(cfg: Config, env: JaxMinAtar, tx, carry, _):
    """One rollout of cfg.num_steps steps of the envs, then one A2C update: a `lax.scan` body over
    carry (params, opt_state, env_state, obs, key)."""
    params, opt_state, env_state, obs, key = carry
    step = functools.partial(_env_step, env, params)
    (env_state, last, key), (frames, actions, rewards, terminals, truncated, cut_values) = (
        jax.lax.scan(step, (env_state, obs, key), None, cfg.num_steps)
    )

    def loss(params):
        obs = jnp.concatenate([frames.reshape(-1, *frames.shape[2:]), last])
        return _a2c_loss(cfg, params, obs, actions, rewards, terminals, truncated, cut_values)

    updates, opt_state = tx.update(jax.grad(loss)(params), opt_state, params)
    params = jax.tree.map(jnp.add, params, updates)
    return (params, opt_state, env_state, last, key), None


def _env_step(env: JaxMinAtar, params: Any, inner, _):
    """One acting step of every env: a `lax.scan` body over (env_state, obs, key) whose outputs
    are the rollout's (obs, actions, rewards, terminals, truncations, truncation values)."""
    env_state, obs, key = inner
    key, act_key = jax.random.split(key)
    actions = jax.random.categorical(act_key, forward(params, obs)[0]).astype(jnp.int32)
    env_state, out = env.step(env_state, actions)
    zeros = jnp.zeros(out.reward.shape, jnp.float32)
    cut_value = jax.lax.cond(
        out.truncated.any(),  # as the learner's rollout: only when an episode was cut
        lambda: jnp.where(out.truncated, forward(params, out.final_obs)[1], 0.0),
        lambda: zeros,
    )
    return (env_state, out.obs, key), (
        obs,
        actions,
        out.reward,
        out.terminal,
        out.truncated,
        cut_value,
    )


def _a2c_loss(
    cfg: Config, params, obs, actions, rewards, terminals, truncated, cut_values
) -> jax.Array:
    """The learner's A2C loss on a rollout, obs [(T + 1) N, ...] the frames and the bootstrap."""
    steps, envs = actions.shape
    logits, values = forward(params, obs)
    values = values.reshape(steps + 1, envs)
    returns = nstep_returns(
        rewards,
        terminals,
        truncated,
        cut_values,
        jax.lax.stop_gradient(values[-1]),
        gamma=cfg.gamma,
    )
    return a2c_loss(
        logits[: steps * envs],
        values[:-1].reshape(-1),
        actions.reshape(-1),
        returns.reshape(-1),
        value_coef=cfg.value_loss_coef,
        entropy_coef=cfg.entropy_coef,
    )[0]


def env_steps_per_s(cfg: Config, game: str, steps: int = 64_000) -> float:
    """Env steps/s of about `steps` env steps in one call, after a compiling call."""
    cycles = max(1, round(steps / (cfg.num_processes * cfg.num_steps)))
    init, run, per_cycle = make_cycles(cfg, game, cycles)
    carry = jax.block_until_ready(run(init(0)))
    start = time.perf_counter()
    jax.block_until_ready(run(carry))
    return cycles * per_cycle / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m tapd_jax.bench.fused_reference", description=__doc__.split("\n")[0]
    )
    p.add_argument("--config", help="the config timed (default configs/minatar.yaml)")
    p.add_argument(
        "--game",
        help="a JAX-native game (default: the config's first task)",
        choices=[g for g in GAMES if is_jax_native(g)],
    )
    p.add_argument(
        "--steps", type=int, default=64_000, help="env steps a measurement, in one jitted call"
    )
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)

    game = args.game or load(args.config or MINATAR_CONFIG).tasks[0]
    cfg = bench_config(game, args.config)
    xla_cache.enable()
    speeds = [env_steps_per_s(cfg, game, args.steps) for _ in range(args.repeats)]
    each = ", ".join(f"{s:,.0f}" for s in speeds)
    print(
        f"{game}, fused A2C reference, {cfg.num_processes} envs x {cfg.num_steps} steps, "
        f"{args.steps} env steps a call: "
        f"{np.median(speeds):,.0f} env steps/s (median of {args.repeats}: {each})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
