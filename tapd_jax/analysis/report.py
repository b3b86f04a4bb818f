"""`bin/report RUN_DIR [RUN_DIR ...]`: the paper's tables and figures from run directories.

Writes <out>/report.md and PNG figures: learning curves (raw score and policy entropy over each
task's progress steps, visits marked, one line per method, mean and a band over seeds), the
forward-transfer table (active column after each visit, arrows against the previous visit, best
per task in bold), the forward-transfer figure (variance across visits, across tasks, average
normalised score per task), the task-agnostic intrinsic reward with its distillation points, the
KB's scores after every task visit (forgetting), and a compute table. Runs are recognised from
their own config.yaml and CSV files; whatever is missing is listed in the report, never fatal.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import gzip
import json
import math
import sys
import warnings
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from tapd_jax.experiment import config as config_lib

CURVE_POINTS = 100


@dataclasses.dataclass
class Run:
    path: Path
    method: str  # the label rows and lines are grouped by (tapd-v1, progress-compress, ...)
    config: dict[str, Any]
    tables: dict[str, list[dict[str, str]]]  # csv name -> rows
    machine: dict[str, Any]
    random: dict[str, float]  # game -> random-policy score, from evaluations/random-*.json

    @functools.cached_property
    def cfg(self) -> config_lib.Config:
        """The run's Config, rebuilt from its config.yaml (keys it lacks as the code had them then)."""
        return config_lib.from_saved(self.config, known_keys_only=True)


def _read_csv(path: Path, problems: list[str]) -> list[dict[str, str]] | None:
    """Rows of a run's CSV, or of its gzipped copy (`<name>.csv.gz`, as results/ keeps them)."""
    zipped = path.with_name(path.name + ".gz")
    if not path.exists() and not zipped.exists():
        return None
    rows, bad = [], 0
    try:
        with path.open(newline="") if path.exists() else gzip.open(zipped, "rt", newline="") as f:
            reader = csv.DictReader(f)
            for r in (
                reader
            ):  # a row cut by a kill has missing trailing fields (None), extra ones a None key
                if None in r or any(v is None for v in r.values()):
                    bad += 1
                    continue
                rows.append(r)
    except (csv.Error, UnicodeDecodeError) as e:
        problems.append(f"`{path}`: unreadable ({e})")
        return None
    if bad:
        problems.append(f"`{path}`: {bad} truncated or malformed row(s) skipped")
    return rows


# the scale options (config.PAPER_LITERAL) and eq. 10's gamma, by the methods whose runs they change
LABELLED_KEYS = {
    "tapd": (*config_lib.PAPER_LITERAL, "ewc_penalty_gamma"),
    "progress-compress": ("value_adaptor_init", "fisher_advantage_norm", "ewc_penalty_gamma"),
    "online-ewc": ("fisher_advantage_norm", "ewc_penalty_gamma"),
    "progressive-nets": ("value_adaptor_init",),
}


def run_label(config: dict) -> str:
    """The group a run's rows and lines go under: its method (TAPD with its variation), then
    "(paper-literal)" when the scale options it depends on are all at the paper's settings (as
    every run made before they existed), else "(key=value, ...)" for those off today's defaults."""
    method = config.get("method", "?")
    label = f"tapd-v{config.get('variation', 1)}" if method == "tapd" else method
    keys = LABELLED_KEYS.get(method, ())
    saved = {**config_lib.PAPER_LITERAL, **config}  # keys a run lacks: it ran before they existed
    defaults = config_lib.Config()
    off = {
        k: saved.get(k, getattr(defaults, k))
        for k in keys
        if saved.get(k, getattr(defaults, k)) != getattr(defaults, k)
    }
    literal = [k for k in keys if k in config_lib.PAPER_LITERAL]
    if (
        literal
        and off
        and all(saved[k] == config_lib.PAPER_LITERAL[k] for k in literal)
        and set(off) <= set(literal)
    ):
        return f"{label} (paper-literal)"
    if off:
        return f"{label} ({', '.join(f'{k}={str(v).lower()}' for k, v in off.items())})"
    return label


