"""The report over a sweep (`bin/sweep`, or `bin/report SWEEP_DIR`): the comparison over seeds.

Writes <out>/sweep.md (out: <sweep>/report unless given; beside it `bin/report`'s report.md over
the same runs). It answers first: each question of the runs' set (`questions.QUESTION_SETS`) as a
paired difference over shared seeds with its interval and n, and the probability of improvement;
then the figures (the paired differences, per-switch retention, the retention matrix, the
probabilities of improvement, the first-visit curves, performance profiles from three tasks on),
then the tables of every metric of docs/metrics.md. A question's primary interval is the inverted
sign-flip test's; every other interval is a 95% bootstrap percentile interval (`analysis.stats`,
seeded: a rebuild from the same CSVs gives the same digits). Only finished runs count. `borrowed`
adds one method's runs of another sweep (a baseline that common random numbers make reusable at the
same seeds).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections import Counter
from pathlib import Path

from tapd_jax.analysis import absorption, metrics, sequence_checks, stats, sweep_tables
from tapd_jax.analysis import comparison_figures as cf
from tapd_jax.analysis import design as design_lib
from tapd_jax.analysis.comparison import Answer, Comparison
from tapd_jax.analysis.design import LEGACY, AnyDesign
from tapd_jax.analysis.questions import OVER_A_SEQUENCE
from tapd_jax.analysis.report import build_report, problems_section
from tapd_jax.analysis.runs import (
    NAMING_KEYS,
    NoUsableRuns,
    Run,
    config_mismatches,
    load_runs,
    machine_mismatches,
)
from tapd_jax.analysis.tables import interval_cell

STATS = (
    "mean over seeds [95% interval: percentile bootstrap over seeds (stratified by task where "
    f"there are several), {stats.RESAMPLES:,} resamples, seed {stats.SEED}]"
)


def build_sweep_report(
    sweep_dir: Path,
    random_json: Path | None = None,
    out: Path | None = None,
    borrowed: list[tuple[Path, str]] = (),
    design_file: Path | None = None,
) -> Path:
    """Writes <out>/sweep.md (and bin/report's report.md over the same runs) -> its path.
    borrowed: (another sweep, a method of it) whose runs join the comparison; design_file: the
    report's design (default: the sweep's design.yaml, else its runs' configs)."""
    sweep_dir = Path(sweep_dir)
    out = sweep_dir / "report" if out is None else Path(out)
    design = design_lib.find(design_file, sweep_dir)
    problems: list[str] = []
    run_dirs, axes, lent = sweep_runs(sweep_dir, borrowed, problems)
    build_report(run_dirs, out, random_json, axes, design, finished_only=True)
    comp = comparison_of(run_dirs, axes, random_json, problems, design)
    answers = comp.answers()
    problems += [
        f"{m}: {len(comp.done(m))} finished run(s), fewer than 2: no interval"
        for m in comp.methods
        if len(comp.done(m)) < 2
    ]
    md = [f"# Sweep `{sweep_dir.name}`", ""]
    md += [f"Borrowed from other sweeps: {'; '.join(lent)}.", ""] if lent else []
    md += [*summary(comp), *questions_table(answers)]
    if comp.question_set in OVER_A_SEQUENCE:
        md += sequence_checks.section(comp) + absorption.section(comp)
    md += cf.section(comp, answers, out) + sweep_tables.section(comp)
    md += problems_section(problems)
    path = out / "sweep.md"
    path.write_text("\n".join(md).rstrip("\n") + "\n")
    return path


def sweep_runs(
    sweep_dir: Path, borrowed: list[tuple[Path, str]], problems: list[str]
) -> tuple[list[Path], set[str], list[str]]:
    """A sweep's run directories with those borrowed from others, the axes of their grids, and
    what was borrowed (for the report's line) -> (run dirs, axes, lent)."""
    runs_dir = Path(sweep_dir) / "runs"
    run_dirs = sorted(p for p in runs_dir.iterdir() if p.is_dir()) if runs_dir.is_dir() else []
    if not run_dirs:
        raise NoUsableRuns(f"{runs_dir} holds no run directory")
    axes = sweep_axes(Path(sweep_dir), problems)
    lent = []
    for other, method in borrowed:
        dirs = borrowed_runs(Path(other), method)
        lent.append(f"{method}: {len(dirs)} runs of `{other}`")
        run_dirs += dirs
        axes |= sweep_axes(Path(other), problems)
    return run_dirs, axes, lent


def comparison_of(
    run_dirs: list[Path],
    axes: set[str],
    random_json: Path | None,
    problems: list[str],
    design: AnyDesign = LEGACY,
) -> Comparison:
    """The runs loaded, labelled by the grid's axes, normalised and grouped; what does not fit
    (configs or machines that differ where they should not) goes to `problems`."""
    runs = labelled_by_axes(load_runs(run_dirs, problems), axes, problems)
    norm = metrics.normaliser(runs, random_json, problems, design)
    problems += config_mismatches(runs, axes) + machine_mismatches(runs)
    return Comparison(runs, norm, design)


def questions_table(answers: list) -> list[str]:
    """The questions section: each Answer (or (question, why not asked)) a row."""
    md = [
        "## The questions",
        "",
        "Each as the paired difference (method - baseline) over the seeds both ran, with the "
        "number of pairs n and two intervals: the inverted sign-flip test's (95%, equal-tailed; "
        "it covers at any n) and the percentile bootstrap's (it under-covers at a few pairs: 90% "
        "at n = 10); and the probability that a run of the method scores above one of the "
        "baseline (0.5: no difference), over the tasks. *Registered*: the exact two-sided "
        "sign-flip test at alpha 0.05, Holm's step-down correction over the questions asked "
        "here (yes / no / not resolved). *Reading*: higher or lower where that test rejects; "
        "else equivalent where two one-sided sign-flip tests against the question's margin ±m "
        'both reject (Holm over the questions); else inconclusive (docs/metrics.md, "The '
        'questions").',
        "",
        "*method / baseline*: the two means whose difference the row is, each seed's mean over "
        "the tasks that have a value for both methods (the one pairing rule, docs/metrics.md).",
        "",
        "| question | metric | n | method / baseline | method - baseline [sign-flip 95%] | "
        "[bootstrap 95%] | P(method > baseline) | registered answer | reading (margin ±m) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for a in answers:
        if not isinstance(a, Answer):
            q, why = a
            md.append(f"| {q.text} | {q.metric} | 0 | - | - | - | - | not asked: {why} | - |")
            continue
        boot = a.bootstrap
        boot_cell = f"[{boot.low:.2f}, {boot.high:.2f}]" if math.isfinite(boot.low) else "-"
        md.append(
            f"| {a.question.text} ({a.method} vs {a.baseline}) | {a.question.metric} | "
            f"{a.difference.n} | {a.means[0]:.2f} / {a.means[1]:.2f} | "
            f"{interval_cell(a.difference)} | {boot_cell} | "
            f"{interval_cell(a.improvement)} | {a.registered} | {a.verdict} |"
        )
    families = Counter(
        q.family for q in (a.question if isinstance(a, Answer) else a[0] for a in answers)
    )
    if len(families) > 1:  # a set of several families: Holm within each (analysis/questions.py)
        listed = ", ".join(
            f"{name} ({n} question{'s' if n > 1 else ''})" for name, n in families.items()
        )
        md += ["", f"Holm's correction goes over each family of questions apart: {listed}."]
    return md + [""]


def borrowed_runs(sweep_dir: Path, method: str) -> list[Path]:
    """The run directories of `method`'s points in a sweep's sweep.json; raises NoUsableRuns for
    a directory that is not a sweep or a method with no run there."""
    try:
        points = json.loads((sweep_dir / "sweep.json").read_text())["points"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError):
        raise NoUsableRuns(f"{sweep_dir}: not a sweep directory (no readable sweep.json)") from None
    dirs = [sweep_dir / "runs" / p["name"] for p in points if _point_method(p) == method]
    dirs = [d for d in dirs if d.is_dir()]
    if not dirs:
        raise NoUsableRuns(f"{sweep_dir} holds no run of {method!r}")
    return sorted(dirs)


def _point_method(point: dict) -> str | None:
    """A sweep.json point's sweep method (tapd-v1, ...), else its config's method."""
    return point.get("method", point.get("overrides", {}).get("method"))


def sweep_axes(sweep_dir: Path, problems: list[str]) -> set[str]:
    """The config keys the sweep's points set (methods, seeds, --set axes)."""
    try:
        points = json.loads((sweep_dir / "sweep.json").read_text())["points"]
        return {k for p in points for k in p.get("overrides", {})}
    except (OSError, json.JSONDecodeError, KeyError, TypeError, AttributeError):
        problems.append(f"`{sweep_dir}/sweep.json`: unreadable, the sweep's axes unknown")
        return set()


def labelled_by_axes(runs: list[Run], axes: set[str], problems: list[str]) -> list[Run]:
    """The runs with the values of the sweep's axes other than method and seed added to their
    label where a method has several (two learning rates of one method are two arms; a value set
    for one method only, `--set METHOD:KEY=VALUE`, is not); a second run of one label and seed is
    left out, with a line in `problems`."""
    cells = {(r.method, r.cfg.seed) for r in runs}
    keys = sorted(  # the axes with several values within one method at one seed (not one a
        # method sets, nor one that changes with the seed only: `--orders latin`'s tasks)
        k
        for k in axes - NAMING_KEYS
        if any(
            len({repr(r.cfg.to_dict()[k]) for r in runs if (r.method, r.cfg.seed) == c}) > 1
            for c in cells
        )
    )
    seen: dict[tuple[str, int], Run] = {}
    for run in runs:
        if keys:
            values = ", ".join(f"{k}={run.cfg.to_dict()[k]}" for k in keys)
            run = dataclasses.replace(run, method=f"{run.method} [{values}]")
        key = (run.method, run.cfg.seed)
        if key in seen:
            problems.append(
                f"`{run.path}`: a second run of {run.method} at seed {run.cfg.seed} (after "
                f"`{seen[key].path}`): left out of the comparison"
            )
            continue
        seen[key] = run
    return list(seen.values())


def summary(comp: Comparison) -> list[str]:
    """The lines under sweep.md's title: the runs by method, the normalisation, the statistics."""
    counts = ", ".join(
        f"{m} ({len(comp.by_method[m])} runs, {len(comp.done(m))} finished)" for m in comp.methods
    )
    ends = ", ".join(
        f"{cf.short(t)} {comp.norm.random.get(t, math.nan):.2f} / "
        f"{comp.norm.reference.get(t, math.nan):.2f}"
        for t in comp.tasks
    )
    return [
        f"{len(comp.runs)} runs ({len(comp.finished)} finished): {counts}.",
        "",
        "Scores are normalised per game, n = (score - random) / (reference - random): 0 is "
        f"the random policy, 1 from-scratch A2C at the task's budget ({comp.design.whose} "
        f"reference_scores). Random / reference: {ends}. Formulas: docs/metrics.md. "
        f"Every number: {STATS}; n = finished runs (seeds), or pairs of runs at one seed. "
        "Only finished runs count. Per-run tables and figures: [report.md](report.md).",
        "",
    ]
