"""`bin/evaluate`: raw game scores of a checkpoint's networks (or of a uniform random policy),
printed as a table and written as JSON; `--video` records episodes instead."""

from __future__ import annotations

import argparse
import datetime
import json
from pathlib import Path

import numpy as np

from tapd_jax.commands.common import Parser, UsageError, run_command
from tapd_jax.commands.video import record
from tapd_jax.envs.games import run_spec
from tapd_jax.experiment import config as config_lib
from tapd_jax.experiment.config import Config
from tapd_jax.experiment.methods import evaluated_networks, run_tasks
from tapd_jax.training import checkpoint as ckpt
from tapd_jax.training.evaluation import evaluate
from tapd_jax.training.learners import Evaluator, RunSteps
from tapd_jax.training.phases import restore_agent


def _evaluate_parser() -> argparse.ArgumentParser:
    p = Parser(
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
        help="which network acts (default and both: every network the run's own evaluations "
        "score: active and kb for P&C and TAPD, kb for Online EWC's one network, column for "
        "Progressive Nets)",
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


def main(argv: list[str] | None = None) -> int:
    return run_command(_evaluate, "bin/evaluate", argv)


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
    nets = ("random",) if args.random else _networks(args.network, evaluated_networks(cfg))
    if args.video:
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
    budget = (
        {"agent_steps": args.steps}
        if args.steps
        else {"episodes": args.episodes or cfg.eval_episodes}
    )
    out = {
        "checkpoint": str(path) if path else None,
        "env_step": meta["env_step"],
        "greedy": None if args.random else not args.sample,
        "random": args.random,
        "seed": seed,
        **budget,
        "results": _score_table(args, cfg, games, nets, act_for, budget, seed, path, meta),
    }
    _write_evaluation(args, path, out)
    return 0


def _score_table(
    args, cfg: Config, games, nets, act_for, budget: dict, seed: int, path, meta
) -> list:
    """Evaluates every (game, network), printing a table as it goes -> the rows of the JSON."""
    what = f"{budget['episodes']} episodes" if "episodes" in budget else f"{args.steps} agent steps"
    source = "random policy" if args.random else f"checkpoint {path} (env step {meta['env_step']})"
    policy = "" if args.random else f", {'sampled' if args.sample else 'greedy'}"
    print(f"{source}, {what} per game{policy}, seed {seed}")
    width = max(16, *(len(g) + 2 for g in games))
    heads = "".join(f"{h:>10}" for h in ("mean", "std", "min", "max"))
    print(f"{'game':<{width}}{'network':<9}{'episodes':>9}{heads}")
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
            n = len(result.scores)
            rows.append(
                {
                    "game": game,
                    "network": net,
                    "episodes": n,
                    "scores": result.scores,
                    "agent_steps": result.agent_steps,
                    **s,
                }
            )
            cells = f"{s['mean']:>10.2f}{s['std']:>10.2f}{s['min']:>10.1f}{s['max']:>10.1f}"
            print(f"{game:<{width}}{net:<9}{n:>9}{cells}")
    return rows


def _evaluation_target(args):
    """(cfg, games, checkpoint path, meta, act_for(game, network) -> act) of a bin/evaluate call."""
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
        for game in games:
            config_lib.check_game(game, "--games")
    except config_lib.ConfigError as e:
        raise UsageError(str(e)) from None
    try:
        spec = run_spec(run_tasks(cfg) if path else games)
        for game in games:
            if run_spec((game,)) != spec:
                raise UsageError(f"game {game!r} does not fit the run's networks ({spec})")
    except ValueError as e:
        raise UsageError(str(e)) from None
    if path is None or args.random:
        return cfg, games, path, meta, lambda game, net: None
    agent = restore_agent(path, cfg, spec, meta)
    evaluator = Evaluator(RunSteps.build(cfg, spec))
    laterals = meta["position"]["laterals"]

    def act_for(game: str, net: str):
        try:
            return evaluator.act(agent, laterals, game, net, greedy=not args.sample)
        except ValueError:
            if net != "column":
                raise
            raise UsageError(f"{game}: no progressive column yet at this checkpoint") from None

    return cfg, games, path, meta, act_for


def _write_evaluation(args, path: Path | None, out: dict) -> None:
    """--json, or <run>/evaluations/<what>-<time>.json for a checkpoint's evaluation."""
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
            f"--network {asked}: this run's evaluations score {', '.join(evaluated)} "
            "(give one of them, or none)"
        )
    return (asked,)


def _stats(scores: list[float]) -> dict[str, float]:
    a = np.asarray(scores, np.float64)
    if a.size == 0:  # no episode completed within the step budget
        return {"mean": float("nan"), "std": float("nan"), "min": float("nan"), "max": float("nan")}
    return {
        "mean": float(a.mean()),
        "std": float(a.std()),
        "min": float(a.min()),
        "max": float(a.max()),
    }
