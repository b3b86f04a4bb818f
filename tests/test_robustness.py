"""Runs that survive: kills at any moment, signals, NaNs, corrupt checkpoints, bad input."""

import csv
import dataclasses
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import cartpole_a2c

from tapd_jax.commands import evaluate as evaluate_command
from tapd_jax.commands import train as train_command
from tapd_jax.commands.common import UsageError, remove_run_dir
from tapd_jax.experiment.config import Config, load
from tapd_jax.experiment.methods import phase_env_steps, schedule
from tapd_jax.training.phases import fresh_agent

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "JAX_PLATFORMS": "cpu"}

# Two MinAtar tasks, one visit: progress 1200, compress 400, Fisher 64 samples (2 rollouts),
# evaluate; a checkpoint every 200 env steps (5 rollouts of 8 x 5).
TINY = str(ROOT / "tests" / "minatar_tiny.yaml")
RUN_ARGS = [
    "--config",
    TINY,
    "--method",
    "progress-compress",
    "--num-visits",
    "1",
    "--num-env-steps-progress",
    "1200",
    "--num-env-steps-compress",
    "400",
    "--checkpoint-every",
    "200",
]
CFG = load(
    TINY,
    {
        "method": "progress-compress",
        "num_visits": 1,
        "num_env_steps_progress": 1200,
        "num_env_steps_compress": 400,
        "checkpoint_every": 200,
    },
)


