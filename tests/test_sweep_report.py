"""The run tables and readers of the reports on small made-up run directories (the comparison's
metrics and report: tests/test_metrics.py)."""

import csv
import math

import pytest
import yaml
from helpers import CONFIG as TWO_TASKS
from helpers import A, B

from tapd_jax.analysis import stats
from tapd_jax.analysis.runs import load_run
from tapd_jax.experiment.runfiles import RESULTS

# progress 100 env steps (10 updates of 2 envs x 5 steps), compress 10, Fisher 4 samples (one
# 10-step rollout): P&C phases 0 progress A, 1 compress, 2 fisher, 3 evaluate, 4 progress B
# (starts at env step 120), ..., 7 evaluate
CONFIG = {k: v for k, v in TWO_TASKS.items() if k != "reference_scores"} | {"num_visits": 1}
RANDOM = {A: 1.0, B: 0.0}


def _write(path, name, fields, rows):
    with (path / f"{name}.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fields)
        w.writeheader()
        w.writerows(rows)


def make_run(root, name, method, seed, results, episodes, wall=(60.0,)):
    """results: {(phase_index, after_task): {(network, eval_task): score}};
    episodes: [(phase_index, env_step, task, score)]; phases.csv has a row for each wall time (a
    finished run: one per phase of its schedule)."""
    path = root / name
    path.mkdir()
    (path / "config.yaml").write_text(yaml.safe_dump({**CONFIG, "method": method, "seed": seed}))
    _write(
        path,
        "results",
        list(RESULTS.fields),
        [
            dict(
                env_step=0,
                phase_index=i,
                after_task=t,
                visit=0,
                eval_task=e,
                network=n,
                score=s,
                episodes=1,
                agent_steps=10,
            )
            for (i, t), cells in results.items()
            for (n, e), s in cells.items()
        ],
    )
    _write(
        path,
        "episodes",
        ["phase_index", "env_step", "phase", "task", "visit", "score", "length"],
        [
            dict(phase_index=i, env_step=k, phase="progress", task=t, visit=0, score=s, length=5)
            for i, k, t, s in episodes
        ],
    )
    _write(
        path,
        "phases",
        [
            "phase_index",
            "env_step",
            "kind",
            "label",
            "task",
            "visit",
            "env_steps",
            "wall_s",
            "resumed",
        ],
        [
            dict(
                phase_index=i,
                env_step=0,
                kind="progress",
                label="progress",
                task=A,
                visit=0,
                env_steps=0,
                wall_s=w,
                resumed=0,
            )
            for i, w in enumerate(wall)
        ],
    )
    _write(
        path, "train_progress", ["phase_index", "env_step", "phase", "task", "visit", "entropy"], []
    )
    return path


def pc_run(root, seed, first_a=4.0):
    return make_run(
        root,
        f"pc_s{seed}",
        "progress-compress",
        seed,
        {
            (3, A): {("active", A): first_a, ("active", B): 1.0, ("kb", A): 3.0, ("kb", B): 0.5},
            (7, B): {("active", A): 2.0, ("active", B): 6.0, ("kb", A): 2.0, ("kb", B): 5.0},
        },
        [(0, 10, A, 0.0), (0, 50, A, 2.0), (0, 100, A, 4.0), (4, 130, B, 3.0)],
        wall=(30.0, 30.0, 0, 0, 30.0, 30.0, 0, 0),
    )


def test_ci95_is_the_t_interval_of_the_mean():
    mean, half = stats.ci95([4.0, 6.0])
    assert mean == 5.0 and half == pytest.approx(12.706 * math.sqrt(2) / math.sqrt(2))
    mean, half = stats.ci95([1.0, 2.0, 3.0, float("nan")])  # nan ignored: n = 3, sd 1, t 4.303
    assert mean == 2.0 and half == pytest.approx(4.303 / math.sqrt(3))
    assert stats.ci95([7.0])[0] == 7.0 and math.isnan(stats.ci95([7.0])[1])


def test_results_table_of_a_run(tmp_path):
    from tapd_jax.analysis.tables import results_table

    run = pc_run(tmp_path, 0)
    lines = results_table(run).splitlines()
    assert lines[0].split() == ["after", "task", "visit", "network", A, B]
    assert [ln.split() for ln in lines[1:]] == [  # in the run's order: the visit to A, then to B
        [A, "v1", "active", "4.00", "1.00"],
        [A, "v1", "kb", "3.00", "0.50"],
        [B, "v1", "active", "2.00", "6.00"],
        [B, "v1", "kb", "2.00", "5.00"],
    ]
    (tmp_path / "empty").mkdir()
    assert results_table(tmp_path / "empty") is None  # no evaluations (plain A2C): no table


def test_a_gzipped_csv_reads_as_the_csv(tmp_path):
    import gzip
    import shutil

    run = load_run(pc_run(tmp_path, 0), [])
    path = tmp_path / "pc_s0" / "episodes.csv"
    with path.open("rb") as src, gzip.open(path.with_name("episodes.csv.gz"), "wb") as dst:
        shutil.copyfileobj(src, dst)
    path.unlink()
    again = load_run(tmp_path / "pc_s0", [])
    assert again.tables["episodes"] == run.tables["episodes"] and len(run.tables["episodes"]) == 4


def test_the_continual_plot_gives_an_outlying_panel_its_own_y_scale():
    """finetune's keeper tops 6 (its last task trained three times over): its panel alone gets
    its own scale; P&C's (top 1.0) and TAPD's (0.7) share one, within 3x the median top."""
    import numpy as np

    from tapd_jax.analysis.comparison_figures import SHARE_SPAN, _own_scales

    assert SHARE_SPAN == 3

    def panel(top: float) -> np.ndarray:  # 2 seeds x 2 tasks x 4 evaluations, one mean = top
        pos = np.zeros((2, 2, 4))
        pos[:, 1, 3] = [top - 0.1, top + 0.1]
        pos[0, 0, 0] = np.nan  # a missing evaluation is no value
        return pos

    panels = [("finetune", panel(6.0)), ("pc", panel(1.0)), ("tapd", panel(0.7))]
    assert _own_scales(panels) == {"finetune"}
    # one low panel (0.25) makes no healthy one an outlier: the median (1.0) is the reference
    assert _own_scales([*panels, ("ewc", panel(0.25))]) == {"finetune"}
    assert _own_scales(panels[1:]) == set()
    assert _own_scales([("a", np.full((1, 1, 2), np.nan))]) == set()
