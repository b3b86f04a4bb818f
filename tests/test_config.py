import dataclasses
from pathlib import Path

import pytest

from tapd_jax.experiment import config as C

ROOT = Path(__file__).resolve().parent.parent


def test_paper_yaml_is_the_defaults_and_every_table_row_is_a_field():
    cfg = C.load(ROOT / "configs" / "paper.yaml")
    assert cfg == C.Config()
    table = {
        "batch_size_fisher": 32,
        "eval_steps": 100_000,
        "ewc_lambda": 2.0,
        "ewc_gamma": 0.3,
        "gamma": 0.99,
        "ewc_start": 150_000,
        "entropy_coef": 0.01,
        "lr": 7e-4,
        "eps": 1e-5,
        "alpha": 0.99,
        "num_env_steps_agnostic": 300_000,
        "num_env_steps_compress": 300_000,
        "num_env_steps_agnostic_compress": 300_000,
        "num_env_steps_progress": 2_500_000,
        "num_processes": 10,
        "num_visits": 3,
        "value_loss_coef": 0.5,
        "max_grad_norm": 0.5,
        "num_steps_fisher": 100,
        "num_steps": 20,
        "num_samples_drawn": 25,
        "agnostic_tasks": ("SpaceInvaders", "BeamRider"),
        "tasks": ("Pong", "SpaceInvaders", "BeamRider", "DemonAttack", "AirRaid"),
    }
    for key, value in table.items():
        assert getattr(cfg, key) == value, key
    assert all(f.metadata.get("doc") for f in dataclasses.fields(C.Config))


def test_quick_yaml_keeps_the_schedule_and_shrinks_the_steps():
    quick, paper = C.load(ROOT / "configs" / "quick.yaml"), C.Config()
    assert quick.tasks == paper.tasks and quick.num_visits == paper.num_visits
    assert quick.num_processes == paper.num_processes and quick.num_steps == paper.num_steps
    assert quick.num_env_steps_progress < paper.num_env_steps_progress / 100


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        C.Config().lr = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "values, message",
    [
        ({"learning_rate": 0.1}, "config key 'learning_rate': unknown key"),
        ({"lr": "fast"}, "config key 'lr': expected a number"),
        ({"num_steps": 2.5}, "config key 'num_steps': expected an integer"),
        ({"agnostic_phase": 1}, "config key 'agnostic_phase': expected true or false"),
        ({"tasks": ["Pong", "Tetris"]}, "config key 'tasks': unknown game 'Tetris'"),
        ({"tasks": "Pong"}, "config key 'tasks': expected a non-empty list"),
        ({"num_env_steps_progress": 0}, "config key 'num_env_steps_progress': must be positive"),
        ({"num_processes": -3}, "config key 'num_processes': must be positive"),
        ({"method": "sgd"}, "config key 'method': unknown method"),
    ],
)
def test_bad_values_name_the_key(values, message):
    with pytest.raises(C.ConfigError) as e:
        C.from_dict(values)
    assert str(e.value).startswith(message)
    assert "\n" not in str(e.value)


def test_yaml_numbers_in_exponent_form_and_dashes(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("eps: 1e-5\nnum-env-steps-progress: 2.5e6\ntasks: [CartPole-v1]\n")
    cfg = C.load(path)
    assert (
        cfg.eps == 1e-5
        and cfg.num_env_steps_progress == 2_500_000
        and cfg.tasks == ("CartPole-v1",)
    )


def test_cli_values_parse_as_the_field_type():
    assert C.parse_cli_value("tasks", "Pong, BeamRider") == ("Pong", "BeamRider")
    assert C.parse_cli_value("num_env_steps_progress", "1e4") == 10_000
    assert C.parse_cli_value("agnostic_phase", "true") is True
    with pytest.raises(C.ConfigError, match="'num_steps': expected an integer"):
        C.parse_cli_value("num_steps", "2.5")


def test_a_reports_keys_are_refused_in_a_config_and_dropped_from_a_saved_one():
    from tapd_jax.experiment.config import ConfigError, from_saved, load

    for key, value in (("reference_scores", {"Pong": 1.0}), ("questions", "sequence")):
        with pytest.raises(ConfigError, match=f"'{key}': a report's, not a run's.*--design"):
            load(None, {"tasks": ["Pong", "BeamRider"], key: value})
    # a run written before design files: its config.yaml keeps them, its Config has neither
    saved = {"tasks": ["Pong", "BeamRider"], "reference_scores": [-3, 900], "questions": "sequence"}
    cfg = from_saved(saved)
    assert cfg.tasks == ("Pong", "BeamRider")
    assert not {"reference_scores", "questions"} & set(cfg.to_dict())


def test_a_task_named_twice_is_refused():
    from tapd_jax.experiment.config import ConfigError, load

    with pytest.raises(ConfigError, match="a task named twice"):
        load(None, {"tasks": ["Pong", "Pong"]})


def test_a_task_of_its_own_budget_gets_it_in_every_methods_schedule():
    """task_env_steps_progress gives a game its progress phases' length, the others keep
    num_env_steps_progress, in every method's schedule; the key round-trips through a saved config
    (resume) and refuses a game that is none, or a budget that is not a positive whole number."""
    from tapd_jax.experiment.methods import METHODS, schedule

    own = {
        "tasks": ["MinAtar/Breakout", "MinAtar/Asterix"],
        "num_env_steps_progress": 300,
        "task_env_steps_progress": {"MinAtar/Asterix": 1000},
    }
    for method in METHODS:
        cfg = C.load(None, {**own, "method": method, "agnostic_tasks": ["MinAtar/Breakout"]})
        lengths = {(p.task, p.steps) for p in schedule(cfg) if p.kind.startswith("progress")}
        assert lengths == {("MinAtar/Breakout", 300), ("MinAtar/Asterix", 1000)}, method
        assert schedule(C.from_saved(cfg.to_dict())) == schedule(cfg)
    assert C.parse_cli_value("task_env_steps_progress", "MinAtar/Asterix=1000") == {
        "MinAtar/Asterix": 1000.0
    }
    for bad, message in (
        ({"Zork": 1000}, "unknown game 'Zork'"),
        ({"MinAtar/Asterix": 0}, "budget must be a positive"),
        ({"MinAtar/Asterix": 10.5}, "got 10.5"),
    ):
        with pytest.raises(C.ConfigError, match=message):
            C.load(None, {**own, "task_env_steps_progress": bad})


def test_a_saved_config_with_the_old_fisher_minmax_key_loads_as_fisher_norm():
    """fisher_minmax (a bool, before fisher_norm) in a run's saved config: false is none, true the
    authors' min-max; the key itself is gone."""
    saved = C.Config().to_dict()
    del saved["fisher_norm"]
    assert C.from_saved({**saved, "fisher_minmax": False}).fisher_norm == "none"
    assert C.from_saved({**saved, "fisher_minmax": True}).fisher_norm == "minmax"
    with pytest.raises(C.ConfigError, match="fisher_norm"):
        C.load(None, {"fisher_norm": "max"})
