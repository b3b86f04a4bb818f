"""`bin/bench`: env steps/s of each phase, through the training code itself (the Trainer's phases).

Each measurement runs a short warm-up phase first (compilation), then times one whole phase of
`--steps` env steps, env start included. The emulator alone (random actions, no learner) is the
ceiling. `--repeats N` runs every measurement N times in the same process and reports the median.
Peak memory is the process's peak resident set over all measurements, paper-config networks.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tapd_jax.config import ATARI_GAMES, Config
from tapd_jax.envs import make_env
from tapd_jax.methods import Phase

MEASURES = ("emulator", "progress", "progress_laterals", "compress", "explore", "fisher")


def _emulator(cfg: Config, game: str, steps: int) -> float:
    env = make_env(cfg, game, seed=0)
    rng = np.random.default_rng(0)
    env.reset()
    for _ in range(50):  # warm-up
        env.step(rng.integers(0, 4, cfg.num_processes))
    n = -(-steps // cfg.num_processes)
    actions = rng.integers(0, 4, (n, cfg.num_processes))
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    elapsed = time.perf_counter() - start
    env.close()
    return n * cfg.num_processes / elapsed


def _timed_phase(trainer, kind: str, game: str, steps: int, warmup: int) -> float:
    run = getattr(trainer, kind)
    run(0, Phase(kind, game, 0, warmup))
    start = time.perf_counter()
    run(1, Phase(kind, game, 0, steps))
    return time.perf_counter() - start


def run_bench(game: str, steps: int, only: tuple[str, ...], cfg: Config, repeats: int = 1) -> dict:
    """{"results": {measure: {"env_steps_per_s" or "seconds": median, "runs": [...], ...}}, ...}."""
    from tapd_jax.phases import Trainer

    runs: dict[str, list[float]] = {name: [] for name in only}
    per_update = cfg.num_steps * cfg.num_processes
    done = -(-steps // per_update) * per_update  # a phase runs whole rollouts
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, Path(tmp), progress_bar=False, tensorboard=False)
        for _ in range(repeats):
            for name in only:
                if name == "emulator":
                    runs[name].append(_emulator(cfg, game, steps))
                elif name == "fisher":
                    n = cfg.num_steps_fisher * cfg.batch_size_fisher
                    trainer.fisher(0, Phase("fisher", game, 0, cfg.batch_size_fisher))  # compile
                    start = time.perf_counter()
                    trainer.fisher(1, Phase("fisher", game, 0, n))
                    runs[name].append(time.perf_counter() - start)
                else:
                    # laterals as a run has them: progress and explore read the KB once it holds
                    # something (every phase but the first); compress distils a teacher that read it
                    trainer.compresses_done = 0 if name == "progress" else 1
                    trainer.active_laterals = name != "progress"
                    kind = "progress" if name.startswith("progress") else name
                    runs[name].append(done / _timed_phase(trainer, kind, game, steps, 2 * per_update))
        trainer.logger.close()
        trainer.checkpointer.close()
    results: dict[str, dict] = {}
    emulator = float(np.median(runs["emulator"])) if "emulator" in runs else None
    for name, values in runs.items():
        key = "seconds" if name == "fisher" else "env_steps_per_s"
        results[name] = {key: float(np.median(values)), "runs": values}
        if name == "fisher":
            results[name]["samples"] = cfg.num_steps_fisher * cfg.batch_size_fisher
        elif emulator:
            results[name]["ratio_to_emulator"] = results[name]["env_steps_per_s"] / emulator
    return {
        "game": game,
        "steps": steps,
        "repeats": repeats,
        "num_processes": cfg.num_processes,
        "num_steps": cfg.num_steps,
        "results": results,
        "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
        "machine": f"{platform.processor() or platform.machine()}, {_cpu_count()} cores, python {platform.python_version()}",
        "jax_devices": _devices(),
    }


def _cpu_count() -> int:
    import os

    return len(os.sched_getaffinity(0))


def _devices() -> str:
    import jax

    return ", ".join(str(d) for d in jax.devices())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bin/bench", description=__doc__)
    p.add_argument("--game", default="Pong", choices=ATARI_GAMES)
    p.add_argument("--steps", type=int, default=20_000, help="env steps per measurement (default 20000)")
    p.add_argument("--only", default=",".join(MEASURES), help=f"comma-separated subset of {','.join(MEASURES)}")
    p.add_argument("--repeats", type=int, default=1, help="runs of every measurement; the median is reported (default 1)")
    p.add_argument("--json", help="also write the results here")
    args = p.parse_args(argv)
    only = tuple(s.strip() for s in args.only.split(",") if s.strip())
    unknown = set(only) - set(MEASURES)
    error = (f"unknown measures {sorted(unknown)}" if unknown else "--steps must be positive" if args.steps <= 0
             else "--repeats must be positive" if args.repeats <= 0 else "no measures given" if not only else None)
    if error:
        print(f"bin/bench: error: {error}", file=sys.stderr)
        return 2
    out = run_bench(args.game, args.steps, only, Config(), args.repeats)
    print(f"{args.game}, {out['num_processes']} envs x {out['num_steps']} steps, {out['machine']}, jax on {out['jax_devices']}"
          + (f", median of {args.repeats} runs" if args.repeats > 1 else ""))
    print(f"{'measure':<20}{'env steps/s':>14}{'x emulator':>12}{'seconds':>10}")
    for name, r in out["results"].items():
        sps = f"{r['env_steps_per_s']:.0f}" if "env_steps_per_s" in r else "-"
        ratio = f"{r['ratio_to_emulator']:.2f}" if "ratio_to_emulator" in r else "-"
        secs = f"{r['seconds']:.1f}" if "seconds" in r else "-"
        print(f"{name:<20}{sps:>14}{ratio:>12}{secs:>10}")
    print(f"peak memory {out['peak_rss_gib']:.2f} GiB")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0
