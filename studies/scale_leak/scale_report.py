"""The task-agnostic phase's scale measured over runs.

`python -m studies.scale_leak.scale_report DIR... --out OUT`: DIR is a run directory or a sweep
directory (its runs/). Runs are grouped by `report.run_label` (method, then the scale settings off
the code's defaults, or "paper-literal"). Per group, mean and 95% t interval over seeds of:
- the explore policy's entropy: the mean over the task-agnostic draws of each draw's last half of
  log rows, and its minimum over the whole phase (train_agnostic_explore.csv);
- the KB's value magnitude when the task-agnostic phase ends: mean |V_kb| over the frames the KB
  meets acting (sampled) on each downstream task, 16 envs x 200 steps, from the checkpoint kept at
  the end of the last draw (the same probe for runs made before the compress logs had it);
- the first downstream progress phase of each task: the policy's entropy over its first tenth
  (the collapse shows there) and the first-visit score (results.csv);
- the KB's final retention per task: its last evaluation, normalised by random and by the first
  visit (this study's measure, kept as it was reported; the comparison's metrics normalise by
  fixed references instead: docs/metrics.md).
Writes OUT/scale.md, OUT/scale.png (the entropy curves: task-agnostic phase and the first task's
first progress phase) and OUT/first_visit_curves.png (each task's first visit, per group).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from collections import defaultdict
from pathlib import Path

import jax
import numpy as np

from tapd_jax.analysis.figures import colour_map, first_visit_figure, pyplot, save_figure
from tapd_jax.analysis.metrics import (
    bin_means,
    evaluations,
    keeper_network,
    raw_first_visit,
)
from tapd_jax.analysis.runs import Run, load_random, load_run, phase_starts, to_float
from tapd_jax.analysis.stats import ci95
from tapd_jax.analysis.tables import cell
from tapd_jax.core.state import networks
from tapd_jax.core.steps import make_a2c_steps
from tapd_jax.envs.games import run_spec
from tapd_jax.experiment import config as config_lib
from tapd_jax.experiment.methods import run_tasks
from tapd_jax.training import checkpoint as ckpt
from tapd_jax.training.evaluation import evaluate
from tapd_jax.training.phases import restore_agent
from tapd_jax.training.settings import hyperparams

PROBE_ENVS, PROBE_STEPS = 16, 200


def run_dirs(paths: list[Path]) -> list[Path]:
    out = []
    for p in paths:
        if (p / "runs").is_dir():
            out += sorted(d for d in (p / "runs").iterdir() if d.is_dir())
        else:
            out.append(p)
    return out


def explore_entropy(run: Run) -> tuple[float, float]:
    """(mean over draws of the last half of each draw's entropy rows, min over the phase); nan
    without rows."""
    by_draw: dict[int, list[float]] = defaultdict(list)
    for r in run.tables["train_agnostic_explore"]:
        by_draw[int(r["visit"])].append(to_float(r["entropy"]))
    if not by_draw:
        return float("nan"), float("nan")
    finals = [float(np.mean(v[len(v) // 2 :])) for v in by_draw.values()]
    return float(np.mean(finals)), float(min(min(v) for v in by_draw.values()))


def first_progress_rows(run: Run, task: str) -> list[dict[str, str]]:
    rows = [r for r in run.tables["train_progress"] if r["task"] == task and int(r["visit"]) == 0]
    first = min((int(r["phase_index"]) for r in rows), default=None)
    return [r for r in rows if int(r["phase_index"]) == first]


def start_entropy(run: Run, task: str) -> float:
    """Mean entropy over the first tenth of the log rows of the task's first progress phase."""
    rows = first_progress_rows(run, task)
    return (
        float(np.mean([to_float(r["entropy"]) for r in rows[: max(1, len(rows) // 10)]]))
        if rows
        else float("nan")
    )


KB_VALUE_FILE = "evaluations/kb_value_agnostic_end.json"  # the probe's result, kept with the run


def kb_value_at_agnostic_end(run: Run) -> dict[str, float]:
    """task -> mean |V_kb| on the frames the KB meets acting on it, from the checkpoint at the end
    of the task-agnostic phase; written to the run's KB_VALUE_FILE and read from it from then on
    (also where the checkpoint is gone: a snapshot). {} for a run without that phase."""
    agnostic = [r for r in run.tables["phases"] if r["label"].startswith("agnostic_")]
    if not agnostic:
        return {}
    kept = run.path / KB_VALUE_FILE
    # measured before (the checkpoint at the phase's end is kept for good: it does not change)
    if kept.exists():
        return json.loads(kept.read_text())
    path = run.path / "checkpoints" / str(max(int(r["env_step"]) for r in agnostic))
    if not (path / "meta").is_dir():
        return {}

    meta = ckpt.read_meta(path)
    cfg = config_lib.from_saved(meta["config"])
    spec = run_spec(run_tasks(cfg))
    agent = restore_agent(path, cfg, spec, meta)
    a2c = make_a2c_steps(networks(hyperparams(cfg).network, spec)[0], hyperparams(cfg))
    out = {}
    for task in cfg.tasks:
        values: list[jax.Array] = []

        def act(obs, key, values=values):  # records the KB's value of every frame it acts on
            actions, v, key = a2c.act(agent.kb.params, None, obs, key, laterals=False)
            values.append(v)
            return actions, key

        evaluate(
            cfg, act, task, agent_steps=PROBE_ENVS * PROBE_STEPS, num_envs=PROBE_ENVS, seed=cfg.seed
        )
        out[task] = float(np.mean(np.abs(np.concatenate([np.asarray(v) for v in values]))))
    kept.parent.mkdir(exist_ok=True)
    kept.write_text(json.dumps(out))
    return out


def measure(run: Run, tasks: list[str], random: dict[str, float]) -> dict[str, float]:
    ent_final, ent_min = explore_entropy(run)
    row = {"explore_entropy": ent_final, "explore_entropy_min": ent_min}
    kb_value = kb_value_at_agnostic_end(run)
    first = raw_first_visit(run)
    evals = evaluations(run, keeper_network(run)) if keeper_network(run) else []
    for task in tasks:
        row[f"kb_value {task}"] = kb_value.get(task, float("nan"))
        row[f"start_entropy {task}"] = start_entropy(run, task)
        row[f"first_visit {task}"] = first.get(task, float("nan"))
        last = evals[-1].scores.get(task, float("nan")) if evals else float("nan")
        row[f"retention {task}"] = _relative(last, first.get(task, float("nan")), random.get(task))
    return row


def _relative(score: float, first: float, random: float | None) -> float:
    """(score - random) / (first-visit score - random); nan where the first visit was no better
    than random."""
    low = 0.0 if random is None else random
    if not math.isfinite(first) or first - low <= 1e-9:
        return float("nan")
    return (score - low) / (first - low)


def build(paths: list[Path], out: Path) -> Path:
    problems: list[str] = []
    runs = [r for r in (load_run(p, problems) for p in run_dirs(paths)) if r is not None]
    random = load_random()
    tasks = list(dict.fromkeys(t for r in runs for t in r.cfg.tasks))
    groups: dict[str, list[Run]] = defaultdict(list)
    for run in runs:
        groups[run.method].append(run)
    rows = {label: [measure(r, tasks, random) for r in rs] for label, rs in sorted(groups.items())}
    short = [t.split("/")[-1] for t in tasks]
    cols = (
        ["explore entropy (final)", "explore entropy (min)"]
        + [f"KB abs value, {s}" for s in short]
        + [f"start entropy, {s}" for s in short]
        + [f"first visit, {s}" for s in short]
        + [f"KB retention, {s}" for s in short]
    )
    keys = (
        ["explore_entropy", "explore_entropy_min"]
        + [f"kb_value {t}" for t in tasks]
        + [f"start_entropy {t}" for t in tasks]
        + [f"first_visit {t}" for t in tasks]
        + [f"retention {t}" for t in tasks]
    )
    md = [
        "# The task-agnostic phase's scale",
        "",
        "Mean ± 95% t interval over seeds (seeds per group in brackets); "
        "`-`: not measured for that method. "
        "Entropy of a uniform policy over MinAtar's 6 actions: 1.79.",
        "",
        "| group | " + " | ".join(cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for label, measured in rows.items():
        cells = [cell(*ci95([m[k] for m in measured])) for k in keys]
        md.append(f"| {label} ({len(measured)}) | " + " | ".join(cells) + " |")
    md += ["", "Runs: " + ", ".join(f"`{r.path}`" for r in runs)]
    if problems:
        md += ["", "Problems:"] + [f"- {p}" for p in problems]
    out.mkdir(parents=True, exist_ok=True)
    figure = _figure(groups, tasks[0] if tasks else None, out)
    if figure:
        md += ["", f"![entropy]({figure.name})"]
    curves = first_visit_figure(groups, tasks, out)
    if curves:
        md += [
            "",
            "First-visit learning curves "
            "(mean raw score of the episodes ending in each bin; 95% bands):",
            "",
            f"![first visits]({curves.name})",
        ]
    (out / "scale.md").write_text("\n".join(md) + "\n")
    return out / "scale.md"


def _figure(groups: dict[str, list[Run]], task: str | None, out: Path) -> Path | None:
    if task is None:
        return None
    plt = pyplot()
    fig, (ax_explore, ax_progress) = plt.subplots(1, 2, figsize=(12, 4))
    colours = colour_map(sorted(groups))
    for label, runs in sorted(groups.items()):
        explore = [
            r.tables["train_agnostic_explore"] for r in runs if r.tables["train_agnostic_explore"]
        ]
        if explore:
            length = max(int(rows[-1]["env_step"]) for rows in explore)
            grid = np.linspace(0, length, 100)
            curves = [
                bin_means(
                    np.array([int(r["env_step"]) for r in rows]),
                    np.array([to_float(r["entropy"]) for r in rows]),
                    grid,
                )
                for rows in explore
            ]
            ax_explore.plot(grid[1:], _mean_curve(curves), color=colours[label], label=label)
        progress = [(r, first_progress_rows(r, task)) for r in runs]
        progress = [(r, rows) for r, rows in progress if rows]
        if progress:
            grid = np.linspace(0, runs[0].cfg.num_env_steps_progress, 100)
            curves = []
            for r, rows in progress:
                start = phase_starts(r)[int(rows[0]["phase_index"])]
                curves.append(
                    bin_means(
                        np.array([int(x["env_step"]) - start for x in rows]),
                        np.array([to_float(x["entropy"]) for x in rows]),
                        grid,
                    )
                )
            ax_progress.plot(grid[1:], _mean_curve(curves), color=colours[label], label=label)
    ax_explore.set(
        title="explore policy entropy, task-agnostic phase", xlabel="env steps", ylabel="entropy"
    )
    ax_progress.set(
        title=f"policy entropy, first progress phase of {task}", xlabel="env steps of the phase"
    )
    for ax in (ax_explore, ax_progress):
        ax.axhline(math.log(6), color="grey", lw=0.5, ls=":")
    ax_progress.legend(fontsize=7)
    return save_figure(plt, fig, out / "scale.png")


def _mean_curve(curves: list[np.ndarray]) -> np.ndarray:
    """The mean over runs of binned curves; a bin empty in every run stays nan (a gap in the
    line) without numpy's "Mean of empty slice" warning."""
    with warnings.catch_warnings(action="ignore", category=RuntimeWarning):
        return np.nanmean(curves, axis=0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m studies.scale_leak.scale_report", description=__doc__.splitlines()[0]
    )
    p.add_argument("dirs", nargs="+", type=Path, help="run or sweep directories")
    p.add_argument("--out", type=Path, required=True, help="where scale.md and scale.png go")
    args = p.parse_args(argv)
    missing = [d for d in args.dirs if not d.is_dir()]
    if missing:
        print(f"scale_report: error: not a directory: {missing[0]}", file=sys.stderr)
        return 2
    print(build(args.dirs, args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
