"""bin/snapshot: a fake sweep's data files kept exactly (no checkpoints, TensorBoard, videos, logs,
report), big CSVs gzipped so that read_rows reads them back, the same bytes on a re-snapshot, and
every bad argument one stderr line, exit status 2, nothing written."""

import csv
import json
import shutil
import time
from pathlib import Path

import pytest
import yaml

from tapd_jax.analysis.runs import load_run
from tapd_jax.commands import snapshot
from tapd_jax.experiment import config as config_lib
from tapd_jax.experiment import methods as methods_lib
from tapd_jax.experiment.runfiles import (
    ATTEMPT_FIELDS,
    COLUMNS,
    EPISODES,
    PHASES,
    RESULTS,
    TRAIN_KEYS,
    read_rows,
    train_file,
)

CONFIG = {**config_lib.Config().to_dict(), "method": "a2c"}
N_PHASES = len(methods_lib.schedule(config_lib.from_dict(CONFIG)))
# what a snapshot of the fake sweep holds, besides each run's KEPT files
SWEEP_KEPT = {"sweep.json", "config.yaml", "attempts/a.csv", "attempts/b.csv"}
KEPT = {
    "config.yaml",
    "machine.json",
    "phases.csv",
    "results.csv",
    "episodes.csv.gz",  # over GZIP_ABOVE
    "train_progress.csv",
    "train_compress.csv",
    "evaluations/random-20250101-120000.json",
}
LEFT_OUT = (
    "checkpoints/100/state/array.bin",
    "checkpoints/100/meta/meta.json",
    "tb/events.out.tfevents.1700000000.host",
    "evaluations/checkpoint-20250101-120000.json",
    "videos/breakout-episode-0.mp4",
    "train.log",
)


