"""The tables section of a sweep's report (sweep.md, "## Tables"): every metric of
docs/metrics.md by method over finished seeds, with its 95% bootstrap interval (analysis.stats):
the first visit, per-switch retention, ACC, forgetting, the sequence's and the revisits' metrics by
game, KB fidelity, forward transfer, wall time."""

from __future__ import annotations

import math

import numpy as np

from tapd_jax.analysis import comparison_figures as cf
from tapd_jax.analysis import metrics, stats
from tapd_jax.analysis.comparison import Comparison
from tapd_jax.analysis.questions import OVER_A_SEQUENCE
from tapd_jax.analysis.runs import run_wall_s
from tapd_jax.analysis.tables import direction, interval_cell


def section(comp: Comparison) -> list[str]:
    """The "## Tables" section of sweep.md."""
    return (
        ["## Tables", ""]
        + first_visit_tables(comp)
        + switch_table(comp)
        + acc_table(comp)
        + forgetting_table(comp)
        + (sequence_tables(comp) if comp.question_set in OVER_A_SEQUENCE else [])
        + fidelity_table(comp)
        + transfer_table(comp)
        + wall_time_table(comp)
    )


def _header(comp: Comparison, first: str = "method") -> list[str]:
    return [
        f"| {first} | " + " | ".join(cf.short(t) for t in comp.tasks) + " | n |",
        "|---|" + "---|" * (len(comp.tasks) + 1),
    ]


def _task_rows(comp: Comparison, metric: str, skip_scratch: bool = False) -> list[str]:
    lines = []
    scratch = {r.method for r in comp.scratch.values()} if skip_scratch else set()
    for m in comp.methods:
        if m in scratch:
            continue
        mat = comp.matrix(m, metric)
        if mat.size == 0 or not np.isfinite(mat).any():
            continue
        cells = [interval_cell(stats.aggregate(mat[:, j])) for j in range(mat.shape[1])]
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {stats.aggregate(mat).n} |")
    return lines


def first_visit_tables(comp: Comparison) -> list[str]:
    md = [
        "### First visit",
        "",
        "The normalised score of the network that learned the task (active column; Online "
        "EWC's and finetune's one network; Progressive Nets' column) at the end of its "
        "first visit.",
        "",
        *_header(comp),
        *_task_rows(comp, "first_visit"),
        "",
        "The same, raw scores:",
        "",
        *_header(comp),
        *_task_rows(comp, "raw_first_visit"),
        "",
        "Over runs and tasks together (stratified by task):",
        "",
        "| method | mean | IQM | n |",
        "|---|---|---|---|",
    ]
    for m in comp.methods:
        mat = comp.matrix(m, "first_visit")
        if mat.size and np.isfinite(mat).any():
            mean, iqm = stats.aggregate(mat), stats.aggregate(mat, "iqm")
            md.append(f"| {m} | {interval_cell(mean)} | {interval_cell(iqm)} | {mean.n} |")
    return md + [""]


def switch_table(comp: Comparison) -> list[str]:
    md = [
        "### Per-switch retention",
        "",
        "The keeper on task A after a visit to another task against before it (normalised "
        "scores): the difference after - before (led with: it is defined whatever the "
        "score before, and adds over seeds), and the ratio of the means over seeds "
        "(mean after / mean before: the share kept).",
        "",
        "| method | task | switch | difference | ratio of means | n |",
        "|---|---|---|---|---|---|",
    ]
    for m in comp.methods:
        for (task, index), pairs in sorted(comp.switches(m).items()):
            s = pairs[0][1]
            # an order a seed: the k-th switch away from a game follows other games
            after = f"after {cf.short(s.visited)} v{s.visit + 1}" if comp.one_order else "away"
            diff = stats.aggregate([p.difference for _, p in pairs])
            ratio = stats.ratio_of_means([p.after for _, p in pairs], [p.before for _, p in pairs])
            md.append(
                f"| {m} | {cf.short(task)} | {index + 1}: {after} | "
                f"{interval_cell(diff)} | {interval_cell(ratio)} | "
                f"{diff.n} |"
            )
    return md + [""]


def acc_table(comp: Comparison) -> list[str]:
    md = [
        "### Average performance (ACC)",
        "",
        "After each visit, the mean normalised score over the tasks visited so far (the "
        "last column: every task, the run's end), of the keeper (KB; Progressive Nets' "
        "columns) and of the learner (active column; the one network).",
        "",
    ]
    for role in ("keeper", "learner"):
        rows = {m: comp.acc(m, role) for m in comp.methods}
        rows = {m: r for m, r in rows.items() if r}
        if not rows:
            continue
        width = max(len(r) for r in rows.values())
        first = max(rows.values(), key=len)
        # an order a seed (--orders): the j-th column is the j-th visit, whichever game
        heads = [
            f"{cf.short(t)} v{v + 1}" if comp.one_order else f"after visit {j + 1}"
            for j, (t, v, _) in enumerate(first)
        ]
        md += [
            f"**{role}**",
            "",
            "| method | " + " | ".join(heads) + " | n |",
            "|---|" + "---|" * (width + 1),
        ]
        for m, r in rows.items():
            cells = [interval_cell(stats.aggregate(x)) for _, _, x in r]
            cells += ["-"] * (width - len(cells))
            md.append(f"| {m} | " + " | ".join(cells) + f" | {len(r[0][2])} |")
        md.append("")
    return md


