"""The held-out diagnosis read as registered (docs/notebook.md, "Pre-registration of the held-out
diagnosis"): each arm's per-seed slope of the KB's share of its teacher against arm (a)'s, paired
by seed; the lambda of the normalised Fishers chosen by the registered rule; the default's rule.

    python -m studies.kb_absorption.reading results/kb_a results/kb_b ... [--out FILE]

Each snapshot is one arm (its name's last letter after "kb_"); an arm with several grid points
(c, d: one lambda each) gives one row a point.
"""

from __future__ import annotations

import argparse
import math
import statistics
from dataclasses import dataclass
from pathlib import Path

from tapd_jax.analysis import absorption, metrics, stats
from tapd_jax.analysis.comparison import Comparison
from tapd_jax.analysis.sweep_report import comparison_of, sweep_runs

# the registered thresholds
FLATTENS = 0.05  # a position, paired mean difference of the slopes against (a)
SEEDS_AGREEING = 3  # of 4
DROP_MARGIN = 0.1  # the sequence's margin: an arm may forget at most this much more than (a)
SHARE_BAR = 0.8  # the default's bar at every position


@dataclass(frozen=True)
class Point:
    """One arm's point: its runs' absorption and the keeper's drop and final ACC."""

    arm: str
    label: str
    slopes: dict[int, float]  # seed -> slope of its shares over the positions
    shares: list[float]  # by position: ratio of the means over seeds
    active: list[float]  # by position: the active column's mean normalised first visit
    drop: float  # mean over seeds of each seed's mean over its tasks
    final: float

    @property
    def later_share(self) -> float:
        """The mean share over positions 2-4 (the lambda rule's and the default's criterion)."""
        return statistics.fmean(self.shares[1:])


def seed_mean(per_task: dict[int, dict[str, float]]) -> float:
    """The mean over seeds of each seed's mean over its finite tasks."""
    means = [
        statistics.fmean(v for v in tasks.values() if math.isfinite(v))
        for tasks in per_task.values()
        if any(math.isfinite(v) for v in tasks.values())
    ]
    return statistics.fmean(means) if means else math.nan


def by_position_means(
    rows: dict[int, list[tuple[float, float]]],
) -> tuple[list[float], list[float]]:
    """(share, active) by position from absorption.by_position's rows: the share the ratio of the
    means over the seeds where both scores are finite (stats.ratio_of_means, the report's table),
    the active column's mean over the seeds where it is finite (a task none of whose evaluation
    episodes ended has a nan score: MinAtar Seaquest's, at one run)."""
    positions = range(len(next(iter(rows.values()))))
    pairs = [[r[k] for r in rows.values()] for k in positions]
    shares = [stats.ratio_of_means([kb for kb, _ in at], [a for _, a in at]).point for at in pairs]
    return shares, [metrics.mean_finite([a for _, a in at]) for at in pairs]


def points(comp: Comparison, arm: str) -> list[Point]:
    out = []
    for label in comp.methods:
        rows = absorption.by_position(comp, label)
        if not rows:
            continue
        shares, active = by_position_means(rows)
        out.append(
            Point(
                arm,
                label,
                absorption.seed_slopes(comp, label),
                shares,
                active,
                seed_mean(comp.per_task(label, "drop")),
                seed_mean(comp.per_task(label, "final")),
            )
        )
    return out


def load(snapshot: Path) -> list[Point]:
    problems: list[str] = []
    run_dirs, axes, _ = sweep_runs(snapshot, [], problems)
    arm = snapshot.name.removeprefix("kb_")
    return points(comparison_of(run_dirs, axes, None, problems), arm)


def paired(x: Point, base: Point) -> tuple[float, int, int]:
    """(mean over shared seeds of slope(x) - slope(base), seeds positive, seeds shared)."""
    seeds = sorted(set(x.slopes) & set(base.slopes))
    diffs = [x.slopes[s] - base.slopes[s] for s in seeds]
    return statistics.fmean(diffs), sum(d > 0 for d in diffs), len(seeds)


def verdict(d: float, positive: int, n: int) -> str:
    if d >= FLATTENS and positive >= SEEDS_AGREEING:
        return "flattens"
    if d <= -FLATTENS and n - positive >= SEEDS_AGREEING:
        return "steepens"
    return "no change shown"


def chosen_lambda(grid: list[Point], base: Point) -> Point:
    """The registered rule: the highest mean share over positions 2-4 among the points whose drop
    is at most (a)'s + 0.1; if none, the lowest drop."""
    eligible = [p for p in grid if p.drop <= base.drop + DROP_MARGIN]
    if eligible:
        return max(eligible, key=lambda p: p.later_share)
    return min(grid, key=lambda p: p.drop)


def reading(arms: dict[str, list[Point]]) -> list[str]:
    (base,) = arms["a"]
    md = [
        "| arm | point | share by position | per-seed slope | slope - (a)'s, paired "
        "| seeds above (a) | reading | drop | final ACC | active by position |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    candidates = []
    for arm, grid in sorted(arms.items()):
        chosen = chosen_lambda(grid, base) if len(grid) > 1 else grid[0]
        for p in grid:
            d, positive, n = paired(p, base)
            mark = " (chosen)" if len(grid) > 1 and p is chosen else ""
            read = "-" if arm == "a" else verdict(d, positive, n)
            if len(grid) > 1 and p is not chosen:
                read = f"({read}: not the chosen lambda)"
            md.append(
                f"| ({arm}) | {p.label}{mark} | {', '.join(f'{s:.3f}' for s in p.shares)} "
                f"| {statistics.fmean(p.slopes.values()):+.3f} | {d:+.3f} | {positive} of {n} "
                f"| {read} | {p.drop:.2f} | {p.final:.2f} "
                f"| {', '.join(f'{a:.2f}' for a in p.active)} |"
            )
        if arm != "a":
            candidates.append(chosen)
    default = [
        p
        for p in candidates
        if all(s >= SHARE_BAR for s in p.shares) and p.drop <= base.drop + DROP_MARGIN
    ]
    best = max(default, key=lambda p: p.later_share) if default else None
    md += [
        "",
        f"(a)'s mean slope {statistics.fmean(base.slopes.values()):+.3f}: the decline "
        + ("reproduces." if statistics.fmean(base.slopes.values()) < 0 else "does not reproduce."),
        "The default's rule (share >= 0.8 at every position, drop <= (a)'s + 0.1): "
        + (f"({best.arm}) {best.label} qualifies." if best else "no arm qualifies."),
    ]
    return md


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("snapshots", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, help="write the table here too")
    args = parser.parse_args(argv)
    arms: dict[str, list[Point]] = {}
    for snapshot in args.snapshots:
        for p in load(snapshot):
            arms.setdefault(p.arm, []).append(p)
    if "a" not in arms:
        parser.error("arm (a), results/kb_a, is the reference of every reading")
    text = "\n".join(reading(arms)) + "\n"
    print(text, end="")
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