def write_csv(path: Path, fields: tuple[str, ...], rows: list[tuple]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(fields)
        w.writerows(rows)


def make_run(run_dir: Path, phases: int, columns: bool = False) -> None:
    """A run directory with every file kind bin/train writes, kept ones and left-out ones."""
    run_dir.mkdir(parents=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(CONFIG, sort_keys=False))
    (run_dir / "machine.json").write_text(json.dumps({"cpu": "fake", "cores": 2}))
    write_csv(
        PHASES.path(run_dir),
        PHASES.fields,
        [(i, 1000 * i, "progress", "progress", "A", 0, 1000, 1.5, 0) for i in range(phases)],
    )
    write_csv(RESULTS.path(run_dir), RESULTS.fields, [(1000, 0, 0, 0, 0, "active", 3.5, 8, 900)])
    episodes = [(i // 100, 10 * i, "progress", "A", 0, i % 7, 100 + i % 13) for i in range(4000)]
    write_csv(EPISODES.path(run_dir), EPISODES.fields, episodes)
    for label in ("progress", "compress"):
        write_csv(run_dir / train_file(label), (*TRAIN_KEYS, "loss"), [(0, 5, label, "A", 0, 0.25)])
    if columns:
        write_csv(COLUMNS.path(run_dir), COLUMNS.fields, [(0, "A", 100, 100)])
    (run_dir / "evaluations").mkdir()
    (run_dir / "evaluations/random-20250101-120000.json").write_text('{"results": []}')
    for rel in LEFT_OUT:
        (run_dir / rel).parent.mkdir(parents=True, exist_ok=True)
        (run_dir / rel).write_bytes(b"large")


@pytest.fixture
def sweep(tmp_path: Path) -> Path:
    """A sweep of run a (finished), run b (unfinished, with columns.csv), run c (not started)."""
    s = tmp_path / "sweep"
    s.mkdir()
    points = [{"name": n, "method": "a2c", "seed": i} for i, n in enumerate("abc")]
    (s / "sweep.json").write_text(json.dumps({"config": "", "points": points}))
    (s / "config.yaml").write_text(yaml.safe_dump(CONFIG))
    for name in "ab":
        write_csv(s / "attempts" / f"{name}.csv", ATTEMPT_FIELDS, [(1, 7, "h", 0.0, "new", 0)])
    (s / "report").mkdir()
    (s / "report/sweep.md").write_text("# old report\n")
    (s / "locks").mkdir()
    (s / "locks/a.lock").write_text("")
    make_run(s / "runs/a", N_PHASES)
    make_run(s / "runs/b", N_PHASES - 2, columns=True)
    return s


def files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def expected(runs: dict[str, set[str]], sweep: bool = True) -> set[str]:
    kept = {f"runs/{r}/{f}" for r, fs in runs.items() for f in fs}
    return kept | (SWEEP_KEPT if sweep else set())


def test_sweep_snapshot_keeps_exactly_the_data_files(sweep, tmp_path, capsys):
    out = tmp_path / "results/snap"
    assert snapshot.main([str(sweep), "--out", str(out)]) == 0
    assert set(files(out)) == expected({"a": KEPT, "b": KEPT | {"columns.csv"}})
    assert [p.name for p in out.parent.iterdir()] == ["snap"]  # no temporary folder left
    printed = capsys.readouterr()
    lines = printed.out.splitlines()
    assert lines[0].startswith(f"snapshot {out}: 2 runs, 21 files, ") and "(2 gzipped)" in lines[0]
    assert lines[1].startswith(f"its report: bin/report {out}")
    warnings = printed.err.splitlines()
    assert len(warnings) == 2, warnings
    assert any("run c not started" in w for w in warnings)
    assert any(f"runs/b: unfinished ({N_PHASES - 2} of {N_PHASES} phases" in w for w in warnings)


def test_big_csv_is_gzipped_and_read_back(sweep, tmp_path):
    out = tmp_path / "snap"
    assert snapshot.main([str(sweep), "--out", str(out)]) == 0
    run, src = out / "runs/a", sweep / "runs/a"
    assert not (run / "episodes.csv").exists()
    assert EPISODES.read(run) == EPISODES.read(src) and len(EPISODES.read(run)) == 4000
    assert (run / "results.csv").read_bytes() == (src / "results.csv").read_bytes()
    header = (run / "episodes.csv.gz").read_bytes()[:10]
    assert header[3] == 0, "no file name (nor any other optional field) in the gzip header"
    assert header[4:8] == b"\0\0\0\0", "gzip mtime 0"
    loaded = load_run(run, problems := [])
    assert loaded.tables["episodes"] == read_rows(src / "episodes.csv"), problems


def test_resnapshot_with_force_gives_the_same_bytes(sweep, tmp_path, monkeypatch):
    out = tmp_path / "snap"
    assert snapshot.main([str(sweep), "--out", str(out)]) == 0
    first = files(out)
    (out / "report").mkdir()
    (out / "report/sweep.md").write_text("rebuilt by bin/report\n")
    monkeypatch.setattr(time, "time", lambda: 2e9)  # a later clock: gzip must not record it
    assert snapshot.main([str(sweep), "--out", str(out), "--force"]) == 0
    again = files(out)
    assert again.pop("report/sweep.md") == b"rebuilt by bin/report\n"
    assert again == first
    # a snapshot of the snapshot (its CSVs read from .csv.gz) is the same again, runs included
    copy = tmp_path / "copy"
    assert snapshot.main([str(out), "--out", str(copy)]) == 0
    assert files(copy) == first


def test_force_replaces_what_the_snapshot_wrote(sweep, tmp_path):
    out = tmp_path / "snap"
    assert snapshot.main([str(sweep), "--out", str(out)]) == 0
    shutil.rmtree(sweep / "runs/b")
    assert snapshot.main([str(sweep), "--out", str(out), "--force"]) == 0
    assert set(files(out)) == expected({"a": KEPT})


def test_run_dirs_snapshot(sweep, tmp_path, capsys):
    out = tmp_path / "snap"
    runs = [str(sweep / "runs/a"), str(sweep / "runs/b")]
    assert snapshot.main([*runs, "--out", str(out)]) == 0
    assert set(files(out)) == expected({"a": KEPT, "b": KEPT | {"columns.csv"}}, sweep=False)
    printed = capsys.readouterr()
    assert f"bin/report {out / 'runs'}/* --out {out / 'report'}" in printed.out
    assert len(printed.err.splitlines()) == 1 and "unfinished" in printed.err


BAD = (
    "not a sweep nor a run",
    "no such directory",
    "--out not empty",
    "--force over a live run",
    "--out inside the sweep",
    "a sweep with other paths",
    "two runs of one name",
    "no --out",
)


def bad_inputs(sweep: Path, tmp: Path) -> dict[str, list[str]]:
    (tmp / "empty").mkdir()
    (tmp / "full").mkdir()
    (tmp / "full/notes.txt").write_text("mine")
    (tmp / "live/runs/a/checkpoints").mkdir(parents=True)
    (tmp / "other/a").mkdir(parents=True)
    (tmp / "other/a/config.yaml").write_text(yaml.safe_dump(CONFIG))
    out = str(tmp / "out")
    return {
        "not a sweep nor a run": [str(tmp / "empty"), "--out", out],
        "no such directory": [str(tmp / "missing"), "--out", out],
        "--out not empty": [str(sweep), "--out", str(tmp / "full")],
        "--force over a live run": [str(sweep), "--out", str(tmp / "live"), "--force"],
        "--out inside the sweep": [str(sweep), "--out", str(sweep / "snap")],
        "a sweep with other paths": [str(sweep), str(sweep / "runs/a"), "--out", out],
        "two runs of one name": [str(sweep / "runs/a"), str(tmp / "other/a"), "--out", out],
        "no --out": [str(sweep)],
    }


@pytest.mark.parametrize("case", BAD)
def test_bad_input_is_one_line_exit_2_nothing_written(case, sweep, tmp_path, capsys):
    argv = bad_inputs(sweep, tmp_path)[case]
    before = files(tmp_path)
    dirs = sorted(tmp_path.rglob("*"))
    assert snapshot.main(argv) == snapshot.EXIT_USAGE
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith("bin/snapshot: error: "), err
    assert files(tmp_path) == before and sorted(tmp_path.rglob("*")) == dirs
