"""Calibrating the learner of a benchmark: the greedy score of from-scratch A2C at the end of each
task's budget, per setting (learning rate, rollout shape, entropy, budget) over seeds, against the
score the MinAtar paper's AC(lambda) reaches at the same number of frames; the rule that picks
one setting for every game; the reference scores it gives the normaliser (docs/metrics.md)."""

from __future__ import annotations

import dataclasses
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from tapd_jax.analysis import metrics, stats
from tapd_jax.analysis.figures import colour_map, pyplot, save_figure
from tapd_jax.analysis.runs import Run
from tapd_jax.envs.games import game as game_record
from tapd_jax.envs.games import random_scores
from tapd_jax.experiment.methods import method_of, progress_steps

# the config keys a calibration point is made of, in the order its tables show them
SETTING_KEYS = ("lr", "num_processes", "num_steps", "entropy_coef", "num_env_steps_progress")
# learned: the mean score over random is at least this share of AC(lambda)'s at the curve's last
# point (5M frames) over random, so that a drop of the score can show
LEARNED_SHARE = 0.1


def ac_lambda_bar(game: str, frames: int) -> float:
    """AC(lambda)'s score at `frames` (Young & Tian 2019, over 30 runs; the game record's
    `ac_lambda_curve`), linear between the points read off its curve (the curve is concave there,
    so this lies at or below it); nan outside them or for a game not read."""
    record = game_record(game)
    points = record.ac_lambda_curve if record else ()
    if not points or not points[0][0] <= frames <= points[-1][0]:
        return math.nan
    xs, ys = zip(*points, strict=True)
    return float(np.interp(frames, xs, ys))


@dataclasses.dataclass(frozen=True)
class Point:
    """One setting and, per game, the from-scratch score at the end of its budget by seed."""

    setting: tuple[tuple[str, object], ...]
    scores: dict[str, dict[int, float]]

    @property
    def budget(self) -> int:
        return int(dict(self.setting)["num_env_steps_progress"])

    def label(self) -> str:
        s = dict(self.setting)
        return (
            f"lr {s['lr']:g}, {s['num_processes']} x {s['num_steps']}, "
            f"entropy {s['entropy_coef']:g}, {self.budget // 1000}k"
        )

    def interval(self, game: str) -> stats.Interval:
        return stats.aggregate(list(self.scores.get(game, {}).values()))

    def margin(self, game: str) -> float:
        """mean score over the AC(lambda) bar (>= 1 passes); nan without a bar."""
        bar = ac_lambda_bar(game, self.budget)
        return self.interval(game).point / bar if bar > 0 else math.nan

    def passes(self, games: list[str]) -> bool:
        return all(self.margin(g) >= 1 for g in games)

    def learned_bar(self, game: str) -> float:
        """The score `learned` asks for: random + LEARNED_SHARE x (AC(lambda)'s last - random)."""
        record, random = game_record(game), random_scores().get(game, math.nan)
        if not record or not record.ac_lambda_curve:
            return math.nan
        return random + LEARNED_SHARE * (record.ac_lambda_curve[-1][1] - random)

    def learned(self, game: str) -> bool:
        return self.interval(game).point >= self.learned_bar(game)


