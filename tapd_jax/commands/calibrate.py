"""`bin/calibrate`: the calibration of a benchmark from sweeps (or run directories).

    bin/calibrate learner SWEEP... --out DIR  # from-scratch A2C: score at the budget per setting
    bin/calibrate lambda SWEEP... --out DIR   # two tasks, one visit: the lambda curve
    bin/calibrate pilot SWEEP... --out DIR --pairs 10 --keep progress-compress:ewc_lambda=200
    bin/calibrate coverage SWEEP... --out DIR --pairs 10  # how often the intervals cover

`learner` writes DIR/calibration.md and calibration.png: every setting's greedy score per game over
seeds against AC(lambda)'s at the same frames, the setting the rule picks and the reference
scores it gives. `lambda` writes DIR/lambda.md and lambda_curve.png: per method and lambda the
keeper's retention of the first task against its share of the second, the first compress's
fidelity, and the lambda the rule picks per method. `pilot` writes DIR/design.md: per question
of `questions.QUESTIONS`, the pilot's paired differences and the difference `--pairs` seeds per arm
can detect (80% power, two-sided 0.05, Holm over the questions asked). `coverage` writes
DIR/coverage.md: the simulated coverage of the report's two 95% intervals of a paired mean (the
inverted sign-flip test's and the percentile bootstrap's) at 6 and `--pairs` pairs, on normal,
heavy-tailed and skewed differences and on each question's own differences, centred and
resampled. Runs that cannot be used
are one line each under "Missing or damaged inputs"; no usable run at all is exit status 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from tapd_jax.analysis import calibration, metrics, power, sign_flip, stability, stats
from tapd_jax.analysis.comparison import Comparison, base_name
from tapd_jax.analysis.report import problems_section
from tapd_jax.analysis.runs import NoUsableRuns, is_finished, load_runs
from tapd_jax.analysis.tables import interval_cell
from tapd_jax.commands.common import Parser, run_command
from tapd_jax.envs.games import GAMES

EXIT_USAGE = 2
COVERAGE_RESAMPLES = 2000  # the percentile bootstrap's resamples in the coverage simulation


def run_dirs(paths: list[Path]) -> list[Path]:
    """Each sweep directory's runs/*, and each run directory as given."""
    out = []
    for p in paths:
        runs = p / "runs"
        if (p / "sweep.json").is_file() and runs.is_dir():
            out += sorted(d for d in runs.iterdir() if d.is_dir())
        else:
            out.append(p)
    return out


def _finished(paths: list[Path], problems: list[str]):
    runs = load_runs(run_dirs(paths), problems)
    done = [r for r in runs if is_finished(r)]
    problems += [f"`{r.path}`: not finished: left out" for r in runs if not is_finished(r)]
    if not done:
        raise NoUsableRuns(f"no finished run among {len(runs)} loaded")
    return done


def learner_report(paths: list[Path], out: Path) -> Path:
    problems: list[str] = []
    pts = calibration.points(_finished(paths, problems), problems)
    games = calibration.games_of(pts)
    chosen = calibration.choose(pts, games)
    md = ["# Calibration of A2C", ""]
    if chosen is None:
        md += ["No setting reaches AC(lambda)'s score on every game at one budget.", ""]
        md += _budgets_section(pts, games)
    else:
        refs = ", ".join(f"{g}: {s:g}" for g, s in calibration.reference_scores(chosen).items())
        md += [
            f"Chosen (smallest budget that passes every game, then the largest worst-game margin "
            f"over the bar): **{chosen.label()}**; reference scores {{{refs}}}.",
            "",
        ]
    md += [
        "Score: greedy evaluation at the end of the budget; mean over seeds [95% interval: "
        "bootstrap over seeds, 10,000 resamples, seed 0]. Bar: Young & Tian (2019)'s AC(lambda) "
        "at the same frames, linear between the points read off its curve "
        f"({_curve_points()}).",
        "",
        *calibration.table(pts),
        "",
    ]
    figure = calibration.figure(pts, out)
    md += [f"![calibration]({figure.name})", ""] if figure else []
    return _write(out / "calibration.md", md + problems_section(problems))


