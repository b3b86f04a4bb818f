"""scale_report.py on made-up run directories: the entropy measures by hand, the KB-value
probe on a checkpoint whose KB value is known, and the grouped table."""

import csv

import jax.numpy as jnp
import pytest
import yaml

from studies.scale_leak import scale_report
from tapd_jax.analysis.runs import load_run
from tapd_jax.envs.games import MINATAR_SPEC
from tapd_jax.experiment.config import PAPER_LITERAL, Config
from tapd_jax.training import checkpoint as ckpt
from tapd_jax.training.phases import fresh_agent

TASKS = ["MinAtar/Breakout", "MinAtar/SpaceInvaders"]
CONFIG = dict(
    method="tapd",
    variation=1,
    agnostic_phase=True,
    tasks=TASKS,
    agnostic_tasks=TASKS,
    num_processes=4,
    num_steps=5,
    num_visits=1,
    num_env_steps_progress=100,
    num_env_steps_compress=20,
    num_samples_drawn=2,
    num_env_steps_agnostic=20,
    num_env_steps_agnostic_compress=20,
    num_steps_fisher=1,
    batch_size_fisher=4,
    eval_steps=20,
    minatar_source="host",
    sticky_action_prob=0.1,
)


def _write(path, name, rows):
    with (path / f"{name}.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]) if rows else ["phase_index"])
        w.writeheader()
        w.writerows(rows)


AGNOSTIC_EXPLORE = dict(
    phase_index=0,
    env_step=40,
    kind="explore",
    label="agnostic_explore",
    task=TASKS[0],
    visit=0,
    env_steps=40,
    wall_s=1.0,
    resumed=0,
)


def _run(root, name, config, explore, progress, phases=(AGNOSTIC_EXPLORE,)):
    """explore: {draw: [entropy per row]}; progress: {task: [entropy per row]} of the first visit;
    phases: the rows of phases.csv."""
    path = root / name
    path.mkdir()
    (path / "config.yaml").write_text(yaml.safe_dump(config))
    _write(
        path,
        "train_agnostic_explore",
        [
            dict(phase_index=3 * d, env_step=20 * k, task=TASKS[0], visit=d, entropy=e)
            for d, es in explore.items()
            for k, e in enumerate(es)
        ],
    )
    _write(
        path,
        "train_progress",
        [
            dict(phase_index=10 + i, env_step=1000 + 20 * k, task=t, visit=0, entropy=e)
            for i, (t, es) in enumerate(progress.items())
            for k, e in enumerate(es)
        ],
    )
    _write(path, "phases", list(phases))
    for name in ("results", "episodes"):
        _write(path, name, [])
    return path


def test_entropy_measures_by_hand(tmp_path):
    path = _run(
        tmp_path,
        "a",
        {**CONFIG, **{k: getattr(Config(), k) for k in PAPER_LITERAL}},
        explore={0: [1.8, 1.6, 1.0, 0.5], 1: [1.7, 1.1, 0.9]},
        progress={TASKS[0]: [1.5] + [0.0] * 19, TASKS[1]: [1.0, 1.2, 1.4]},
    )
    run = load_run(path, [])
    final, low = scale_report.explore_entropy(run)
    # draw 0: mean of its last half [1.0, 0.5] = 0.75; draw 1 (3 rows): rows from index 1,
    # [1.1, 0.9] = 1.0
    assert final == pytest.approx((0.75 + 1.0) / 2) and low == pytest.approx(0.5)
    assert scale_report.start_entropy(run, TASKS[0]) == pytest.approx(
        0.75
    )  # first tenth of 20 rows: 2 rows
    assert scale_report.start_entropy(run, TASKS[1]) == pytest.approx(
        1.0
    )  # fewer than 10 rows: the first
    assert scale_report.kb_value_at_agnostic_end(run) == {}  # no checkpoint kept there


def test_kb_value_probe_reads_the_checkpoint_at_the_end_of_the_agnostic_phase(tmp_path):
    """Three checkpoints, each with its own KB value bias: inside the task-agnostic phase (after its
    explore), at its end (after its compress) and after the first progress phase. The probe reads
    the one at the end: about 50, not 20 or 100."""
    cfg = Config(**CONFIG)
    agent = fresh_agent(cfg, MINATAR_SPEC)

    def with_kb_value_bias(bias):
        critic = {**agent.kb.params["params"]["critic"], "bias": jnp.full((1,), bias)}
        params = {"params": {**agent.kb.params["params"], "critic": critic}}
        return agent.replace(kb=agent.kb.replace(params=params))

    phases = [
        {**AGNOSTIC_EXPLORE, "env_step": 20, "env_steps": 20},
        {
            **AGNOSTIC_EXPLORE,
            "phase_index": 1,
            "kind": "compress",
            "label": "agnostic_compress",
            "env_steps": 20,
        },
        {
            **AGNOSTIC_EXPLORE,
            "phase_index": 2,
            "env_step": 140,
            "kind": "progress",
            "label": "progress",
            "env_steps": 100,
        },
    ]
    path = _run(tmp_path, "b", cfg.to_dict(), explore={0: [1.0]}, progress={}, phases=phases)
    saver = ckpt.Checkpointer(path)
    for step, bias in ((20, -20.0), (40, -50.0), (140, -100.0)):
        meta = {"config": cfg.to_dict(), "progressive_columns": 0}
        saver.save(step, with_kb_value_bias(bias), meta, permanent=True)
    saver.close()
    values = scale_report.kb_value_at_agnostic_end(load_run(path, []))
    assert set(values) == set(TASKS)
    for v in values.values():  # -50 plus the critic's own small output on MinAtar frames
        assert 45.0 < v < 55.0
    # kept with the run: a copy without checkpoints still has it
    import shutil

    shutil.rmtree(path / "checkpoints")
    assert scale_report.kb_value_at_agnostic_end(load_run(path, [])) == values


def test_table_groups_by_setting(tmp_path):
    today = {**CONFIG, **{k: getattr(Config(), k) for k in PAPER_LITERAL}}
    # Breakout's first progress phase, 20 rows: its start entropy is the mean of the first tenth,
    # 1.2 and 1.6 (the rest of the phase, 0.2, is not the start)
    _run(tmp_path, "t0", {**today, "seed": 0}, {0: [1.0, 1.0]}, {TASKS[0]: [1.2] * 2 + [0.2] * 18})
    _run(tmp_path, "t1", {**today, "seed": 1}, {0: [1.4, 1.4]}, {TASKS[0]: [1.6] * 2 + [0.2] * 18})
    _run(
        tmp_path, "old", CONFIG, {0: [0.0, 0.0]}, {TASKS[0]: [0.0]}
    )  # no scale keys: paper-literal
    md = scale_report.build(
        [tmp_path / n for n in ("t0", "t1", "old")], tmp_path / "out"
    ).read_text()
    rows = {
        line.split(" | ")[0].lstrip("| "): line.split(" | ")
        for line in md.splitlines()
        if line.startswith("| tapd")
    }
    assert set(rows) == {"tapd-v1 (2)", "tapd-v1 (paper-literal) (1)"}
    assert (
        rows["tapd-v1 (2)"][1].startswith("1.20 ± ")
        and rows["tapd-v1 (paper-literal) (1)"][1] == "0.00"
    )
    # start entropy, Breakout: mean 1.40 over the two seeds; 95% t half-width, 1 degree of freedom:
    # 12.706 * std([1.2, 1.6], ddof=1) / sqrt(2) = 12.706 * 0.2 = 2.54
    assert rows["tapd-v1 (2)"][5] == "1.40 ± 2.54"
    assert rows["tapd-v1 (paper-literal) (1)"][5] == "0.00"
    assert (tmp_path / "out" / "scale.png").exists()
