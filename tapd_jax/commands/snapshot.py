"""`bin/snapshot`: a results snapshot, small enough for git, of one sweep directory or of run
directories. It keeps every run's data (its config, machine, CSVs and random-policy evaluations)
and nothing large (no checkpoints, TensorBoard events, videos or logs); CSVs over GZIP_ABOVE bytes
are written gzipped, byte for byte the same for the same data, and the readers of
`experiment.runfiles` read them so. The sweep's report is not copied: `bin/report` rebuilds it from
the snapshot. A bad argument is one line on stderr, exit status 2, and nothing written."""

from __future__ import annotations

import argparse
import fnmatch
import gzip
import json
import shutil
import sys
import tempfile
from pathlib import Path

import yaml
from tqdm import tqdm

from tapd_jax.experiment import config as config_lib
from tapd_jax.experiment import methods as methods_lib
from tapd_jax.experiment.runfiles import COLUMNS, EPISODES, PHASES, RESULTS, train_file

EXIT_USAGE = 2
# what a snapshot keeps of a run directory, as paths inside it (a CSV also as <name>.csv.gz)
RUN_KEEPS = (
    "config.yaml",
    "machine.json",
    PHASES.name,
    RESULTS.name,
    EPISODES.name,
    COLUMNS.name,
    train_file("*"),
    "evaluations/random-*.json",
)
SWEEP_KEEPS = ("sweep.json", "config.yaml", "design.yaml", "attempts/*.csv")
# CSVs larger than this are written gzipped. A TAPD run at configs/minatar.yaml writes
# results.csv, phases.csv and most train_*.csv at 0.5-25 KB, which stay plain text (read and diffed
# as they are); its episodes.csv (1.8 MB, 19x smaller gzipped) and train_progress.csv (90 KB) are
# the ones over it.
GZIP_ABOVE = 64 * 1024
MANY_RUNS = 10  # from this many runs on, a progress bar over them
CHUNK = 1 << 20


class SnapshotError(Exception):
    """A bad argument: one line on stderr, exit status 2, nothing written."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        raise SnapshotError(message)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="bin/snapshot",
        description="Copy a sweep's (or run directories') data, without checkpoints or "
        "TensorBoard events, into a results snapshot that git keeps.",
    )
    p.add_argument(
        "paths", nargs="+", help="one bin/sweep directory, or run directories (bin/train's)"
    )
    p.add_argument("--out", required=True, help="the snapshot's directory (results/NAME)")
    p.add_argument(
        "--force",
        action="store_true",
        help="--out may hold an earlier snapshot: what this one writes replaces it",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        return _snapshot(_parser().parse_args(argv))
    except SnapshotError as e:
        print(f"bin/snapshot: error: {e}", file=sys.stderr)
        return EXIT_USAGE


def _snapshot(args: argparse.Namespace) -> int:
    out = Path(args.out)
    sweep, run_dirs, warnings = _sources([Path(p) for p in args.paths])
    _check_out(out, args.force, [sweep] if sweep else run_dirs)
    plans = [] if sweep is None else [_plan(sweep, SWEEP_KEEPS, Path())]
    plans += [_plan(d, RUN_KEEPS, Path("runs", d.name)) for d in run_dirs]
    warnings += [w for w in map(_unfinished, run_dirs) if w]
    for w in warnings:
        print(f"bin/snapshot: warning: {w}", file=sys.stderr)
    files, size, zipped = _write(plans, out, bar=len(run_dirs) >= MANY_RUNS)
    print(f"snapshot {out}: {len(run_dirs)} runs, {files} files, {_human(size)} ({zipped} gzipped)")
    if sweep is not None:
        print(f"its report: bin/report {out}  (writes {out / 'report'}/)")
    else:
        print(
            f"its report: bin/report {out / 'runs'}/* --out {out / 'report'} "
            "[--design configs/designs/NAME.yaml: its questions and reference scores]"
        )
    return 0


def _sources(paths: list[Path]) -> tuple[Path | None, list[Path], list[str]]:
    """(the sweep or None, the run directories to keep, warnings) of the command's paths."""
    sweeps = [p for p in paths if (p / "sweep.json").is_file()]
    if sweeps:
        if len(paths) > 1:
            raise SnapshotError(f"{sweeps[0]} is a sweep: snapshot it alone, not with other paths")
        return sweeps[0], *_sweep_runs(sweeps[0])
    for p in paths:
        if not (p / "config.yaml").is_file():
            what = "no such directory" if not p.is_dir() else "no sweep.json nor config.yaml"
            raise SnapshotError(f"{p}: not a sweep nor a run directory ({what})")
    names = [p.name for p in paths]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise SnapshotError(f"two run directories named {', '.join(twice)}: names must differ")
    return None, paths, []


def _sweep_runs(sweep: Path) -> tuple[list[Path], list[str]]:
    """The run directories of a sweep, and a warning for each of its points without one."""
    try:
        points = [p["name"] for p in json.loads((sweep / "sweep.json").read_text())["points"]]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise SnapshotError(f"{sweep / 'sweep.json'}: unreadable ({type(e).__name__})") from e
    runs = sweep / "runs"
    dirs = sorted(d for d in runs.iterdir() if d.is_dir()) if runs.is_dir() else []
    kept = [d for d in dirs if (d / "config.yaml").is_file()]
    warnings = [
        f"{d}: no config.yaml, not a run directory (left out)" for d in dirs if d not in kept
    ]
    have = {d.name for d in dirs}
    warnings += [f"{sweep}: run {n} not started (no runs/{n}/)" for n in points if n not in have]
    return kept, warnings


