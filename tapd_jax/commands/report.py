"""`bin/report`: the report over run directories, or over one sweep directory (its comparison
over seeds). A directory that is not a run is one line on stderr and exit status 2."""

from __future__ import annotations

import sys
from pathlib import Path

from tapd_jax.analysis import design as design_lib
from tapd_jax.analysis.report import build_report
from tapd_jax.analysis.runs import NoUsableRuns
from tapd_jax.analysis.sweep_report import build_sweep_report
from tapd_jax.commands.common import EXIT_USAGE, Parser, run_command


def _parser() -> Parser:
    p = Parser(
        prog="bin/report", description="Tables and figures of the paper from run directories."
    )
    p.add_argument(
        "runs",
        nargs="+",
        help="run directories (several seeds of a method are averaged), or one "
        "bin/sweep directory (its report over seeds: <sweep>/report/sweep.md)",
    )
    p.add_argument(
        "--out",
        help="output directory (default: report/; for a sweep or a snapshot: its report/)",
    )
    p.add_argument(
        "--random", help="JSON of `bin/evaluate --random` (random-policy scores for normalisation)"
    )
    p.add_argument(
        "--design",
        help="the report's design (questions, reference_scores: configs/designs/*.yaml); default: "
        "a sweep's design.yaml, else the keys the runs' configs record",
    )
    p.add_argument(
        "--with",
        dest="borrowed",
        action="append",
        default=[],
        metavar="SWEEP:METHOD",
        help="a sweep's report only: METHOD's runs of another sweep join the comparison (a "
        "baseline reused at the same seeds)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    return run_command(_report, "bin/report", argv)


def _report(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    random = Path(args.random) if args.random else None
    try:
        design = design_lib.load(args.design) if args.design else design_lib.LEGACY
        borrowed = [tuple(b.rsplit(":", 1)) for b in args.borrowed]
        if any(len(b) != 2 or not b[0] or not b[1] for b in borrowed):
            print("bin/report: error: --with: expected SWEEP:METHOD", file=sys.stderr)
            return EXIT_USAGE
        if len(args.runs) == 1 and (Path(args.runs[0]) / "sweep.json").is_file():
            out = Path(args.out) if args.out else None
            lent = [(Path(d), m) for d, m in borrowed]
            given = Path(args.design) if args.design else None
            print(f"wrote {build_sweep_report(Path(args.runs[0]), random, out, lent, given)}")
            return 0
        if borrowed:
            print("bin/report: error: --with needs one sweep directory", file=sys.stderr)
            return EXIT_USAGE
        if not any((Path(r) / "config.yaml").is_file() for r in args.runs):
            missing = [r for r in args.runs if not Path(r).is_dir()]
            what = "no such" if len(missing) == len(args.runs) else "not a"
            print(
                f"bin/report: error: {what} run directory: {', '.join(args.runs)}", file=sys.stderr
            )
            return EXIT_USAGE
        runs = [Path(r) for r in args.runs]
        path = build_report(runs, Path(args.out or "report"), random, design=design)
    except (NoUsableRuns, design_lib.DesignError) as e:
        print(f"bin/report: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {path}")
    return 0