def _budgets_section(pts: list[calibration.Point], games: list[str]) -> list[str]:
    """A budget a game (task_env_steps_progress): the rule a game at a time."""
    chosen = calibration.choose_budgets(pts, games)
    md = [
        "## A budget a game",
        "",
        "Each game's smallest budget at which the mean score reaches the AC(lambda) bar and the "
        f"game is learned (mean - random >= {calibration.LEARNED_SHARE:g} x (AC(lambda) at the "
        "curve's last point - random)); there, the setting of the largest margin over the bar.",
        "",
        "| game | budget | setting | mean [95% CI] | AC(lambda) bar | learned bar | reference |",
        "|---|---|---|---|---|---|---|",
    ]
    for g, p in chosen.items():
        tried = sorted({q.budget // 1000 for q in pts if g in q.scores})
        if p is None:
            md.append(
                f"| {g} | none of {', '.join(f'{b}k' for b in tried)} | - | - | - | - | "
                "leaves the sequence |"
            )
            continue
        iv = p.interval(g)
        md.append(
            f"| {g} | {p.budget:,} | {p.label()} | {iv.point:.2f} [{iv.low:.2f}, {iv.high:.2f}] "
            f"| {calibration.ac_lambda_bar(g, p.budget):.2f} | {p.learned_bar(g):.2f} | "
            f"{calibration.reference_scores(p)[g]:g} |"
        )
    return [*md, ""]


def _curve_points() -> str:
    return "; ".join(
        f"{name.split('/')[-1]} " + ", ".join(f"{f / 1e6:g}M: {s:g}" for f, s in g.ac_lambda_curve)
        for name, g in GAMES.items()
        if g.ac_lambda_curve
    )


def lambda_report(paths: list[Path], out: Path, random: Path | None) -> Path:
    problems: list[str] = []
    runs = _finished(paths, problems)
    norm = metrics.normaliser(runs, random, problems)
    pts = stability.curve(runs, norm, problems)
    md = ["# The lambda curve", "", *stability.table(pts), ""]
    md += ["## The first compress (no EWC yet): KB over active column on task A", ""]
    md += ["| method | compress steps | n(KB) / n(active) [95% CI] | n |", "|---|---|---|---|"]
    for (method, steps), iv in stability.first_fidelity(pts).items():
        md.append(f"| {method} | {steps:,} | {stability.cell(iv)} | {iv.n} |")
    md += [
        "",
        "## Chosen setting",
        "",
        "The largest mean keeper ACC over both tasks after B, among the points with every seed; "
        "means equal to two decimals go to the smaller lambda, then the earlier onset.",
        "",
    ]
    chosen = stability.choose(pts)
    md += [f"- {m}: {p.label()} (ACC {stability.cell(p.acc())})" for m, p in chosen.items()]
    md += [
        "",
        "Each other point's keeper ACC minus the chosen one's, paired by seed [inverted "
        "sign-flip 95% interval]:",
        "",
        "| point | n | ACC - chosen's ACC |",
        "|---|---|---|",
    ]
    for p in chosen.values():
        md += [
            f"| {q.label()} | {iv.n} | {interval_cell(iv)} |"
            for q, iv in stability.against_chosen(pts, p)
        ]
    figure = stability.figure(pts, out)
    md += ["", f"![lambda curve]({figure.name})", ""] if figure else [""]
    return _write(out / "lambda.md", md + problems_section(problems))


def _kept(run, keep: list[tuple[str, str, str]]) -> bool:
    """False for a run of a method --keep names at another value of the key."""
    values = run.cfg.to_dict()
    return all(
        base_name(run.method) != m or str(values[k]) == v or _same_number(values[k], v)
        for m, k, v in keep
    )


def _same_number(value, text: str) -> bool:
    try:
        return float(value) == float(text)
    except (TypeError, ValueError):
        return False


def pilot_report(
    paths: list[Path], out: Path, random: Path | None, pairs: int, keep: list[str]
) -> Path:
    problems: list[str] = []
    rules = []
    for item in keep:
        method, _, rest = item.partition(":")
        key, sep, value = rest.partition("=")
        if not sep:
            raise NoUsableRuns(f"--keep {item!r}: expected METHOD:KEY=VALUE")
        rules.append((method, key.replace("-", "_"), value))
    runs = [r for r in _finished(paths, problems) if _kept(r, rules)]
    norm = metrics.normaliser(runs, random, problems)
    rows = power.design(Comparison(runs, norm), pairs)
    md = [
        "# The design from the pilot",
        "",
        f"Seeds per arm: {pairs}. Test: the exact two-sided sign-flip test of the paired "
        "differences, alpha 0.05, Holm's correction over the questions asked "
        f"({len(rows)}: each is sized at alpha / {len(rows)} = "
        f"{rows[0]['level'] if rows else float('nan'):.4f}), power 0.8 (simulated for that test, "
        "docs/metrics.md). SD_d: the sample SD of the pilot's paired differences [its "
        "normal-theory (chi-square) 95% interval: a pilot of a few seeds pins it loosely].",
        "",
        "| question | metric | pilot n | pilot mean difference [95% sign-flip interval] | "
        "SD_d [95% CI] | "
        "detectable d (SD_d units) | detectable difference (at SD_d's upper end) | "
        "seeds the pilot's difference needs |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        a = r["answer"]
        needed = r["needed"] if r["needed"] is not None else "more than 16"
        md.append(
            f"| {a.question.text} ({a.method} vs {a.baseline}) | {a.question.metric} | "
            f"{a.difference.n} | {interval_cell(a.difference)} | {interval_cell(r['sd'])} | "
            f"{r['d_min']:.2f} | {r['detectable']:.3f} ({r['detectable_high']:.3f}) | {needed} |"
        )
    return _write(out / "design.md", md + [""] + problems_section(problems))


def _bootstrap(d: np.ndarray) -> stats.Interval:
    """The percentile bootstrap interval of the paired mean, as the reports print it."""
    return stats.paired_difference(d, np.zeros(d.size), COVERAGE_RESAMPLES)


def coverage_report(paths: list[Path], out: Path, random: Path | None, pairs: int) -> Path:
    problems: list[str] = []
    runs = _finished(paths, problems)
    comp = Comparison(runs, metrics.normaliser(runs, random, problems))
    shapes = dict(power.SHAPES)
    for a in comp.answers():
        if not isinstance(a, tuple) and a.difference.n > 1:
            observed = list(comp.differences(a.question, a.method, a.baseline).values())
            label = f"{a.method} - {a.baseline}, {a.question.metric} (n = {len(observed)})"
            shapes[f"resampled: {label}"] = power.empirical_shape(observed)
    sizes = sorted({6, pairs})  # 6: a tuning grid's seeds a point
    md = [
        "# Coverage of the 95% intervals of a paired mean",
        "",
        f"The share of {power.SIMULATIONS:,} simulated sets of n paired differences (true mean 0; "
        f"seed {power.SEED}) whose interval contains 0. *Sign-flip*: the inverted exact sign-flip "
        "test, equal-tailed (the reports' primary interval; exact under symmetry: "
        "1 - 2 floor(2^n 0.025) / 2^n). *Bootstrap*: the percentile bootstrap over the pairs "
        f"({COVERAGE_RESAMPLES:,} resamples). *Resampled*: a question's own paired differences, "
        "centred on their mean and drawn with replacement (a shape the data give).",
        "",
        "| shape | " + " | ".join(f"sign-flip, n = {n} | bootstrap, n = {n}" for n in sizes) + " |",
        "|---|" + "---|---|" * len(sizes),
    ]
    for name, draw in shapes.items():
        cells = []
        for n in sizes:
            cells += [
                f"{power.coverage(sign_flip.interval, draw, n):.3f}",
                f"{power.coverage(_bootstrap, draw, n):.3f}",
            ]
        md.append(f"| {name} | " + " | ".join(cells) + " |")
    return _write(out / "coverage.md", md + [""] + problems_section(problems))


def _write(path: Path, md: list[str]) -> Path:
    path.write_text("\n".join(md).rstrip("\n") + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    return run_command(_calibrate, "bin/calibrate", argv)


def _calibrate(argv: list[str] | None) -> int:
    p = Parser(
        prog="bin/calibrate",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "what", choices=("learner", "lambda", "pilot", "coverage"), help="which calibration"
    )
    p.add_argument("paths", nargs="+", type=Path, help="sweep or run directories")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--random", type=Path, help="random-policy scores JSON (lambda, pilot)")
    p.add_argument(
        "--pairs", type=int, default=10, help="pilot, coverage: seeds per arm of the design"
    )
    p.add_argument(
        "--keep",
        action="append",
        default=[],
        metavar="METHOD:KEY=VALUE",
        help="pilot: of METHOD's runs, only those at this value (the lambda the curve chose)",
    )
    args = p.parse_args(argv)
    missing = [str(x) for x in args.paths if not x.is_dir()]
    if missing:
        print(f"bin/calibrate: error: no such directory: {', '.join(missing)}", file=sys.stderr)
        return EXIT_USAGE
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        if args.what == "learner":
            path = learner_report(args.paths, args.out)
        elif args.what == "lambda":
            path = lambda_report(args.paths, args.out, args.random)
        elif args.what == "pilot":
            path = pilot_report(args.paths, args.out, args.random, args.pairs, args.keep)
        else:
            path = coverage_report(args.paths, args.out, args.random, args.pairs)
    except NoUsableRuns as e:
        print(f"bin/calibrate: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {path}")
    return 0
