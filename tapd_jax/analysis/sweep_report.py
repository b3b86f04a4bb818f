"""The report over a sweep (`bin/sweep`, or `bin/report SWEEP_DIR`): the comparison's numbers over seeds.

Writes <sweep>/report/sweep.md (and, beside it, `bin/report`'s report.md over the same runs) with:
- first visit: each method's score on each task at the end of its first visit (the network that
  learned it: the active column, Online EWC's and finetune's one network, Progressive Nets' column),
  mean and 95% confidence interval over seeds (Student's t);
- retention: the keeper network (the KB; Progressive Nets' columns) on task i after each task
  visit j, normalised per run as (score - random_i) / (first-visit score_i - random_i): 1 keeps
  what the first visit reached, 0 is the random policy; mean over seeds;
- forgetting: per task, the best score of the keeper network at any evaluation from the task's
  first visit on, minus its score at the final evaluation (raw; mean and 95% CI over seeds);
- forward transfer: the area under the first-visit learning curve (the mean over CURVE_BINS equal
  bins of the phase's env steps of the mean raw score of the episodes ending there) normalised as
  (AUC - random) / (AUC of from-scratch A2C - random), minus 1: 0 learns as fast as from scratch,
  > 0 faster; needs the sweep's a2c runs (mean over their seeds);
- first-visit learning curves with 95% bands over seeds, and each method's wall time.
A number that cannot be computed (no episode ended, a first visit no better than random) is "-".
"""

from __future__ import annotations

import json
import math
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from tapd_jax.analysis.report import (
    Run,
    _colours,
    _curve,
    _f,
    _phase_starts,
    _pyplot,
    _save,
    build_report,
    load_run,
)
from tapd_jax.envs.games import RANDOM_SCORES

CURVE_BINS = 20

# t_{0.975, n-1} for n = 2..30 seeds (a 95% interval of the mean); beyond, the normal 1.96
_T975 = [
    12.706,
    4.303,
    3.182,
    2.776,
    2.571,
    2.447,
    2.365,
    2.306,
    2.262,
    2.228,
    2.201,
    2.179,
    2.160,
    2.145,
    2.131,
    2.120,
    2.110,
    2.101,
    2.093,
    2.086,
    2.080,
    2.074,
    2.069,
    2.064,
    2.060,
    2.056,
    2.052,
    2.048,
    2.045,
]


def ci95(xs) -> tuple[float, float]:
    """(mean, half-width of the 95% t interval) of the finite values; half-width nan for fewer than 2."""
    a = np.array([x for x in xs if x is not None and math.isfinite(x)], float)
    if a.size == 0:
        return float("nan"), float("nan")
    if a.size == 1:
        return float(a[0]), float("nan")
    t = _T975[a.size - 2] if a.size - 2 < len(_T975) else 1.96
    return float(a.mean()), float(t * a.std(ddof=1) / math.sqrt(a.size))


def learner_network(run: Run) -> str:
    """The network a run's evaluations score for the task just learned (active column if it has one)."""
    return "active" if any(r["network"] == "active" for r in run.tables["results"]) else "kb"


def keeper_network(run: Run) -> str:
    """The network that keeps every task: the KB (P&C, TAPD, Online EWC, finetune) or, for
    Progressive Nets, its columns (scored as `active` rows, each task by its own column)."""
    return "active" if run.method.startswith("progressive-nets") else "kb"


def first_visit_scores(run: Run) -> dict[str, float]:
    net = learner_network(run)
    return {
        r["eval_task"]: _f(r["score"])
        for r in run.tables["results"]
        if r["network"] == net and r["after_task"] == r["eval_task"] and int(r["visit"]) == 0
    }


def evaluations(run: Run, network: str) -> list[tuple[str, int, dict[str, float]]]:
    """[(after_task, visit, {eval_task: score})] of one network, in the order the run evaluated."""
    out: dict[int, tuple[str, int, dict[str, float]]] = {}
    for r in run.tables["results"]:
        if r["network"] == network:
            key = int(r["phase_index"])
            out.setdefault(key, (r["after_task"], int(r["visit"]), {}))[2][r["eval_task"]] = _f(
                r["score"]
            )
    return [out[k] for k in sorted(out)]