def forgetting_table(comp: Comparison) -> list[str]:
    return [
        "### Forgetting",
        "",
        "Per task but the last one visited: the keeper's best normalised score from the "
        "task's first visit up to the evaluation before the last, minus its last (0: "
        "nothing lost). Read it with per-switch retention.",
        "",
        *_header(comp),
        *_task_rows(comp, "forgetting"),
        "",
    ]


def sequence_tables(comp: Comparison) -> list[str]:
    if comp.question_set == "revisits":
        title = "### Drop by cycle and final score by game"
        intro = (
            "The questions' metrics by game: the keeper's drop within cycle c (n after the "
            "task's visit in cycle c minus n at that cycle's last evaluation; every task but "
            "the cycle's last) and its final n after the three cycles."
        )
        metrics_ = [f"cycle_drop_{c}" for c in (1, 2, 3)] + ["final"]
    else:
        title = "### Drop and final score by game"
        intro = (
            "The questions' metrics by game: the keeper's drop (n after the task's visit minus "
            "n at the sequence's end; every task but the seed's last) and its final n."
        )
        metrics_ = ["drop", "final"]
    md = [title, "", intro, ""]
    for metric in metrics_:
        md += [f"**{metric}**", "", *_header(comp), *_task_rows(comp, metric), ""]
    return md + (visit_auc_table(comp) if comp.question_set == "revisits" else [])


def fidelity_table(comp: Comparison) -> list[str]:
    md = ["### KB fidelity", ""]
    rows = [
        f"| {m} | {cf.short(task)} v{visit + 1} | {interval_cell(iv)} | {iv.n} |"
        for m in comp.methods
        for task, visit, iv in comp.fidelity(m)
    ]
    if not rows:
        return md + ["(no method here has a KB)", ""]
    md += [
        "At each visit's end, the KB's normalised score on the task just visited over the "
        "active column's: the ratio of the means over seeds (1: the KB keeps what the "
        "column learned).",
        "",
        "| method | after | n(KB) / n(active) | n |",
        "|---|---|---|---|",
    ]
    return md + rows + [""]


def transfer_table(comp: Comparison) -> list[str]:
    md = ["### Forward transfer", ""]
    if not comp.scratch:
        return md + ["(no finished a2c runs: no from-scratch reference)", ""]
    md += [
        f"n(first-visit AUC) - n(first-visit AUC of from-scratch A2C at the same seed), "
        f"the AUC the mean over {metrics.CURVE_BINS} equal bins of the visit of the mean "
        "raw score of the episodes ending there; 0: as fast as from scratch.",
        "",
        *_header(comp),
        *_task_rows(comp, "transfer", skip_scratch=True),
        "",
    ]
    return md


def visit_auc_table(comp: Comparison) -> list[str]:
    """The paper's Table 3 at this scale: each method's learning-curve area (the learner's
    normalised AUC, metrics.visit_aucs) on each task at each visit, mean over finished seeds,
    with its direction against the task's previous visit."""
    visits = max((r.cfg.num_visits for r in comp.runs), default=1)
    cols = [(t, v) for t in comp.tasks for v in range(visits)]
    md = [
        "### Learning-curve area by visit",
        "",
        "The learner's normalised AUC on each task at each visit (metrics.visit_aucs: the mean "
        f"over {metrics.CURVE_BINS} bins of its progress phase), mean over finished seeds; ↑/↓ "
        "against the task's previous visit. The paper's Table 3 in kind.",
        "",
        "| method | " + " | ".join(f"{cf.short(t)} v{v + 1}" for t, v in cols) + " | n |",
        "|---|" + "---|" * (len(cols) + 1),
    ]
    for m in comp.methods:
        runs = [r for r in comp.done(m) if r.cfg.num_visits == visits]
        if not runs:
            continue
        per_seed = [metrics.visit_aucs(r, comp.norm) for r in runs]
        means = {(t, v): metrics.mean_finite([a[t][v] for a in per_seed]) for t, v in cols}
        cells = [
            f"{means[t, v]:.2f}{direction(means[t, v], means[t, v - 1] if v else math.nan)}"
            if math.isfinite(means[t, v])
            else "-"
            for t, v in cols
        ]
        md.append(f"| {m} | " + " | ".join(cells) + f" | {len(runs)} |")
    return md + [""]


def wall_time_table(comp: Comparison) -> list[str]:
    """Each method's wall time per run (sum of its phases), as a markdown table."""
    md = [
        "### Wall time",
        "",
        "Sum of the run's phase wall times (a resumed run: its last attempt's phases and "
        "the earlier ones it kept), minutes.",
        "",
        "| method | wall time per run | n |",
        "|---|---|---|",
    ]
    for m in comp.methods:
        walls = [run_wall_s(r) / 60 for r in comp.done(m)]
        md.append(f"| {m} | {interval_cell(stats.aggregate(walls), digits=1)} | {len(walls)} |")
    return md + [""]
