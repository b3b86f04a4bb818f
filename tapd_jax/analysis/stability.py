"""The stability-plasticity curve of a method that keeps tasks under EWC: over runs of two tasks
A -> B (one visit each) at several `ewc_lambda`s, how much of A the keeper keeps after B against
how much of B it takes in; and the rule that picks each method's lambda on that curve
(docs/metrics.md, "The lambda curve").

Per run (normalised scores n, keeper = the KB, learner = the network that trained the task):
- before = n(keeper on A after A), after = n(keeper on A after B): retention = after / before;
- kept_b = n(keeper on B after B); active_b = n(learner on B after B): share = kept_b / active_b
  (P&C's KB against its active column; for Online EWC and finetune keeper and learner are the one
  network and the share is 1, so their curve plots kept_b itself);
- active_a = n(learner on A after A): before / active_a is the first compress's fidelity;
- acc = the keeper's mean n over A and B after B, the rule's criterion.
Over seeds, ratios are ratios of means with paired bootstrap intervals."""

from __future__ import annotations

import dataclasses
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from tapd_jax.analysis import metrics, sign_flip, stats
from tapd_jax.analysis.figures import colour_map, pyplot, save_figure
from tapd_jax.analysis.runs import Run
from tapd_jax.analysis.stats import Interval
from tapd_jax.experiment.methods import schedule

# what makes one point of a curve besides the method
POINT_KEYS = ("ewc_lambda", "num_env_steps_compress", "ewc_start")


@dataclasses.dataclass(frozen=True)
class TwoTasks:
    """One run's numbers (see the module's docstring); nan where an evaluation is missing."""

    seed: int
    before: float
    after: float
    kept_b: float
    active_b: float
    active_a: float
    acc: float


def two_tasks(run: Run, norm: metrics.Normaliser) -> TwoTasks | None:
    """The run's TwoTasks, None for a run with no keeper or not of two tasks with one visit."""
    keeper, learner = metrics.keeper_network(run), metrics.learner_network(run)
    if not keeper or len(run.cfg.tasks) != 2 or run.cfg.num_visits != 1:
        return None
    a, b = run.cfg.tasks
    kept = {e.after_task: e.scores for e in metrics.evaluations(run, keeper)}
    learned = {e.after_task: e.scores for e in metrics.evaluations(run, learner)}
    n = lambda net, after, task: norm(task, net.get(after, {}).get(task, math.nan))  # noqa: E731
    before = n(kept, a, a)
    return TwoTasks(
        seed=run.cfg.seed,
        before=before,
        after=n(kept, b, a),
        kept_b=n(kept, b, b),
        active_b=n(learned, b, b),
        active_a=n(learned, a, a),
        acc=float(np.mean([n(kept, b, a), n(kept, b, b)])),
    )


@dataclasses.dataclass(frozen=True)
class CurvePoint:
    """One method at one setting of POINT_KEYS, over seeds."""

    method: str
    setting: tuple[tuple[str, object], ...]
    runs: tuple[TwoTasks, ...]

    def _values(self, name: str) -> np.ndarray:
        return np.array([getattr(r, name) for r in self.runs], float)

    @property
    def ewc_lambda(self) -> float:
        return float(dict(self.setting)["ewc_lambda"])

    def retention(self) -> stats.Interval:
        return stats.ratio_of_means(self._values("after"), self._values("before"))

    def share(self) -> stats.Interval:
        return stats.ratio_of_means(self._values("kept_b"), self._values("active_b"))

    def kept_b(self) -> stats.Interval:
        return stats.aggregate(self._values("kept_b"))

    def acc(self) -> stats.Interval:
        return stats.aggregate(self._values("acc"))

    def label(self) -> str:
        s = dict(self.setting)
        if s["ewc_lambda"] == 0:
            return f"{self.method} (no EWC)"
        if not self.has_kb():  # one network: no compress phase
            return f"{self.method}, lambda {s['ewc_lambda']:g}"
        return (
            f"{self.method}, lambda {s['ewc_lambda']:g}, compress "
            f"{s['num_env_steps_compress'] / 1000:g}k (EWC from {s['ewc_start'] / 1000:g}k)"
        )

    def has_kb(self) -> bool:
        """The keeper is a KB distinct from the learner (its share is not 1 by definition)."""
        return any(abs(r.kept_b - r.active_b) > 1e-12 for r in self.runs)


def curve(runs: list[Run], norm: metrics.Normaliser, problems: list[str]) -> list[CurvePoint]:
    """The runs grouped by method label and POINT_KEYS, ordered by method then lambda."""
    groups: dict[tuple, list[TwoTasks]] = defaultdict(list)
    for run in runs:
        t = two_tasks(run, norm)
        if t is None:
            problems.append(f"`{run.path}`: not two tasks of one visit with a keeper: left out")
            continue
        setting = tuple((k, getattr(run.cfg, k)) for k in POINT_KEYS)
        if not any(p.kind == "fisher" for p in schedule(run.cfg)):  # no EWC: lambda 0 in effect
            setting = tuple((k, 0.0 if k == "ewc_lambda" else v) for k, v in setting)
        groups[(run.method, setting)].append(t)
    return [
        CurvePoint(m, s, tuple(sorted(groups[(m, s)], key=lambda r: r.seed)))
        for m, s in sorted(groups, key=lambda k: (k[0], [v for _, v in k[1]]))
    ]


