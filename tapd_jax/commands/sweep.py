"""`bin/sweep`: methods x seeds x config overrides of one config, each run a Ray task, in one
sweep directory.

A sweep directory holds
  sweep.json       the grid (the config file's text, every point's overrides and full config):
                   what a rerun must match
  config.yaml      the config every run starts from
  design.yaml      the report's design (--design: its questions and reference scores), if given
  runs/<name>/     one run directory per point (a `bin/train` run directory)
  attempts/<name>.csv  one row per attempt at the run: pid, start, what it started from
  report/          `bin/report` over the sweep (analysis.sweep_report), written at the end

Fault tolerance: each run is a Ray task with `max_retries`; a task whose worker dies (SIGKILL,
OOM, a preempted node) is run again by Ray, and every attempt goes on from the run's newest
checkpoint (`Runner.resume`), never from scratch. The same command given again skips finished runs
and resumes the others. A per-run file lock keeps two attempts (say, an orphaned worker of a killed
driver and a new one) from writing one run directory at once: the second waits for the first.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
import warnings
from pathlib import Path

from tqdm import tqdm

from tapd_jax.analysis import design as design_lib
from tapd_jax.analysis.runs import NoUsableRuns
from tapd_jax.analysis.sweep_report import build_sweep_report
from tapd_jax.commands.common import EXIT_USAGE, Parser, run_command
from tapd_jax.commands.sweep_grid import (
    ORDERS,
    GridError,
    Point,
    check_sweep_dir,
    parse_grid,
    scheduled_env_steps,
)
from tapd_jax.commands.sweep_runs import read_attempts, run_env_steps, run_point, run_state
from tapd_jax.experiment import config as config_lib
from tapd_jax.experiment.methods import SWEEP_METHODS


def _parser() -> Parser:
    p = Parser(
        prog="bin/sweep",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--config", help="YAML config every run starts from (default: the paper's table)"
    )
    p.add_argument(
        "--methods",
        default=",".join(SWEEP_METHODS),
        help=f"comma-separated, of {', '.join(SWEEP_METHODS)} (default: all of them)",
    )
    p.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (default 0,1,2)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="[METHOD:]KEY=VALUE",
        help="a config override for every run (METHOD: for that method's runs only); "
        "give one key several times to make it an axis of the grid",
    )
    p.add_argument(
        "--paper-literal",
        action="store_true",
        help="every run at the paper's settings of the scale options (config.PAPER_LITERAL), "
        "under --set",
    )
    p.add_argument(
        "--orders",
        choices=ORDERS,
        default="fixed",
        help="fixed (default): every run takes the config's tasks in its order; latin: the i-th "
        "seed's runs (every method's) take them in row i mod n of a balanced Latin square",
    )
    p.add_argument("--sweep-dir", help="the sweep directory (default: sweeps/<config file name>)")
    p.add_argument(
        "--design",
        help="the report's design (questions, reference_scores: configs/designs/*.yaml), copied "
        "into the sweep as design.yaml (default: the config's namesake in designs/ beside it, "
        "if there is one)",
    )
    p.add_argument(
        "--cpus-per-run",
        type=float,
        default=1.0,
        help="Ray CPUs per run (default 1; fractions allowed)",
    )
    p.add_argument(
        "--gpus-per-run",
        type=float,
        default=0.0,
        help="Ray GPUs per run (default 0; 0.5 puts two runs on a GPU)",
    )
    p.add_argument(
        "--num-cpus", type=int, help="CPUs of the local Ray instance (default: this machine's)"
    )
    p.add_argument(
        "--address",
        help="join a running Ray cluster (e.g. auto, or ray://head:10001) instead of starting one",
    )
    p.add_argument(
        "--max-retries", type=int, default=3, help="reruns of a run whose worker died (default 3)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    return p


def _worker_env(args) -> dict[str, str]:
    root = str(Path(__file__).resolve().parents[2])  # the folder that holds the tapd_jax package
    env = {"PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)}
    # one core's worth: XLA's matmuls single-threaded (as fast per core, and no contention between
    # the runs sharing the cores)
    if args.cpus_per_run <= 1:
        env["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false"
        ).strip()
    if 0 < args.gpus_per_run < 1:  # runs sharing a GPU: no run takes all its memory
        env["XLA_PYTHON_CLIENT_MEM_FRACTION"] = f"{0.9 * args.gpus_per_run:.3f}"
    return env


def main(argv: list[str] | None = None) -> int:
    return run_command(_sweep, "bin/sweep", argv)


def _sweep(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.cpus_per_run <= 0 or args.gpus_per_run < 0 or args.max_retries < 0:
            raise GridError(
                "--cpus-per-run must be positive, --gpus-per-run and --max-retries not negative"
            )
        points = parse_grid(
            args.config,
            args.methods,
            args.seeds,
            args.set,
            paper_literal=args.paper_literal,
            orders=args.orders,
        )
        config_text = (
            Path(args.config).read_text() if args.config else "{}\n"
        )  # no file: the paper's table
        sweep_dir = Path(
            args.sweep_dir or Path("sweeps") / (Path(args.config).stem if args.config else "paper")
        )
        configs = {p.name: config_lib.load(args.config, p.overrides).to_dict() for p in points}
        grid = json.loads(
            json.dumps(
                {"config": config_text, "points": [p.to_dict() for p in points], "configs": configs}
            )
        )  # as stored
        check_sweep_dir(sweep_dir, grid)
        held = sweep_dir / design_lib.FILE  # a sweep begun with a design keeps it
        design = args.design or (None if held.is_file() else _namesake(args.config))
        design_text = _design_text(design, sweep_dir)
        chosen = design or (held if held.is_file() else None)
        if chosen is not None:
            visits = {c["num_visits"] for c in configs.values()}
            design_lib.check_visits(design_lib.load(chosen), visits)
    except (GridError, design_lib.DesignError) as e:
        print(f"bin/sweep: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    sweep_dir.mkdir(parents=True, exist_ok=True)
    if not (sweep_dir / "sweep.json").exists():
        (sweep_dir / "config.yaml").write_text(config_text)
        (sweep_dir / "sweep.json").write_text(
            json.dumps({**grid, "created": time.strftime("%Y-%m-%d %H:%M:%S")}, indent=1)
        )
    if design_text is not None:
        (sweep_dir / design_lib.FILE).write_text(design_text)
        print(f"bin/sweep: the report's design: {design} (its copy: {sweep_dir / design_lib.FILE})")
    failed = Driver(sweep_dir, points, args).run()
    if not args.no_report:
        try:
            print(f"report: {build_sweep_report(sweep_dir)}")
        except (NoUsableRuns, design_lib.DesignError) as e:
            print(f"bin/sweep: no report: {e}", file=sys.stderr)
    return 1 if failed else 0


def _namesake(config: str | None) -> str | None:
    """configs/designs/NAME.yaml for configs/NAME.yaml, where there is one."""
    if config is None:
        return None
    path = Path(config).parent / "designs" / Path(config).name
    return str(path) if path.is_file() else None


def _design_text(path: str | None, sweep_dir: Path) -> str | None:
    """The text of the design file given (checked), None for none; GridError where the sweep
    already holds another."""
    if path is None:
        return None
    try:
        design_lib.load(path)
    except design_lib.DesignError as e:
        raise GridError(str(e)) from None
    text = Path(path).read_text()
    held = sweep_dir / design_lib.FILE
    if held.is_file() and held.read_text() != text:
        raise GridError(f"{sweep_dir} holds another design ({held}); give a new --sweep-dir")
    return text


class Driver:
    """Submits the unfinished points as Ray tasks and reports on them until every one has ended."""

    def __init__(self, sweep_dir: Path, points: list[Point], args):
        self.sweep_dir, self.points, self.args = sweep_dir, points, args
        self.seen_attempts: dict[str, int] = {}

    def say(self, name: str, what: str) -> None:
        print(f"[{time.strftime('%H:%M:%S')}] {name}: {what}", flush=True)

    def run(self) -> list[str]:
        todo = [
            p for p in self.points if run_state(self.sweep_dir / "runs" / p.name)[0] != "finished"
        ]
        done_before = len(self.points) - len(todo)
        if not todo:
            print(
                f"bin/sweep: nothing to run: "
                f"all {len(self.points)} runs of {self.sweep_dir} have finished"
            )
            return []
        if done_before:
            print(
                f"bin/sweep: {done_before} of {len(self.points)} runs have finished already; "
                f"running the other {len(todo)}"
            )
        for p in todo:
            self.seen_attempts[p.name] = len(read_attempts(self.sweep_dir, p.name))
        import ray  # heavy: only a sweep that runs imports it, not a grid refused in one line

        started_here = not (self.args.address or ray.is_initialized())
        with warnings.catch_warnings():
            # reading a partial run's checkpoint (run_state) started JAX's threads; ray.init then
            # starts its processes by fork and exec, which JAX warns of as if it forked alone
            warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)
            if started_here:
                # address "local": a new instance even where `ray start` left one running
                # (ray.init() would join that)
                ray.init(
                    address="local",
                    num_cpus=self.args.num_cpus,
                    include_dashboard=False,
                    log_to_driver=False,
                    logging_level="ERROR",
                )
            elif not ray.is_initialized():
                ray.init(address=self.args.address, log_to_driver=False, logging_level="ERROR")

        # SIGTERM / SIGINT: shut down (the runs keep their checkpoints), then exit
        def stop(signum, frame):
            print(
                f"bin/sweep: stopped by signal {signum}; "
                "the same command again resumes every unfinished run",
                file=sys.stderr,
                flush=True,
            )
            raise SystemExit(128 + signum)

        previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
        try:
            return self._watch(ray, todo, done_before)
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            if started_here:
                ray.shutdown()

    def _watch(self, ray, todo: list[Point], done_before: int) -> list[str]:
        # a fresh worker process a run (max_calls=1): a worker reused for ten runs died in
        # LLVM's "Cannot allocate memory" loading a compiled program (each run's stay mapped)
        task = ray.remote(max_calls=1)(run_point).options(
            num_cpus=self.args.cpus_per_run,
            num_gpus=self.args.gpus_per_run,
            max_retries=self.args.max_retries,
            retry_exceptions=False,
            runtime_env={"env_vars": _worker_env(self.args)},
        )
        sweep_dir = str(self.sweep_dir.resolve())
        refs = {task.remote(sweep_dir, p.name, p.overrides): p for p in todo}
        for p in todo:
            self.say(p.name, "queued")
        bar = self._progress_bar(done_before)
        start, start_steps = time.time(), self._steps_done()
        failed: list[str] = []
        finished = done_before
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=2.0)
            self._report_attempts(todo)
            for ref in ready:
                if self._ended(ray, ref, refs[ref]):
                    finished += 1
                else:
                    failed.append(refs[ref].name)
            steps = self._steps_done()
            bar.update(steps - bar.n)
            bar.set_description(f"runs {finished}/{len(self.points)}")
            bar.set_postfix(sps=f"{(steps - start_steps) / max(time.time() - start, 1e-9):.0f}")
        bar.close()
        retry = f" ({', '.join(failed)}); give the same command again to retry them"
        print(
            f"bin/sweep: {finished} of {len(self.points)} runs finished, {len(failed)} failed"
            + (retry if failed else "")
        )
        return failed

    def _ended(self, ray, ref, point: Point) -> bool:
        """Says how a run's task ended -> whether it finished (else it raised, e.g. a numerical
        fault or a bad checkpoint, or its retries ran out)."""
        try:
            out = ray.get(ref)
        except Exception as e:
            text = str(e).strip()
            self.say(
                point.name, f"failed: {text.splitlines()[-1][:300] if text else type(e).__name__}"
            )
            return False
        self.say(point.name, f"finished ({out['wall_s']:.0f} s this attempt)")
        return True

    def _progress_bar(self, done_before: int):
        config = self.sweep_dir / "config.yaml"
        total = sum(scheduled_env_steps(config_lib.load(config, p.overrides)) for p in self.points)
        return tqdm(
            total=total,
            unit=" env steps",
            unit_scale=True,
            dynamic_ncols=True,
            disable=self.args.no_progress,
            desc=f"runs {done_before}/{len(self.points)}",
        )

    def _steps_done(self) -> int:
        return sum(run_env_steps(self.sweep_dir / "runs" / p.name) for p in self.points)

    def _report_attempts(self, todo: list[Point]) -> None:
        for p in todo:
            rows = read_attempts(self.sweep_dir, p.name)
            for row in rows[self.seen_attempts[p.name] :]:
                start = (
                    f"resumed from its checkpoint at env step {row['from_env_step']}"
                    if row["from_state"] == "partial"
                    else "started"
                    if row["from_state"] == "new"
                    else "found finished"
                )
                self.say(p.name, f"{start} (attempt {row['attempt']}, pid {row['pid']})")
            self.seen_attempts[p.name] = len(rows)
