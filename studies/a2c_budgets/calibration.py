"""`python -m studies.a2c_budgets.calibration RUN_DIR ...`: how many env steps plain A2C needs on
each game.

The table behind configs/minatar.yaml's step counts: for each game (the task of single-task `a2c`
runs, one per seed) and each budget N, the mean raw score of the training episodes that ended in
the last `window` env steps before N, per seed, in bold where it clears the bar
max(3 x random mean, random mean + 3 random std) of results/random_scores/random_scores.json. A seed
whose run is shorter than N, or had no episode end in the window, shows "-". The runs were made with

    bin/train --method a2c --tasks MinAtar/<Game> --num-visits 1 --num-processes 64 --num-steps 5 \\
        --sticky-action-prob 0.1 --num-env-steps-progress 1000000 --seed <s> --name a2c_<Game>_s<s>
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml

from tapd_jax.experiment.runfiles import EPISODES, read_rows, train_file

# the random-policy measurement (means and stds; the game records hold the means)
RANDOM_SCORES = (
    Path(__file__).resolve().parents[2] / "results" / "random_scores" / "random_scores.json"
)

BUDGETS = (100_000, 150_000, 200_000, 250_000, 300_000, 400_000, 800_000, 1_000_000)


def bar(mean: float, std: float) -> float:
    return max(3 * mean, mean + 3 * std)


def window_mean(steps: np.ndarray, scores: np.ndarray, budget: int, window: int) -> float:
    """Mean score of the episodes ending in (budget - window, budget]; nan if none did."""
    sel = (steps > budget - window) & (steps <= budget)
    return float(scores[sel].mean()) if sel.any() else float("nan")


def _reached(run_dir: Path) -> int:
    """Env steps the run got to (its last training-log row: a killed run counts up to there)."""
    rows = read_rows(run_dir / train_file("progress")) or []
    return int(rows[-1]["env_step"]) if rows else 0


def table(
    run_dirs: list[Path], budgets=BUDGETS, window: int = 50_000, random_path: Path = RANDOM_SCORES
) -> str:
    random = {
        r["game"]: (r["mean"], r["std"]) for r in json.loads(random_path.read_text())["results"]
    }
    by_game: dict[str, list[tuple[int, np.ndarray, np.ndarray]]] = defaultdict(list)
    for d in run_dirs:
        cfg = yaml.safe_load((d / "config.yaml").read_text())
        eps = EPISODES.read(d) or []
        by_game[cfg["tasks"][0]].append(
            (
                _reached(d),
                np.array([int(e["env_step"]) for e in eps]),
                np.array([float(e["score"]) for e in eps]),
            )
        )
    lines = [
        "| game | random (mean ± std) | bar | "
        + " | ".join(f"{b // 1000}k" for b in budgets)
        + " |",
        "|---|---|---|" + "---|" * len(budgets),
    ]
    for game, runs in by_game.items():
        m, s = random.get(game, (0.0, 0.0))
        cells = []
        for b in budgets:
            vals = [window_mean(st, sc, b, window) for reached, st, sc in runs if reached >= b]
            cells.append(
                " / ".join(
                    "-" if np.isnan(v) else f"**{v:.1f}**" if v > bar(m, s) else f"{v:.1f}"
                    for v in vals
                )
            )
        lines.append(
            f"| {game} | {m:.2f} ± {s:.2f} | {bar(m, s):.2f} | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m studies.a2c_budgets.calibration",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("runs", nargs="+", type=Path, help="single-task a2c run directories")
    p.add_argument(
        "--window",
        type=int,
        default=50_000,
        help="env steps before each budget whose episodes count",
    )
    args = p.parse_args(argv)
    print(table(args.runs, window=args.window))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
