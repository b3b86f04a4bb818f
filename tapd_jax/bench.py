"""`bin/bench`: env steps/s of each phase, through the training code itself (the Trainer's phases).

Each measurement runs a short warm-up phase first (compilation, env start), then times one phase of
`--steps` env steps. The emulator alone (random actions, no learner) is the ceiling.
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


def run_bench(game: str, steps: int, only: tuple[str, ...], cfg: Config) -> dict:
    from tapd_jax.phases import Trainer

    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, Path(tmp), progress_bar=False, tensorboard=False)
        warmup = 2 * cfg.num_steps * cfg.num_processes
        emulator = _emulator(cfg, game, steps) if "emulator" in only or len(only) > 1 else None
        for name in only:
            if name == "emulator":
                sps = emulator
                results[name] = {"env_steps_per_s": sps}
                continue
            if name == "fisher":
                n = cfg.num_steps_fisher * cfg.batch_size_fisher
                trainer.fisher(0, Phase("fisher", game, 0, cfg.batch_size_fisher))  # compile
                start = time.perf_counter()
                trainer.fisher(1, Phase("fisher", game, 0, n))
                results[name] = {"samples": n, "seconds": time.perf_counter() - start}
                continue
            kind = "progress" if name.startswith("progress") else name
            # laterals as a run has them: progress and explore read the KB once it holds something
            # (every phase but the first); compress distils a teacher that read it
            trainer.compresses_done = 0 if name == "progress" else 1
            trainer.active_laterals = name != "progress"
            seconds = _timed_phase(trainer, kind, game, steps, warmup)
            done = -(-steps // (cfg.num_steps * cfg.num_processes)) * cfg.num_steps * cfg.num_processes
            results[name] = {"env_steps_per_s": done / seconds}
        trainer.logger.close()
        trainer.checkpointer.close()
    for r in results.values():
        if "env_steps_per_s" in r and emulator:
            r["ratio_to_emulator"] = r["env_steps_per_s"] / emulator
    return {
        "game": game,
        "steps": steps,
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
    p.add_argument("--json", help="also write the results here")
    args = p.parse_args(argv)
    only = tuple(s.strip() for s in args.only.split(",") if s.strip())
    unknown = set(only) - set(MEASURES)
    if unknown or args.steps <= 0:
        print(f"bin/bench: error: unknown measures {sorted(unknown)}" if unknown else "bin/bench: error: --steps must be positive", file=sys.stderr)
        return 2
    out = run_bench(args.game, args.steps, only, Config())
    print(f"{args.game}, {out['num_processes']} envs x {out['num_steps']} steps, {out['machine']}, jax on {out['jax_devices']}")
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
