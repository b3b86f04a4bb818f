"""The commands end to end, in this process (their main()), and one real script in a subprocess
(the scripts in bin/ end in the same main())."""

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tapd_jax.commands import evaluate as evaluate_command
from tapd_jax.commands import report as report_command
from tapd_jax.commands import train as train_command

ROOT = Path(__file__).resolve().parent.parent
# every method end to end on MinAtar: conftest's every_method; Pong is the one Atari smoke run
TASKS = ("MinAtar/Breakout", "MinAtar/SpaceInvaders")


ENV = {**os.environ, "JAX_PLATFORMS": "cpu"}


def _run(args, **kw):
    return subprocess.run(
        [sys.executable, *args],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=1800,
        **kw,
    )


@pytest.mark.slow
def test_train_then_evaluate_quick(tmp_path, capsys):
    """The Atari smoke run: plain A2C on Pong and BeamRider, then bin/evaluate three ways."""
    args = ["--config", "configs/quick.yaml", "--runs-dir", str(tmp_path), "--name", "q"]
    args += ["--method", "a2c", "--tasks", "Pong,BeamRider", "--num-visits", "1", "--no-progress"]
    args += ["--num-env-steps-progress", "1000", "--checkpoint-every", "600", "--log-every", "1"]
    assert train_command.main(args) == 0
    capsys.readouterr()
    run = tmp_path / "q"
    assert (run / "config.yaml").exists() and any((run / "tb").iterdir())
    rows = list(csv.DictReader((run / "train_progress.csv").open()))
    assert {r["task"] for r in rows} == {"Pong", "BeamRider"}
    assert int(rows[-1]["env_step"]) == 2000  # 5 rollouts of 10 x 20 per task
    steps = sorted(int(p.name) for p in (run / "checkpoints").iterdir() if p.name.isdigit())
    # every 600 run env steps (3 kept) and each visit's end (kept for good, at its evaluation);
    # the second progress phase's end at 2000, rotating until its evaluation, rotated 600 out
    assert steps == [1000, 1200, 1800, 2000]

    ev = ["--checkpoint", str(run), "--episodes", "1", "--games", "Pong"]
    assert evaluate_command.main(ev) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("Pong"))
    game, network, episodes, mean = line.split()[:4]
    assert (network, episodes) == ("active", "1") and -21 <= float(mean) <= 21
    mid = ["--checkpoint", str(run / "checkpoints" / "1000"), "--episodes", "1", "--games", "Pong"]
    assert evaluate_command.main([*mid, "--network", "both", "--sample"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert sum(ln.startswith("Pong") for ln in printed) == 1  # plain A2C trains no KB
    kb = ["--checkpoint", str(run), "--episodes", "1", "--network", "kb"]
    assert "this run's evaluations score active" in _usage_error(evaluate_command.main, kb, capsys)


def test_progress_compress_logs_then_evaluate_a_boundary_and_report(every_method, tmp_path, capsys):
    """The tiny P&C run (conftest's every_method: two tasks, one visit): what it logged, then
    bin/evaluate at a mid-run boundary and bin/report over it."""
    run = every_method[1]["progress-compress"]
    results = list(csv.DictReader((run / "results.csv").open()))
    seen = {(r["after_task"], r["visit"], r["eval_task"], r["network"]) for r in results}
    assert seen == {(a, "0", e, n) for a in TASKS for e in TASKS for n in ("active", "kb")}
    assert len(results) == 8
    for r in results:
        assert int(r["agent_steps"]) == 80
        if int(r["episodes"]):
            assert math.isfinite(float(r["score"])), r  # finite where an episode completed

    compress = list(csv.DictReader((run / "train_compress.csv").open()))
    assert len(compress) == 2 * 5  # 2 compresses of 5 rollouts of 8 x 5 env steps
    first, second = compress[:5], compress[5:]
    assert all(float(r["ewc_on"]) == 0.0 and float(r["ewc"]) == 0.0 for r in first)
    for i, r in enumerate(second):
        on = i >= 2  # the phase has passed ewc_start=80 env steps from its third rollout on
        assert float(r["ewc_on"]) == float(on)
        assert (float(r["ewc"]) > 0.0) == on
    assert len(list(csv.DictReader((run / "train_fisher_estimate.csv").open()))) == 2

    # a mid-run boundary: the end of the first task visit: 400 + 200 + 80 (64 Fisher samples,
    # 2 rollouts) env steps.
    # bin/evaluate with the run's seed and eval steps gives exactly the in-training evaluation.
    boundary = run / "checkpoints" / "680"
    out = tmp_path / "eval.json"
    args = ["--checkpoint", str(boundary), "--steps", "80", "--games", ",".join(TASKS)]
    assert evaluate_command.main([*args, "--network", "both", "--json", str(out)]) == 0
    got = {
        (r["game"], r["network"]): (r["episodes"], r["mean"])
        for r in json.loads(out.read_text())["results"]
    }
    want = {
        (r["eval_task"], r["network"]): (int(r["episodes"]), float(r["score"]))
        for r in results
        if r["phase_index"] == "3"
    }
    assert got.keys() == want.keys()
    for k in want:
        assert got[k][0] == want[k][0] and (got[k][1] == want[k][1] or math.isnan(want[k][1])), (
            k,
            got[k],
            want[k],
        )

    assert report_command.main([str(run), "--out", str(tmp_path / "report")]) == 0
    md = (tmp_path / "report" / "report.md").read_text()
    assert (
        "| *progress-compress* |" in md and "KB after each task visit" in md and "## Compute" in md
    )
    for fig in ("learning_curves.png", "forward_transfer.png"):
        assert (tmp_path / "report" / fig).stat().st_size > 10_000


# TAPD's variations and every method end to end: tests/test_sweep.py (conftest's every_method)


def _usage_error(main, args, capsys) -> str:
    """main(args) in this process: exit status 2 and one line on stderr -> that line."""
    code = main(args)
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    return err


def test_variation_flag_conflicts_with_another_method(tmp_path, capsys):
    args = ["--variation", "2", "--method", "a2c", "--runs-dir", str(tmp_path)]
    assert "--variation needs --method tapd" in _usage_error(train_command.main, args, capsys)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    "yaml_text, args, message",
    [
        ("lr: fast\n", [], "config key 'lr'"),
        ("colour: red\n", [], "config key 'colour': unknown key"),
        ("tasks: [Pong, Zork]\n", [], "unknown game 'Zork'"),
        (
            "",
            ["--num-env-steps-progress", "-5"],
            "config key 'num_env_steps_progress': must be positive",
        ),
        ("", ["--no-such-flag"], "unrecognized arguments"),
        ("", ["--tasks", "Pendulum-v1"], "config key 'tasks'"),
    ],
)
def test_bad_config_one_line_exit_2_nothing_written(tmp_path, capsys, yaml_text, args, message):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml_text)
    runs = tmp_path / "runs"
    err = _usage_error(
        train_command.main, ["--config", str(cfg), "--runs-dir", str(runs), *args], capsys
    )
    assert message in err
    assert not runs.exists()


def test_the_real_command_turns_a_bad_key_into_one_line_and_exit_2(tmp_path):
    # the scripts in bin/ end in the same main(); one of them started as a user starts it
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("colour: red\n")
    r = _run(["bin/train", "--config", str(cfg), "--runs-dir", str(tmp_path / "runs")])
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "config key 'colour': unknown key" in lines[0]
    assert not (tmp_path / "runs").exists()


def test_existing_run_dir_is_refused(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    args = ["--runs-dir", str(tmp_path), "--name", "x"]
    assert "exists" in _usage_error(train_command.main, args, capsys)


def test_evaluate_missing_checkpoint(tmp_path, capsys):
    args = ["--checkpoint", str(tmp_path)]
    assert "no checkpoint found" in _usage_error(evaluate_command.main, args, capsys)
