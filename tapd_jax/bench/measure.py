"""What `bin/bench` measures: env steps/s of each phase through the training code itself (the
runner, the loop and the learners of a real run), the emulator alone, the PyTorch loop and the
fused reference beside them, and XLA's FLOP count of a progress env step.

Each measurement runs a short warm-up phase first (compilation), then times one whole phase of
`steps` env steps, env start included (the wall time phases.csv records); `repeats` runs every
measurement that many times in one process, and the median is reported.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import resource
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from tapd_jax.bench import fused_reference, torch_baseline
from tapd_jax.core.batch import Rollout
from tapd_jax.core.state import new_agent
from tapd_jax.envs.games import run_spec
from tapd_jax.experiment.config import Config
from tapd_jax.experiment.methods import Phase, fisher_samples, run_tasks
from tapd_jax.experiment.runfiles import PHASES
from tapd_jax.training.learners import RunSteps
from tapd_jax.training.rollout import DeviceCollector, make_collector
from tapd_jax.training.runner import Runner
from tapd_jax.training.settings import hyperparams

MEASURES = ("emulator", "progress", "progress_laterals", "compress", "explore", "fisher")


# the PyTorch reference loop (`torch_baseline`, MinAtar games, `--torch`): A2C without and with
# laterals
TORCH_MEASURES = {"torch_progress": False, "torch_progress_laterals": True}
# the same A2C fused into one jitted scan of many cycles (`fused_reference`, `--reference`): the
# bound of what restructuring the learner could reach
REFERENCE_MEASURE = "fused_reference"
# what each measure is compared with in the "x torch" column (compress: the loop with laterals,
# the compress speed target's reference)
# on JAX-native games every phase is also timed through the unfused loop (`fused: false`), under
# its name with this suffix, and the fused one's "x unfused" ratio is given
UNFUSED = "_unfused"
TORCH_REFERENCE = {
    "progress": "torch_progress",
    "progress_laterals": "torch_progress_laterals",
    "compress": "torch_progress_laterals",
    REFERENCE_MEASURE: "torch_progress",
}


def _emulator(cfg: Config, game: str, steps: int) -> float:
    """Env steps/s of the envs alone, uniform random actions: the host's vector env stepped in a
    plain loop, or a JAX-native game's jitted scan (the collector a run uses, no learner)."""

    collector = make_collector(cfg, game, seed=0)
    n_actions, n = collector.env.spec.num_actions, cfg.num_processes
    if not isinstance(collector, DeviceCollector):
        env, rng = collector.env, np.random.default_rng(0)
        for _ in range(50):  # warm-up
            env.step(rng.integers(0, n_actions, n))
        actions = rng.integers(0, n_actions, (-(-steps // n), n))
        start = time.perf_counter()
        for a in actions:
            env.step(a)
        elapsed = time.perf_counter() - start
        env.close()
        return actions.size / elapsed

    def act(key, obs):
        key, sub = jax.random.split(key)
        return jax.random.randint(sub, (n,), 0, n_actions), key, None

    key, _, _ = collector.collect(act, None, jax.random.PRNGKey(0))  # warm-up (and compilation)
    rollouts = -(-steps // (cfg.num_steps * n))
    start = time.perf_counter()
    for _ in range(rollouts):
        key, batch, _ = collector.collect(act, None, key)
    jax.block_until_ready(batch.obs)
    return rollouts * cfg.num_steps * n / (time.perf_counter() - start)


# the A2C measures whose arithmetic `flops_per_env_step` counts (laterals on or off)
FLOP_MEASURES = {"progress": False, "progress_laterals": True}


def flops_per_env_step(cfg: Config, game: str, *, laterals: bool) -> dict[str, float]:
    """Floating-point operations of one progress env step as XLA compiles it (its cost analysis of
    the programs a run executes): the acting step on num_processes frames (KB and active column when
    `laterals`) and the A2C update on a rollout, per env step -> {"act", "update", "total"} in FLOP.
    Times env steps/s, the GFLOP/s a measured or a target speed asks of the machine."""

    spec = run_spec(run_tasks(cfg))
    a2c = RunSteps.build(cfg, spec).a2c
    # the active column and the KB it reads, whichever method the config names
    agent = new_agent(hyperparams(cfg), spec, cfg.seed, cfg.num_processes, {"active", "kb"})
    T, N = cfg.num_steps, cfg.num_processes
    frames = np.zeros((N, *spec.obs_shape), spec.obs_dtype)

    def flops(fn, *args, **kwargs) -> float:
        cost = fn.lower(*args, **kwargs).compile().cost_analysis()
        return float((cost[0] if isinstance(cost, list) else cost)["flops"])

    active, kb = agent.active.params, agent.kb.params
    if laterals:
        act = flops(a2c.act_keeping_kb, active, kb, frames, agent.key)
        kb_acts = a2c.act_keeping_kb(active, kb, frames, agent.key)[3]
        kept = jax.tree.map(
            lambda x: np.broadcast_to(x, (T, *x.shape)), kb_acts
        )  # the KB activations acting keeps
    else:
        act, kept = flops(a2c.act, active, None, frames, agent.key, laterals=False), None
    zeros = np.zeros((T, N), np.float32)
    batch = Rollout(
        obs=np.zeros((T + 1, *frames.shape), frames.dtype),
        actions=zeros.astype(np.int32),
        rewards=zeros,
        terminals=zeros.astype(bool),
        truncations=zeros.astype(bool),
        truncation_values=zeros,
        resets=zeros.astype(bool),
        kb_activations=kept,
    )
    update = flops(a2c.update, agent.active, kb, batch, laterals=laterals)
    return {"act": act / N, "update": update / (T * N), "total": act / N + update / (T * N)}


def bench_schedule(
    game: str, steps: int, only: tuple[str, ...], cfg: Config
) -> list[tuple[Phase, str | None]]:
    """The phases one repeat runs, each with the measure it times (None: a warm-up that compiles, or
    a phase that brings the run where the measure needs it: laterals read the KB once it holds a
    compress, and a compress distils a teacher that read it)."""
    warm = 2 * cfg.num_steps * cfg.num_processes
    out: list[tuple[Phase, str | None]] = []

    def add(kind: str, measure: str | None, n: int = steps) -> None:
        out.append((Phase(kind, game, 0, n if measure else warm), measure))

    if "progress" in only:
        add("progress", None)
        add("progress", "progress")
    if {"progress_laterals", "compress", "explore"} & set(only):
        add("compress", None)
        add("progress", None)  # from here on the active column reads the KB
    if "progress_laterals" in only:
        add("progress", "progress_laterals")
    for kind in ("compress", "explore"):
        if kind in only:
            add(kind, None)
            add(kind, kind)
    if "fisher" in only:
        out.append((Phase("fisher", game, 0, cfg.batch_size_fisher), None))
        out.append((Phase("fisher", game, 0, fisher_samples(cfg)), "fisher"))
    return out


def _timed_phases(cfg: Config, schedule: list[tuple[Phase, str | None]]) -> dict[str, float]:
    """Runs the schedule through the Runner (the training loop itself, no checkpoints) -> each
    measure's env steps/s (the Fisher's: its seconds), from the phases.csv rows."""

    with tempfile.TemporaryDirectory() as tmp:
        Runner(
            cfg,
            Path(tmp),
            progress_bar=False,
            tensorboard=False,
            schedule=[p for p, _ in schedule],
            save_checkpoints=False,
        ).run()
        rows = PHASES.read(tmp)
    out = {}
    for (_, measure), row in zip(schedule, rows, strict=True):
        if measure == "fisher":
            out[measure] = float(row["wall_s"])
        elif measure:
            out[measure] = int(row["env_steps"]) / float(row["wall_s"])
    return out


def run_bench(
    game: str,
    steps: int,
    only: tuple[str, ...],
    cfg: Config,
    repeats: int = 1,
    *,
    unfused: bool = False,
) -> dict:
    """{"results": {measure: {"env_steps_per_s" or "seconds": median, "runs": [...], ...}}, ...}.

    Each repeat is a fresh run (so the first progress phase again reads no KB), compiled in its
    own warm-up phases; every phase is timed whole, env start included. `unfused`: each repeat
    also runs the phases through the unfused loop (measures named <measure>_unfused)."""
    schedule = bench_schedule(game, steps, only, cfg)
    timed = [name for _, name in schedule if name]
    runs: dict[str, list[float]] = {name: [] for name in only}
    runs.update({name + UNFUSED: [] for name in timed if unfused})
    for _ in range(repeats):
        if "emulator" in only:
            runs["emulator"].append(_emulator(cfg, game, steps))
        for name, value in _timed_phases(cfg, schedule).items():
            runs[name].append(value)
        if unfused:
            loop_cfg = dataclasses.replace(cfg, fused=False)
            for name, value in _timed_phases(loop_cfg, schedule).items():
                runs[name + UNFUSED].append(value)
        for name, laterals in TORCH_MEASURES.items():
            if name in only:
                runs[name].append(torch_baseline.run(cfg, game, steps, laterals=laterals))
        if REFERENCE_MEASURE in only:
            runs[REFERENCE_MEASURE].append(fused_reference.env_steps_per_s(cfg, game, steps))
    results = _medians(runs, cfg)
    _ratios(results, cfg, game)
    return {
        "game": game,
        "steps": steps,
        "repeats": repeats,
        "num_processes": cfg.num_processes,
        "num_steps": cfg.num_steps,
        "results": results,
        "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
        "machine": f"{platform.processor() or platform.machine()}, {_cpu_count()} cores, "
        f"python {platform.python_version()}",
        "jax_devices": _devices(),
    }


def _medians(runs: dict[str, list[float]], cfg: Config) -> dict[str, dict]:
    results: dict[str, dict] = {}
    for name, values in runs.items():
        fisher = name.removesuffix(UNFUSED) == "fisher"
        key = "seconds" if fisher else "env_steps_per_s"
        results[name] = {key: float(np.median(values)), "runs": values}
        if fisher:
            results[name]["samples"] = fisher_samples(cfg)
    return results


def _ratios(results: dict[str, dict], cfg: Config, game: str) -> None:
    """Each measure's ratios, of medians of the same repeats (so one host state): to the emulator,
    the PyTorch loop, its own unfused loop, and (progress) the fused reference."""
    emulator = results.get("emulator", {}).get("env_steps_per_s")
    for name, r in results.items():
        if emulator and "env_steps_per_s" in r and name != "emulator":
            r["ratio_to_emulator"] = r["env_steps_per_s"] / emulator
        loop = results.get(name + UNFUSED, {})
        if "env_steps_per_s" in loop:
            r["ratio_to_unfused"] = r["env_steps_per_s"] / loop["env_steps_per_s"]
        elif "seconds" in loop:
            r["ratio_to_unfused"] = loop["seconds"] / r["seconds"]  # a speed-up, as the others
    if "progress" in results and REFERENCE_MEASURE in results:
        results["progress"]["ratio_to_reference"] = (
            results["progress"]["env_steps_per_s"] / results[REFERENCE_MEASURE]["env_steps_per_s"]
        )
    for name, laterals in FLOP_MEASURES.items():
        if name in results:
            per_step = flops_per_env_step(cfg, game, laterals=laterals)["total"]
            results[name]["mflop_per_env_step"] = per_step / 1e6
            results[name]["gflop_per_s"] = per_step * results[name]["env_steps_per_s"] / 1e9
    for name, reference in TORCH_REFERENCE.items():
        if (
            name in results and reference in results
        ):  # medians of the same repeats, so one host state
            results[name]["ratio_to_torch"] = (
                results[name]["env_steps_per_s"] / results[reference]["env_steps_per_s"]
            )


def _cpu_count() -> int:

    return len(os.sched_getaffinity(0))


def _devices() -> str:

    return ", ".join(str(d) for d in jax.devices())
