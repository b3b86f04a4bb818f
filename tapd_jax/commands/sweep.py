"""`bin/sweep`: methods x seeds x config overrides of one config, each run a Ray task, into one sweep directory.

A sweep directory holds
  sweep.json       the grid (the config file's text, every point's overrides and full config): what a rerun must match
  config.yaml      the config every run starts from
  runs/<name>/     one run directory per point (a `bin/train` run directory)
  attempts/<name>.csv  one row per attempt at the run: pid, start, what it started from
  report/          `bin/report` over the sweep (sweep_report.py), written at the end

Fault tolerance: each run is a Ray task with `max_retries`; a task whose worker dies (SIGKILL,
OOM, a preempted node) is run again by Ray, and every attempt goes on from the run's newest
checkpoint (`Runner.resume`), never from scratch. The same command given again skips finished runs
and resumes the others. A per-run file lock keeps two attempts (say, an orphaned worker of a killed
driver and a new one) from writing one run directory at once: the second waits for the first.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import fcntl
import itertools
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from tapd_jax.experiment import config as config_lib
from tapd_jax.experiment.methods import SWEEP_METHODS

GRID_KEYS = (
    "method",
    "variation",
    "agnostic_phase",
    "seed",
)  # set by the grid's axes, not by --set
EXIT_USAGE = 2


class GridError(ValueError):
    """A bad grid: one line, exit status 2, nothing written."""


@dataclasses.dataclass(frozen=True)
class Point:
    name: str  # the run directory's name
    method: str  # a key of SWEEP_METHODS
    seed: int
    overrides: dict[
        str, Any
    ]  # config keys over the sweep's config file (method, seed and --set values)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "method": self.method,
            "seed": self.seed,
            "overrides": self.overrides,
        }


def parse_grid(
    config_path: str | None,
    methods: str,
    seeds: str,
    sets: list[str],
    *,
    paper_literal: bool = False,
) -> list[Point]:
    """Every point of methods x seeds x (each --set key's values), its config checked; raises GridError.
    `paper_literal`: config.PAPER_LITERAL under every point's --set values."""
    names = [m.strip() for m in methods.split(",") if m.strip()]
    unknown = [m for m in names if m not in SWEEP_METHODS]
    if unknown:
        raise GridError(f"unknown method {unknown[0]!r} (one of {', '.join(SWEEP_METHODS)})")
    try:
        seed_list = [int(s) for s in seeds.split(",") if s.strip()]
    except ValueError:
        raise GridError(f"--seeds: expected comma-separated integers, got {seeds!r}") from None
    axes: dict[str, list[Any]] = {}
    for item in sets:
        key, sep, text = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep:
            raise GridError(f"--set {item!r}: expected KEY=VALUE")
        if key not in config_lib.FIELDS:
            raise GridError(f"--set {item!r}: '{key}' is not a config key")
        if key in GRID_KEYS:
            raise GridError(f"--set {item!r}: '{key}' is an axis of the grid (--methods, --seeds)")
        try:
            value = config_lib.parse_cli_value(key, text)
        except config_lib.ConfigError as e:
            raise GridError(str(e)) from None
        axes.setdefault(key, []).append(value)
    if not names or not seed_list:
        raise GridError("empty grid: give at least one method (--methods) and one seed (--seeds)")
    keys = sorted(axes)
    points = []
    # seed-major: the first seed of every method comes first, so a sweep cut short has whole comparisons
    for seed, method, values in itertools.product(
        seed_list, names, itertools.product(*(axes[k] for k in keys))
    ):
        chosen = dict(zip(keys, values, strict=True))
        suffix = "".join(f"_{k}={_slug(v)}" for k, v in chosen.items() if len(axes[k]) > 1)
        overrides = {
            **(config_lib.PAPER_LITERAL if paper_literal else {}),
            **SWEEP_METHODS[method],
            "seed": seed,
            **chosen,
        }
        point = Point(f"{method}_s{seed}{suffix}", method, seed, overrides)
        try:
            cfg = config_lib.load(config_path, overrides)
            from tapd_jax.envs.games import run_spec
            from tapd_jax.experiment.methods import run_tasks

            run_spec(run_tasks(cfg))
        except (config_lib.ConfigError, ValueError) as e:
            raise GridError(f"point {point.name}: {e}") from None
        points.append(point)
    if len({p.name for p in points}) != len(points):
        raise GridError("the grid names two points alike (a method or seed given twice)")
    return points


def _slug(value: Any) -> str:
    text = ",".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)
    return text.replace("/", "-").replace(" ", "")


def scheduled_env_steps(cfg) -> int:
    """The env steps a finished run has taken."""
    from tapd_jax.experiment.methods import phase_env_steps

    return sum(phase_env_steps(cfg))


