"""Exploratory readings of the revisits' snapshot, beside its registered questions (sweep.md).
They were chosen after the first seeds' data, so no test of theirs decides anything: docs/results.md
reports them as exploratory.

- The keeper's final ACC without the seed's last-visited task. The registered final ACC counts the
  task the sequence ends on. Finetune's one network holds that task from its own training, three
  visits of it, not as a memory. Without it, the final ACC is what each keeper kept across at
  least one switch.
- The keeper's final score on that last-visited task alone.

    python -m studies.revisits.reading results/revisits --with results/revisits_a2c:a2c

Each is a paired difference against finetune over the registered questions' seeds (those at which
every method they compare finished: `Comparison.question_seeds`) where both have both values (a
task without a score at a seed drops that seed from the row), with the inverted sign-flip test's
95% interval (analysis.sign_flip).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from tapd_jax.analysis import design, metrics, sign_flip
from tapd_jax.analysis.comparison import Comparison
from tapd_jax.analysis.sweep_report import comparison_of, sweep_runs
from tapd_jax.analysis.tables import interval_cell

BASELINE = "finetune"
KEEPERS = ("online-ewc", "progress-compress", "tapd-v1")


def split_final(comp: Comparison, method: str) -> dict[int, tuple[float, float]]:
    """seed -> (the keeper's mean final score over the tasks but the seed's last-visited one, its
    final score on that last one), normalised; a task without a score is left out of the mean."""
    last = {r.cfg.seed: r.cfg.tasks[-1] for r in comp.done(method)}
    out = {}
    for seed, scores in comp.per_task(method, "final").items():
        kept = metrics.mean_finite([v for t, v in scores.items() if t != last[seed]])
        out[seed] = (kept, scores.get(last[seed], math.nan))
    return out


def reading(comp: Comparison) -> list[str]:
    """The markdown table: each keeper's two finals and their paired differences with finetune."""
    base = split_final(comp, BASELINE)
    md = [
        "| method | n | final ACC without the last task | - finetune [sign-flip 95%] "
        "| final on the last task | - finetune [sign-flip 95%] |",
        "|---|---|---|---|---|---|",
    ]
    for method in (BASELINE, *KEEPERS):
        if method not in comp.methods:
            continue
        own = split_final(comp, method)
        # the seeds where both methods have both values: every cell of the row over the same n
        seeds = [
            s
            for s in sorted(set(own) & set(base) & comp.question_seeds)
            if all(math.isfinite(v) for v in (*own[s], *base[s]))
        ]
        cells = []
        for k in (0, 1):
            mean = metrics.mean_finite([own[s][k] for s in seeds])
            diff = sign_flip.interval([own[s][k] - base[s][k] for s in seeds])
            cells += [f"{mean:.2f}", "-" if method == BASELINE else interval_cell(diff)]
        md.append(f"| {method} | {len(seeds)} | " + " | ".join(cells) + " |")
    return md


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.revisits.reading", description=__doc__)
    p.add_argument("snapshot", type=Path, help="the revisits' snapshot (results/revisits)")
    p.add_argument("--with", dest="borrowed", action="append", default=[], metavar="SWEEP:METHOD")
    args = p.parse_args(argv)
    borrowed = [(Path(d), m) for d, m in (b.rsplit(":", 1) for b in args.borrowed)]
    problems: list[str] = []
    run_dirs, axes, _ = sweep_runs(args.snapshot, borrowed, problems)
    comp = comparison_of(run_dirs, axes, None, problems, design.find(None, args.snapshot))
    print("\n".join(reading(comp)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
