"""Runs as the reports see them: a run directory's config and CSV files, loaded once, and the
label its rows are grouped under. Whatever is missing or damaged goes to `problems`, never fatal."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import yaml

from tapd_jax.envs import games
from tapd_jax.experiment import config as config_lib
from tapd_jax.experiment import machine
from tapd_jax.experiment import methods as methods_lib
from tapd_jax.experiment.runfiles import EPISODES, PHASES, RESULTS, read_rows, train_file


@dataclasses.dataclass
class Run:
    """One run directory as loaded: its config (raw and as a Config) and its tables' rows."""

    path: Path
    method: str  # the label rows and lines are grouped by (tapd-v1, progress-compress, ...)
    config: dict[str, Any]
    tables: dict[str, list[dict[str, str]]]  # csv name -> rows
    machine: dict[str, Any]
    random: dict[str, float]  # game -> random-policy score, from evaluations/random-*.json

    # the run's Config, rebuilt from its config.yaml (keys it lacks as the code had them then)
    cfg: config_lib.Config


def run_label(config: dict) -> str:
    """The group a run's rows and lines go under: its method's sweep name (TAPD with its
    variation), then "(paper-literal)" when the scale options it depends on are all at the paper's
    settings (as every run whose config lacks them), else "(key=value, ...)" for those of its
    method's label keys off the code's defaults."""
    name = config.get("method", "?")
    method = methods_lib.METHODS.get(name)
    if method is None:
        return name
    defaults = config_lib.Config().to_dict()
    # keys a run lacks: the scale options at the paper's settings (a config without them ran so),
    # the others at the code's defaults
    full = {**defaults, **config_lib.PAPER_LITERAL, **config}
    label = method.variant_of(full)
    keys = method.label_keys
    off = {k: full[k] for k in keys if full[k] != defaults[k]}
    literal = [k for k in keys if k in config_lib.PAPER_LITERAL]
    at_paper = all(full[k] == config_lib.PAPER_LITERAL[k] for k in literal)
    if literal and off and at_paper and set(off) <= set(literal):
        return f"{label} (paper-literal)"
    if off:
        return f"{label} ({', '.join(f'{k}={str(v).lower()}' for k, v in off.items())})"
    return label


# the tables a report reads, by the name `Run.tables` keys them
TABLES = {
    "results": RESULTS.name,
    "episodes": EPISODES.name,
    "train_progress": train_file("progress"),
    "train_agnostic_explore": train_file("agnostic_explore"),
    "phases": PHASES.name,
}


def load_run(path: Path, problems: list[str]) -> Run | None:
    cfg_path = path / "config.yaml"
    if not cfg_path.exists():
        problems.append(f"`{path}`: no config.yaml, not a run directory (skipped)")
        return None
    try:
        config = yaml.safe_load(cfg_path.read_text()) or {}
        cfg = config_lib.from_saved(config, known_keys_only=True)
    except yaml.YAMLError:
        problems.append(f"`{cfg_path}`: not valid YAML (skipped)")
        return None
    except config_lib.ConfigError as e:
        problems.append(f"`{cfg_path}`: {e} (skipped)")
        return None
    method = methods_lib.METHODS.get(config.get("method"))
    explores = method is not None and method.agnostic_phase
    tables = {}
    for name, file in TABLES.items():
        rows = read_rows(path / file, problems)
        if rows and name == "phases" and not {"label", "wall_s", "env_steps"} <= set(rows[0]):
            problems.append(f"`{path}/{file}`: columns missing")
            rows = []
        if rows is None:
            if name != "train_agnostic_explore" or explores:
                problems.append(f"`{path}`: missing {file}")
            rows = []
        tables[name] = rows
    machine = {}
    if (path / "machine.json").exists():
        try:
            machine = json.loads((path / "machine.json").read_text())
        except json.JSONDecodeError:
            problems.append(f"`{path}/machine.json`: unreadable")
    random: dict[str, float] = {}
    for f in (
        sorted((path / "evaluations").glob("random-*.json"))
        if (path / "evaluations").is_dir()
        else []
    ):
        try:
            for r in json.loads(f.read_text())["results"]:
                random[r["game"]] = r["mean"]
        except (json.JSONDecodeError, KeyError, TypeError):
            problems.append(f"`{f}`: unreadable random-policy evaluation")
    return Run(path, run_label(config), config, tables, machine, random, cfg)


def to_float(x: str) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def phase_starts(run: Run) -> dict[int, int]:
    """Env step at which each phase began, recomputed from the run's own schedule."""
    steps = methods_lib.phase_env_steps(run.cfg)
    return {i: sum(steps[:i]) for i in range(len(steps))}