# ---------------------------------------------------------------- one run (the Ray task's body)
def run_state(run_dir: Path) -> tuple[str, int]:
    """("new" | "partial" | "finished", env step of the newest checkpoint) of a run directory."""
    from tapd_jax.training import checkpoint as ckpt
    from tapd_jax.training.checkpoint import CheckpointError

    try:
        meta = ckpt.read_meta(ckpt.resolve(run_dir))
    except CheckpointError:
        return "new", 0
    pos = meta["position"]
    finished = pos["phase_complete"] and pos["phase_index"] == len(meta["schedule"]) - 1
    return ("finished" if finished else "partial"), int(pos["env_step"])


def run_point(sweep_dir: str, name: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """Train one point to the end, from its newest checkpoint when it has one -> summary."""
    from tapd_jax.commands.cli import _remove_run_dir
    from tapd_jax.core import xla_cache
    from tapd_jax.training.runner import Runner

    _exit_when_orphaned()
    xla_cache.enable()  # every seed of a config compiles the same programs: once per machine
    sweep = Path(sweep_dir)
    run_dir = sweep / "runs" / name
    (sweep / "locks").mkdir(exist_ok=True)
    with open(sweep / "locks" / f"{name}.lock", "w") as lock:
        fcntl.flock(
            lock, fcntl.LOCK_EX
        )  # an earlier attempt still alive (a killed driver's worker) goes first
        state, env_step = run_state(run_dir)
        _record_attempt(sweep, name, state, env_step)
        started = time.time()
        if state == "finished":
            return {"name": name, "state": "finished", "wall_s": 0.0}
        if state == "partial":
            runner = Runner.resume(run_dir, progress_bar=False, tensorboard=False)
        else:
            if run_dir.exists():  # an attempt that died before its first checkpoint: start it again
                _remove_run_dir(run_dir)
            cfg = config_lib.load(sweep / "config.yaml", overrides)
            runner = Runner(cfg, run_dir, progress_bar=False, tensorboard=False)
        runner.run()
        return {"name": name, "state": "trained", "wall_s": time.time() - started}


def _exit_when_orphaned(every_s: float = 2.0) -> None:
    """A Ray worker outlives its raylet when the driver is killed while it trains (no Ray call
    notices); exit as soon as the worker's parent process changes, so no orphan keeps training."""
    import threading

    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(every_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="orphan-watch").start()


ATTEMPT_FIELDS = ("attempt", "pid", "host", "started", "from_state", "from_env_step")


def _record_attempt(sweep: Path, name: str, state: str, env_step: int) -> None:
    path = sweep / "attempts" / f"{name}.csv"
    path.parent.mkdir(exist_ok=True)
    rows = read_attempts(sweep, name)
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, ATTEMPT_FIELDS)
        if new:
            w.writeheader()
        w.writerow(
            dict(
                attempt=len(rows) + 1,
                pid=os.getpid(),
                host=os.uname().nodename,
                started=f"{time.time():.3f}",
                from_state=state,
                from_env_step=env_step,
            )
        )


def read_attempts(sweep: Path, name: str) -> list[dict[str, str]]:
    path = sweep / "attempts" / f"{name}.csv"
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def _run_env_steps(run_dir: Path) -> int:
    """Env steps of the run's finished phases (the newest row of phases.csv)."""
    path = run_dir / "phases.csv"
    if not path.exists():
        return 0
    last = 0
    with path.open() as f:
        for row in csv.DictReader(f):
            last = int(row["env_step"])
    return last


# ---------------------------------------------------------------- the driver
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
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
        metavar="KEY=VALUE",
        help="a config override for every run; give one key several times to make it an axis of the grid",
    )
    p.add_argument(
        "--paper-literal",
        action="store_true",
        help="every run at the paper's settings of the scale options (config.PAPER_LITERAL), under --set",
    )
    p.add_argument("--sweep-dir", help="the sweep directory (default: sweeps/<config file name>)")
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


def _check_sweep_dir(sweep_dir: Path, grid: dict[str, Any]) -> None:
    """A rerun must be the same sweep: the same config text and points, and (so that runs not yet
    started are not made under other defaults than the ones before them) the same full configs."""
    if (sweep_dir / "sweep.json").exists():
        old = json.loads((sweep_dir / "sweep.json").read_text())

        def by_name(points):
            return {p["name"]: p for p in points or []}

        if old.get("config") != grid["config"] or by_name(old.get("points")) != by_name(
            grid["points"]
        ):
            raise GridError(
                f"{sweep_dir} holds a different sweep (another config or grid); give a new --sweep-dir"
            )
        if "configs" in old:
            for name, cfg in grid["configs"].items():
                changed = sorted(
                    k
                    for k in set(cfg) | set(old["configs"].get(name, {}))
                    if cfg.get(k) != old["configs"].get(name, {}).get(k)
                )
                if changed:
                    raise GridError(
                        f"{sweep_dir}: the code's defaults changed since the sweep began ({name}: "
                        f"{', '.join(changed)}); give them with --set, or a new --sweep-dir"
                    )
        elif any(
            not (sweep_dir / "runs" / p["name"] / "config.yaml").exists() for p in grid["points"]
        ):
            raise GridError(
                f"{sweep_dir} was made before sweeps recorded their runs' full configs, and some of its "
                "runs have not started: they would take today's defaults; finish it with the code that "
                "began it, or give a new --sweep-dir"
            )
    elif sweep_dir.exists() and any(sweep_dir.iterdir()):
        raise GridError(f"{sweep_dir} exists and is not a sweep directory")


