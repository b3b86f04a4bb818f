"""Command lines: `bin/train` and `bin/evaluate`. User errors are one line on stderr and exit status 2."""

from __future__ import annotations

import argparse
import contextlib
import datetime
import os
import shutil
import signal
import sys
from pathlib import Path

from tapd_jax import config as config_lib
from tapd_jax.checkpoint import CheckpointError

EXIT_USAGE = 2


class UsageError(Exception):
    """A user error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line instead of usage + message
        raise UsageError(message)


def _train_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="bin/train", description="Train a continual-RL method on the Meta-Environment.")
    p.add_argument("--config", help="YAML config (default: the paper's table, configs/paper.yaml)")
    p.add_argument("--name", help="run name: the run directory is <runs-dir>/<name>")
    p.add_argument("--runs-dir", default="runs", help="parent of run directories (default: runs)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    p.add_argument("--resume", metavar="RUN_DIR", help="go on with a run from its newest checkpoint (its own config)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-tensorboard", action="store_true", help="CSV logs only")
    group = p.add_argument_group("config overrides (one per config key; lists comma-separated)")
    for name in config_lib.FIELDS:
        group.add_argument(f"--{name.replace('_', '-')}", dest=f"cfg_{name}", metavar="V", help=config_lib.field_doc(name))
    return p


def _overrides(args: argparse.Namespace) -> dict:
    out = {}
    for name in config_lib.FIELDS:
        text = getattr(args, f"cfg_{name}")
        if text is not None:
            out[name] = config_lib.parse_cli_value(name, text)
    if "variation" in out:  # --variation N implies --method tapd
        if out.setdefault("method", "tapd") != "tapd":
            raise UsageError(f"--variation needs --method tapd, not {out['method']!r}")
    return out


def _run(main, prog: str, argv: list[str] | None) -> int:
    try:
        return main(argv)
    except (UsageError, config_lib.ConfigError, CheckpointError) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_USAGE


def train_main(argv: list[str] | None = None) -> int:
    return _run(_train, "bin/train", argv)


def _train(argv: list[str] | None) -> int:
    args = _train_parser().parse_args(argv)
    from tapd_jax.phases import NumericalError, Stopped, Trainer

    kw = dict(progress_bar=not args.no_progress, tensorboard=not args.no_tensorboard)
    if args.resume:
        if args.config or _overrides(args) or args.name or args.overwrite:
            raise UsageError("--resume takes the run's own config: give no --config, --name, --overwrite or overrides")
        run_dir = Path(args.resume)
        if not run_dir.is_dir():
            raise UsageError(f"--resume: no run directory {run_dir}")
        trainer = Trainer.resume(run_dir, **kw)
        first, done = trainer.start
        print(f"resuming {run_dir} at phase {first + 1}/{len(trainer.schedule)}, {done} env steps into it "
              f"(run env step {trainer.env_step}); envs restart from fresh seeded resets", file=sys.stderr)
    else:
        cfg = config_lib.load(args.config, _overrides(args))
        from tapd_jax.envs import run_spec
        from tapd_jax.methods import run_tasks

        try:
            run_spec(run_tasks(cfg))
        except ValueError as e:
            raise config_lib.ConfigError(f"config key 'tasks': {e}") from None
        name = args.name or f"{cfg.method}_seed{cfg.seed}_{datetime.datetime.now():%Y%m%d-%H%M%S}"
        run_dir = Path(args.runs_dir) / name
        if run_dir.exists():
            if not args.overwrite:
                raise UsageError(f"run directory {run_dir} exists (use --resume {run_dir} or --overwrite)")
            shutil.rmtree(run_dir)
        trainer = Trainer(cfg, run_dir, **kw)
        print(f"run directory: {run_dir}", file=sys.stderr)

    with _stop_on_signals(trainer):
        try:
            final = trainer.run()
        except Stopped as e:
            where = f"checkpoint {e.checkpoint}" if e.checkpoint else "no checkpoint yet"
            print(f"bin/train: stopped by signal {e.signum}; {where}; resume with: bin/train --resume {run_dir}", file=sys.stderr)
            return 128 + e.signum
        except NumericalError as e:
            print(f"bin/train: numerical fault: {e}", file=sys.stderr)
            return 3
    print(f"final checkpoint: {final}")
    print(f"evaluate with: bin/evaluate --checkpoint {final}")
    return 0


@contextlib.contextmanager
def _stop_on_signals(trainer):
    """SIGINT/SIGTERM: finish the current update, checkpoint, exit 130/143; a second one exits at once."""

    def handler(signum, _frame):
        if trainer.stop_signal is not None:
            os._exit(128 + signum)
        trainer.request_stop(signum)
        print(f"\nbin/train: signal {signum}: stopping after this update (again to quit at once)", file=sys.stderr)

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)


def _evaluate_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="bin/evaluate", description="Evaluate a checkpoint: mean raw game score over N episodes.")
    p.add_argument("--checkpoint", required=True, help="a checkpoint directory, or a run directory (its newest)")
    p.add_argument("--episodes", type=int, help="episodes per game (default: the run's eval_episodes)")
    p.add_argument("--games", help="comma-separated games (default: every task of the run)")
    p.add_argument("--network", choices=("active", "kb", "both"), default="active", help="which network acts")
    p.add_argument("--sample", action="store_true", help="sample actions instead of the greedy argmax")
    p.add_argument("--seed", type=int, default=0, help="seed of the evaluation envs and sampling")
    return p


def evaluate_main(argv: list[str] | None = None) -> int:
    return _run(_evaluate, "bin/evaluate", argv)


def _evaluate(argv: list[str] | None) -> int:
    args = _evaluate_parser().parse_args(argv)
    from tapd_jax import checkpoint as ckpt
    from tapd_jax.envs import run_spec
    from tapd_jax.evaluation import evaluate
    from tapd_jax.methods import run_tasks
    from tapd_jax.state import networks, new_agent
    from tapd_jax.steps import make_a2c_steps

    path = ckpt.resolve(args.checkpoint)
    meta = ckpt.read_meta(path)
    cfg = config_lib.from_dict(meta["config"])
    episodes = args.episodes if args.episodes is not None else cfg.eval_episodes
    if episodes <= 0:
        raise UsageError(f"--episodes must be positive, got {episodes}")
    games = tuple(g.strip() for g in args.games.split(",")) if args.games else tuple(cfg.tasks)
    spec = run_spec(run_tasks(cfg))
    for game in games:
        if run_spec((game,)) != spec:
            raise UsageError(f"game {game!r} does not fit the run's networks ({spec})")
    agent = ckpt.restore(path, new_agent(cfg, spec))
    steps = make_a2c_steps(networks(cfg, spec)[0], cfg)
    nets = ("active", "kb") if args.network == "both" else (args.network,)
    print(f"checkpoint {path} (env step {meta['env_step']}), {episodes} episodes, {'sampled' if args.sample else 'greedy'}")
    print(f"{'game':<16}{'network':<9}{'mean':>10}{'std':>10}{'min':>10}{'max':>10}")
    for game in games:
        for net in nets:
            result = evaluate(
                cfg, steps, agent, game, episodes=episodes, network=net, laterals=meta["laterals"],
                greedy=not args.sample, seed=args.seed,
            )
            s = _stats(result.scores)
            print(f"{game:<16}{net:<9}{s['mean']:>10.2f}{s['std']:>10.2f}{s['min']:>10.1f}{s['max']:>10.1f}")
    return 0


def _stats(scores: list[float]) -> dict[str, float]:
    import numpy as np

    a = np.asarray(scores, np.float64)
    return {"mean": float(a.mean()), "std": float(a.std()), "min": float(a.min()), "max": float(a.max())}
