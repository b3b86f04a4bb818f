"""bin/report on synthetic run directories with known numbers, and on damaged ones."""

import csv
import json
from pathlib import Path

import numpy as np
import yaml

from tapd_jax.analysis.report import build_report
from tapd_jax.commands.report import main
from tapd_jax.experiment import runfiles
from tapd_jax.experiment.config import PAPER_LITERAL, Config

RESULTS = runfiles.RESULTS.fields


# a run of today's code records every key; without these it reads as one from before they existed
# (paper-literal)
TODAYS_SCALE_OPTIONS = {k: getattr(Config(), k) for k in PAPER_LITERAL}


def _run(
    root: Path, name: str, method: str, seed: int, active: dict, kb: dict | None = None, random=None
) -> Path:
    """A run directory: tasks Pong, BeamRider, 2 visits; active[(visit, task)] = score."""
    d = root / name
    d.mkdir(parents=True)
    cfg = {
        "method": method,
        "seed": seed,
        "tasks": ["Pong", "BeamRider"],
        "num_visits": 2,
        "num_env_steps_progress": 1000,
        "num_env_steps_compress": 200,
        "num_steps_fisher": 1,
        "batch_size_fisher": 32,
        "reference_scores": {
            "Pong": 15.0,
            "BeamRider": 1000.0,
        },  # the normalisation's 1 (from-scratch A2C)
        **TODAYS_SCALE_OPTIONS,
    }
    (d / "config.yaml").write_text(yaml.safe_dump(cfg))
    with (d / "results.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=RESULTS)
        w.writeheader()
        for (visit, task), score in active.items():
            for net, value in (("active", score), ("kb", (kb or {}).get((visit, task), score / 2))):
                w.writerow(
                    dict(
                        env_step=0,
                        phase_index=0,
                        after_task=task,
                        visit=visit,
                        eval_task=task,
                        network=net,
                        score=value,
                        episodes=3,
                        agent_steps=100,
                    )
                )
    with (d / "episodes.csv").open("w", newline="") as f:
        w = csv.DictWriter(
            f, fieldnames=("phase_index", "env_step", "phase", "task", "visit", "score", "length")
        )
        w.writeheader()
        for k in range(1, 6):
            w.writerow(
                dict(
                    phase_index=0,
                    env_step=200 * k,
                    phase="progress",
                    task="Pong",
                    visit=0,
                    score=k,
                    length=10,
                )
            )
    with (d / "train_progress.csv").open("w", newline="") as f:
        w = csv.DictWriter(
            f, fieldnames=("phase_index", "env_step", "phase", "task", "visit", "entropy")
        )
        w.writeheader()
        for k in range(1, 6):
            w.writerow(
                dict(
                    phase_index=0,
                    env_step=200 * k,
                    phase="progress",
                    task="Pong",
                    visit=0,
                    entropy=1.3 - 0.1 * k,
                )
            )
    with (d / "phases.csv").open("w", newline="") as f:
        w = csv.DictWriter(
            f,
            fieldnames=(
                "phase_index",
                "env_step",
                "kind",
                "label",
                "task",
                "visit",
                "env_steps",
                "wall_s",
                "resumed",
            ),
        )
        w.writeheader()
        w.writerow(
            dict(
                phase_index=0,
                env_step=1000,
                kind="progress",
                label="progress",
                task="Pong",
                visit=0,
                env_steps=1000,
                wall_s=10.0,
                resumed=0,
            )
        )
    if random:
        (d / "evaluations").mkdir()
        (d / "evaluations" / "random-1.json").write_text(
            json.dumps({"results": [{"game": g, "mean": s} for g, s in random.items()]})
        )
    return d


def _rows(md: str, method: str) -> list[str]:
    return [ln for ln in md.splitlines() if ln.startswith(f"| *{method}*")]


def test_table_arrows_bold_and_normalised(tmp_path):
    a = _run(
        tmp_path,
        "pc",
        "progress-compress",
        0,
        {(0, "Pong"): -5.0, (0, "BeamRider"): 700.0, (1, "Pong"): 10.0, (1, "BeamRider"): 600.0},
        random={"Pong": -20.0, "BeamRider": 300.0},
    )
    b = _run(
        tmp_path,
        "tapd",
        "tapd",
        0,
        {(0, "Pong"): 15.0, (0, "BeamRider"): 500.0, (1, "Pong"): 12.0, (1, "BeamRider"): 1000.0},
    )
    md = build_report([a, b], tmp_path / "out").read_text()
    pc, tapd = _rows(md, "progress-compress"), _rows(md, "tapd-v1")
    assert pc[0] == "| *progress-compress* | -5.00 | **700.00** |"
    assert tapd[0] == "| *tapd-v1* | **15.00** | 500.00 |"
    assert pc[1] == "| *progress-compress* | 10.00 ↑ | 600.00 ↓ |"
    assert tapd[1] == "| *tapd-v1* | **12.00** ↓ | **1000.00** ↑ |"
    # normalised: Pong reference 15, random -20 (the run's own evaluation: the package's JSON has
    # no Atari game); BeamRider reference 1000, random 300 -> means over visits
    pc_norm = [(-5 + 20) / 35, (10 + 20) / 35], [(700 - 300) / 700, (600 - 300) / 700]
    line = next(ln for ln in md.splitlines() if ln.startswith("| progress-compress |"))
    cells = [float(c) for c in line.strip("|").split("|")[1:]]
    np.testing.assert_allclose(cells[:2], [np.mean(pc_norm[0]), np.mean(pc_norm[1])], atol=0.006)
    for fig in ("learning_curves.png", "forward_transfer.png"):
        assert (tmp_path / "out" / fig).stat().st_size > 10_000
    assert "| progress-compress | progress | 0.2 min | 1000 | 100 |" in md


def test_two_methods_two_seeds_give_mean_and_spread(tmp_path):
    runs = [
        _run(tmp_path, "pc0", "progress-compress", 0, {(0, "Pong"): 10.0, (0, "BeamRider"): 100.0}),
        _run(tmp_path, "pc1", "progress-compress", 1, {(0, "Pong"): 20.0, (0, "BeamRider"): 300.0}),
        _run(tmp_path, "t0", "tapd", 0, {(0, "Pong"): 0.0, (0, "BeamRider"): 400.0}),
        _run(tmp_path, "t1", "tapd", 1, {(0, "Pong"): 4.0, (0, "BeamRider"): 600.0}),
    ]
    md = build_report(runs, tmp_path / "out").read_text()
    # mean ± the sample SD over seeds (n - 1 in its denominator: 10, 20 -> 7.07)
    assert (
        _rows(md, "progress-compress")[0]
        == "| *progress-compress* | **15.00 ± 7.07** | 200.00 ± 141.42 |"
    )
    assert _rows(md, "tapd-v1")[0] == "| *tapd-v1* | 2.00 ± 2.83 | **500.00 ± 141.42** |"
    assert "(2 seeds)" not in md  # seeds show in the figure legend, not the text


def test_missing_and_truncated_files_are_reported(tmp_path):
    good = _run(tmp_path, "pc", "progress-compress", 0, {(0, "Pong"): 1.0})
    broken = _run(tmp_path, "broken", "progress-compress", 1, {(0, "Pong"): 2.0})
    (broken / "phases.csv").unlink()
    text = (broken / "episodes.csv").read_text()
    (broken / "episodes.csv").write_text(text + "0,1200,progress")  # a row cut by a kill
    md = build_report([good, broken, tmp_path / "nowhere", tmp_path], tmp_path / "out").read_text()
    section = md[md.index("## Missing or damaged inputs") :]
    assert f"`{broken}`: missing phases.csv" in section
    assert f"`{broken / 'episodes.csv'}`: 1 truncated or malformed row(s) skipped" in section
    assert f"`{tmp_path / 'nowhere'}`: no such directory" in section
    assert f"`{tmp_path}`: no config.yaml" in section
    assert "no random-policy score for Pong, BeamRider" in section


def test_cli_exit_codes(tmp_path, capsys):
    assert main([str(tmp_path / "none")]) == 2
    # a directory that is not a run: one line on stderr, exit 2, no report written
    (tmp_path / "notes").mkdir()
    capsys.readouterr()
    assert main([str(tmp_path / "notes"), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"bin/report: error: not a run directory: {tmp_path / 'notes'}"
    assert not (tmp_path / "r").exists()
    run = _run(tmp_path, "pc", "progress-compress", 0, {(0, "Pong"): 1.0})
    assert main([str(run), "--out", str(tmp_path / "o")]) == 0
    assert (tmp_path / "o" / "report.md").exists()
    # runs none of which loads (a config.yaml that is not YAML), a sweep without runs: one line
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "config.yaml").write_text("tasks: [unclosed")
    capsys.readouterr()
    assert main([str(tmp_path / "bad"), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"bin/report: error: no usable run (1 given): {tmp_path}/bad/config.yaml: "
        "not valid YAML (skipped)"
    ]
    assert not (tmp_path / "b").exists()
    (tmp_path / "sweep").mkdir()
    (tmp_path / "sweep" / "sweep.json").write_text("{}")
    assert main([str(tmp_path / "sweep")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"bin/report: error: {tmp_path}/sweep/runs holds no run directory"
    )


def _finish(run_dir: Path) -> Path:
    """Gives the run a phases.csv row for every phase of its schedule (a finished run)."""
    from tapd_jax.analysis.runs import load_runs
    from tapd_jax.experiment import methods

    (run,) = load_runs([run_dir], [])
    with (run_dir / "phases.csv").open("a", newline="") as f:
        w = csv.writer(f)
        for i in range(1, len(methods.schedule(run.cfg))):
            w.writerow([i, 1000, "progress", "progress", "Pong", 0, 0, 1.0, 0])
    return run_dir


def test_a_sweep_s_report_leaves_out_unfinished_runs_and_a_plain_one_marks_them(tmp_path):
    """A sweep's numbers count finished runs only, so its report.md must not average a run still
    under way into its tables; a report over run directories keeps it, marked."""
    done = _finish(_run(tmp_path, "pc0", "progress-compress", 0, {(0, "Pong"): 10.0}))
    partial = _run(tmp_path, "pc1", "progress-compress", 1, {(0, "Pong"): 20.0})
    swept = build_report([done, partial], tmp_path / "sweep", finished_only=True).read_text()
    assert _rows(swept, "progress-compress")[0] == "| *progress-compress* | 10.00 | - |"
    assert f"Left out, unfinished: `{partial}`." in swept and f"`{partial}`: " not in swept
    plain = build_report([done, partial], tmp_path / "plain").read_text()
    assert _rows(plain, "progress-compress")[0] == "| *progress-compress* | 15.00 ± 7.07 | - |"
    assert f"- `{partial}`: progress-compress, seed 1" in plain
    assert plain.count("(unfinished)") == 1 and f"{partial}`: progress-compress" in plain
    # a sweep none of whose runs has finished yet says so, not that its runs hold no rows
    none_yet = build_report([partial], tmp_path / "none", finished_only=True).read_text()
    assert "(no finished run yet)" in none_yet and "no results.csv rows" not in none_yet


def test_a_one_visit_reference_covers_only_the_first_visit_of_the_learning_curves(tmp_path):
    """The revisits borrow a one-visit a2c: on a figure of two visits, its curve is the first
    visit's steps and nothing after (not stretched over both visits' positions)."""
    from tapd_jax.analysis.figures import CURVE_POINTS, curve_axis, task_curve
    from tapd_jax.analysis.runs import load_runs

    two = _run(tmp_path, "pc", "progress-compress", 0, {(0, "Pong"): 1.0})
    one = _run(tmp_path, "a2c", "a2c", 0, {(0, "Pong"): 1.0})
    cfg = yaml.safe_load((one / "config.yaml").read_text())
    (one / "config.yaml").write_text(yaml.safe_dump({**cfg, "num_visits": 1}))
    short = _run(tmp_path, "short", "a2c", 1, {(0, "Pong"): 1.0})
    (short / "config.yaml").write_text(
        yaml.safe_dump({**cfg, "num_visits": 1, "num_env_steps_progress": 500})
    )
    pc, run, half_budget = load_runs([two, one, short], [])
    # the axis is the most visits and the largest budget, whichever run comes last
    assert curve_axis([pc, run], "Pong") == curve_axis([run, pc], "Pong") == (1000, 2)
    # episodes end at env steps 200, 400, ..., 1000 of the 1000-step visit, scores 1..5; the
    # axis: 2 visits of 1000 steps in CURVE_POINTS = 100 bins of 20 steps
    assert CURVE_POINTS == 100
    curve = task_curve(run, "episodes", "score", "Pong", (1000, 2), [])
    assert np.isnan(curve[:10]).all()  # before the first episode ends
    assert curve[10] == 1.0 and curve[40] == 4.0 and curve[49] == 4.0  # the visit's own steps
    assert np.isnan(curve[50:]).all()  # the second visit, which the run never had
    # a budget of 500 a visit on the axis of 1000: its episodes at 200 and 400, nothing past 500
    curve = task_curve(half_budget, "episodes", "score", "Pong", (1000, 2), [])
    assert curve[10] == 1.0 and curve[24] == 2.0 and np.isnan(curve[25:]).all()


def test_a_variance_panel_goes_to_a_log_scale_only_when_its_bars_span_over_a_hundredfold():
    from tapd_jax.analysis.figures import LOG_SPAN, wide_span

    assert LOG_SPAN == 100
    # finetune's revisits: 8.5 against P&C's 0.002 (4,250-fold)
    assert wide_span({"finetune": np.array([0.005, 8.5]), "pc": np.array([0.002, np.nan])})
    assert not wide_span({"a": np.array([0.01, 0.99]), "b": np.array([0.5])})  # 99-fold
    # a one-visit method's zero variance and a missing task's nan are no bars: they do not count
    assert not wide_span({"a2c": np.array([0.0, np.nan]), "pc": np.array([0.01, 0.5])})


def test_the_forward_transfer_variances_are_the_figure_s_in_numbers():
    from tapd_jax.analysis.report import _variance_table

    nan = np.nan
    norm = {
        # visits x tasks: task A 0.2, 0.4, 0.9 (variance 0.0867), task B 1.0, 1.0, 1.0 (0)
        "pc": np.array([[0.2, 1.0], [0.4, 1.0], [0.9, 1.0]]),
        "a2c": np.array([[0.5, 0.9], [nan, nan], [nan, nan]]),  # one visit
    }
    rows = _variance_table(norm)
    # across tasks, by visit: (0.4^2, 0.3^2, 0.05^2) -> mean 0.0842; a2c 0.04 at its one visit
    assert "| pc | 0.043 | 0.084 |" in rows
    assert "| a2c | - | 0.040 |" in rows
    assert _variance_table({"a2c": np.array([[0.5, 0.9]])}) == []