def points(runs: list[Run], problems: list[str]) -> list[Point]:
    """The runs' settings (from-scratch A2C runs only), each with its games' first-visit
    greedy scores by seed, in the order of the settings' values. A game's budget is its own
    (task_env_steps_progress), so a run whose games have budgets of their own adds to a point
    per budget."""
    by_setting: dict[tuple, dict[str, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
    for run in runs:
        if not method_of(run.cfg).transfer_reference:
            problems.append(f"`{run.path}`: {run.method} is not from-scratch A2C: left out")
            continue
        for game, score in metrics.raw_first_visit(run).items():
            budget = {"num_env_steps_progress": progress_steps(run.cfg, game)}
            setting = tuple((k, budget.get(k, getattr(run.cfg, k))) for k in SETTING_KEYS)
            if math.isfinite(score):
                by_setting[setting][game][run.cfg.seed] = score
    return [Point(s, dict(by_setting[s])) for s in sorted(by_setting, key=_order)]


def _order(setting: tuple) -> tuple:
    s = dict(setting)
    return (s["num_env_steps_progress"], s["num_processes"], s["entropy_coef"], s["lr"])


def choose(pts: list[Point], games: list[str]) -> Point | None:
    """The rule: the smallest budget at which some setting passes on every game; there, the
    setting whose worst game clears its bar by the largest factor. None if none passes."""
    passing = [p for p in pts if p.passes(games)]
    if not passing:
        return None
    budget = min(p.budget for p in passing)
    return max(
        (p for p in passing if p.budget == budget), key=lambda p: min(p.margin(g) for g in games)
    )


def choose_budgets(pts: list[Point], games: list[str]) -> dict[str, Point | None]:
    """The rule a game at a time, where no one budget serves every game: its smallest budget at
    which a setting reaches the AC(lambda) bar and has learned the game (`Point.learned`); there,
    the setting of the largest margin over the bar. None: no budget tried does both (the game
    leaves the sequence)."""
    out: dict[str, Point | None] = {}
    for g in games:
        ok = [p for p in pts if g in p.scores and p.margin(g) >= 1 and p.learned(g)]
        smallest = min((p.budget for p in ok), default=None)
        out[g] = max(
            (p for p in ok if p.budget == smallest), key=lambda p: p.margin(g), default=None
        )
    return out


def games_of(pts: list[Point]) -> list[str]:
    return list(dict.fromkeys(g for p in pts for g in p.scores))


def table(pts: list[Point]) -> list[str]:
    """One row a setting and game: seeds' scores, mean with its interval, n, the bar, pass."""
    lines = [
        "| setting | game | scores by seed | mean [95% CI] | n | AC(lambda) bar | passes |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in pts:
        for g in games_of(pts):
            if g not in p.scores:
                continue
            iv, bar = p.interval(g), ac_lambda_bar(g, p.budget)
            seeds = ", ".join(f"{p.scores[g][s]:.2f} (s{s})" for s in sorted(p.scores[g]))
            ok = "yes" if p.margin(g) >= 1 else "no" if math.isfinite(bar) else "-"
            lines.append(
                f"| {p.label()} | {g} | {seeds} | {iv.point:.2f} [{iv.low:.2f}, {iv.high:.2f}] | "
                f"{iv.n} | {bar:.1f} | {ok} |"
            )
    return lines


def figure(pts: list[Point], out: Path) -> Path | None:
    """One panel a game: mean score over seeds (95% interval) against the learning rate, one line
    a setting of the other keys; AC(lambda)'s bar at each budget dashed."""
    games = games_of(pts)
    if not games:
        return None
    rest = lambda p: tuple(kv for kv in p.setting if kv[0] != "lr")  # noqa: E731
    groups: dict[tuple, list[Point]] = defaultdict(list)
    for p in pts:
        groups[rest(p)].append(p)
    names = {k: _group_label(k) for k in groups}
    colours = colour_map(list(names.values()))
    plt = pyplot()
    fig, axes = plt.subplots(1, len(games), figsize=(5.5 * len(games), 3.8), squeeze=False)
    for ax, game in zip(axes[0], games, strict=True):
        for key, group in groups.items():
            group = [p for p in group if game in p.scores]
            if not group:
                continue
            lrs = [dict(p.setting)["lr"] for p in group]
            ivs = [p.interval(game) for p in group]
            ys = np.array([iv.point for iv in ivs])
            err = np.array([[y - iv.low, iv.high - y] for y, iv in zip(ys, ivs, strict=True)]).T
            c = colours[names[key]]
            ax.errorbar(
                lrs, ys, yerr=np.nan_to_num(err), marker="o", capsize=3, color=c, label=names[key]
            )
        for budget in sorted({p.budget for p in pts if game in p.scores}):
            bar = ac_lambda_bar(game, budget)
            if math.isfinite(bar):
                ax.axhline(bar, color="grey", ls="--", lw=0.8)
                ax.annotate(
                    f"AC(lambda) at {budget // 1000}k",
                    (0.01, bar),
                    fontsize=7,
                    xycoords=("axes fraction", "data"),
                    va="bottom",
                )
        ax.set_xscale("log")
        ax.set_xlabel("learning rate")
        ax.set_ylabel("greedy score at the budget's end")
        ax.set_title(game.split("/")[-1])
    axes[0][0].legend(fontsize=7)
    return save_figure(plt, fig, out / "calibration.png")


def _group_label(rest: tuple) -> str:
    s = dict(rest)
    return (
        f"{s['num_processes']} x {s['num_steps']}, entropy {s['entropy_coef']:g}, "
        f"{s['num_env_steps_progress'] // 1000}k"
    )


def reference_scores(point: Point) -> dict[str, float]:
    """game -> the mean from-scratch score of the chosen setting (the normaliser's reference)."""
    return {g: round(point.interval(g).point, 3) for g in point.scores}