def _worker_env(args) -> dict[str, str]:
    root = str(Path(__file__).resolve().parent.parent)
    env = {"PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)}
    if (
        args.cpus_per_run <= 1
    ):  # one core's worth: XLA's matmuls single-threaded (as fast per core here, no contention)
        env["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false"
        ).strip()
    if 0 < args.gpus_per_run < 1:  # runs sharing a GPU: no run takes all its memory
        env["XLA_PYTHON_CLIENT_MEM_FRACTION"] = f"{0.9 * args.gpus_per_run:.3f}"
    return env


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.cpus_per_run <= 0 or args.gpus_per_run < 0 or args.max_retries < 0:
            raise GridError(
                "--cpus-per-run must be positive, --gpus-per-run and --max-retries not negative"
            )
        points = parse_grid(
            args.config, args.methods, args.seeds, args.set, paper_literal=args.paper_literal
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
        _check_sweep_dir(sweep_dir, grid)
    except GridError as e:
        print(f"bin/sweep: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    sweep_dir.mkdir(parents=True, exist_ok=True)
    if not (sweep_dir / "sweep.json").exists():
        (sweep_dir / "config.yaml").write_text(config_text)
        (sweep_dir / "sweep.json").write_text(
            json.dumps({**grid, "created": time.strftime("%Y-%m-%d %H:%M:%S")}, indent=1)
        )
    failed = Driver(sweep_dir, points, args).run()
    if not args.no_report:
        from tapd_jax.analysis.sweep_report import build_sweep_report

        print(f"report: {build_sweep_report(sweep_dir)}")
    return 1 if failed else 0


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
                f"bin/sweep: nothing to run: all {len(self.points)} runs of {self.sweep_dir} have finished"
            )
            return []
        if done_before:
            print(
                f"bin/sweep: {done_before} of {len(self.points)} runs have finished already; running the other {len(todo)}"
            )
        for p in todo:
            self.seen_attempts[p.name] = len(read_attempts(self.sweep_dir, p.name))
        import signal

        import ray

        started_here = not (self.args.address or ray.is_initialized())
        if started_here:
            # address "local": a new instance even where `ray start` left one running (ray.init() would join that)
            ray.init(
                address="local",
                num_cpus=self.args.num_cpus,
                include_dashboard=False,
                log_to_driver=False,
                logging_level="ERROR",
            )
        elif not ray.is_initialized():
            ray.init(address=self.args.address, log_to_driver=False, logging_level="ERROR")

        def stop(
            signum, frame
        ):  # SIGTERM / SIGINT: shut down (the runs keep their checkpoints), then exit
            print(
                f"bin/sweep: stopped by signal {signum}; the same command again resumes every unfinished run",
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
        from tqdm import tqdm

        task = ray.remote(run_point).options(
            num_cpus=self.args.cpus_per_run,
            num_gpus=self.args.gpus_per_run,
            max_retries=self.args.max_retries,
            retry_exceptions=False,
            runtime_env={"env_vars": _worker_env(self.args)},
        )
        refs = {task.remote(str(self.sweep_dir.resolve()), p.name, p.overrides): p for p in todo}
        for p in todo:
            self.say(p.name, "queued")
        totals = {
            p.name: scheduled_env_steps(
                config_lib.load(self.sweep_dir / "config.yaml", p.overrides)
            )
            for p in self.points
        }
        bar = tqdm(
            total=sum(totals.values()),
            unit=" env steps",
            unit_scale=True,
            dynamic_ncols=True,
            disable=self.args.no_progress,
            desc=f"runs {done_before}/{len(self.points)}",
        )
        start, start_steps = time.time(), self._steps_done()
        failed: list[str] = []
        finished = done_before
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=2.0)
            self._report_attempts(todo)
            for ref in ready:
                point = refs[ref]
                try:
                    out = ray.get(ref)
                    finished += 1
                    self.say(point.name, f"finished ({out['wall_s']:.0f} s this attempt)")
                except Exception as e:  # the run raised (a numerical fault, a bad checkpoint) or its retries ran out
                    failed.append(point.name)
                    message = (
                        str(e).strip().splitlines()[-1][:300]
                        if str(e).strip()
                        else type(e).__name__
                    )
                    self.say(point.name, f"failed: {message}")
            steps = self._steps_done()
            bar.update(steps - bar.n)
            bar.set_description(f"runs {finished}/{len(self.points)}")
            bar.set_postfix(sps=f"{(steps - start_steps) / max(time.time() - start, 1e-9):.0f}")
        bar.close()
        print(
            f"bin/sweep: {finished} of {len(self.points)} runs finished, {len(failed)} failed"
            + (
                f" ({', '.join(failed)}); give the same command again to retry them"
                if failed
                else ""
            )
        )
        return failed

    def _steps_done(self) -> int:
        return sum(_run_env_steps(self.sweep_dir / "runs" / p.name) for p in self.points)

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