def first_fidelity(pts: list[CurvePoint]) -> dict[tuple, stats.Interval]:
    """(method, compress steps) -> the first compress's fidelity over the seeds with a run of that
    compress length (the first compress has no EWC, so lambda does not touch it and one run a
    seed counts): the ratio of the means of n(KB on A) and n(active on A) after A."""
    pooled: dict[tuple, dict[int, TwoTasks]] = defaultdict(dict)
    for p in pts:
        if p.has_kb():  # one run a seed: at one seed the first compress is the same at every lambda
            for r in p.runs:
                pooled[(p.method, dict(p.setting)["num_env_steps_compress"])].setdefault(r.seed, r)
    out = {}
    for key, by_seed in pooled.items():
        before, active_a = np.array([[r.before, r.active_a] for r in by_seed.values()]).T
        out[key] = stats.ratio_of_means(before, active_a)
    return out


def choose(pts: list[CurvePoint]) -> dict[str, CurvePoint]:
    """method -> the point of its curve with the largest mean keeper ACC after B (the mean n over
    both tasks), among its points with the most seeds (a point that lacks a seed the others have
    is out); means equal to two decimals go to the earlier point in `curve`'s order: the smaller
    lambda, then the shorter compress, then the earlier onset."""
    best: dict[str, CurvePoint] = {}
    most = defaultdict(int)
    for p in pts:
        most[p.method] = max(most[p.method], len(p.runs))
    for p in pts:
        a = p.acc().point
        b = best.get(p.method)
        if len(p.runs) < most[p.method] or not math.isfinite(a):
            continue
        if b is None or round(a, 2) > round(b.acc().point, 2):
            best[p.method] = p
    return best


def against_chosen(pts: list[CurvePoint], chosen: CurvePoint) -> list[tuple[CurvePoint, Interval]]:
    """Each other point of the chosen one's method: the mean over the seeds both ran of (its keeper
    ACC - the chosen point's), paired by seed (common random numbers), with the inverted sign-flip
    test's 95% interval: how clearly the rule's choice beats each alternative."""
    mine = {r.seed: r.acc for r in chosen.runs}
    out = []
    for p in pts:
        if p.method == chosen.method and p is not chosen:
            d = [r.acc - mine[r.seed] for r in p.runs if r.seed in mine]
            out.append((p, sign_flip.interval(d)))
    return out


def cell(iv: stats.Interval) -> str:
    return f"{iv.point:.2f} [{iv.low:.2f}, {iv.high:.2f}]"


def table(pts: list[CurvePoint]) -> list[str]:
    lines = [
        "| method, setting | n | retention of A (after / before) | B kept (n) | "
        "share of the active column's B | keeper ACC after B |",
        "|---|---|---|---|---|---|",
    ]
    for p in pts:
        share = cell(p.share()) if p.has_kb() else "1 (one network)"
        lines.append(
            f"| {p.label()} | {len(p.runs)} | {cell(p.retention())} | {cell(p.kept_b())} | "
            f"{share} | {cell(p.acc())} |"
        )
    return lines


def figure(pts: list[CurvePoint], out: Path) -> Path | None:
    """The stability-plasticity curve: one panel a method, the keeper's retention of A against its
    normalised score on B, one line for each setting of the keys besides lambda (the onset and the
    compress), each point a lambda with its 95% intervals both ways, joined in order of lambda."""
    methods = list(dict.fromkeys(p.method for p in pts))
    if not methods:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, len(methods), figsize=(5.5 * len(methods), 4.2), squeeze=False)
    for ax, method in zip(axes[0], methods, strict=True):
        lines: dict[str, list[CurvePoint]] = defaultdict(list)
        for p in pts:
            if p.method == method:
                lines[_line_label(p)].append(p)
        colours = colour_map(list(lines))
        for name, line in lines.items():
            xs, ys = [p.kept_b() for p in line], [p.retention() for p in line]
            px, py = [x.point for x in xs], [y.point for y in ys]
            ax.errorbar(
                px,
                py,
                xerr=_err(xs),
                yerr=_err(ys),
                marker="o",
                capsize=3,
                color=colours[name],
                label=name,
            )
            for p, x, y in zip(line, px, py, strict=True):
                ax.annotate(
                    f"{p.ewc_lambda:g}",
                    (x, y),
                    textcoords="offset points",
                    xytext=(4, 4),
                    fontsize=7,
                )
        ax.axhline(1.0, color="grey", lw=0.6, ls=":")
        ax.set_xlabel("keeper's normalised score on task B after B (mean)")
        ax.set_ylabel("retention of task A (after B / before)")
        ax.set_title(f"{method} (points: ewc_lambda)", fontsize=9)
        ax.legend(fontsize=7)
    return save_figure(plt, fig, out / "lambda_curve.png")


def _line_label(p: CurvePoint) -> str:
    s = dict(p.setting)
    if s["ewc_lambda"] == 0:
        return "no EWC"
    onset = f"EWC from {s['ewc_start'] / 1000:g}k"
    return f"compress {s['num_env_steps_compress'] / 1000:g}k, {onset}" if p.has_kb() else onset


def _err(ivs: list[stats.Interval]) -> np.ndarray:
    return np.nan_to_num(np.array([[iv.point - iv.low, iv.high - iv.point] for iv in ivs]).T)
