"""What several test files share: made-up rollouts; a JAX-native env that compiles in no time;
made-up finished runs with their CSVs (the
continual-learning metrics' fixtures); every method's real tiny runs; reading what runs wrote. Test
files import from here, never from each other."""

import csv
import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import yaml

from tapd_jax.analysis import metrics
from tapd_jax.core.batch import Rollout
from tapd_jax.envs.games import MINATAR_CHANNELS, MINATAR_SPEC
from tapd_jax.envs.gymnax import EnvState, StepOut
from tapd_jax.experiment import methods
from tapd_jax.experiment.config import MOVED_TO_DESIGN, PAPER_LITERAL, Config


def rollout(
    T=4,
    N=3,
    obs_shape=(4, 84, 84),
    *,
    seed=0,
    num_actions=4,
    rewards=None,
    terminals=None,
    resets=None,
) -> Rollout:
    """A made-up rollout: uint8 frames for image shapes, normal floats for vectors; sign rewards and
    20% terminals unless given; no truncations."""
    rng = np.random.default_rng(seed)
    if len(obs_shape) == 3:
        obs = rng.integers(0, 256, (T + 1, N, *obs_shape), dtype=np.uint8)
    else:
        obs = rng.normal(size=(T + 1, N, *obs_shape)).astype(np.float32)
    return Rollout(
        obs=obs,
        actions=rng.integers(0, num_actions, (T, N)).astype(np.int32),
        rewards=np.sign(rng.normal(size=(T, N))).astype(np.float32)
        if rewards is None
        else np.asarray(rewards, np.float32),
        terminals=(rng.random((T, N)) < 0.2) if terminals is None else np.asarray(terminals, bool),
        truncations=np.zeros((T, N), bool),
        truncation_values=np.zeros((T, N), np.float32),
        resets=np.zeros((T, N), bool) if resets is None else np.asarray(resets, bool),
    )


@dataclasses.dataclass(frozen=True)
class CountingEnv:
    """A JAX-native vector env (`envs.gymnax.JaxMinAtar`'s interface and MinAtar's frames and
    actions) whose step compiles in no time, for tests of what drives envs rather than of a game
    (a gymnax game's step takes seconds to compile into every program that holds it). Env i's
    frame lights cell (t mod 10, action) of channel i (t: its episode's step count, starting at
    i mod 7 after the reset, at 0 after an episode's end); the reward is 1 where the action is
    t mod 6, plus 1 at random (1 in 4, from the state's key); an episode ends (terminal) at
    t = 4 + i, or is cut at max_episode_steps (truncated): at 7, envs 4-7 are cut in every 5
    consecutive steps."""

    num_envs: int
    max_episode_steps: int

    @property
    def spec(self):
        return MINATAR_SPEC

    def _frame(self, t, actions):
        rows = jnp.arange(self.num_envs)
        frames = jnp.zeros((self.num_envs, MINATAR_CHANNELS, 10, 10), bool)
        return frames.at[rows, rows % MINATAR_CHANNELS, t % 10, actions % 10].set(True)

    def reset(self, seed: int):
        start = jnp.arange(self.num_envs, dtype=jnp.int32) % 7
        zeros = jnp.zeros(self.num_envs, jnp.int32)
        state = EnvState(start, jax.random.PRNGKey(seed), zeros.astype(jnp.float32), zeros)
        return state, self._frame(start, zeros)

    def step(self, state: EnvState, actions):
        key, sub = jax.random.split(state.key)
        t = state.inner + 1
        bonus = jax.random.uniform(sub, (self.num_envs,)) < 1 / 4
        reward = (actions == state.inner % 6).astype(jnp.float32) + bonus
        terminal = t >= 4 + jnp.arange(self.num_envs)
        truncated = (t >= self.max_episode_steps) & ~terminal
        ended = terminal | truncated
        final = self._frame(t, actions)
        restart = jnp.where(ended, 0, t)
        obs = jnp.where(ended[:, None, None, None], self._frame(restart, 0 * actions), final)
        score, length = state.score + reward, state.length + 1
        out = StepOut(obs, reward, terminal, truncated, final, ended, score, length)
        keep = ~ended
        return EnvState(restart, key, jnp.where(keep, score, 0.0), jnp.where(keep, length, 0)), out


