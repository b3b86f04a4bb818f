"""The speed reference of `bin/bench --torch`: a plain PyTorch A2C host loop on MinAtar.

What a researcher would write first, so that tapd_jax's speed is judged against it on the same
machine in the same run: a gymnasium `SyncVectorEnv` of the reference minatar envs (full action
set, sticky actions as the config says), channels zero-padded to 10, the column of `core.networks`
at MinAtar size (conv 16 3x3 -> conv 32 3x3 -> dense 128 -> actor and critic), and, with laterals,
a frozen KB of the same shape whose activations feed the active column's adaptors (1x1 convs, a
128-128-128 MLP, a scalar for the value) as in the paper. A2C: n-step returns, RMSprop, gradient
clipping, the config's coefficients. Only its speed is used; tests/test_bench.py checks that its
networks give the JAX column's outputs and that its loop takes the JAX learner's A2C step (a
truncation ends its returns as a terminal does). Needs torch (`pip install -e '.[torch]'`).
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

from tapd_jax.envs.minatar import make_minatar_gym
from tapd_jax.experiment.config import Config


def _modules():
    import torch  # an optional extra, '.[torch]' (heavy): only bin/bench --torch imports it
    from torch import nn

    class Column(nn.Module):
        def __init__(self, channels: int, actions: int, laterals: bool):
            super().__init__()
            self.conv1, self.conv2 = nn.Conv2d(channels, 16, 3), nn.Conv2d(16, 32, 3)
            self.hidden, self.actor, self.critic = (
                nn.Linear(32 * 6 * 6, 128),
                nn.Linear(128, actions),
                nn.Linear(128, 1),
            )
            self.laterals = laterals
            if laterals:
                self.lat_conv1, self.lat_conv2 = nn.Conv2d(16, 16, 1), nn.Conv2d(32, 32, 1)
                self.lat_hidden = nn.Sequential(nn.Linear(128, 128), nn.ReLU(), nn.Linear(128, 128))
                self.lat_value = nn.Linear(1, 1)

        def forward(self, x, kb=None):
            acts = {}
            x = torch.relu(self.conv1(x))
            x = acts["conv1"] = x + self.lat_conv1(kb["conv1"]) if kb else x
            x = torch.relu(self.conv2(x))
            x = acts["conv2"] = x + self.lat_conv2(kb["conv2"]) if kb else x
            x = torch.relu(self.hidden(x.flatten(1)))
            x = acts["hidden"] = x + self.lat_hidden(kb["hidden"]) if kb else x
            value = self.critic(x)
            value = acts["value"] = value + self.lat_value(kb["value"]) if kb else value
            return self.actor(x), value[:, 0], acts

    return torch, Column


def _vector_env(game: str, num_envs: int, sticky: float, seed: int):

    return gym.vector.SyncVectorEnv(
        [lambda: make_minatar_gym(game, sticky_action_prob=sticky) for _ in range(num_envs)]
    )


def _frames(obs: np.ndarray, torch) -> object:
    """[N, 10, 10, C] bool -> [N, 10, 10, 10] float channels first, padded with zeros."""
    n, h, w, c = obs.shape
    padded = np.zeros((n, 10, h, w), np.float32)
    padded[:, :c] = obs.transpose(0, 3, 1, 2)
    return torch.from_numpy(padded)


def run(cfg: Config, game: str, steps: int, *, laterals: bool, seed: int = 0) -> float:
    """Env steps/s of `steps` env steps of A2C (after 2 warm-up rollouts), `cfg.num_processes` envs
    x `cfg.num_steps` steps per update, for MinAtar `game` (e.g. "MinAtar/Breakout")."""
    torch, Column = _modules()
    torch.manual_seed(seed)
    n, t_len = cfg.num_processes, cfg.num_steps
    env = _vector_env(game, n, cfg.sticky_action_prob, seed)
    actions_n = int(env.single_action_space.n)
    active = Column(10, actions_n, laterals)
    kb = Column(10, actions_n, False).requires_grad_(False) if laterals else None
    opt = torch.optim.RMSprop(active.parameters(), lr=cfg.lr, alpha=cfg.alpha, eps=cfg.eps)
    obs = _frames(env.reset(seed=seed)[0], torch)

    def kb_acts(x):
        return kb(x)[2] if kb is not None else None

    def rollout_and_update(obs):
        frames, acts, rewards, dones = [obs], [], [], []
        with torch.no_grad():
            for _ in range(t_len):
                logits, _, _ = active(frames[-1], kb_acts(frames[-1]))
                a = torch.distributions.Categorical(logits=logits).sample()
                next_obs, r, term, trunc, _ = env.step(a.numpy())
                acts.append(a)
                rewards.append(torch.from_numpy(np.sign(r).astype(np.float32)))
                dones.append(torch.from_numpy((term | trunc).astype(np.float32)))
                frames.append(_frames(next_obs, torch))
        x = torch.cat(frames)
        logits, values, _ = active(x, kb_acts(x))
        values = values.view(t_len + 1, n)
        ret = values[-1].detach()
        returns = []
        for t in reversed(range(t_len)):
            ret = rewards[t] + cfg.gamma * ret * (1.0 - dones[t])
            returns.append(ret)
        returns = torch.stack(returns[::-1])
        adv = returns - values[:-1]
        dist = torch.distributions.Categorical(logits=logits.view(t_len + 1, n, -1)[:-1])
        log_pi = dist.log_prob(torch.stack(acts))
        loss = (
            -(log_pi * adv.detach()).mean()
            + cfg.value_loss_coef * adv.pow(2).mean()
            - cfg.entropy_coef * dist.entropy().mean()
        )
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(active.parameters(), cfg.max_grad_norm)
        opt.step()
        return frames[-1]

    for _ in range(2):
        obs = rollout_and_update(obs)
    updates = -(-steps // (n * t_len))
    start = time.perf_counter()
    for _ in range(updates):
        obs = rollout_and_update(obs)
    elapsed = time.perf_counter() - start
    env.close()
    return updates * n * t_len / elapsed
