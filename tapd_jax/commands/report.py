"""`bin/report`: the report over run directories, or over one sweep directory (its comparison
over seeds). A directory that is not a run is one line on stderr and exit status 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tapd_jax.analysis.report import build_report
from tapd_jax.analysis.sweep_report import build_sweep_report

EXIT_USAGE = 2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="bin/report", description="Tables and figures of the paper from run directories."
    )
    p.add_argument(
        "runs",
        nargs="+",
        help="run directories (several seeds of a method are averaged), or one "
        "bin/sweep directory (its report over seeds: <sweep>/report/sweep.md)",
    )
    p.add_argument("--out", default="report", help="output directory (default: report/)")
    p.add_argument(
        "--random", help="JSON of `bin/evaluate --random` (random-policy scores for normalisation)"
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    random = Path(args.random) if args.random else None
    if len(args.runs) == 1 and (Path(args.runs[0]) / "sweep.json").is_file():
        print(f"wrote {build_sweep_report(Path(args.runs[0]), random)}")
        return 0
    if not any((Path(r) / "config.yaml").is_file() for r in args.runs):
        missing = [r for r in args.runs if not Path(r).is_dir()]
        what = "no such run directory" if len(missing) == len(args.runs) else "not a run directory"
        print(f"bin/report: error: {what}: {', '.join(args.runs)}", file=sys.stderr)
        return EXIT_USAGE
    path = build_report([Path(r) for r in args.runs], Path(args.out), random)
    print(f"wrote {path}")
    return 0
