"""What a run's Config sets below it: the core's hyperparameter records (`core.hparams`) and the
run's envs. The one place where the Config's names meet the core's and the envs' arguments."""

from __future__ import annotations

from tapd_jax.core import hparams
from tapd_jax.envs.gymnax import JaxMinAtar
from tapd_jax.envs.meta import MetaEnv
from tapd_jax.experiment.config import Config


def hyperparams(cfg: Config) -> hparams.Hyperparams:
    return hparams.Hyperparams(
        optimiser=hparams.Optimiser(
            lr=cfg.lr, alpha=cfg.alpha, eps=cfg.eps, max_grad_norm=cfg.max_grad_norm
        ),
        network=hparams.Network(
            mlp_hidden=tuple(cfg.mlp_hidden), value_adaptor_init=cfg.value_adaptor_init
        ),
        a2c=hparams.A2C(
            gamma=cfg.gamma, value_coef=cfg.value_loss_coef, entropy_coef=cfg.entropy_coef
        ),
        explore=hparams.Explore(
            forward_target=cfg.forward_target,
            eps=cfg.intrinsic_eps,
            episodic=cfg.intrinsic_episodic,
            reward_norm=cfg.intrinsic_reward_norm,
        ),
        distill_temperature=cfg.distill_temperature,
    )


def make_env(
    cfg: Config, task: str, seed: int, *, training: bool = True, num_envs: int | None = None
) -> MetaEnv:
    """`task`'s host vector env: num_envs (default cfg.num_processes) games, the config's sticky
    actions, no-op starts and episode cut."""
    return MetaEnv(
        task,
        num_envs or cfg.num_processes,
        seed,
        training=training,
        sticky_action_prob=cfg.sticky_action_prob,
        noop_max=cfg.noop_max,
        max_episode_frames=cfg.max_episode_frames,
    )


def make_jax_env(cfg: Config, task: str, num_envs: int | None = None) -> JaxMinAtar:
    """`task`'s JAX-native vector env: num_envs (default cfg.num_processes) games, the config's
    sticky actions and episode cut."""
    return JaxMinAtar(
        task, num_envs or cfg.num_processes, cfg.sticky_action_prob, cfg.max_episode_frames
    )
