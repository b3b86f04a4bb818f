"""The commands end to end, in this process (their main()), and one real script in a subprocess
(the scripts in bin/ end in the same main())."""

import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tapd_jax.commands import evaluate as evaluate_command
from tapd_jax.commands import train as train_command
from tapd_jax.training import checkpoint as ckpt_lib

ROOT = Path(__file__).resolve().parent.parent
# every method end to end on MinAtar: tests/test_every_method.py; Pong is the one Atari smoke run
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

    # ale-py's emulators cannot be saved: a resume inside an Atari phase (at 1800, BeamRider's
    # progress) says in one line that its envs restart, and the run finishes
    cut = tmp_path / "cut"
    shutil.copytree(run, cut)
    shutil.rmtree(cut / "checkpoints" / "2000")
    assert "env_task" not in ckpt_lib.read_meta(cut / "checkpoints" / "1800")
    assert train_command.main(["--resume", str(cut), "--no-progress"]) == 0
    warned = [ln for ln in capsys.readouterr().err.splitlines() if "restart" in ln]
    assert len(warned) == 1 and "on BeamRider" in warned[0], warned


# every method end to end, and P&C's boundary evaluation and report: tests/test_every_method.py


def _usage_error(main, args, capsys) -> str:
    """main(args) in this process: exit status 2 and one line on stderr -> that line."""
    try:
        code = main(args)
    except SystemExit as e:  # argparse's own exit, usage lines and all: a failure below
        code = e.code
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


# every command's game, method and path arguments: (command, its arguments with OUT for a path it
# would write, what the line says)
BAD_ARGUMENTS = [
    ("train", ["--tasks", "MinAtar/Nope", "--runs-dir", "OUT"], "unknown game 'MinAtar/Nope'"),
    ("train", ["--method", "nope", "--runs-dir", "OUT"], "'nope'"),
    ("train", ["--config", "/nope.yaml", "--runs-dir", "OUT"], "/nope.yaml"),
    ("evaluate", ["--checkpoint", "/nope", "--json", "OUT"], "/nope"),
    (
        "evaluate",
        ["--random", "--games", "MinAtar/Nope", "--json", "OUT"],
        "unknown game 'MinAtar/Nope'",
    ),
    ("evaluate", ["--checkpoint", "/nope", "--network", "nope"], "'nope'"),
    ("report", ["/nope", "--out", "OUT"], "no such run directory: /nope"),
    ("report", ["/nope", "--random", "/nope.json", "--out", "OUT"], "/nope"),
    ("snapshot", ["/nope", "--out", "OUT"], "/nope"),
    ("calibrate", ["learner", "/nope", "--out", "OUT"], "no such directory: /nope"),
    ("calibrate", ["nope", "/nope", "--out", "OUT"], "'nope'"),
    ("sweep", ["--methods", "nope", "--sweep-dir", "OUT"], "nope"),
    ("sweep", ["--config", "/nope.yaml", "--sweep-dir", "OUT"], "/nope.yaml"),
    ("sweep", ["--set", "colour=red", "--sweep-dir", "OUT"], "colour"),
    ("bench", ["--game", "Nope", "--json", "OUT"], "'Nope'"),
    ("bench", ["--config", "/nope.yaml", "--json", "OUT"], "/nope.yaml"),
    ("report", ["--out", "OUT"], "required: runs"),
]


@pytest.mark.parametrize(
    "command, args, message", BAD_ARGUMENTS, ids=[f"{c} {a[0]} {a[1]}" for c, a, _ in BAD_ARGUMENTS]
)
def test_every_command_refuses_a_bad_argument_in_one_line_and_writes_nothing(
    tmp_path, capsys, command, args, message
):
    import importlib

    main = importlib.import_module(f"tapd_jax.commands.{command}").main
    out = tmp_path / "out"
    err = _usage_error(main, [str(out) if a == "OUT" else a for a in args], capsys)
    assert message in err and err.startswith(f"bin/{command}: error: "), err
    assert not out.exists()


def test_existing_run_dir_is_refused(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    args = ["--runs-dir", str(tmp_path), "--name", "x"]
    assert "exists" in _usage_error(train_command.main, args, capsys)


def test_evaluate_missing_checkpoint(tmp_path, capsys):
    args = ["--checkpoint", str(tmp_path)]
    assert "no checkpoint found" in _usage_error(evaluate_command.main, args, capsys)