def _check_out(out: Path, force: bool, sources: list[Path]) -> None:
    """--out is new, empty, or (with --force) an earlier snapshot outside the sources."""
    where = out.resolve()
    for s in sources:
        src = s.resolve()
        if where == src or src in where.parents or where in src.parents:
            raise SnapshotError(f"--out {out} overlaps {s}: a snapshot goes beside its source")
    if out.exists() and not out.is_dir():
        raise SnapshotError(f"--out {out} is a file")
    if not out.is_dir() or not any(out.iterdir()):
        return
    if not force:
        raise SnapshotError(f"--out {out} is not empty (--force replaces the snapshot there)")
    foreign = _foreign(out)
    if foreign:
        raise SnapshotError(f"--force: {foreign} is not what a snapshot writes; nothing replaced")


def _foreign(out: Path) -> Path | None:
    """A file or folder under --out's runs/ or attempts/ that no snapshot writes (a live run's
    checkpoints, say), or None."""
    patterns = [f"runs/*/{k}" for k in RUN_KEEPS] + list(SWEEP_KEEPS)
    for top in ("runs", "attempts"):
        for path in sorted((out / top).rglob("*")) if (out / top).is_dir() else []:
            rel = path.relative_to(out).as_posix().removesuffix(".gz")
            if path.is_dir():
                ok = rel.count("/") == 1 or rel.endswith("/evaluations")
            else:
                ok = any(fnmatch.fnmatchcase(rel, p) for p in patterns)
            if not ok:
                return path
    return None


def _plan(src_dir: Path, keeps: tuple[str, ...], dest: Path) -> list[tuple[Path, Path]]:
    """(source file, its path in the snapshot) for every file of src_dir that `keeps` names; a CSV
    found as <name>.csv.gz (an earlier snapshot) has the plain name in the snapshot."""
    found: dict[Path, Path] = {}
    for keep in keeps:
        gz = sorted(src_dir.glob(keep + ".gz")) if keep.endswith(".csv") else []
        for path in [*gz, *sorted(src_dir.glob(keep))]:  # the plain CSV wins over its .gz
            if path.is_file():
                rel = path.relative_to(src_dir)
                found[dest / rel.with_name(rel.name.removesuffix(".gz"))] = path
    return [(src, rel) for rel, src in sorted(found.items())]


def _unfinished(run_dir: Path) -> str | None:
    """A warning when phases.csv lacks a phase of the run's schedule (an unfinished run)."""
    try:
        config = yaml.safe_load((run_dir / "config.yaml").read_text()) or {}
        total = len(methods_lib.schedule(config_lib.from_saved(config, known_keys_only=True)))
        done = {int(r["phase_index"]) for r in PHASES.read(run_dir) or []}
    except (yaml.YAMLError, config_lib.ConfigError, KeyError, ValueError) as e:
        return f"{run_dir}: cannot tell whether it finished ({type(e).__name__}); kept"
    have = len(done & set(range(total)))
    if have < total:
        return f"{run_dir}: unfinished ({have} of {total} phases in phases.csv); kept"
    return None


def _write(plans: list[list[tuple[Path, Path]]], out: Path, bar: bool) -> tuple[int, int, int]:
    """Write the plans' files (one plan a run, or the sweep's own files) into a folder beside
    `out`, then move them into `out`, replacing what an earlier snapshot wrote there -> (files,
    bytes, gzipped files)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    files = size = zipped = 0
    try:
        for plan in tqdm(
            plans, desc="runs", unit=" run", file=sys.stderr, disable=None if bar else True
        ):
            for src, rel in plan:
                n, z = _copy(src, tmp / rel)
                files, size, zipped = files + 1, size + n, zipped + z
        _install(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return files, size, zipped


def _install(tmp: Path, out: Path) -> None:
    """Move tmp's entries into out, each replacing the entry of that name there."""
    out.mkdir(exist_ok=True)
    for entry in sorted(tmp.iterdir()):
        old = out / entry.name
        if old.is_dir():
            shutil.rmtree(old)
        elif old.exists():
            old.unlink()
        entry.rename(old)


def _copy(src: Path, dest: Path) -> tuple[int, bool]:
    """src to dest, a CSV over GZIP_ABOVE bytes to <dest>.gz (mtime 0, no file name: the same
    bytes for the same data) -> (bytes written, whether gzipped)."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    zipped_src = src.name.endswith(".csv.gz")
    if dest.suffix != ".csv" or _plain_size(src, zipped_src) <= GZIP_ABOVE:
        with _open(src, zipped_src) as f, dest.open("wb") as g:
            shutil.copyfileobj(f, g, CHUNK)
        return dest.stat().st_size, False
    target = dest.with_name(dest.name + ".gz")
    with _open(src, zipped_src) as f, target.open("wb") as raw:
        with gzip.GzipFile(filename="", mode="wb", fileobj=raw, compresslevel=9, mtime=0) as g:
            shutil.copyfileobj(f, g, CHUNK)
    return target.stat().st_size, True


def _open(src: Path, zipped: bool):
    return gzip.open(src, "rb") if zipped else src.open("rb")


def _plain_size(src: Path, zipped: bool) -> int:
    if not zipped:
        return src.stat().st_size
    with gzip.open(src, "rb") as f:
        return sum(len(chunk) for chunk in iter(lambda: f.read(CHUNK), b""))


def _human(n: int) -> str:
    for unit in ("B", "KB", "MB"):
        if n < 1000:
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} GB"