def _start(args):
    return subprocess.Popen(
        [sys.executable, "bin/train", "--no-progress", *args],
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def assert_ran_exactly_once(run: Path, cfg: Config) -> None:
    """Every phase of the schedule ran to its full step count, no update logged twice."""
    phases = schedule(cfg)
    per_update = cfg.num_steps * cfg.num_processes
    step = 0
    rows = {}
    for path in run.glob("train_*.csv"):
        for r in csv.DictReader(path.open()):
            rows.setdefault((path.name, int(r["phase_index"])), []).append(int(r["env_step"]))
    results = list(csv.DictReader((run / "results.csv").open()))
    for i, p in enumerate(phases):
        if p.kind == "evaluate":
            mine = [(r["eval_task"], r["network"]) for r in results if int(r["phase_index"]) == i]
            assert sorted(mine) == sorted((t, n) for t in cfg.tasks for n in ("active", "kb")), (
                i,
                mine,
            )
            continue
        n = -(-p.steps // per_update)
        logged = rows[(f"train_{p.label}.csv", i)]
        assert logged == [step + per_update * (k + 1) for k in range(n)], (i, p, logged)
        step += n * per_update
        if p.kind == "fisher":
            assert len(rows[(f"train_{p.label}_estimate.csv", i)]) == 1
    final = max(int(d.name) for d in (run / "checkpoints").iterdir() if d.name.isdigit())
    assert final == step


def _newest_checkpoint(run: Path) -> int:
    ckpts = run / "checkpoints"
    steps = [int(p.name) for p in ckpts.iterdir() if p.name.isdigit()] if ckpts.is_dir() else []
    return max(steps, default=-1)


@pytest.mark.slow
@pytest.mark.parametrize(
    "windows",
    [
        ((0.05, 0.25), (0.45, 0.7)),
        pytest.param(((0.05, 0.25), (0.3, 0.5), (0.55, 0.7)), marks=pytest.mark.more),
    ],
    ids=["2-moments", "3-moments"],
)
def test_sigkill_at_random_moments_then_resume(tmp_path, windows, capsys):
    # Kill moments are placed by the run's progress (its newest checkpoint), not by wall-clock time,
    # so that a faster or slower machine cannot finish the run before the kills: a kill at a
    # random point of each window of the schedule, a random delay after each (mid-update,
    # mid-phase), and, second, one while Orbax is writing (its temporary directory exists). The
    # default suite kills at two moments; `-m more` at three.
    rng = random.Random(1234)
    run = tmp_path / "k"
    total = sum(phase_env_steps(CFG))
    targets = [rng.uniform(lo, hi) * total for lo, hi in windows]
    proc = _start([*RUN_ARGS, "--runs-dir", str(tmp_path), "--name", "k"])
    kills = 0
    for target in [targets[0], "checkpoint-write", *targets[1:]]:
        deadline = time.time() + 300
        while proc.poll() is None and time.time() < deadline:
            if target == "checkpoint-write":
                ckpts = run / "checkpoints"
                if ckpts.is_dir() and any("tmp" in p.name for p in ckpts.iterdir()):
                    break
            elif _newest_checkpoint(run) >= target:
                time.sleep(rng.uniform(0, 1.5))
                break
            time.sleep(0.005)
        if proc.poll() is not None:
            break  # finished (or failed): the assertions below say which
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        kills += 1
        if _newest_checkpoint(run) < 0:
            proc = _start(
                [*RUN_ARGS, "--runs-dir", str(tmp_path), "--name", "k", "--overwrite"]
            )  # killed before any checkpoint
        else:
            proc = _start(["--resume", str(run)])
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-3000:]
    assert kills == len(targets) + 1
    assert_ran_exactly_once(run, CFG)
    ev = ["--checkpoint", str(run), "--episodes", "1", "--games", "MinAtar/Breakout"]
    assert evaluate_command.main(ev) == 0


@pytest.mark.slow
def test_sigterm_exits_cleanly_and_resumes(tmp_path):
    run = tmp_path / "t"
    proc = _start([*RUN_ARGS, "--runs-dir", str(tmp_path), "--name", "t"])
    deadline = time.time() + 120
    while (
        not (run / "train_progress.csv").exists() and time.time() < deadline
    ):  # wait for the first update
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err[-2000:]
    assert f"resume with: bin/train --resume {run}" in err
    resumed = _start(["--resume", str(run)])
    out, err = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, err[-3000:]
    assert_ran_exactly_once(run, CFG)


def test_nan_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch, capsys):
    import jax.numpy as jnp

    from tapd_jax.training import checkpoint as ckpt
    from tapd_jax.training.learners import base as learners

    real = learners.make_a2c_steps

    def poisoned(column, cfg):
        steps = real(column, cfg)
        calls = {"n": 0}

        def update(state, kb, batch, *, laterals):
            calls["n"] += 1
            state, metrics = steps.update(state, kb, batch, laterals=laterals)
            if calls["n"] == 8:
                metrics = {**metrics, "loss": jnp.float32(np.nan)}
            return state, metrics

        return dataclasses.replace(steps, update=update)

    monkeypatch.setattr(learners, "make_a2c_steps", poisoned)
    code = train_command.main(cartpole_a2c(tmp_path, "n", 1, 4000, "--checkpoint-every", "1000"))
    err = capsys.readouterr().err
    assert code == 3
    line = next(ln for ln in err.splitlines() if "numerical fault" in ln)
    assert "non-finite loss" in line and "progress CartPole-v1" in line and "env step 1400" in line
    good = ckpt.resolve(tmp_path / "n")
    assert good.name == "1000" and str(good) in line
    import jax

    from tapd_jax.envs.games import env_spec

    restored = ckpt.restore(
        good, fresh_agent(Config(method="a2c", tasks=("CartPole-v1",)), env_spec("CartPole-v1"))
    )
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(restored))


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("saved")
    code = train_command.main(cartpole_a2c(root, "r", 1, 400))
    assert code == 0
    return root / "r"


def _copy(run: Path, dest: Path) -> Path:
    import shutil

    shutil.copytree(run, dest)
    return dest


def _one_line_exit_2(args, capsys, match):
    main = evaluate_command.main if args[0] == "evaluate" else train_command.main
    code = main(args[1:])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and match in err, err