def retention_matrix(
    run: Run, tasks: list[str], random: dict[str, float]
) -> tuple[list[str], np.ndarray]:
    """(column labels "task vN", [tasks, evaluations]) of the keeper's normalised scores; nan where
    the task was not evaluated, or its first visit was no better than random."""
    first = first_visit_scores(run)
    evals = evaluations(run, keeper_network(run))
    labels = [f"{t.split('/')[-1]} v{v + 1}" for t, v, _ in evals]
    m = np.full((len(tasks), len(evals)), np.nan)
    for j, (_, _, scores) in enumerate(evals):
        for i, task in enumerate(tasks):
            low, high = random.get(task, 0.0), first.get(task, float("nan"))
            if task in scores and math.isfinite(high) and high - low > 1e-9:
                m[i, j] = (scores[task] - low) / (high - low)
    return labels, m


def forgetting(run: Run, tasks: list[str]) -> dict[str, float]:
    """task -> best keeper score from the end of the task's first visit on, minus the final one."""
    evals = evaluations(run, keeper_network(run))
    out = {}
    for task in tasks:
        start = next((j for j, (t, v, _) in enumerate(evals) if t == task and v == 0), None)
        seen = (
            [s[task] for _, _, s in evals[start:] if task in s and math.isfinite(s[task])]
            if start is not None
            else []
        )
        if seen and task in evals[-1][2] and math.isfinite(evals[-1][2][task]):
            out[task] = max(seen) - evals[-1][2][task]
    return out


def first_visit_auc(run: Run, task: str, bins: int = CURVE_BINS) -> float:
    """Mean over `bins` equal bins of the first-visit progress phase of the mean score of the episodes
    ending in each bin (empty bins carry the previous one forward; nan before the first episode)."""
    starts = _phase_starts(run)
    length = int(run.config.get("num_env_steps_progress", 1))
    rows = [
        r
        for r in run.tables["episodes"]
        if r["phase"] == "progress" and r["task"] == task and int(r["visit"]) == 0
    ]
    if not rows:
        return float("nan")
    xs = np.array([int(r["env_step"]) - starts[int(r["phase_index"])] for r in rows])
    ys = np.array([_f(r["score"]) for r in rows])
    curve = _curve(
        xs, ys, np.linspace(0, length, bins + 1) + 0.5
    )  # an episode ending at step k*length/bins is in bin k
    return float(np.nanmean(curve)) if np.isfinite(curve).any() else float("nan")


def forward_transfer(auc: float, auc_scratch: float, random: float) -> float:
    """(AUC - random) / (AUC_scratch - random) - 1; nan when from-scratch A2C was no better than random."""
    if not (math.isfinite(auc) and math.isfinite(auc_scratch)) or auc_scratch - random <= 1e-9:
        return float("nan")
    return (auc - random) / (auc_scratch - random) - 1.0


def _cell(mean: float, half: float = float("nan"), digits: int = 2) -> str:
    if not math.isfinite(mean):
        return "-"
    return f"{mean:.{digits}f} ± {half:.{digits}f}" if math.isfinite(half) else f"{mean:.{digits}f}"


def load_random(path: Path | None = None) -> dict[str, float]:
    path = RANDOM_SCORES if path is None else path
    if not path.exists():
        return {}
    return {r["game"]: float(r["mean"]) for r in json.loads(path.read_text())["results"]}


def _finished(run: Run) -> bool:
    """Every phase of the run's schedule has its row in phases.csv."""
    from tapd_jax.experiment.methods import schedule

    return {int(r["phase_index"]) for r in run.tables["phases"]} >= set(
        range(len(schedule(run.cfg)))
    )