def load_random(path: Path | None = None) -> dict[str, float]:
    """game -> random-policy score of a `bin/evaluate --random` JSON (default: the game records'
    `random_score`)."""
    if path is None:
        return games.random_scores()
    if not Path(path).exists():
        return {}
    return {r["game"]: float(r["mean"]) for r in json.loads(Path(path).read_text())["results"]}


def is_finished(run: Run) -> bool:
    """Every phase of the run's schedule has its row in phases.csv."""
    done = {int(r["phase_index"]) for r in run.tables["phases"]}
    return done >= set(range(len(methods_lib.schedule(run.cfg))))


def one_order(runs: list[Run]) -> bool:
    """Every run visits the tasks in one order (False for an order a seed, `--orders latin`:
    then no game names the k-th visit of every run, and the tables number visits instead)."""
    return len({r.cfg.tasks for r in runs}) <= 1


def run_wall_s(run: Run) -> float:
    return sum(to_float(r["wall_s"]) for r in run.tables["phases"])


class NoUsableRuns(Exception):
    """Not one of a report's run directories could be loaded; the message says why (its first
    problem)."""


def load_runs(run_dirs: list[Path], problems: list[str]) -> list[Run]:
    """The runs among run_dirs (what is not a run, or is missing, goes to problems); raises
    NoUsableRuns where none is usable."""
    problems += [f"`{p}`: no such directory" for p in run_dirs if not Path(p).is_dir()]
    loaded = (load_run(Path(p), problems) for p in run_dirs if Path(p).is_dir())
    runs = [r for r in loaded if r is not None]
    if not runs:
        why = problems[0].replace("`", "") if problems else "no run directories"
        raise NoUsableRuns(f"no usable run ({len(run_dirs)} given): {why}")
    return runs


def random_scores(runs: list[Run], path: Path | None, problems: list[str]) -> dict[str, float]:
    """game -> random-policy score: the JSON at `path` (`--random`, else the game records'
    `random_score`), one fixed number a game for every run; a run's own evaluations
    (`bin/evaluate --random` into its evaluations/) only for games without one."""
    fixed: dict[str, float] = {}
    if path is not None and not Path(path).is_file():
        problems.append(f"`{path}`: no such random-policy scores file")
    else:
        try:
            fixed = load_random(path)
        except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
            problems.append(f"`{path}`: unreadable random-policy scores ({type(e).__name__})")
    own: dict[str, float] = {}
    for run in runs:
        own.update(run.random)
    return {**own, **fixed}


# the config keys that say which run of a comparison a run is (its method and its seed)
NAMING_KEYS = {"seed", "method", "variation", "agnostic_phase"}


def config_mismatches(runs: list[Run], axes: set[str]) -> list[str]:
    """One line per config key, outside `axes` and the keys that name a method, on which the runs
    differ (a comparison of them is then not like with like)."""
    allowed = set(axes) | NAMING_KEYS
    allowed |= {k for m in methods_lib.METHODS.values() for k in m.label_keys}
    configs = {r.path.name: r.cfg.to_dict() for r in runs}
    lines = []
    for key in sorted(config_lib.FIELDS):
        values: dict[str, list[str]] = {}
        for name, c in configs.items():
            values.setdefault(repr(c[key]), []).append(name)
        if key not in allowed and len(values) > 1:
            which = "; ".join(
                f"{v} ({', '.join(n[:3])}{'...' if len(n) > 3 else ''})" for v, n in values.items()
            )
            lines.append(
                f"the runs differ in config key `{key}`, not an axis of the comparison: {which}"
            )
    return lines


def machine_mismatches(runs: list[Run]) -> list[str]:
    """One line where the runs (their starts and resumes) were made on machine records that differ
    in a field deciding XLA's digits (experiment.machine): runs on two records share neither their
    numbers nor their pairing by common random numbers. Fields some record lacks (older runs) are
    not compared."""
    made = [
        (run.path.name, rec) for run in runs if run.machine for rec in machine.records(run.machine)
    ]
    common = [k for k in machine.DIGIT_FIELDS if made and all(k in rec for _, rec in made)]
    groups: dict[str, list[str]] = {}
    for name, rec in made:
        groups.setdefault(json.dumps({k: rec[k] for k in common}), []).append(name)
    if len(groups) < 2:
        return []
    differ = [k for k in common if len({json.dumps(json.loads(g)[k]) for g in groups}) > 1]
    which = "; ".join(
        ", ".join(f"{k} {json.loads(g)[k]}" for k in differ)
        + f" ({', '.join(dict.fromkeys(names))})"
        for g, names in groups.items()
    )
    return [
        f"the runs were made on {len(groups)} machine records that decide XLA's digits: {which}; "
        "runs on different records are not paired by common random numbers"
    ]
