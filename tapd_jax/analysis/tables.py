"""The reports' tables as Markdown or text: the active column after each visit, the KB after each
visit, compute, and a run's results.csv."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from tapd_jax.analysis.metrics import mean_finite
from tapd_jax.analysis.runs import Run, to_float
from tapd_jax.analysis.stats import Interval
from tapd_jax.experiment.runfiles import RESULTS


def direction(x: float, prev: float) -> str:
    """x against the value before it: " ↑", " ↓" or " =" ("" where there is none before)."""
    if math.isnan(prev):
        return ""
    return " ↑" if x > prev else " ↓" if x < prev else " ="


def transfer_table(
    scores: dict[str, dict[tuple[int, str], list[float]]],
    tasks: list[str],
    visits: int,
    numbered: bool = True,
) -> str:
    """The paper's Table "Performance of the active column": rows per visit and method; columns
    "Task k: game" where every run visits the games in one order (`numbered`), else the game."""
    methods = sorted(scores)
    heads = [f"Task {i + 1}: {t}" if numbered else t for i, t in enumerate(tasks)]
    lines = [
        "| | " + " | ".join(heads) + " |",
        "|---|" + "---|" * len(tasks),
    ]
    for v in range(visits):
        lines.append(f"| **Visit {v + 1}** |" + " |" * len(tasks))
        means = {m: [mean_finite(scores[m].get((v, t), [])) for t in tasks] for m in methods}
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
                cell = f"{x:.2f}" + (f" ± {np.std(runs, ddof=1):.2f}" if len(runs) > 1 else "")
                if x == best[i] and len(methods) > 1:
                    cell = f"**{cell}**"
                if v > 0:
                    cell += direction(x, mean_finite(scores[m].get((v - 1, t), [])))
                cells.append(cell)
            lines.append(f"| *{m}* | " + " | ".join(cells) + " |")
    return "\n".join(lines)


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
        cells[key][r["eval_task"]] = to_float(r["score"])
        active = [
            x
            for x in run.tables["results"]
            if x["network"] == "active"
            and (int(x["visit"]), x["after_task"]) == key
            and x["eval_task"] == x["after_task"]
        ]
        if active:
            cells[key]["_active"] = to_float(active[0]["score"])
    lines = [
        "| after | active on it | " + " | ".join(f"KB on {t}" for t in tasks) + " |",
        "|---|---|" + "---|" * len(tasks),
    ]
    for key in order:
        c = cells[key]
        lines.append(
            f"| {key[1]} visit {key[0] + 1} | {cell(c.get('_active'))} | "
            + " | ".join(cell(c.get(t)) for t in tasks)
            + " |"
        )
    return "\n".join(lines)


def cell(mean: float | None, half: float = float("nan"), digits: int = 2) -> str:
    """A table cell: "mean ± half" (the interval's half-width where there is one), "-" where the
    number is missing or not finite."""
    if mean is None or not math.isfinite(mean):
        return "-"
    if math.isfinite(half):
        return f"{mean:.{digits}f} ± {half:.{digits}f}"
    return f"{mean:.{digits}f}"


def interval_cell(iv: Interval, digits: int = 2) -> str:
    """A statistic with its interval: "point [low, high]"; the point alone where the interval is
    nan (fewer than 2 values), "-" where the point is."""
    if not math.isfinite(iv.point):
        return "-"
    if math.isnan(iv.low) or math.isnan(iv.high):
        return f"{iv.point:.{digits}f}"
    return f"{iv.point:.{digits}f} [{iv.low:.{digits}f}, {iv.high:.{digits}f}]"


def compute_table(runs: list[Run]) -> str:
    per: dict[tuple[str, str], list[float]] = defaultdict(lambda: [0.0, 0.0])
    totals: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    hardware = set()
    for run in runs:
        for p in run.tables["phases"]:
            key = (run.method, p["label"])
            per[key][0] += to_float(p["wall_s"])
            per[key][1] += to_float(p["env_steps"])
            totals[run.method][0] += to_float(p["wall_s"])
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
    one column per task scored (raw score, mean of the completed episodes; - where none
    completed)."""
    problems: list[str] = []
    rows = RESULTS.read(run_dir, problems)
    if not rows:
        return None
    tasks = list(dict.fromkeys(r["eval_task"] for r in rows))
    keyed: dict[tuple[int, str, int, str], dict[str, float]] = defaultdict(dict)
    for r in rows:
        keyed[(int(r["phase_index"]), r["after_task"], int(r["visit"]), r["network"])][
            r["eval_task"]
        ] = to_float(r["score"])
    first = max(len("after task visit"), *(len(f"{t} v{v + 1}") for _, t, v, _ in keyed))
    widths = [max(9, len(t) + 2) for t in tasks]
    lines = [
        f"{'after task visit':<{first}}  {'network':<8}"
        + "".join(f"{t:>{w}}" for t, w in zip(tasks, widths, strict=True))
    ]
    for (_, task, visit, network), scores in sorted(keyed.items()):
        cells = "".join(
            f"{cell(scores.get(t, float('nan'))):>{w}}" for t, w in zip(tasks, widths, strict=True)
        )
        lines.append(f"{f'{task} v{visit + 1}':<{first}}  {network:<8}" + cells)
    return "\n".join(lines)