@pytest.mark.parametrize("command", ["evaluate", "resume"])
@pytest.mark.parametrize(
    "damage, match",
    [
        ("truncate_state", "state does not restore"),
        ("corrupt_meta", "unreadable metadata"),
        ("wrong_version", "format version 1, this code reads 2"),
        ("remove_meta", "no checkpoint found"),
    ],
)
def test_bad_checkpoints(saved_run, tmp_path, capsys, command, damage, match):
    run = _copy(saved_run, tmp_path / "copy")
    ck = run / "checkpoints" / "400"
    if damage == "truncate_state":
        for f in sorted((ck / "state").rglob("*")):
            if f.is_file() and f.stat().st_size > 1000:
                f.write_bytes(f.read_bytes()[: f.stat().st_size // 3])
    elif damage == "corrupt_meta":
        (ck / "meta" / "metadata").write_text("{not json")
    elif damage == "wrong_version":
        meta = json.loads((ck / "meta" / "metadata").read_text())
        (ck / "meta" / "metadata").write_text(
            json.dumps({**meta, "format_version": 1})
        )  # an old checkpoint
    else:
        import shutil

        shutil.rmtree(ck / "meta")
    if command == "evaluate":
        _one_line_exit_2(
            ["evaluate", "--checkpoint", str(ck if damage != "remove_meta" else run)], capsys, match
        )
    else:
        _one_line_exit_2(["train", "--resume", str(run), "--no-progress"], capsys, match)


def test_resume_refuses_overrides_and_missing_dirs(saved_run, tmp_path, capsys):
    _one_line_exit_2(
        ["train", "--resume", str(saved_run), "--lr", "0.1"],
        capsys,
        "--resume takes the run's own config",
    )
    _one_line_exit_2(["train", "--resume", str(tmp_path / "nope")], capsys, "no run directory")
    _one_line_exit_2(
        ["train", "--resume", str(_copy(saved_run, tmp_path / "done")), "--no-progress"],
        capsys,
        "has finished: nothing left to run",
    )


def test_evaluate_an_unknown_game_is_one_line_exit_2(saved_run, capsys):
    _one_line_exit_2(
        ["evaluate", "--checkpoint", str(saved_run), "--games", "MinAtar/Nope"],
        capsys,
        "--games: unknown game 'MinAtar/Nope' (Atari games: ",
    )


def test_a_checkpoint_of_other_random_streams_resumes_with_a_warning(tmp_path, capsys):
    from tapd_jax.experiment.machine import machine_info
    from tapd_jax.experiment.streams import STREAMS_VERSION

    args = cartpole_a2c(tmp_path, "r", 2, 400)
    assert train_command.main(args) == 0
    shutil.rmtree(tmp_path / "r" / "checkpoints" / "800")  # back to the end of the first visit
    for stamp in (STREAMS_VERSION, None):  # this code's; none: written before the stamp (1)
        run = _copy(tmp_path / "r", tmp_path / f"stamp-{stamp}")
        metadata = run / "checkpoints" / "400" / "meta" / "metadata"
        meta = json.loads(metadata.read_text())
        assert meta["streams_version"] == STREAMS_VERSION  # what this code writes
        if stamp is None:
            del meta["streams_version"]
        metadata.write_text(json.dumps(meta))
        capsys.readouterr()
        assert train_command.main(["--resume", str(run), "--no-progress"]) == 0
        warned = [ln for ln in capsys.readouterr().err.splitlines() if "random streams" in ln]
        expected = (
            f"warning: checkpoint {run / 'checkpoints' / '400'} was written with random "
            f"streams version 1, this code draws version {STREAMS_VERSION}: the phases after it "
            "are neither run's uninterrupted numbers (start the run anew to compare it with runs "
            "of this code)"
        )
        assert warned == ([] if stamp else [expected])
        assert "machine record" not in capsys.readouterr().err  # this machine wrote it

    # written where XLA compiled for another instruction set: the resume warns in one line, and
    # machine.json keeps the run's start's record with this one's added
    run = _copy(tmp_path / "r", tmp_path / "elsewhere")
    for f in (run / "checkpoints" / "400" / "meta" / "metadata", run / "machine.json"):
        record = json.loads(f.read_text())
        machine = record.get("machine", record)
        machine["isa"] = "AVX512"
        f.write_text(json.dumps(record))
    assert train_command.main(["--resume", str(run), "--no-progress"]) == 0
    warned = [ln for ln in capsys.readouterr().err.splitlines() if "machine record" in ln]
    assert len(warned) == 1 and f"isa: AVX512 vs {machine_info()['isa']}" in warned[0], warned
    kept = json.loads((run / "machine.json").read_text())
    assert kept["isa"] == "AVX512" and kept["resumed_on"] == [machine_info()]


def test_existing_run_dir_needs_resume_or_overwrite(saved_run, capsys):
    _one_line_exit_2(
        ["train", "--runs-dir", str(saved_run.parent), "--name", "r"],
        capsys,
        "exists (use --resume",
    )


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_a_non_finite_float_is_a_one_line_error_before_anything_is_written(tmp_path, capsys, value):
    runs = tmp_path / "runs"
    _one_line_exit_2(
        ["train", "--runs-dir", str(runs), f"--lr={value}"],
        capsys,
        "config key 'lr': must be a finite number",
    )
    _one_line_exit_2(
        ["train", "--runs-dir", str(runs), f"--ewc-lambda={value}"],
        capsys,
        "config key 'ewc_lambda'",
    )
    assert not runs.exists()


def test_a_snapshot_s_unfinished_run_is_removed_to_start_again(tmp_path):
    # a sweep copied back from its snapshot: an unfinished run has no checkpoint, and its large CSVs
    # are gzipped; the sweep starts it again, so it must be removable (it was refused once)
    run = tmp_path / "run"
    run.mkdir()
    for name in ("config.yaml", "phases.csv", "episodes.csv.gz", "train_progress.csv.gz"):
        (run / name).write_text("x")
    remove_run_dir(run)
    assert not run.exists()
    run.mkdir()
    (run / "config.yaml").write_text("x")
    (run / "notes.txt.gz").write_text("mine")  # gzipped, but no CSV: refused
    with pytest.raises(UsageError, match="notes.txt.gz"):
        remove_run_dir(run)
    assert (run / "notes.txt.gz").exists()


def test_overwrite_removes_only_a_run_directory(saved_run, tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    _one_line_exit_2(
        ["train", "--runs-dir", str(tmp_path), "--name", "mine", "--overwrite"],
        capsys,
        "not a run directory",
    )
    assert (mine / "thesis.tex").read_text() == "years of work"
    run = _copy(saved_run, tmp_path / "run")
    (run / "notes.txt").write_text(
        "mine too"
    )  # a user's file inside a run directory: refused, nothing removed
    _one_line_exit_2(
        ["train", "--runs-dir", str(tmp_path), "--name", "run", "--overwrite"], capsys, "notes.txt"
    )
    assert (run / "notes.txt").exists() and (run / "checkpoints").is_dir()
    (run / "notes.txt").unlink()
    code = train_command.main(
        [
            "--runs-dir",
            str(tmp_path),
            "--name",
            "run",
            "--overwrite",
            "--no-progress",
            "--no-tensorboard",
            "--method",
            "a2c",
            "--tasks",
            "CartPole-v1",
            "--num-visits",
            "1",
            "--num-env-steps-progress",
            "200",
        ]
    )
    assert code == 0
    assert [int(p.name) for p in (run / "checkpoints").iterdir()] == [
        200
    ]  # the old run's checkpoints are gone


def test_compilation_cache_dir_from_the_environment(monkeypatch, tmp_path):
    from tapd_jax.core import xla_cache

    monkeypatch.setenv(xla_cache.ENV_VAR, "off")
    assert xla_cache.cache_dir() is None and xla_cache.enable() is None
    monkeypatch.setenv(xla_cache.ENV_VAR, str(tmp_path / "x"))
    assert xla_cache.cache_dir() == tmp_path / "x"
    monkeypatch.delenv(xla_cache.ENV_VAR)
    assert xla_cache.cache_dir() == Path.home() / ".cache" / "tapd_jax" / "xla"