# ---- made-up runs: two MinAtar tasks, normalised by hand ----
A, B = "MinAtar/Breakout", "MinAtar/SpaceInvaders"
RANDOM, REFERENCE = {A: 1.0, B: 0.0}, {A: 5.0, B: 10.0}  # n_A(s) = (s - 1) / 4, n_B(s) = s / 10
NORM = metrics.Normaliser(RANDOM, REFERENCE)
CONFIG = dict(
    tasks=[A, B],
    reference_scores=REFERENCE,
    num_visits=2,
    num_env_steps_progress=100,
    num_env_steps_compress=10,
    num_processes=2,
    num_steps=5,
    num_steps_fisher=1,
    batch_size_fisher=4,
    eval_steps=10,
    **{k: getattr(Config(), k) for k in PAPER_LITERAL},  # as today's runs record them
)
# raw scores after each visit (A v1, B v1, A v2, B v2): network -> [{task: score}] per evaluation
PC = {
    "kb": [{A: 5, B: 0}, {A: 3, B: 8}, {A: 5, B: 6}, {A: 4, B: 9}],
    "active": [{A: 5, B: 1}, {A: 1, B: 10}, {A: 6, B: 0}, {A: 1, B: 10}],
}
FINETUNE = {"kb": [{A: 5, B: 0}, {A: 1, B: 10}, {A: 5, B: 2}, {A: 2, B: 9}]}


def write_csv(path, name, rows):
    with (path / f"{name}.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]) if rows else ["phase_index"])
        w.writeheader()
        w.writerows(rows)


def read_csv(path) -> list[dict[str, str]]:
    with Path(path).open() as f:
        return list(csv.DictReader(f))


def assert_every_phase_once(run) -> None:
    """phases.csv holds each phase of the schedule once, in order, and no train log a row twice."""
    rows = read_csv(run / "phases.csv")
    assert [int(r["phase_index"]) for r in rows] == list(range(len(rows)))
    for log in run.glob("train_*.csv"):
        keys = [(r["phase_index"], r["env_step"]) for r in read_csv(log)]
        assert len(keys) == len(set(keys)), log


def make_run(root, name, method, seed, scores, episodes=(), **config):
    """A finished run of `method`: its schedule's phases.csv, results.csv from `scores` (the k-th
    evaluation of the schedule gets scores[network][k]), episodes [(phase_index, env_step, task,
    score)]."""
    path = root / name
    path.mkdir(parents=True)
    values = {**CONFIG, **config, "method": method, "seed": seed}
    (path / "config.yaml").write_text(yaml.safe_dump(values))
    # the report's keys stay in config.yaml, as every run before design files wrote them
    run_keys = {k: v for k, v in values.items() if k not in MOVED_TO_DESIGN}
    schedule = methods.schedule(
        Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in run_keys.items()})
    )
    evaluations = [(i, p) for i, p in enumerate(schedule) if p.kind == "evaluate"]
    results = [
        dict(
            env_step=0,
            phase_index=i,
            after_task=p.task,
            visit=p.visit,
            eval_task=t,
            network=network,
            score=s,
            episodes=1,
            agent_steps=10,
        )
        for network, per_eval in scores.items()
        for (i, p), cells in zip(evaluations, per_eval, strict=False)
        for t, s in cells.items()
    ]
    write_csv(path, "results", results)
    write_csv(
        path,
        "phases",
        [
            dict(
                phase_index=i,
                env_step=0,
                kind=p.kind,
                label=p.label,
                task=p.task,
                visit=p.visit,
                env_steps=0,
                wall_s=30.0,
                resumed=0,
            )
            for i, p in enumerate(schedule)
        ],
    )
    write_csv(
        path,
        "episodes",
        [
            dict(
                phase_index=i,
                env_step=k,
                phase="progress",
                task=t,
                visit=schedule[i].visit,
                score=s,
                length=5,
            )
            for i, k, t, s in episodes
        ],
    )
    write_csv(path, "train_progress", [])
    return path


# ---- real runs: every method of the registry on the tiny MinAtar config ----
TINY = Path(__file__).resolve().parent / "minatar_tiny.yaml"


def sweep_of_every_method(out: Path) -> tuple[Path, dict[str, Path]]:
    """A sweep directory of every method bin/sweep runs by default, on the tiny config (seed 0,
    one visit), each run trained in this process by the body of the sweep's Ray task
    (commands.sweep_runs.run_point), then the sweep's report -> (out, {sweep name: run dir})."""
    from tapd_jax.analysis.sweep_report import build_sweep_report
    from tapd_jax.commands import sweep

    points = sweep.parse_grid(
        str(TINY), sweep._parser().get_default("methods"), "0", ["num_visits=1"]
    )
    out.mkdir(parents=True)
    (out / "config.yaml").write_text(TINY.read_text())
    for point in points:
        sweep.run_point(str(out), point.name, point.overrides)
    build_sweep_report(out)
    return out, {p.name.split("_s")[0]: out / "runs" / p.name for p in points}


def cartpole_a2c(runs_dir, name: str, visits: int, steps: int, *more: str) -> list[str]:
    """bin/train's arguments for a small a2c run on CartPole in runs_dir/name (no progress bar,
    no TensorBoard): `visits` visits of `steps` env steps, then `more`."""
    return [
        *("--runs-dir", str(runs_dir), "--name", name, "--no-progress", "--no-tensorboard"),
        *("--method", "a2c", "--tasks", "CartPole-v1", "--num-visits", str(visits)),
        *("--num-env-steps-progress", str(steps), *more),
    ]