def load_run(path: Path, problems: list[str]) -> Run | None:
    cfg_path = path / "config.yaml"
    if not cfg_path.exists():
        problems.append(f"`{path}`: no config.yaml, not a run directory (skipped)")
        return None
    try:
        config = yaml.safe_load(cfg_path.read_text()) or {}
    except yaml.YAMLError:
        problems.append(f"`{cfg_path}`: not valid YAML (skipped)")
        return None
    method = run_label(config)
    tables = {}
    for name in ("results", "episodes", "train_progress", "train_agnostic_explore", "phases"):
        rows = _read_csv(path / f"{name}.csv", problems)
        if rows and name == "phases" and not {"label", "wall_s", "env_steps"} <= set(rows[0]):
            problems.append(f"`{path}/phases.csv`: columns missing")
            rows = []
        if rows is None:
            if name != "train_agnostic_explore" or method.startswith("tapd"):
                problems.append(f"`{path}`: missing {name}.csv")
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
    return Run(path, method, config, tables, machine, random)


# ---------------------------------------------------------------- numbers
def _f(x: str) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def active_scores(runs: list[Run]) -> dict[str, dict[tuple[int, str], list[float]]]:
    """method -> (visit, task) -> per-seed score of the active column on the task it just learned
    (Online EWC has no active column: its one network, evaluated as the KB, learns each task)."""
    out: dict[str, dict[tuple[int, str], list[float]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        learner = "active" if any(r["network"] == "active" for r in run.tables["results"]) else "kb"
        for r in run.tables["results"]:
            if r["network"] == learner and r["after_task"] == r["eval_task"]:
                out[run.method][(int(r["visit"]), r["eval_task"])].append(_f(r["score"]))
    return out


def _mean(xs: list[float]) -> float:
    xs = [x for x in xs if not math.isnan(x)]
    return float(np.mean(xs)) if xs else float("nan")


def transfer_table(
    scores: dict[str, dict[tuple[int, str], list[float]]], tasks: list[str], visits: int
) -> str:
    """The paper's Table "Performance of the active column": rows per visit and method."""
    methods = sorted(scores)
    lines = [
        "| | " + " | ".join(f"Task {i + 1}: {t}" for i, t in enumerate(tasks)) + " |",
        "|---|" + "---|" * len(tasks),
    ]
    for v in range(visits):
        lines.append(f"| **Visit {v + 1}** |" + " |" * len(tasks))
        means = {m: [_mean(scores[m].get((v, t), [])) for t in tasks] for m in methods}
        best = [
            max((means[m][i] for m in methods if not math.isnan(means[m][i])), default=float("nan"))
            for i in range(len(tasks))
        ]
        for m in methods:
            cells = []
            for i, t in enumerate(tasks):
                x = means[m][i]
                if math.isnan(x):
                    cells.append("-")
                    continue
                runs = scores[m].get((v, t), [])
                cell = f"{x:.2f}" + (f" ± {np.std(runs):.2f}" if len(runs) > 1 else "")
                if x == best[i] and len(methods) > 1:
                    cell = f"**{cell}**"
                if v > 0:
                    prev = _mean(scores[m].get((v - 1, t), []))
                    if not math.isnan(prev):
                        cell += " ↑" if x > prev else " ↓" if x < prev else " ="
                cells.append(cell)
            lines.append(f"| *{m}* | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def normalised(
    scores, tasks: list[str], visits: int, random: dict[str, float]
) -> dict[str, np.ndarray]:
    """method -> [visits, tasks] of (score - random) / (best compared score - random)."""
    means = {
        m: np.array([[_mean(scores[m].get((v, t), [])) for t in tasks] for v in range(visits)])
        for m in scores
    }
    out = {}
    for m, a in means.items():
        norm = np.full_like(a, np.nan)
        for j, t in enumerate(tasks):
            column = np.concatenate([b[:, j] for b in means.values()])
            best = float(np.nanmax(column)) if not np.all(np.isnan(column)) else float("nan")
            low = random.get(t, 0.0)
            if not math.isnan(best) and best != low:
                norm[:, j] = (a[:, j] - low) / (best - low)
        out[m] = norm
    return out


# ---------------------------------------------------------------- figures
def _phase_starts(run: Run) -> dict[int, int]:
    """Env step at which each phase began, recomputed from the run's own schedule."""
    from tapd_jax.experiment.methods import phase_env_steps

    steps = phase_env_steps(run.cfg)
    return {i: sum(steps[:i]) for i in range(len(steps))}


def _curve(xs: np.ndarray, ys: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Mean of ys in each grid bin, carried forward over empty bins."""
    out = np.full(len(grid) - 1, np.nan)
    idx = np.digitize(xs, grid) - 1
    for b in range(len(grid) - 1):
        sel = ys[idx == b]
        if sel.size:
            out[b] = sel.mean()
        elif b > 0:
            out[b] = out[b - 1]
    return out


def learning_curves(
    runs: list[Run], tasks: list[str], out: Path, problems: list[str]
) -> Path | None:
    plt = _pyplot()

    have = [r for r in runs if r.tables["episodes"] or r.tables["train_progress"]]
    if not have:
        problems.append("no episodes.csv / train_progress.csv in any run: no learning curves")
        return None
    fig, axes = plt.subplots(len(tasks), 2, figsize=(12, 2.6 * len(tasks)), squeeze=False)
    colours = _colours(sorted({r.method for r in runs}))
    for row, task in enumerate(tasks):
        for col, (table, key, label) in enumerate(
            (("episodes", "score", "raw score"), ("train_progress", "entropy", "policy entropy"))
        ):
            ax = axes[row][col]
            by_method: dict[str, list[np.ndarray]] = defaultdict(list)
            length = None
            for run in have:
                progress = int(run.config.get("num_env_steps_progress", 1))
                visits = int(run.config.get("num_visits", 1))
                length = progress * visits
                grid = np.linspace(0, length, CURVE_POINTS + 1)
                starts = _phase_starts(run)
                rows = [
                    r
                    for r in run.tables[table]
                    if r.get("task") == task and r.get("phase", "progress") == "progress"
                ]
                if not rows:
                    continue
                if "phase_index" not in rows[0]:
                    problems.append(
                        f"`{run.path}/{table}.csv`: no phase_index column (an older run): no {label} curve"
                    )
                    continue
                xs = np.array(
                    [
                        int(r["visit"]) * progress
                        + int(r["env_step"])
                        - starts.get(int(r["phase_index"]), 0)
                        for r in rows
                    ]
                )
                ys = np.array([_f(r[key]) for r in rows])
                by_method[run.method].append(_curve(xs, ys, grid))
            for method, curves in sorted(by_method.items()):
                a = np.array(curves)
                centre = (
                    np.linspace(0, length, CURVE_POINTS + 1)[:-1] + length / CURVE_POINTS / 2
                ) / 1e6
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    mean, sd = np.nanmean(a, axis=0), np.nanstd(a, axis=0)
                ax.plot(
                    centre,
                    mean,
                    color=colours[method],
                    label=f"{method} ({len(curves)} seed{'s' if len(curves) > 1 else ''})",
                )
                if len(curves) > 1:
                    ax.fill_between(centre, mean - sd, mean + sd, color=colours[method], alpha=0.2)
            if length:
                progress = length / max(int(have[0].config.get("num_visits", 1)), 1)
                for v in range(1, int(have[0].config.get("num_visits", 1))):
                    ax.axvline(v * progress / 1e6, color="grey", lw=0.8, ls="--")
            ax.set_title(f"{task}: {label}", fontsize=10)
            ax.set_xlabel("progress env steps on this task (M); dashed: next visit", fontsize=8)
            ax.grid(alpha=0.3)
            if row == 0 and col == 0:
                ax.legend(fontsize=8)
    return _save(plt, fig, out / "learning_curves.png")


def transfer_figure(norm: dict[str, np.ndarray], tasks: list[str], out: Path) -> Path | None:
    plt = _pyplot()

    if not norm:
        return None
    methods = sorted(norm)
    colours = _colours(methods)
    fig, axes = plt.subplots(3, 1, figsize=(9, 10))
    width = 0.8 / len(methods)
    x = np.arange(len(tasks))
    for k, m in enumerate(methods):
        a = norm[m]
        with warnings.catch_warnings():  # tasks or visits without scores are gaps, not warnings
            warnings.simplefilter("ignore", RuntimeWarning)
            axes[0].bar(x + k * width, np.nanvar(a, axis=0), width, color=colours[m], label=m)
            axes[1].bar(
                np.arange(a.shape[0]) + k * width,
                np.nanvar(a, axis=1),
                width,
                color=colours[m],
                label=m,
            )
            axes[2].plot(x, np.nanmean(a, axis=0), "o-", color=colours[m], label=m)
    axes[0].set_title("variance across visits (normalised score), per task")
    axes[0].set_xticks(x + 0.4 - width / 2, tasks)
    axes[1].set_title("variance across tasks (normalised score), per visit")
    axes[1].set_xticks(
        np.arange(next(iter(norm.values())).shape[0]) + 0.4 - width / 2,
        [f"visit {v + 1}" for v in range(next(iter(norm.values())).shape[0])],
    )
    axes[2].set_title("average normalised score per task (over visits)")
    axes[2].set_xticks(x, tasks)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(plt, fig, out / "forward_transfer.png")


def agnostic_figure(runs: list[Run], out: Path) -> Path | None:
    plt = _pyplot()

    tapd = [r for r in runs if r.tables["train_agnostic_explore"]]
    if not tapd:
        return None
    fig, ax = plt.subplots(figsize=(10, 4))
    colours = _colours([str(r.path.name) for r in tapd])
    for run in tapd:
        rows = run.tables["train_agnostic_explore"]
        ax.plot(
            [int(r["env_step"]) / 1e6 for r in rows],
            [_f(r["intrinsic_reward"]) for r in rows],
            color=colours[run.path.name],
            label=f"{run.path.name} ({run.method})",
        )
        for p in run.tables["phases"]:
            if p["label"] == "agnostic_compress":
                start = (int(p["env_step"]) - int(p["env_steps"])) / 1e6
                ax.axvline(start, color="grey", lw=0.8, ls="--")
                ax.text(start, ax.get_ylim()[1], p["task"][:5], fontsize=7, rotation=90, va="top")
    ax.set_xlabel("run env steps (M); dashed: a distillation into the KB begins (game of the draw)")
    ax.set_ylabel("mean intrinsic reward log(L_forward + eps)")
    ax.set_title("task-agnostic phase")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(plt, fig, out / "agnostic_phase.png")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _colours(names: list[str]) -> dict[str, Any]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {n: cmap(i % 10) for i, n in enumerate(names)}


# ---------------------------------------------------------------- tables
def kb_table(run: Run, tasks: list[str]) -> str | None:
    rows = [r for r in run.tables["results"] if r["network"] == "kb"]
    if not rows:
        return None
    cells: dict[tuple[int, str], dict[str, float]] = defaultdict(dict)
    order: list[tuple[int, str]] = []
    for r in rows:
        key = (int(r["visit"]), r["after_task"])
        if key not in cells:
            order.append(key)
        cells[key][r["eval_task"]] = _f(r["score"])
        active = [
            x
            for x in run.tables["results"]
            if x["network"] == "active"
            and (int(x["visit"]), x["after_task"]) == key
            and x["eval_task"] == x["after_task"]
        ]
        if active:
            cells[key]["_active"] = _f(active[0]["score"])
    lines = [
        "| after | active on it | " + " | ".join(f"KB on {t}" for t in tasks) + " |",
        "|---|---|" + "---|" * len(tasks),
    ]
    for key in order:
        c = cells[key]
        lines.append(
            f"| {key[1]} visit {key[0] + 1} | {_cell(c.get('_active'))} | "
            + " | ".join(_cell(c.get(t)) for t in tasks)
            + " |"
        )
    return "\n".join(lines)


def _cell(x: float | None) -> str:
    return "-" if x is None or math.isnan(x) else f"{x:.2f}"


def compute_table(runs: list[Run]) -> str:
    per: dict[tuple[str, str], list[float]] = defaultdict(lambda: [0.0, 0.0])
    totals: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    hardware = set()
    for run in runs:
        for p in run.tables["phases"]:
            key = (run.method, p["label"])
            per[key][0] += _f(p["wall_s"])
            per[key][1] += _f(p["env_steps"])
            totals[run.method][0] += _f(p["wall_s"])
        if run.machine:
            hardware.add(
                f"{run.machine.get('cpu', '?')} ({run.machine.get('cores', '?')} cores), "
                f"jax on {', '.join(run.machine.get('jax_devices', []))}"
            )
    if not per:
        return "(no phases.csv in any run)"
    lines = ["| method | phase | wall time | env steps | env steps/s |", "|---|---|---|---|---|"]
    for (m, label), (wall, steps) in sorted(per.items()):
        rate = f"{steps / wall:.0f}" if wall > 0 and steps > 0 else "-"
        lines.append(f"| {m} | {label} | {wall / 60:.1f} min | {int(steps)} | {rate} |")
    for m, (wall, _) in sorted(totals.items()):
        n = len({r.path for r in runs if r.method == m})
        lines.append(
            f"| **{m}** | **total** ({n} run{'s' if n > 1 else ''}) | **{wall / 60:.1f} min** | | |"
        )
    lines.append("")
    lines.append("Hardware: " + ("; ".join(sorted(hardware)) if hardware else "not recorded"))
    return "\n".join(lines)


# ---------------------------------------------------------------- the report
def results_table(run_dir: Path) -> str | None:
    """results.csv as a text table: one row per evaluation (after which task visit, which network),
    one column per task scored (raw score, mean of the completed episodes; - where none completed)."""
    problems: list[str] = []
    rows = _read_csv(Path(run_dir) / "results.csv", problems)
    if not rows:
        return None
    tasks = list(dict.fromkeys(r["eval_task"] for r in rows))
    keyed: dict[tuple[int, str, int, str], dict[str, float]] = defaultdict(dict)
    for r in rows:
        keyed[(int(r["phase_index"]), r["after_task"], int(r["visit"]), r["network"])][
            r["eval_task"]
        ] = _f(r["score"])
    first = max(len("after task visit"), *(len(f"{t} v{v + 1}") for _, t, v, _ in keyed))
    widths = [max(9, len(t) + 2) for t in tasks]
    lines = [
        f"{'after task visit':<{first}}  {'network':<8}"
        + "".join(f"{t:>{w}}" for t, w in zip(tasks, widths, strict=True))
    ]
    for (_, task, visit, network), scores in sorted(keyed.items()):
        cells = "".join(
            f"{_cell(scores.get(t, float('nan'))):>{w}}" for t, w in zip(tasks, widths, strict=True)
        )
        lines.append(f"{f'{task} v{visit + 1}':<{first}}  {network:<8}" + cells)
    return "\n".join(lines)


def build_report(run_dirs: list[Path], out: Path, random_json: Path | None = None) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    problems: list[str] = [f"`{p}`: no such directory" for p in run_dirs if not Path(p).is_dir()]
    run_dirs = [p for p in run_dirs if Path(p).is_dir()]
    runs = [r for r in (load_run(Path(p), problems) for p in run_dirs) if r is not None]
    random: dict[str, float] = {}
    for run in runs:
        random.update(run.random)
    if random_json is not None:
        try:
            random.update(
                {r["game"]: r["mean"] for r in json.loads(Path(random_json).read_text())["results"]}
            )
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
            problems.append(
                f"`{random_json}`: unreadable random-policy scores ({type(e).__name__})"
            )
    tasks = list(dict.fromkeys(t for r in runs for t in r.config.get("tasks", [])))
    visits = max((int(r.config.get("num_visits", 1)) for r in runs), default=1)
    scores = active_scores(runs)
    missing_random = [t for t in tasks if t not in random]
    if missing_random and scores:
        problems.append(
            "no random-policy score for "
            + ", ".join(missing_random)
            + " (`bin/evaluate --checkpoint RUN --random`): normalised with random = 0 there"
        )
    norm = normalised(scores, tasks, visits, random) if scores else {}

    md = ["# tapd_jax report", "", "Runs:", ""]
    for r in runs:
        md.append(
            f"- `{r.path}`: {r.method}, seed {r.config.get('seed')}, tasks {', '.join(r.config.get('tasks', []))}, "
            f"{r.config.get('num_visits')} visits"
        )
    md += ["", "## Active column on each task after each visit (forward transfer)", ""]
    if scores:
        md += [
            "Raw score of the active column on the task it has just learned, at the end of the visit (greedy, "
            "eval_steps agent steps); mean over seeds (± std where several); ↑/↓ against the previous visit; "
            "best per task in bold; - where no episode completed or the run has no such visit.",
            "",
            transfer_table(scores, tasks, visits),
            "",
        ]
    else:
        md += ["(no results.csv rows in any run)", ""]
    for name, path in (
        ("Learning curves", learning_curves(runs, tasks, out, problems)),
        ("Forward transfer", transfer_figure(norm, tasks, out)),
        ("Task-agnostic phase", agnostic_figure(runs, out)),
    ):
        if path is not None:
            md += [f"## {name}", "", f"![{name}]({path.name})", ""]
    if norm:
        md += [
            "## Normalised scores",
            "",
            "(score - random) / (best compared score - random), mean over visits:",
            "",
            "| method | " + " | ".join(tasks) + " | mean |",
            "|---|" + "---|" * (len(tasks) + 1),
        ]
        for m, a in sorted(norm.items()):
            with np.errstate(all="ignore"):
                per_task = np.array(
                    [np.nanmean(c) if not np.all(np.isnan(c)) else np.nan for c in a.T]
                )
            overall = (
                float(np.nanmean(per_task)) if not np.all(np.isnan(per_task)) else float("nan")
            )
            md.append(
                f"| {m} | " + " | ".join(_cell(x) for x in per_task) + f" | {_cell(overall)} |"
            )
        md.append("")
    for run in runs:
        table = kb_table(run, tasks)
        if table:
            md += [
                f"## KB after each task visit: `{run.path.name}` ({run.method})",
                "",
                "The KB's raw score on every task (forgetting shows as a drop on earlier tasks).",
                "",
                table,
                "",
            ]
    md += ["## Compute", "", compute_table(runs), ""]
    if problems:
        md += (
            ["## Missing or damaged inputs", ""]
            + [f"- {p}" for p in dict.fromkeys(problems)]
            + [""]
        )
    path = out / "report.md"
    path.write_text("\n".join(md))
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="bin/report", description="Tables and figures of the paper from run directories."
    )
    p.add_argument(
        "runs",
        nargs="+",
        help="run directories (several seeds of a method are averaged), or one "
        "bin/sweep directory (its report over seeds: <sweep>/report/sweep.md)",
    )
    p.add_argument("--out", default="report", help="output directory (default: report/)")
    p.add_argument(
        "--random", help="JSON of `bin/evaluate --random` (random-policy scores for normalisation)"
    )
    args = p.parse_args(argv)
    if (
        len(args.runs) == 1 and (Path(args.runs[0]) / "sweep.json").is_file()
    ):  # a bin/sweep directory
        from tapd_jax.analysis.sweep_report import build_sweep_report

        print(
            f"wrote {build_sweep_report(Path(args.runs[0]), Path(args.random) if args.random else None)}"
        )
        return 0
    missing = [r for r in args.runs if not Path(r).is_dir()]
    if len(missing) == len(args.runs):
        print(f"bin/report: error: no such run directory: {', '.join(missing)}", file=sys.stderr)
        return 2
    path = build_report(
        [Path(r) for r in args.runs], Path(args.out), Path(args.random) if args.random else None
    )
    print(f"wrote {path}")
    return 0