def _wall_s(run: Run) -> float:
    return sum(_f(r["wall_s"]) for r in run.tables["phases"])


def build_sweep_report(sweep_dir: Path, random_json: Path | None = None) -> Path:
    """Writes <sweep_dir>/report/sweep.md (and bin/report's report.md over the same runs) -> its path."""
    sweep_dir = Path(sweep_dir)
    out = sweep_dir / "report"
    run_dirs = (
        sorted(p for p in (sweep_dir / "runs").iterdir() if p.is_dir())
        if (sweep_dir / "runs").is_dir()
        else []
    )
    random_path = random_json or (RANDOM_SCORES if RANDOM_SCORES.exists() else None)
    build_report(run_dirs, out, random_path)
    problems: list[str] = []
    runs = [r for r in (load_run(p, problems) for p in run_dirs) if r is not None]
    finished = {r.path for r in runs if _finished(r)}
    random = {**load_random(random_path)} if random_path else {}
    for run in runs:
        random.update(run.random)
    tasks = list(dict.fromkeys(t for r in runs for t in r.config.get("tasks", [])))
    by_method: dict[str, list[Run]] = defaultdict(list)
    for run in runs:
        by_method[run.method].append(run)
    methods = sorted(by_method)
    md = [
        f"# Sweep `{sweep_dir}`",
        "",
        f"{len(runs)} runs ({len(finished)} finished): "
        + ", ".join(
            f"{m} ({len(by_method[m])} seeds, {sum(r.path in finished for r in by_method[m])} finished)"
            for m in methods
        ),
        "",
        "First visits count every run that has one; retention, forgetting, transfer and wall time only finished runs. "
        "Means over seeds ± the half-width of their 95% confidence interval (Student's t); the per-run "
        "tables and figures are in [report.md](report.md). Random-policy scores: "
        + (
            ", ".join(f"{t} {random[t]:.2f}" for t in tasks if t in random)
            or "none (normalised with 0)"
        ),
        "",
    ]

    evaluated = [m for m in methods if any(r.tables["results"] for r in by_method[m])]
    md += [
        "## First visit",
        "",
        "Score on each task at the end of its first visit (the network that learned it).",
        "",
        "| method | " + " | ".join(tasks) + " |",
        "|---|" + "---|" * len(tasks),
    ]
    for m in evaluated:
        scores = [first_visit_scores(r) for r in by_method[m]]
        md.append(
            f"| {m} | "
            + " | ".join(_cell(*ci95([s.get(t, float("nan")) for s in scores])) for t in tasks)
            + " |"
        )

    md += [
        "",
        "## Retention",
        "",
        "The keeper network (KB; Progressive Nets' columns) on each task (rows) after each "
        "task visit (columns), (score - random) / (first-visit score - random): 1 keeps the first visit's score.",
        "",
    ]
    for m in evaluated:
        mats = [retention_matrix(r, tasks, random) for r in by_method[m] if r.path in finished]
        width = min((mat.shape[1] for _, mat in mats), default=0)
        if width == 0:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(np.stack([mat[:, :width] for _, mat in mats]), axis=0)
        md += [
            f"**{m}**",
            "",
            "| task | " + " | ".join(mats[0][0][:width]) + " |",
            "|---|" + "---|" * width,
        ]
        md += [
            f"| {t} | " + " | ".join(_cell(x) for x in mean[i]) + " |" for i, t in enumerate(tasks)
        ] + [""]

    md += [
        "## Forgetting",
        "",
        "Best keeper score from the task's first visit on minus its final score (raw; 0: nothing "
        "lost).",
        "",
        "| method | " + " | ".join(tasks) + " |",
        "|---|" + "---|" * len(tasks),
    ]
    for m in evaluated:
        f = [forgetting(r, tasks) for r in by_method[m] if r.path in finished]
        md.append(
            f"| {m} | "
            + " | ".join(_cell(*ci95([x.get(t, float("nan")) for x in f])) for t in tasks)
            + " |"
        )

    md += ["", "## Forward transfer", ""]
    scratch = by_method.get("a2c", [])
    if not scratch:
        md += ["(no a2c runs in the sweep: no from-scratch reference)"]
    else:
        ref = {
            t: ci95([first_visit_auc(r, t) for r in scratch if r.path in finished])[0]
            for t in tasks
        }
        md += [
            f"(AUC - random) / (AUC of from-scratch A2C - random) - 1 over the first visit ({CURVE_BINS} bins); "
            "0: as fast as from scratch. From-scratch AUC: "
            + ", ".join(f"{t} {_cell(ref[t])}" for t in tasks),
            "",
            "| method | " + " | ".join(tasks) + " |",
            "|---|" + "---|" * len(tasks),
        ]
        for m in methods:
            if m == "a2c":
                continue
            cells = [
                _cell(
                    *ci95(
                        [
                            forward_transfer(first_visit_auc(r, t), ref[t], random.get(t, 0.0))
                            for r in by_method[m]
                            if r.path in finished
                        ]
                    )
                )
                for t in tasks
            ]
            md.append(f"| {m} | " + " | ".join(cells) + " |")
    figure = first_visit_figure(by_method, tasks, out)
    if figure is not None:
        md += [
            "",
            "## First-visit learning curves",
            "",
            "Mean raw score of the episodes ending in each bin, mean over seeds with a 95% band.",
            "",
            f"![first-visit curves]({figure.name})",
        ]
    md += [
        "",
        "## Wall time",
        "",
        "Sum of the run's phase wall times (a resumed run: its last attempt's phases and the "
        "earlier ones it kept).",
        "",
        "| method | wall time per run (min) | finished runs |",
        "|---|---|---|",
    ]
    for m in methods:
        walls = [_wall_s(r) / 60 for r in by_method[m] if r.path in finished]
        md.append(f"| {m} | {_cell(*ci95(walls), digits=1)} | {len(walls)} |")
    if problems:
        md += ["", "## Missing or damaged inputs", ""] + [f"- {p}" for p in dict.fromkeys(problems)]
    path = out / "sweep.md"
    path.write_text("\n".join(md) + "\n")
    return path


