"""The game registry (envs/games.py): each record checked against what it stands for, and a game
added to the registry alone trains."""

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import TINY, read_csv

from tapd_jax.commands import train as train_command
from tapd_jax.envs import games
from tapd_jax.envs.games import GAMES, MINATAR, MINATAR_SPEC, Game
from tapd_jax.envs.meta import MetaEnv
from tapd_jax.experiment.config import ConfigError, check_game

ROOT = Path(__file__).resolve().parent.parent


def test_the_random_scores_are_the_measurements_means():
    """Each record's random_score is the mean of its game's 100 random episodes in the kept
    measurement (bin/evaluate --random, docs/results.md), to the digit."""
    measured = json.loads((ROOT / "results" / "random_scores" / "random_scores.json").read_text())
    means = {r["game"]: float(np.mean(r["scores"])) for r in measured["results"]}
    assert set(means) == set(games.games(MINATAR)) == set(games.random_scores())
    for name, mean in means.items():
        assert GAMES[name].random_score == pytest.approx(mean, abs=1e-12), name


def test_records_that_cannot_work_are_refused():
    ok = dict(name="MinAtar/X", backend=MINATAR, spec=MINATAR_SPEC, action_map=tuple(range(6)))
    with pytest.raises(ValueError, match="backend"):
        Game(**{**ok, "backend": "snes"}, host_module="x")
    with pytest.raises(ValueError, match="5 actions in its map"):
        Game(**{**ok, "action_map": (0, 1, 2, 3, 4)}, host_module="x")
    with pytest.raises(ValueError, match="needs its host_module"):
        Game(**ok)
    with pytest.raises(ValueError, match="registered already"):
        games.register(GAMES["MinAtar/Breakout"])


def test_a_game_added_to_the_registry_alone_trains_on_a_tiny_config(tmp_path, monkeypatch):
    """A new name whose record alone says what it is (the reference Breakout on the host, its
    actions mirrored) is a game of the config, steps in the Meta-Environment with its action map,
    and trains to the end of a tiny run."""
    mirrored = (0, 3, 2, 1, 4, 5)  # left and right swapped: the env must read the record's map
    new = Game("MinAtar/Mirrored", MINATAR, MINATAR_SPEC, mirrored, host_module="breakout")
    with pytest.raises(ConfigError, match="unknown game 'MinAtar/Mirrored'"):
        check_game(new.name, "--tasks")
    monkeypatch.setitem(GAMES, new.name, new)
    check_game(new.name, "--tasks")
    assert games.is_minatar(new.name) and not games.is_jax_native(new.name)

    # the new game's action 1 (left) is Breakout's 3 (right): the same frames, unlike Breakout's
    # own action 1
    envs = [MetaEnv(name, 1, seed=0) for name in (new.name, "MinAtar/Breakout", "MinAtar/Breakout")]
    for env in envs:
        env.reset()
    for _ in range(5):
        frames = [env.step(np.array([a])).obs for env, a in zip(envs, (1, 3, 1), strict=True)]
    np.testing.assert_array_equal(frames[0], frames[1])
    assert not np.array_equal(frames[0], frames[2])

    args = [
        "--config",
        str(TINY),
        "--method",
        "a2c",
        "--tasks",
        new.name,
        "--num-visits",
        "1",
        "--runs-dir",
        str(tmp_path),
        "--name",
        "new",
        "--no-progress",
    ]
    assert train_command.main(args) == 0
    rows = read_csv(tmp_path / "new" / "train_progress.csv")
    assert rows and {r["task"] for r in rows} == {new.name}


def test_a_minatar_game_is_named_in_one_place():
    """No string of the package's code but the registry's names a MinAtar game, its reference
    module or its gymnax port (docstrings and comments may)."""
    import ast

    records = [GAMES[name] for name in games.games(MINATAR)]
    names = {r.name for r in records} | {r.host_module for r in records}
    names |= {r.gymnax_id for r in records if r.gymnax_id}
    found = []
    for path in sorted((ROOT / "tapd_jax").rglob("*.py")):
        tree = ast.parse(path.read_text())
        docstrings = {
            id(node.body[0].value)
            for node in ast.walk(tree)
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
            and node.body
            and isinstance(node.body[0], ast.Expr)
            and isinstance(node.body[0].value, ast.Constant)
        }
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                if id(node) not in docstrings and any(n in node.value for n in names):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value[:60]!r}")
    assert found and all(f.startswith("tapd_jax/envs/games.py:") for f in found), found
