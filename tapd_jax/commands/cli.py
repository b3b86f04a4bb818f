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

from tapd_jax.experiment import config as config_lib
from tapd_jax.experiment.methods import AGNOSTIC_METHOD
from tapd_jax.training.checkpoint import CheckpointError

EXIT_USAGE = 2


class UsageError(Exception):
    """A user error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line instead of usage + message
        raise UsageError(message)


def _train_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="bin/train", description="Train a continual-RL method on the Meta-Environment."
    )
    p.add_argument("--config", help="YAML config (default: the paper's table, configs/paper.yaml)")
    p.add_argument("--name", help="run name: the run directory is <runs-dir>/<name>")
    p.add_argument("--runs-dir", default="runs", help="parent of run directories (default: runs)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    p.add_argument(
        "--resume",
        metavar="RUN_DIR",
        help="go on with a run from its newest checkpoint (its own config)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-tensorboard", action="store_true", help="CSV logs only")
    p.add_argument(
        "--paper-literal",
        action="store_true",
        help="the paper's settings of the scale options (config.PAPER_LITERAL) under the other overrides",
    )
    group = p.add_argument_group("config overrides (one per config key; lists comma-separated)")
    for name in config_lib.FIELDS:
        group.add_argument(
            f"--{name.replace('_', '-')}",
            dest=f"cfg_{name}",
            metavar="V",
            help=config_lib.field_doc(name),
        )
    return p


def _overrides(args: argparse.Namespace) -> dict:
    out = dict(config_lib.PAPER_LITERAL) if getattr(args, "paper_literal", False) else {}
    for name in config_lib.FIELDS:
        text = getattr(args, f"cfg_{name}")
        if text is not None:
            out[name] = config_lib.parse_cli_value(name, text)
    if "variation" in out:  # --variation N implies the method with the task-agnostic phase
        if out.setdefault("method", AGNOSTIC_METHOD) != AGNOSTIC_METHOD:
            raise UsageError(f"--variation needs --method {AGNOSTIC_METHOD}, not {out['method']!r}")
    return out


def _run(main, prog: str, argv: list[str] | None) -> int:
    from tapd_jax.core import xla_cache

    xla_cache.enable()
    try:
        return main(argv)
    except (UsageError, config_lib.ConfigError, CheckpointError) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_USAGE


def train_main(argv: list[str] | None = None) -> int:
    return _run(_train, "bin/train", argv)


def _train(argv: list[str] | None) -> int:
    args = _train_parser().parse_args(argv)
    from tapd_jax.training.runner import NumericalError, Runner, Stopped

    kw = dict(progress_bar=not args.no_progress, tensorboard=not args.no_tensorboard)
    if args.resume:
        if args.config or _overrides(args) or args.name or args.overwrite:
            raise UsageError(
                "--resume takes the run's own config: give no --config, --name, --overwrite or overrides"
            )
        run_dir = Path(args.resume)
        if not run_dir.is_dir():
            raise UsageError(f"--resume: no run directory {run_dir}")
        runner = Runner.resume(run_dir, **kw)
        pos = runner.position
        print(
            f"resuming {run_dir} at phase {pos.phase_index + 1}/{runner.num_phases}, {pos.phase_steps_done} env steps "
            f"into it (run env step {pos.env_step}); envs restart from fresh seeded resets",
            file=sys.stderr,
        )
    else:
        cfg = config_lib.load(args.config, _overrides(args))
        from tapd_jax.envs.games import run_spec
        from tapd_jax.experiment.methods import run_tasks

        try:
            run_spec(run_tasks(cfg))
        except ValueError as e:
            raise config_lib.ConfigError(f"config key 'tasks': {e}") from None
        name = args.name or f"{cfg.method}_seed{cfg.seed}_{datetime.datetime.now():%Y%m%d-%H%M%S}"
        run_dir = Path(args.runs_dir) / name
        if run_dir.exists():
            if not args.overwrite:
                raise UsageError(
                    f"run directory {run_dir} exists (use --resume {run_dir} or --overwrite)"
                )
            _remove_run_dir(run_dir)
        runner = Runner(cfg, run_dir, **kw)
        print(f"run directory: {run_dir}", file=sys.stderr)

    with _stop_on_signals(runner):
        try:
            final = runner.run()
        except Stopped as e:
            where = f"checkpoint {e.checkpoint}" if e.checkpoint else "no checkpoint yet"
            print(
                f"bin/train: stopped by signal {e.signum}; {where}; resume with: bin/train --resume {run_dir}",
                file=sys.stderr,
            )
            return 128 + e.signum
        except NumericalError as e:
            print(f"bin/train: numerical fault: {e}", file=sys.stderr)
            return 3
    from tapd_jax.analysis.report import results_table

    table = results_table(run_dir)
    if table:
        print(f"raw scores after each task visit ({run_dir}/results.csv):\n{table}")
    print(f"final checkpoint: {final}")
    print(f"evaluate with: bin/evaluate --checkpoint {final}")
    return 0


# what a run directory holds (runner, logger, bin/evaluate): --overwrite removes nothing else
RUN_DIR_ENTRIES = ("config.yaml", "machine.json", "checkpoints", "tb", "evaluations")


def _remove_run_dir(run_dir: Path) -> None:
    """--overwrite: remove run_dir only if it is recognisably a run directory of this project."""
    if not run_dir.is_dir():
        raise UsageError(f"--overwrite: {run_dir} is not a directory; not removed")
    entries = sorted(run_dir.iterdir())
    if entries and not (run_dir / "config.yaml").is_file():
        raise UsageError(
            f"--overwrite: {run_dir} has no config.yaml, so it is not a run directory; not removed"
        )
    for entry in entries:
        if entry.name not in RUN_DIR_ENTRIES and not (entry.suffix == ".csv" and entry.is_file()):
            raise UsageError(
                f"--overwrite: {entry} is not something a run writes; {run_dir} not removed"
            )
    shutil.rmtree(run_dir)


@contextlib.contextmanager
def _stop_on_signals(runner):
    """SIGINT/SIGTERM: finish the current update, checkpoint, exit 130/143; a second one exits at once."""

    def handler(signum, _frame):
        if runner.stop_signal is not None:
            os._exit(128 + signum)
        runner.request_stop(signum)
        print(
            f"\nbin/train: signal {signum}: stopping after this update (again to quit at once)",
            file=sys.stderr,
        )

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)


def _evaluate_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="bin/evaluate",
        description="Evaluate a checkpoint (or a uniform random policy): raw game scores.",
    )
    p.add_argument("--checkpoint", help="a checkpoint directory, or a run directory (its newest)")
    p.add_argument(
        "--episodes", type=int, help="episodes per game (default: the run's eval_episodes)"
    )
    p.add_argument(
        "--steps",
        type=int,
        help="instead of episodes: agent steps per game, mean of the episodes completed",
    )
    p.add_argument("--envs", type=int, help="parallel envs (default: the run's eval_envs)")
    p.add_argument("--games", help="comma-separated games (default: every task of the run)")
    p.add_argument(
        "--network",
        choices=("active", "kb", "column", "both"),
        help="which network acts (default and both: every network the run's own evaluations score: "
        "active and kb for P&C and TAPD, kb for Online EWC's one network, column for Progressive Nets)",
    )
    p.add_argument(
        "--random",
        action="store_true",
        help="evaluate a uniform random policy instead (for normalisation)",
    )
    p.add_argument(
        "--config",
        help="--random without --checkpoint: the YAML config whose env settings to use "
        "(sticky actions, time limits; default: the paper's)",
    )
    p.add_argument(
        "--sample", action="store_true", help="sample actions instead of the greedy argmax"
    )
    p.add_argument(
        "--seed",
        type=int,
        help="seed of the evaluation envs and sampling (default: the run's seed)",
    )
    p.add_argument(
        "--json", help="write the results here (default: <run>/evaluations/<what>-<time>.json)"
    )
    p.add_argument(
        "--video",
        metavar="DIR",
        help="record episodes of the first game to MP4 files in DIR instead",
    )
    return p


def evaluate_main(argv: list[str] | None = None) -> int:
    return _run(_evaluate, "bin/evaluate", argv)


def _evaluate(argv: list[str] | None) -> int:
    args = _evaluate_parser().parse_args(argv)
    for flag in ("episodes", "steps", "envs"):
        if getattr(args, flag) is not None and getattr(args, flag) <= 0:
            raise UsageError(f"--{flag} must be positive, got {getattr(args, flag)}")
    if args.episodes is not None and args.steps is not None:
        raise UsageError("give --episodes or --steps, not both")
    if args.checkpoint is None and not args.random:
        raise UsageError("--checkpoint is required (or --random with --games)")
    cfg, games, path, meta, act_for = _evaluation_target(args)
    seed = cfg.seed if args.seed is None else args.seed
    from tapd_jax.experiment.methods import evaluated_networks

    nets = ("random",) if args.random else _networks(args.network, evaluated_networks(cfg))
    if args.video:
        from tapd_jax.commands.video import record

        for net in nets:
            files = record(
                cfg,
                act_for(games[0], net),
                games[0],
                Path(args.video),
                name=net,
                episodes=args.episodes or 1,
                seed=seed,
            )
            print("\n".join(str(f) for f in files))
        return 0
    from tapd_jax.training.evaluation import evaluate

    budget = (
        {"agent_steps": args.steps}
        if args.steps
        else {"episodes": args.episodes or cfg.eval_episodes}
    )
    what = (
        f"{budget.get('episodes', '')} episodes"
        if "episodes" in budget
        else f"{args.steps} agent steps"
    )
    source = "random policy" if args.random else f"checkpoint {path} (env step {meta['env_step']})"
    policy = "" if args.random else f", {'sampled' if args.sample else 'greedy'}"
    print(f"{source}, {what} per game{policy}, seed {seed}")
    width = max(16, *(len(g) + 2 for g in games))
    print(
        f"{'game':<{width}}{'network':<9}{'episodes':>9}{'mean':>10}{'std':>10}{'min':>10}{'max':>10}"
    )
    rows = []
    for game in games:
        for net in nets:
            result = evaluate(
                cfg,
                act_for(game, net),
                game,
                **budget,
                num_envs=args.envs or cfg.eval_envs,
                seed=seed,
            )
            s = _stats(result.scores)
            rows.append(
                {
                    "game": game,
                    "network": net,
                    "episodes": len(result.scores),
                    "scores": result.scores,
                    "agent_steps": result.agent_steps,
                    **s,
                }
            )
            print(
                f"{game:<{width}}{net:<9}{len(result.scores):>9}{s['mean']:>10.2f}{s['std']:>10.2f}{s['min']:>10.1f}{s['max']:>10.1f}"
            )
    out = {
        "checkpoint": str(path) if path else None,
        "env_step": meta["env_step"],
        "greedy": None if args.random else not args.sample,
        "random": args.random,
        "seed": seed,
        **budget,
        "results": rows,
    }
    _write_evaluation(args, path, out)
    return 0


def _evaluation_target(args):
    """(cfg, games, checkpoint path, meta, act_for(game, network) -> act) of a bin/evaluate call."""
    from tapd_jax.core.state import networks, new_agent
    from tapd_jax.core.steps import make_a2c_steps, make_progressive_steps
    from tapd_jax.envs.games import run_spec
    from tapd_jax.experiment.methods import run_tasks
    from tapd_jax.training import checkpoint as ckpt
    from tapd_jax.training.evaluation import make_act

    meta, path = {"env_step": None, "position": {"laterals": False}}, None
    if args.checkpoint is not None:
        if args.config:
            raise UsageError(
                "--config is for --random without --checkpoint (a checkpoint has its own config)"
            )
        path = ckpt.resolve(args.checkpoint)
        meta = ckpt.read_meta(path)
        cfg = config_lib.from_saved(meta["config"])
    else:
        if not args.games:
            raise UsageError("--random without --checkpoint needs --games")
        cfg = config_lib.load(args.config)
    games = (
        tuple(g.strip() for g in args.games.split(",") if g.strip())
        if args.games
        else tuple(cfg.tasks)
    )
    try:
        spec = run_spec(run_tasks(cfg) if path else games)
        for game in games:
            if run_spec((game,)) != spec:
                raise UsageError(f"game {game!r} does not fit the run's networks ({spec})")
    except ValueError as e:
        raise UsageError(str(e)) from None
    if path is None or args.random:
        return cfg, games, path, meta, lambda game, net: None
    agent = ckpt.restore(path, new_agent(cfg, spec, meta["progressive_columns"]))
    steps = make_a2c_steps(networks(cfg, spec)[0], cfg)
    progressive = make_progressive_steps(spec.num_actions, cfg)

    def act_for(game: str, net: str):
        index = None
        if net == "column":  # Progressive Nets: the task id selects the column
            index = cfg.tasks.index(game) if game in cfg.tasks else len(agent.columns)
            if index >= len(agent.columns):
                raise UsageError(f"{game}: no progressive column yet at this checkpoint")
        return make_act(
            steps,
            agent,
            net,
            laterals=meta["position"]["laterals"],
            greedy=not args.sample,
            progressive=progressive,
            task_index=index,
        )

    return cfg, games, path, meta, act_for


def _write_evaluation(args, path: Path | None, out: dict) -> None:
    """--json, or <run>/evaluations/<what>-<time>.json for a checkpoint's evaluation."""
    import json

    if args.json:
        target = Path(args.json)
    elif path is not None:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        target = (
            path.parent.parent
            / "evaluations"
            / f"{'random' if args.random else 'step' + path.name}-{stamp}.json"
        )
    else:
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(out, indent=2))
    print(f"wrote {target}")


def _networks(asked: str | None, evaluated: tuple[str, ...]) -> tuple[str, ...]:
    """The networks to evaluate: those of the run's own evaluations unless --network picks one.
    --network active means the task's own column in a Progressive Nets run."""
    if asked is None or asked == "both":
        return evaluated
    if asked == "active" and evaluated == ("column",):
        return evaluated
    if asked not in evaluated:
        raise UsageError(
            f"--network {asked}: this run's evaluations score {', '.join(evaluated)} (give one of them, or none)"
        )
    return (asked,)


def _stats(scores: list[float]) -> dict[str, float]:
    import numpy as np

    a = np.asarray(scores, np.float64)
    if a.size == 0:  # no episode completed within the step budget
        return {"mean": float("nan"), "std": float("nan"), "min": float("nan"), "max": float("nan")}
    return {
        "mean": float(a.mean()),
        "std": float(a.std()),
        "min": float(a.min()),
        "max": float(a.max()),
    }