def first_visit_figure(by_method: dict[str, list[Run]], tasks: list[str], out: Path) -> Path | None:
    if not tasks or not any(r.tables["episodes"] for rs in by_method.values() for r in rs):
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.2), squeeze=False)
    colours = _colours(sorted(by_method))
    for ax, task in zip(axes[0], tasks, strict=True):
        for m, runs in sorted(by_method.items()):
            curves = []
            for run in runs:
                length = int(run.config.get("num_env_steps_progress", 1))
                rows = [
                    r
                    for r in run.tables["episodes"]
                    if r["phase"] == "progress" and r["task"] == task and int(r["visit"]) == 0
                ]
                if rows:
                    starts = _phase_starts(run)
                    xs = np.array(
                        [int(r["env_step"]) - starts[int(r["phase_index"])] for r in rows]
                    )
                    curves.append(
                        _curve(
                            xs,
                            np.array([_f(r["score"]) for r in rows]),
                            np.linspace(0, length, CURVE_BINS + 1) + 0.5,
                        )
                    )
            if not curves:
                continue
            a = np.array(curves)
            stats = [ci95(a[:, b]) for b in range(a.shape[1])]
            mean, half = (
                np.array([s[0] for s in stats]),
                np.nan_to_num(np.array([s[1] for s in stats])),
            )
            x = (np.arange(CURVE_BINS) + 0.5) * length / CURVE_BINS / 1e3
            ax.plot(x, mean, color=colours[m], label=f"{m} ({len(curves)})")
            ax.fill_between(x, mean - half, mean + half, color=colours[m], alpha=0.15)
        ax.set_title(task, fontsize=10)
        ax.set_xlabel("env steps of the first visit (k)", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("raw score")
    axes[0][0].legend(fontsize=7)
    return _save(plt, fig, out / "first_visit_curves.png")
